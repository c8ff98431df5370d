"""The airframe's roll response, measured on JSBSim: how late a bank command turns the course.

A bank step from ``bank_from`` to ``bank_to`` is flown by one JSBSim aircraft under its
autopilot (the scenario's FDM and autopilot rates), and the course rate over the ground is
recorded at every FDM step. Its *equivalent delay*

    T_d = integral over t >= 0 of (1 - y(t)) dt,   y = (chi_dot(t) - chi_dot_0) / (chi_dot_ss - chi_dot_0)

is the dead time of the pure delay whose response has the same area: the guidance's
turn-rate command acts, on average, T_d after it is sent (docs/fixed_wing.md, item 1).
The overshoot is the flown bank's largest excursion past ``bank_to``.

Cheap enough to run from ``shoal check``: one aircraft, ~10 s simulated at 120 Hz, a few
milliseconds of JSBSim per step measured.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RollStep:
    """One measured bank step: airspeed (m/s), banks (rad), T_d (s), overshoot (rad)."""

    airspeed_m_s: float
    bank_from_rad: float
    bank_to_rad: float
    delay_s: float
    overshoot_rad: float


def measure_step(airspeed_m_s: float, bank_from_rad: float, bank_to_rad: float, *,
                 fdm_rate_hz: float = 120.0, controller_rate_hz: float = 40.0,
                 bank_limit_rad: float = math.radians(45.0), settle_s: float = 3.0,
                 response_s: float = 6.0, altitude_m: float = 100.0, origin_lat_deg: float = 47.0,
                 origin_lon_deg: float = 8.0, origin_h_m: float = 0.0) -> RollStep:
    """Fly the step on a fresh JSBSim aircraft in still air (at ``altitude_m`` above the
    origin) and return its :class:`RollStep`."""
    from fdm.jsbsim_fleet import JsbsimFleet  # jsbsim is imported only when used

    if bank_from_rad == bank_to_rad:
        raise ValueError("a bank step needs two different banks")
    dt = 1.0 / fdm_rate_hz
    with JsbsimFleet(origin_lat_deg, origin_lon_deg, [[0.0, 0.0]], 0.0, airspeed_m_s, altitude_m,
                     bank_limit_rad=bank_limit_rad, fdm_rate_hz=fdm_rate_hz, controller_rate_hz=controller_rate_hz,
                     origin_h_m=origin_h_m) as fleet:
        fleet.command([bank_from_rad])
        for _ in range(int(round(settle_s * fdm_rate_hz))):
            fleet.step(dt)
        before = float(fleet.state().turn_rate_rad_s[0])
        fleet.command([bank_to_rad])
        steps = int(round(response_s * fdm_rate_hz))
        rate = np.empty(steps)
        bank = np.empty(steps)
        for k in range(steps):
            fleet.step(dt)
            st = fleet.state()
            rate[k] = st.turn_rate_rad_s[0]
            bank[k] = st.bank_rad[0]
    tail = rate[-int(round(fdm_rate_hz)):]  # the last second: the steady turn
    steady = float(tail.mean())
    y = (rate - before) / (steady - before)
    delay = float(np.sum(1.0 - y) * dt)
    sign = 1.0 if bank_to_rad > bank_from_rad else -1.0
    overshoot = max(0.0, float(np.max(sign * (bank - bank_to_rad))))
    return RollStep(float(airspeed_m_s), float(bank_from_rad), float(bank_to_rad), delay, overshoot)
