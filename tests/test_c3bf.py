"""C3BF terms against central finite differences of h along the unicycle dynamics.

Along p_dot_k = s_k (cos th_k, sin th_k), th_dot_k = omega_k the barrier's derivative is
dh/dt = Lf h + Lg h^i omega_i + Lg h^j omega_j. We integrate both robots exactly
(arc flow) for +/- eps, +/- 2 eps and compare the central difference (fourth-order
stencil) with the analytic value: relative error <= 1e-6 (issue #2).
"""

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

from fdm.unicycle import arc_step
from guidance.c3bf import barrier, pair_terms
from guidance.gvf import unit

angles = st.floats(-np.pi, np.pi)
speeds = st.floats(0.2, 25.0)
rates = st.floats(-3.0, 3.0)


def _h_along(t, p_i, th_i, s_i, w_i, p_j, th_j, s_j, w_j, r, d):
    pi, hi = arc_step(p_i[None], np.array([th_i]), np.array([s_i]), np.array([w_i]), t)
    pj, hj = arc_step(p_j[None], np.array([th_j]), np.array([s_j]), np.array([w_j]), t)
    return barrier(pi[0], s_i * unit(hi[0]), pj[0], s_j * unit(hj[0]), r, d)


@settings(max_examples=300, deadline=None)
@given(st.floats(-20, 20), st.floats(-20, 20), angles, speeds, rates,
       st.floats(1.1, 30.0), angles, angles, speeds, rates,
       st.floats(0.2, 3.0), st.floats(0.0, 1.0))
def test_h_dot_matches_central_difference(x, y, th_i, s_i, w_i, dist_over_r, bearing, th_j, s_j,
                                          w_j, r, d):
    p_i = np.array([x, y])
    p_j = p_i + dist_over_r * r * unit(bearing)
    v_i, v_j = s_i * unit(th_i), s_j * unit(th_j)
    t = pair_terms(p_i, v_i, p_j, v_j, r, d)
    # stay clear of the two places where h is not differentiable: |v| = 0 and q = 0
    assume(np.linalg.norm(v_j - v_i) > 0.05 * max(s_i, s_j))
    assume(t.q > 0.05 * t.dist)
    # step: a small fraction of the smallest length scale (q) travelled at the fastest
    # relative speed; fourth-order central stencil, truncation ~ (1e-3)^4
    eps = 1e-3 * min(float(t.q), 1.0) / max(s_i + s_j, abs(w_i) + abs(w_j), 1.0)
    h = lambda tau: _h_along(tau, p_i, th_i, s_i, w_i, p_j, th_j, s_j, w_j, r, d)  # noqa: E731
    fd = (-h(2 * eps) + 8 * h(eps) - 8 * h(-eps) + h(-2 * eps)) / (12 * eps)
    analytic = t.lf + t.lg_i * w_i + t.lg_j * w_j
    scale = abs(t.lf) + abs(t.lg_i * w_i) + abs(t.lg_j * w_j)
    assert abs(analytic - fd) <= 1e-6 * scale + 1e-9


def test_psi_is_h_dot_plus_class_k_term():
    p_i, p_j = np.array([0.0, 0.0]), np.array([3.0, 0.5])
    v_i, v_j = np.array([2.0, 0.0]), np.array([0.5, 0.2])
    t = pair_terms(p_i, v_i, p_j, v_j, 1.0, 0.6)
    psi = t.psi(0.3, t.lg_j * -0.1, 2.0)
    assert psi == pytest.approx(t.lf + 0.3 * t.lg_i - 0.1 * t.lg_j + 2.0 * t.h**3, rel=1e-14)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.1, 5.0), st.floats(0.0, 1.0), st.floats(1.0, 50.0))
def test_adaptive_radius_properties(r, d, ratio):
    """rho(r) = r, rho <= |p| beyond r, rho increasing in |p|; d = 1 gives rho = |p|."""
    p_i = np.zeros(2)
    v = np.array([1.0, 0.0])
    at_r = pair_terms(p_i, v, np.array([r, 0.0]), -v, r, d)
    assert at_r.rho == pytest.approx(r, rel=1e-12)
    far = pair_terms(p_i, v, np.array([ratio * r, 0.0]), -v, r, d)
    farther = pair_terms(p_i, v, np.array([1.01 * ratio * r, 0.0]), -v, r, d)
    assert far.rho <= far.dist * (1 + 1e-12)
    assert farther.rho >= far.rho * (1 - 1e-12)
    one = pair_terms(p_i, v, np.array([ratio * r, 0.0]), -v, r, 1.0)
    assert one.rho == pytest.approx(one.dist, rel=1e-12)


def test_head_on_is_unsafe_and_diverging_is_safe():
    p_i, p_j = np.zeros(2), np.array([5.0, 0.0])
    closing = pair_terms(p_i, np.array([1.0, 0.0]), p_j, np.array([-1.0, 0.0]), 1.0, 0.6)
    opening = pair_terms(p_i, np.array([-1.0, 0.0]), p_j, np.array([1.0, 0.0]), 1.0, 0.6)
    assert closing.h < 0 < opening.h


def test_lg_terms_closed_form():
    """Lg h^i = c . E v_i and Lg h^j = -c . E v_j with c = p + v q/|v| (hand-computed case)."""
    p_i, p_j = np.array([0.0, 0.0]), np.array([4.0, 0.0])
    v_i, v_j = np.array([1.0, 0.0]), np.array([0.0, 1.0])
    r, d = 1.0, 0.5
    t = pair_terms(p_i, v_i, p_j, v_j, r, d)
    rho = 1.0 * 4.0**0.5  # 2
    q = np.sqrt(16 - rho**2)
    v = v_j - v_i
    c = np.array([4.0, 0.0]) + v * q / np.linalg.norm(v)
    E = np.array([[0, 1], [-1, 0]])
    assert t.rho == pytest.approx(rho)
    assert t.lg_i == pytest.approx(c @ (E @ v_i))
    assert t.lg_j == pytest.approx(-c @ (E @ v_j))


def test_broadcasts_over_leading_axes():
    rng = np.random.default_rng(0)
    p_i = rng.normal(size=(3, 4, 2)) * 10
    v_i = rng.normal(size=(3, 4, 2))
    p_j = rng.normal(size=(4, 2)) * 10
    v_j = rng.normal(size=(1, 4, 2))
    t = pair_terms(p_i, v_i, p_j, v_j, 0.6, 0.6)
    assert t.h.shape == (3, 4)
    one = pair_terms(p_i[1, 2], v_i[1, 2], p_j[2], v_j[0, 2], 0.6, 0.6)
    assert t.lg_i[1, 2] == pytest.approx(one.lg_i)


def test_degenerate_geometry_stays_finite():
    # identical velocities (|v| = 0) and a pair already inside r
    same = pair_terms(np.zeros(2), np.array([1.0, 0.0]), np.array([2.0, 0.0]), np.array([1.0, 0.0]), 1.0, 0.6)
    inside = pair_terms(np.zeros(2), np.array([1.0, 0.0]), np.array([0.5, 0.0]), np.array([0.0, 1.0]), 1.0, 0.6)
    for t in (same, inside):
        for name in ("h", "lf", "lg_i", "lg_j"):
            assert np.isfinite(getattr(t, name))
    assert bool(inside.inside) and not bool(same.inside)
