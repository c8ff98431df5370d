"""Coordinated-turn relations between turn rate and bank angle.

Sign convention: turn rate omega is counter-clockwise positive (course increasing);
bank is right-wing-down positive, which turns the aircraft clockwise. Hence a
coordinated level turn at true airspeed V has omega = -g tan(bank) / V.
(With ENU and counter-clockwise course this minus sign is the one frame flip;
it lives here and nowhere else.)
"""

from __future__ import annotations

import numpy as np

G0_M_S2 = 9.80665  # standard gravity, m/s^2 (ISO 80000-3)


def bank_for_turn_rate(omega_rad_s: np.ndarray, airspeed_m_s: np.ndarray,
                       bank_limit_rad: float | np.ndarray) -> np.ndarray:
    """Bank angle (rad, right wing down positive) for a coordinated turn at omega.

    bank = atan(-V omega / g), clipped to +/- bank_limit_rad.
    """
    bank = np.arctan(-np.asarray(airspeed_m_s) * np.asarray(omega_rad_s) / G0_M_S2)
    lim = np.asarray(bank_limit_rad, dtype=float)
    return np.minimum(np.maximum(bank, -lim), lim)


def turn_rate_for_bank(bank_rad: np.ndarray, airspeed_m_s: np.ndarray) -> np.ndarray:
    """Turn rate (rad/s, counter-clockwise positive) of a coordinated level turn."""
    return -G0_M_S2 * np.tan(np.asarray(bank_rad)) / np.asarray(airspeed_m_s)


def max_turn_rate(bank_limit_rad: float | np.ndarray, airspeed_m_s: np.ndarray) -> np.ndarray:
    """omega_max = g tan(bank_max) / V, rad/s."""
    return G0_M_S2 * np.tan(np.asarray(bank_limit_rad)) / np.asarray(airspeed_m_s)
