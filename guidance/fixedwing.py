"""Coordinated-turn relations between turn rate and bank angle: the one home of the
bank <-> turn-rate conversion.

Sign convention: turn rate omega is counter-clockwise positive (course increasing);
bank is right-wing-down positive, which turns the aircraft clockwise. Hence a
coordinated level turn at true airspeed V has omega = -g tan(bank) / V.
(With ENU and counter-clockwise course this minus sign is the one frame flip;
it lives here and nowhere else.)

``turn_gain`` k: an autopilot whose turns are not coordinated flies k times the
coordinated rate, omega = -k g tan(bank) / V (ArduPlane SITL's plane model: k = 0.745,
measured; ``shoal fly`` measures k in flight). k = 1 is the coordinated turn.

In a mean wind the bank turns the air velocity, so omega here is the air-relative
heading rate psi_dot (guidance.wind turns course rates into heading rates first).

Two limits, two names: the *command* limit ``bank_cmd_limit_rad`` (what guidance may ask
for: the airframe's limit less a margin, scenario ``[aircraft] bank_cmd_margin_deg``), which
the conversions here clip to; and the flight dynamics' own ``bank_limit_rad`` (fdm/, the
autopilot's ROLL_LIMIT), never exceeded in flight.

Three forms of the same arithmetic, in the same order (logs stay bit for bit the same
whichever a run takes): :func:`bank_for_turn_rate` (numpy, any shapes, with a turn gain),
:func:`bank_for_turn_rate_fleet` (a fleet's (N,) commands in one buffer, the batch runner's
tick) and the compiled scalar pieces :func:`tan_bank_cmd` and :func:`clip_bank` that
shoal.fast_tick inlines around numpy's arctangent.
"""

from __future__ import annotations

import numpy as np
from guidance.jit import njit

from guidance.units import G0_M_S2


def bank_for_turn_rate(omega_rad_s: np.ndarray, airspeed_m_s: np.ndarray,
                       bank_cmd_limit_rad: float | np.ndarray, turn_gain: float = 1.0) -> np.ndarray:
    """Bank angle (rad, right wing down positive) for a turn at omega.

    bank = atan(-V omega / (k g)), clipped to +/- bank_cmd_limit_rad (k = turn_gain).
    """
    g = G0_M_S2 if turn_gain == 1.0 else turn_gain * G0_M_S2
    bank = np.arctan(-np.asarray(airspeed_m_s) * np.asarray(omega_rad_s) / g)
    lim = np.asarray(bank_cmd_limit_rad, dtype=float)
    return np.minimum(np.maximum(bank, -lim), lim)


def bank_for_turn_rate_fleet(omega_rad_s: np.ndarray, neg_airspeed_m_s: np.ndarray,
                             bank_cmd_limit_rad: float) -> np.ndarray:
    """:func:`bank_for_turn_rate` (k = 1) for a fleet's (N,) float64 turn rates, in one new
    buffer: the same operations in the same order, without the temporaries.

    neg_airspeed_m_s : (N,) -V, negated once by the caller (as the numpy form negates V)."""
    bank = neg_airspeed_m_s * omega_rad_s
    bank /= G0_M_S2
    np.arctan(bank, out=bank)
    np.maximum(bank, -bank_cmd_limit_rad, out=bank)
    return np.minimum(bank, bank_cmd_limit_rad, out=bank)


@njit(cache=True, inline="always")
def tan_bank_cmd(neg_airspeed_m_s, omega_rad_s):
    """tan(bank) = -V omega / g of one aircraft (k = 1), before the arctangent: the compiled
    form of :func:`bank_for_turn_rate_fleet`'s first two steps, in their order."""
    b = neg_airspeed_m_s * omega_rad_s
    return b / G0_M_S2


@njit(cache=True, inline="always")
def clip_bank(bank_rad, bank_cmd_limit_rad):
    """``bank_rad`` within +/- ``bank_cmd_limit_rad``, as np.maximum then np.minimum do it (a
    NaN stays NaN): :func:`bank_for_turn_rate_fleet`'s last two steps, compiled."""
    b = bank_rad
    if b < -bank_cmd_limit_rad:
        b = -bank_cmd_limit_rad
    if b > bank_cmd_limit_rad:
        b = bank_cmd_limit_rad
    return b


def turn_rate_for_bank(bank_rad: np.ndarray, airspeed_m_s: np.ndarray, turn_gain: float = 1.0) -> np.ndarray:
    """Turn rate (rad/s, counter-clockwise positive) of a level turn (coordinated: k = 1)."""
    g = G0_M_S2 if turn_gain == 1.0 else turn_gain * G0_M_S2
    return -g * np.tan(np.asarray(bank_rad)) / np.asarray(airspeed_m_s)


def max_turn_rate(bank_cmd_limit_rad: float | np.ndarray, airspeed_m_s: np.ndarray,
                  turn_gain: float = 1.0) -> np.ndarray:
    """omega_max = k g tan(bank_cmd_limit) / V, rad/s (k = turn_gain: multiplied after, as
    the coordinated rate an autopilot turning less than coordinated achieves a fraction of)."""
    w = G0_M_S2 * np.tan(np.asarray(bank_cmd_limit_rad)) / np.asarray(airspeed_m_s)
    return w if turn_gain == 1.0 else w * turn_gain
