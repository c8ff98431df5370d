"""The swarm law in a constant wind (guidance.wind, the wind terms of guidance.c3bf).

An aircraft at airspeed V_a and air heading psi flies over the ground at
v_g = V_a (cos psi, sin psi) + w, and its bank sets psi_dot. Every term is checked against
finite differences of that motion (exact arcs of the air velocity plus the drift), not
against the formulas it implements; still air must reproduce the seed's terms bit for bit.
"""

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

from guidance import wind as windlaw
from guidance.c3bf import barrier, pair_terms
from guidance.gvf import omega_ref, unit
from guidance.paths import Ellipse
from guidance.stale import predict as predict_arc

angles = st.floats(-np.pi, np.pi)
airspeeds = st.floats(12.0, 32.0)
rates = st.floats(-0.6, 0.6)
winds = st.floats(0.0, 10.0)


def _fly(p, psi, va, psi_dot, w, t):
    """Position and ground velocity after t s at heading rate psi_dot in wind w (exact)."""
    x, y, psi1 = predict_arc(np.array([p[0]]), np.array([p[1]]), np.array([psi]), np.array([va]),
                             np.array([psi_dot]), t, True)
    pos = np.array([x[0], y[0]]) + w * t
    return pos, va * unit(psi1[0]) + w


def _course(v):
    return np.arctan2(v[..., 1], v[..., 0])


@settings(max_examples=300, deadline=None)
@given(st.floats(-200, 200), st.floats(-200, 200), angles, airspeeds, rates,
       st.floats(1.2, 15.0), angles, angles, airspeeds, rates, winds, angles,
       st.floats(0.0, 1.0))
def test_wind_h_dot_matches_central_difference(x, y, psi_i, va_i, w_i, dist_over_r, bearing, psi_j, va_j,
                                               w_j, wind_speed, wind_dir, d):
    """dh/dt along the windy motion = Lf h + Lg h^i psi_dot_i + Lg h^j psi_dot_j."""
    r = 12.0
    w = wind_speed * unit(wind_dir)
    p_i = np.array([x, y])
    p_j = p_i + dist_over_r * r * unit(bearing)
    v_i, v_j = va_i * unit(psi_i) + w, va_j * unit(psi_j) + w
    t = pair_terms(p_i, v_i, p_j, v_j, r, d, wind=w)
    assume(np.linalg.norm(v_j - v_i) > 0.05 * max(va_i, va_j))
    assume(t.q > 0.05 * t.dist)
    eps = 1e-3 * min(float(t.q), 1.0) / max(va_i + va_j + 2 * wind_speed, 1.0)

    def h(tau):
        pi, vi = _fly(p_i, psi_i, va_i, w_i, w, tau)
        pj, vj = _fly(p_j, psi_j, va_j, w_j, w, tau)
        return barrier(pi, vi, pj, vj, r, d)

    fd = (-h(2 * eps) + 8 * h(eps) - 8 * h(-eps) + h(-2 * eps)) / (12 * eps)
    analytic = t.lf + t.lg_i * w_i + t.lg_j * w_j
    scale = abs(t.lf) + abs(t.lg_i * w_i) + abs(t.lg_j * w_j)
    assert abs(analytic - fd) <= 1e-6 * scale + 1e-7


def test_still_air_lg_terms_would_be_wrong_in_wind():
    """The still-air Lg h^i (c . E v_i on the ground velocity) misses dh/dt in wind: the
    check above would fail without the wind terms."""
    w = np.array([8.0, 0.0])
    p_i, p_j = np.zeros(2), np.array([40.0, 10.0])
    psi_i, psi_j, va = 0.3, 2.0, 20.0
    v_i, v_j = va * unit(psi_i) + w, va * unit(psi_j) + w
    windy = pair_terms(p_i, v_i, p_j, v_j, 12.0, 0.6, wind=w)
    still = pair_terms(p_i, v_i, p_j, v_j, 12.0, 0.6)
    assert windy.h == still.h and windy.lf == still.lf  # the drift is the same
    eps = 1e-4
    h = lambda tau: barrier(*_fly(p_i, psi_i, va, 0.4, w, tau), *_fly(p_j, psi_j, va, 0.0, w, tau),  # noqa: E731
                            12.0, 0.6)
    fd = (h(eps) - h(-eps)) / (2 * eps)
    assert fd == pytest.approx(windy.lf + 0.4 * windy.lg_i, rel=1e-6)
    assert abs(fd - (still.lf + 0.4 * still.lg_i)) > 1e-2 * abs(fd)


