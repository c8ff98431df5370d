"""Turn rate <-> bank angle of a coordinated level turn."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from guidance.fixedwing import G0_M_S2, bank_for_turn_rate, max_turn_rate, turn_rate_for_bank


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
