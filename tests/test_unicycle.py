"""The unicycle's exact arc integration."""

import numpy as np
import pytest

from fdm.unicycle import UnicycleFleet, arc_step
from guidance.angles import wrap_pi_incl_pi


def test_full_circle_returns_to_start_and_radius_is_s_over_omega():
    f = UnicycleFleet(np.zeros((1, 2)), np.array([0.0]), np.array([2.0]))
    w = 0.5
    f.command(np.array([w]))
    n = 400
    pts = []
    for _ in range(n):
        f.step(2 * np.pi / w / n)
        pts.append(f.pos[0].copy())
    assert np.allclose(f.pos[0], 0.0, atol=1e-9)
    centre = np.array([0.0, 2.0 / w])
    assert np.allclose(np.hypot(*(np.array(pts) - centre).T), 2.0 / w, rtol=1e-12)


def test_step_size_does_not_change_the_arc():
    p0, h0 = np.array([[1.0, 2.0]]), np.array([0.3])
    a, ha = arc_step(p0, h0, np.array([3.0]), np.array([0.7]), 1.0)
    b, hb = p0, h0
    for _ in range(100):
        b, hb = arc_step(b, hb, np.array([3.0]), np.array([0.7]), 0.01)
    assert np.allclose(a, b, atol=1e-10) and np.allclose(ha, hb)


def test_straight_line_limit():
    p, h = arc_step(np.zeros((1, 2)), np.array([np.pi / 2]), np.array([4.0]), np.array([0.0]), 0.5)
    assert np.allclose(p, [[0.0, 2.0]])


def test_wrap():
    assert wrap_pi_incl_pi(np.array([3 * np.pi]))[0] == pytest.approx(np.pi)
    assert wrap_pi_incl_pi(np.array([-np.pi / 2 - 2 * np.pi]))[0] == pytest.approx(-np.pi / 2)


def test_bad_speeds_are_rejected():
    with pytest.raises(ValueError, match="speeds"):
        UnicycleFleet(np.zeros((2, 2)), np.zeros(2), np.array([1.0, 0.0]))
