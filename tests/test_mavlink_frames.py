"""comms.frames: ENU <-> NED, course <-> NED heading, quaternion <-> Euler (round trips and
hand-checked values). Tolerances: 1e-9 (float64 arithmetic)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from comms.frames import (
    course_enu_to_ned,
    course_ned_to_enu,
    enu_to_ned,
    euler_from_quat,
    ned_to_enu,
    quat_from_euler,
)
from guidance.angles import wrap_2pi, wrap_pi

finite = st.floats(-1e4, 1e4, allow_nan=False)
angle = st.floats(-20.0, 20.0, allow_nan=False)


def _ang_diff(a, b):
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


@pytest.mark.parametrize("enu, ned", [
    ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),   # east
    ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0)),   # north
    ((0.0, 0.0, 1.0), (0.0, 0.0, -1.0)),  # up is minus down
    ((3.0, -4.0, 100.0), (-4.0, 3.0, -100.0)),
])
def test_enu_ned_known_vectors(enu, ned):
    np.testing.assert_allclose(enu_to_ned(enu), ned)
    np.testing.assert_allclose(ned_to_enu(ned), enu)


@given(st.tuples(finite, finite, finite))
def test_enu_ned_round_trip(v):
    np.testing.assert_allclose(ned_to_enu(enu_to_ned(v)), v, rtol=0, atol=1e-9)
    np.testing.assert_allclose(enu_to_ned(ned_to_enu(v)), v, rtol=0, atol=1e-9)


def test_enu_ned_broadcasts_over_leading_axes():
    v = np.arange(12.0).reshape(4, 3)
    out = enu_to_ned(v)
    assert out.shape == (4, 3)
    np.testing.assert_allclose(out[:, 0], v[:, 1])


@pytest.mark.parametrize("course_deg, heading_deg", [
    (0.0, 90.0),     # flying east
    (90.0, 0.0),     # north
    (180.0, 270.0),  # west
    (-90.0, 180.0),  # south
    (45.0, 45.0),    # north-east
])
def test_course_heading_known_values(course_deg, heading_deg):
    assert math.isclose(math.degrees(course_enu_to_ned(math.radians(course_deg))), heading_deg, abs_tol=1e-9)
    back = course_ned_to_enu(math.radians(heading_deg))
    assert _ang_diff(back, math.radians(course_deg)) < 1e-12


@given(angle)
def test_course_heading_round_trip_and_ranges(c):
    h = course_enu_to_ned(c)
    assert 0.0 <= h < 2 * math.pi
    c2 = course_ned_to_enu(h)
    assert -math.pi <= c2 < math.pi
    assert _ang_diff(c2, c) < 1e-9


def test_course_velocity_consistency():
    """The NED heading of a course is the atan2 of the NED velocity components (east over north)."""
    for c in np.linspace(-3, 3, 13):
        vn, ve, _ = enu_to_ned((math.cos(c), math.sin(c), 0.0))
        assert _ang_diff(course_enu_to_ned(c), math.atan2(ve, vn)) < 1e-12


def test_wrap_ranges():
    assert 0.0 <= wrap_2pi(-1e-18) < 2 * math.pi  # np.mod alone would give exactly 2 pi
    assert wrap_pi(math.pi) == -math.pi
    assert isinstance(wrap_pi(0.3), float)
    assert wrap_2pi(np.array([-0.1, 7.0])).shape == (2,)


def test_wrap_of_a_float_is_the_same_double_as_the_array_path():
    """A Python float takes the scalar shortcut; an array the numpy path. Every log was
    recorded with the latter's doubles, so the two must agree to the bit, signed zeros,
    the 2 pi round-up, huge and non-finite inputs included."""
    rng = np.random.default_rng(7)
    xs = [0.0, -0.0, 1e-300, -1e-300, 5e-324, -5e-324, -1e-17, -1e-18, math.pi, -math.pi, 2 * math.pi,
          -2 * math.pi, 1e300, -1e300, math.inf, -math.inf, math.nan, *rng.normal(0.0, 10.0, 4000),
          *rng.uniform(-1e6, 1e6, 1000), *(k * math.pi + d for k in range(-8, 9) for d in (-1e-15, 0.0, 1e-15))]
    xs = [float(x) for x in xs]
    arr = np.array(xs)
    with np.errstate(invalid="ignore"):
        for f in (wrap_2pi, wrap_pi):
            want = f(arr)
            got = [f(x) for x in xs]
            assert all(type(g) is float for g in got)
            # the bytes of the doubles: equal values, the same sign of zero, NaN where NaN
            assert np.array(got).tobytes() == want.tobytes(), f.__name__


def test_pure_roll_quaternion():
    """Right wing down 30 deg is a +30 deg rotation about body x (forward)."""
    q = quat_from_euler(math.radians(30), 0.0, 0.0)
    np.testing.assert_allclose(q, (math.cos(math.radians(15)), math.sin(math.radians(15)), 0.0, 0.0), atol=1e-15)
    roll, pitch, yaw = euler_from_quat(q)
    assert math.isclose(roll, math.radians(30), abs_tol=1e-12)
    assert abs(pitch) < 1e-12 and abs(yaw) < 1e-12


@settings(max_examples=300)
@given(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))
def test_quat_euler_round_trip(roll, pitch, yaw):
    q = quat_from_euler(roll, pitch, yaw)
    assert math.isclose(sum(c * c for c in q), 1.0, abs_tol=1e-12)
    r2, p2, y2 = euler_from_quat(q)
    assert _ang_diff(r2, roll) < 1e-8 and abs(p2 - pitch) < 1e-8 and _ang_diff(y2, yaw) < 1e-8


def test_euler_from_quat_normalises_and_rejects_garbage():
    q = [2.0 * c for c in quat_from_euler(0.4, 0.0, 0.0)]
    assert math.isclose(euler_from_quat(q)[0], 0.4, abs_tol=1e-12)
    for bad in ([0, 0, 0, 0], [math.nan, 0, 0, 0], [math.inf, 1, 0, 0]):
        with pytest.raises(ValueError):
            euler_from_quat(bad)
