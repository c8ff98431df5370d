"""Stale neighbour information: prediction against the exact unicycle, the error bound as
an invariant over random manoeuvres, and the rules of guidance.stale.apply."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings, strategies as hst

from fdm.unicycle import UnicycleFleet
from guidance import stale as st


def fly(x, y, course, speed, rates, dt):
    """Integrate a unicycle exactly through piecewise-constant turn rates."""
    f = UnicycleFleet(np.array([[x, y]]), np.array([course]), np.array([speed]))
    for w in rates:
        f.command(np.array([w]))
        f.step(dt)
    s = f.state()
    return s.pos_m[0], s.course_rad[0]


def test_constant_turn_prediction_is_the_exact_arc():
    rng = np.random.default_rng(3)
    for _ in range(50):
        x, y, c = rng.uniform(-100, 100), rng.uniform(-100, 100), rng.uniform(-np.pi, np.pi)
        v, w, age = rng.uniform(5, 30), rng.uniform(-0.8, 0.8), rng.uniform(0, 2)
        px, py, pc = st.predict(np.array([x]), np.array([y]), np.array([c]), np.array([v]),
                                np.array([w]), np.array([age]), np.array([True]))
        (tx, ty), tc = fly(x, y, c, v, [w], age)
        assert abs(px[0] - tx) < 1e-9 and abs(py[0] - ty) < 1e-9
        assert abs(np.angle(np.exp(1j * (pc[0] - tc)))) < 1e-12


def test_straight_prediction_when_not_turning():
    px, py, pc = st.predict(np.array([0.0]), np.array([0.0]), np.array([np.pi / 2]), np.array([10.0]),
                            np.array([0.5]), np.array([2.0]), np.array([False]))
    assert abs(px[0]) < 1e-12 and abs(py[0] - 20.0) < 1e-12 and pc[0] == np.pi / 2


@settings(max_examples=200, deadline=None)
@given(speed=hst.floats(1.0, 40.0), w0=hst.floats(-0.7, 0.7), age=hst.floats(0.0, 3.0),
       seed=hst.integers(0, 10_000), turning=hst.booleans())
def test_error_bound_holds_for_any_manoeuvre_within_the_rate_limit(speed, w0, age, seed, turning):
    """Whatever j does with |omega| <= omega_max, it ends within the bound of the prediction."""
    w_max = 0.7
    rng = np.random.default_rng(seed)
    steps = 60
    dt = age / steps
    kind = rng.integers(3)
    if kind == 0:
        rates = rng.uniform(-w_max, w_max, steps)
    elif kind == 1:  # the extreme: hard over the other way at once
        rates = np.full(steps, -np.sign(w0 or 1.0) * w_max)
    else:
        rates = np.full(steps, rng.choice([-w_max, w_max]))
    (tx, ty), _ = fly(0.0, 0.0, 0.3, speed, rates, dt)
    px, py, _ = st.predict(np.array([0.0]), np.array([0.0]), np.array([0.3]), np.array([speed]),
                           np.array([w0]), np.array([age]), np.array([turning]))
    assumed = w0 if turning else 0.0
    bound = st.prediction_error_bound(np.array([speed]), np.array([assumed]), np.array([w_max]),
                                      np.array([age]))[0]
    assert np.hypot(tx - px[0], ty - py[0]) <= bound + 1e-6


def _apply(spec, age, known=True, own=(0.0, -100.0), omega=0.3):
    one = lambda v: np.array([float(v)])  # noqa: E731
    return st.apply(spec, one(0.0), one(0.0), one(np.pi / 2), one(20.0), one(omega),
                    np.array([known]), one(age), one(0.6), one(12.0), one(own[0]), one(own[1]))


def test_fresh_state_is_used_as_is():
    v = _apply(st.StaleSpec(), 0.0)
    assert v.x[0] == 0.0 and v.y[0] == 0.0 and v.r_c3bf_m[0] == 12.0 and v.known[0] and v.keep[0]


def test_old_rate_is_not_trusted_and_radius_widens_capped():
    spec = st.StaleSpec(rate_trust_s=0.5, margin_cap_r=2.0)
    v = _apply(spec, 0.4)
    assert v.known[0]
    grow = st.prediction_error_bound(np.array([20.0]), np.array([0.3]), np.array([0.6]), np.array([0.4]))[0]
    assert abs(v.r_c3bf_m[0] - (12.0 + grow)) < 1e-12
    v = _apply(spec, 0.8)
    assert not v.known[0]  # worst case from now on; and predicted straight
    assert abs(v.x[0]) < 1e-12 and abs(v.y[0] - 16.0) < 1e-12
    v = _apply(spec, 0.95)
    assert abs(v.r_c3bf_m[0] - (12.0 + 0.5 * 20.0 * 0.6 * 0.95 ** 2)) < 1e-12  # straight: assumed rate 0
    v = _apply(st.StaleSpec(margin_cap_r=2.0, lost_after_s=5.0), 3.0)
    assert v.r_c3bf_m[0] == 12.0 + 24.0  # capped at 2 r


def test_widened_radius_stays_below_the_predicted_distance():
    v = _apply(st.StaleSpec(margin_cap_r=5.0), 0.9, own=(0.0, 40.0))  # predicted 18 m ahead, 22 m away
    d = np.hypot(v.x[0] - 0.0, v.y[0] - 40.0)
    assert v.r_c3bf_m[0] <= 0.98 * d + 1e-12 and v.r_c3bf_m[0] > 12.0


def test_lost_neighbour_rules():
    obst = _apply(st.StaleSpec(lost_after_s=1.0, forget_after_s=5.0), 2.0)
    assert obst.lost[0] and obst.keep[0] and not obst.known[0]
    assert not _apply(st.StaleSpec(lost_after_s=1.0, forget_after_s=5.0), 6.0).keep[0]
    assert not _apply(st.StaleSpec(lost="forget", lost_after_s=1.0), 2.0).keep[0]


def test_disabled_measures_fly_on_the_raw_state():
    v = _apply(st.StaleSpec(enabled=False), 3.0)
    assert v.x[0] == 0.0 and v.y[0] == 0.0 and v.r_c3bf_m[0] == 12.0 and v.known[0] and not v.lost[0]


def test_margin_is_taken_at_the_given_margin_age():
    spec = st.StaleSpec(margin_cap_r=5.0)
    one = lambda v: np.array([float(v)])  # noqa: E731
    args = (one(0.0), one(0.0), one(np.pi / 2), one(20.0), one(0.3), np.array([True]))
    fresh = st.apply(spec, *args, one(0.1), one(0.6), one(12.0), one(0.0), one(-100.0))
    held = st.apply(spec, *args, one(0.1), one(0.6), one(12.0), one(0.0), one(-100.0), margin_age=one(0.6))
    later = st.apply(spec, *args, one(0.6), one(0.6), one(12.0), one(0.0), one(-100.0))
    assert fresh.r_c3bf_m[0] < held.r_c3bf_m[0]
    # the margin held at the envelope equals the margin of a state that old (straight, rate not trusted
    # there, so compare the bound directly); the prediction itself still uses the true age
    bound = st.prediction_error_bound(np.array([20.0]), np.array([0.3]), np.array([0.6]), np.array([0.6]))[0]
    assert abs(held.r_c3bf_m[0] - (12.0 + bound)) < 1e-12
    assert held.y[0] == fresh.y[0] and later.y[0] != fresh.y[0]
