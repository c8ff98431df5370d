"""Turn rate <-> bank angle of a coordinated level turn."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from guidance.fixedwing import bank_for_turn_rate, max_turn_rate, turn_rate_for_bank
from guidance.units import G0_M_S2


@settings(max_examples=200, deadline=None)
@given(st.floats(-1.2, 1.2), st.floats(8.0, 40.0))
def test_round_trip(bank, v):
    w = turn_rate_for_bank(bank, v)
    assert bank_for_turn_rate(w, v, np.pi / 2) == pytest.approx(bank, abs=1e-12)


def test_hand_values_and_sign():
    # 30 deg right bank at 22 m/s: g tan(30 deg) / 22 = 0.25736 rad/s clockwise
    w = turn_rate_for_bank(np.radians(30), 22.0)
    assert w == pytest.approx(-G0_M_S2 * np.tan(np.radians(30)) / 22.0)
    assert w == pytest.approx(-0.257358, abs=1e-6)
    assert bank_for_turn_rate(0.3, 20.0, 1.0) < 0  # counter-clockwise turn: left wing down


def test_bank_limit_and_omega_max():
    lim = np.radians(35)
    assert abs(bank_for_turn_rate(5.0, 20.0, lim)) == pytest.approx(lim)
    wmax = max_turn_rate(lim, 20.0)
    assert abs(bank_for_turn_rate(wmax, 20.0, lim)) == pytest.approx(lim)
    assert abs(bank_for_turn_rate(0.99 * wmax, 20.0, lim)) < lim


def test_the_fleet_and_compiled_forms_are_bit_for_bit_the_numpy_form():
    """The batch tick's one-buffer form and fast_tick's compiled pieces (with numpy's
    arctangent between them) give exactly bank_for_turn_rate's bits, limits and NaN included."""
    from guidance.fixedwing import bank_for_turn_rate_fleet, clip_bank, tan_bank_cmd

    rng = np.random.default_rng(7)
    va = rng.uniform(15.0, 30.0, 400)
    omega = np.concatenate((rng.normal(0.0, 0.6, 397), [np.nan, 5.0, -5.0]))
    lim = np.radians(40.0)
    want = bank_for_turn_rate(omega, va, lim)
    assert np.sum(np.abs(want) == lim) >= 2 and np.isnan(want[-3])  # the limits and a NaN are exercised
    np.testing.assert_array_equal(bank_for_turn_rate_fleet(omega, -va, lim), want)
    x = np.array([tan_bank_cmd(-v, w) for v, w in zip(va, omega)])
    got = np.array([clip_bank(b, lim) for b in np.arctan(x)])
    np.testing.assert_array_equal(got, want)
