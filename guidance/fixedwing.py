"""Coordinated-turn relations between turn rate and bank angle.

Sign convention: turn rate omega is counter-clockwise positive (course increasing);
bank is right-wing-down positive, which turns the aircraft clockwise. Hence a
coordinated level turn at true airspeed V has omega = -g tan(bank) / V.
(With ENU and counter-clockwise course this minus sign is the one frame flip;
it lives here and nowhere else.)

``turn_gain`` k: an autopilot whose turns are not coordinated flies k times the
coordinated rate, omega = -k g tan(bank) / V (ArduPlane SITL's plane model: k = 0.745,
measured; ``shoal fly`` measures k in flight). k = 1 is the coordinated turn.
"""

from __future__ import annotations

import numpy as np

G0_M_S2 = 9.80665  # standard gravity, m/s^2 (ISO 80000-3)


def bank_for_turn_rate(omega_rad_s: np.ndarray, airspeed_m_s: np.ndarray,
                       bank_limit_rad: float | np.ndarray, turn_gain: float = 1.0) -> np.ndarray:
    """Bank angle (rad, right wing down positive) for a turn at omega.

    bank = atan(-V omega / (k g)), clipped to +/- bank_limit_rad (k = turn_gain).
    """
    g = G0_M_S2 if turn_gain == 1.0 else turn_gain * G0_M_S2
    bank = np.arctan(-np.asarray(airspeed_m_s) * np.asarray(omega_rad_s) / g)
    lim = np.asarray(bank_limit_rad, dtype=float)
    return np.minimum(np.maximum(bank, -lim), lim)


def turn_rate_for_bank(bank_rad: np.ndarray, airspeed_m_s: np.ndarray, turn_gain: float = 1.0) -> np.ndarray:
    """Turn rate (rad/s, counter-clockwise positive) of a level turn (coordinated: k = 1)."""
    g = G0_M_S2 if turn_gain == 1.0 else turn_gain * G0_M_S2
    return -g * np.tan(np.asarray(bank_rad)) / np.asarray(airspeed_m_s)


def max_turn_rate(bank_limit_rad: float | np.ndarray, airspeed_m_s: np.ndarray) -> np.ndarray:
    """omega_max = g tan(bank_max) / V, rad/s."""
    return G0_M_S2 * np.tan(np.asarray(bank_limit_rad)) / np.asarray(airspeed_m_s)