def test_zero_wind_is_the_seed_bit_for_bit():
    """With w = 0 the Lg terms are the seed's c . E v_i and -c . E v_j, written out here in
    the kernel's order of operations: equal to the last bit."""
    rng = np.random.default_rng(3)
    p_i, p_j = rng.normal(size=(50, 2)) * 30, rng.normal(size=(50, 2)) * 30
    v_i, v_j = rng.normal(size=(50, 2)) * 10, rng.normal(size=(50, 2)) * 10
    t = pair_terms(p_i, v_i, p_j, v_j, 12.0, 0.6, wind=(0.0, 0.0))
    p, v = p_j - p_i, v_j - v_i
    vn = np.sqrt(v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1])
    scale = t.q / vn
    cx, cy = p[:, 0] + v[:, 0] * scale, p[:, 1] + v[:, 1] * scale
    np.testing.assert_array_equal(t.lg_i, cx * v_i[:, 1] - cy * v_i[:, 0])
    np.testing.assert_array_equal(t.lg_j, cy * v_j[:, 0] - cx * v_j[:, 1])


@settings(max_examples=200, deadline=None)
@given(angles, airspeeds, rates, winds, angles)
def test_heading_rate_gives_the_course_rate(psi, va, chi_dot, wind_speed, wind_dir):
    """Flying heading_rate(chi_dot) turns the ground track at chi_dot (finite difference);
    course_rate is its inverse."""
    assume(wind_speed < 0.9 * va)
    w = wind_speed * unit(wind_dir)
    v = va * unit(psi) + w
    psi_dot = windlaw.heading_rate(chi_dot, v, w)
    eps = 1e-5
    c = lambda tau: _course(_fly(np.zeros(2), psi, va, float(psi_dot), w, tau)[1])  # noqa: E731
    fd = np.angle(np.exp(1j * (c(eps) - c(-eps)))) / (2 * eps)
    assert fd == pytest.approx(chi_dot, rel=1e-6, abs=1e-9)
    assert float(windlaw.course_rate(psi_dot, v, w)) == pytest.approx(chi_dot, rel=1e-12, abs=1e-15)


def test_predict_is_the_flown_trochoid():
    """windlaw.predict against a fine Euler integration of the windy turn."""
    w = np.array([5.0, -2.0])
    pos = np.array([[10.0, 20.0], [0.0, 0.0]])
    va = np.array([18.0, 25.0])
    psi = np.array([0.7, -2.0])
    psi_dot = np.array([0.3, -0.25])
    vel = va[:, None] * unit(psi) + w
    p1, v1 = windlaw.predict(pos, vel, psi_dot, w, 2.0)
    n = 200000
    dt = 2.0 / n
    p, ps = pos.copy(), psi.copy()
    for _ in range(n):
        p = p + (va[:, None] * unit(ps + 0.5 * psi_dot * dt) + w) * dt
        ps = ps + psi_dot * dt
    np.testing.assert_allclose(p1, p, atol=1e-6)
    np.testing.assert_allclose(v1, va[:, None] * unit(ps) + w, atol=1e-9)


