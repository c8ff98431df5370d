"""GVF and heading controller against finite differences and closed forms."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from guidance import GvfLaw
from guidance.gvf import cross, field, field_rate, omega_ref, rot_e, unit
from guidance.paths import Circle, Ellipse, Superellipse

ELL = Ellipse(25.0, 13.0, rotation=-np.pi / 4)


def _angle(v):
    return np.arctan2(v[..., 1], v[..., 0])


@settings(max_examples=80, deadline=None)
@given(st.floats(-40, 40), st.floats(-40, 40), st.floats(-np.pi, np.pi), st.floats(0.5, 20),
       st.sampled_from([1, -1]), st.floats(0.05, 3.0))
def test_field_rate_matches_central_difference(x, y, heading, speed, sigma, ke):
    """m_d_dot along p_dot equals d/dt m_d(p + p_dot t) at t = 0 (relative 1e-6)."""
    p = np.array([x, y])
    p_dot = speed * unit(heading)
    eps = 1e-5
    fd = (field(ELL, p + eps * p_dot, ke, sigma)[0] - field(ELL, p - eps * p_dot, ke, sigma)[0]) / (2 * eps)
    an = field_rate(ELL, p, p_dot, ke, sigma)
    assert np.allclose(an, fd, rtol=1e-6, atol=1e-9 * max(1.0, np.abs(an).max()))


@settings(max_examples=80, deadline=None)
@given(st.floats(-40, 40), st.floats(-40, 40), st.floats(0.5, 20), st.sampled_from([1, -1]),
       st.floats(0.05, 3.0), st.sampled_from([ELL, Circle(7.0, (2, 1)), Superellipse(9, 6, 4, rotation=0.2)]))
def test_aligned_aircraft_turns_at_the_rate_of_the_field_direction(x, y, speed, sigma, ke, path):
    """With the velocity along m_d the k_d term vanishes and omega_ref is exactly the
    rate of change of the field's direction along the trajectory (finite difference)."""
    p = np.array([x, y])
    m_d = field(path, p, ke, sigma)[0]
    if np.linalg.norm(m_d) < 1e-3:
        return  # field singular (centre of the ellipse)
    heading = _angle(m_d)
    p_dot = speed * unit(heading)
    eps = 1e-6
    a1 = _angle(field(path, p + eps * p_dot, ke, sigma)[0])
    a0 = _angle(field(path, p - eps * p_dot, ke, sigma)[0])
    fd = np.angle(np.exp(1j * (a1 - a0))) / (2 * eps)
    w = omega_ref(path, p, heading, speed, ke, kd=2.0, direction=sigma)
    assert w == pytest.approx(fd, rel=1e-5, abs=1e-7)


def test_published_law_differentiates_along_the_field_vector():
    p = np.array([12.0, -3.0])
    m_d = field(ELL, p, 0.3, 1)[0]
    heading = _angle(m_d)
    w_pub = omega_ref(ELL, p, heading, 9.0, 0.3, 2.0, 1, GvfLaw.PUBLISHED)
    ff = cross(m_d, field_rate(ELL, p, m_d, 0.3, 1)) / np.dot(m_d, m_d)
    assert w_pub == pytest.approx(ff, rel=1e-12)
    # the correct law scales the feed-forward with speed; the published one does not
    w1 = omega_ref(ELL, p, heading, 1.0, 0.3, 2.0, 1)
    w9 = omega_ref(ELL, p, heading, 9.0, 0.3, 2.0, 1)
    assert w9 == pytest.approx(9 * w1, rel=1e-9)
    assert omega_ref(ELL, p, heading, 1.0, 0.3, 2.0, 1, GvfLaw.PUBLISHED) == pytest.approx(w_pub)


def test_circle_steady_turn_rate_on_the_path():
    """On a circle of radius R, flying the tangent at speed s: omega_ref = -sigma s / R."""
    R, s = 5.0, 3.0
    c = Circle(R)
    for sigma in (1, -1):
        for ang in np.linspace(0, 2 * np.pi, 7):
            p = R * unit(ang)
            tangent = sigma * rot_e(c.grad(p))
            w = omega_ref(c, p, _angle(tangent), s, ke=1.0, kd=2.0, direction=sigma)
            assert w == pytest.approx(-sigma * s / R, rel=1e-12)


def test_direction_convention_clockwise_is_plus_one():
    c = Circle(1.0)
    m_d = field(c, np.array([1.0, 0.0]), 0.5, 1)[0]  # east point of the circle
    assert m_d[1] < 0  # clockwise: heading south there


def test_heading_error_term_turns_towards_the_field():
    p = np.array([30.0, 0.0])
    m_d = field(ELL, p, 0.3, 1)[0]
    base = _angle(m_d)
    w_left = omega_ref(ELL, p, base - 0.5, 5.0, 0.3, 2.0, 1)  # heading to the right of the field
    w_right = omega_ref(ELL, p, base + 0.5, 5.0, 0.3, 2.0, 1)
    w0 = omega_ref(ELL, p, base, 5.0, 0.3, 2.0, 1)
    assert w_left > w0 > w_right


def test_vectorised_over_leading_axes():
    rng = np.random.default_rng(3)
    p = rng.uniform(-30, 30, size=(4, 5, 2))
    h = rng.uniform(-3, 3, size=(4, 5))
    s = rng.uniform(1, 5, size=(4, 5))
    sig = np.where(rng.random((4, 5)) > 0.5, 1, -1)
    w = omega_ref(ELL, p, h, s, 0.3, 2.0, sig)
    assert w.shape == (4, 5)
    assert w[2, 3] == pytest.approx(omega_ref(ELL, p[2, 3], h[2, 3], s[2, 3], 0.3, 2.0, sig[2, 3]))


def test_fleet_turn_rate_matches_the_broadcasting_law():
    """omega_ref_fleet (one compiled pass on an ellipse, the guidance tick's call) gives
    omega_ref's turn rates, for both GVF laws, both orbit directions, and on a path
    without the ellipse kernel (which takes omega_ref's route)."""
    from guidance.gvf import omega_ref_fleet
    from guidance.paths import Superellipse
    from guidance.types import GvfLaw

    rng = np.random.default_rng(11)
    p = rng.uniform(-700.0, 700.0, size=(40, 2))
    heading = rng.uniform(-np.pi, np.pi, 40)
    speed = rng.uniform(14.0, 26.0, 40)
    sigma = rng.choice([-1.0, 1.0], 40)
    paths = (ELL, Ellipse(450.0, 280.0, center=(25.0, -40.0), rotation=-np.pi / 4),
             Superellipse(400.0, 300.0, 4.0, rotation=0.3))
    for path in paths:
        for law in (GvfLaw.CORRECT, GvfLaw.PUBLISHED):
            want = omega_ref(path, p, heading, speed, 0.8, 1.3, sigma, law)
            got = omega_ref_fleet(path, p, heading, speed, 0.8, 1.3, sigma, law)
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)