def test_windy_gvf_tracks_the_path_with_heading_rates():
    """A lone aircraft flying psi_dot = heading_rate(omega_ref) in a 8 m/s wind settles on
    the ellipse; flying omega_ref itself as the heading rate (the still-air law) does not
    track nearly as well. Kinematic, exact arcs, 0.1 s steps, 300 s."""
    path = Ellipse(450.0, 280.0, rotation=-np.pi / 4)
    w = np.array([8.0, 0.0])
    va = 16.0
    wmax = 9.80665 * np.tan(np.radians(43.0)) / va

    def fly(convert):
        p, psi = np.array([[-500.0, 0.0]]), np.array([np.pi / 2])
        worst = 0.0
        for k in range(3000):
            v = va * unit(psi) + w
            wr = omega_ref(path, p, _course(v), np.hypot(v[:, 0], v[:, 1]), 1.0, 1.0, 1)
            u = windlaw.heading_rate(wr, v, w) if convert else wr
            u = np.clip(u, -wmax, wmax)
            p, v = windlaw.predict(p, v, u, w, 0.1)
            psi = _course(v - w)
            if k * 0.1 > 150.0:
                worst = max(worst, float(abs(path.phi(p)[0])))
        return worst

    converted, unconverted = fly(True), fly(False)
    # measured: 3.2e-4 (under 0.1 m) against 3.3e-2 (5-9 m) unconverted
    assert converted < 2e-3
    assert unconverted > 10 * converted


def test_decide_and_decide_pairs_agree_in_wind():
    """The perfect-comms decision and the exchange path's (neighbours given per pair, as
    received, here exactly) convert the same rates in wind and decide the same turn rates."""
    from types import SimpleNamespace

    from guidance import GvfLaw, NeighbourRate
    from guidance.paths import Circle
    from guidance.core import GuidanceCore, SwarmSpec

    n = 6
    rng = np.random.default_rng(11)
    w = np.array([5.0, -3.0])
    va = rng.uniform(14.0, 28.0, n)
    ang = np.linspace(0, 0.3, n)  # an arc of 90 m: close enough for constraints
    pos = np.column_stack((300 * np.cos(ang), 300 * np.sin(ang))) + rng.normal(size=(n, 2)) * 5
    psi = ang - np.pi / 2 + rng.normal(size=n) * 0.2
    vel = va[:, None] * unit(psi) + w
    ones = np.ones(n)
    spec = SwarmSpec(group_names=("a",), group=np.zeros(n, int), sigma=ones, r_safety_m=12 * ones, d=0.6 * ones,
                     gamma=7e-5 * ones, omega_max_rad_s=0.6 * ones, airspeed_m_s=va,
                     relation=np.zeros((1, 1), np.int8), r_c3bf_m=18 * ones, wind_m_s=(5.0, -3.0))
    core = GuidanceCore(spec, Circle(300.0), 1.0, 1.0, GvfLaw.CORRECT, 400.0, 5.0, NeighbourRate.KNOWN, 50.0,
                        lead_s=0.3)
    course, gs = _course(vel), np.hypot(vel[:, 0], vel[:, 1])
    omega_last = rng.normal(size=n) * 0.1
    active = np.ones(n, bool)
    a = core.decide(pos, vel, course, gs, active, omega_last)
    pairs = SimpleNamespace(i=a.pair_i, j=a.pair_j, pos=pos[a.pair_j], vel=vel[a.pair_j], omega=omega_last[a.pair_j],
                            known=np.ones(len(a.pair_i), bool), r_c3bf_m=spec.r_c3bf_m[a.pair_i])
    b = core.decide_pairs(pos, vel, course, gs, active, pairs, omega_own_rad_s=omega_last)
    assert len(a.pair_i) > 0 and np.any(a.n_active > 0)
    np.testing.assert_allclose(b.omega, a.omega, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(b.omega_ref, a.omega_ref, rtol=1e-12)


def test_the_wind_triangle_heading_flies_the_course():
    """heading_for_course: V_a (cos psi, sin psi) + w points along the course asked for, and a
    crosswind as fast as the airspeed is refused."""
    from guidance.wind import heading_for_course

    rng = np.random.default_rng(5)
    for _ in range(200):
        chi, va = rng.uniform(-np.pi, np.pi), rng.uniform(12.0, 30.0)
        we, wn = rng.uniform(-8.0, 8.0, 2)
        psi = heading_for_course(chi, va, we, wn)
        ground = va * np.array([np.cos(psi), np.sin(psi)]) + (we, wn)
        along = ground @ (np.cos(chi), np.sin(chi))
        across = ground @ (-np.sin(chi), np.cos(chi))
        assert along > 0.0 and abs(across) < 1e-9
    with pytest.raises(ValueError, match="crosswind"):
        heading_for_course(0.0, 10.0, 0.0, 10.0)
