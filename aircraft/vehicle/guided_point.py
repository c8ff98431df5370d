"""The vehicle's own lateral law: the bank that flies to a point and circles it
(GUIDED without attitude targets, and RTL).

Part of :mod:`aircraft.vehicle`.
"""

from __future__ import annotations

import math

import numpy as np

from guidance import gvf, wind
from guidance.fixedwing import bank_for_turn_rate
from guidance.units import G0_M_S2
from guidance.paths import Circle

#: GVF gains of the vehicle's own lateral law: the fixed-wing scenarios' ke (1) and kd (1/s)
GUIDED_POINT_KE = 1.0
GUIDED_POINT_KD_1_S = 1.0
#: bank the circle leaves for corrections: it is flown at a radius of at least
#: V^2 / (g tan(bank_limit - this)) (V = airspeed + wind speed)
GUIDED_POINT_BANK_MARGIN_RAD = math.radians(5.0)


def guided_point_bank_rad(pos_enu_m, vel_enu_m_s, airspeed_m_s: float, center_enu_m, radius_m: float,
                          bank_limit_rad: float, wind_enu_m_s=(0.0, 0.0)) -> float:
    """Bank (rad, right wing down positive) that flies to a point and circles it.

    The circle about ``center_enu_m`` of radius ``R = max(|radius_m|, V^2 / (g tan(b)))``,
    ``V = airspeed_m_s + |wind|``, ``b = max(bank_limit_rad - 5 deg, bank_limit_rad / 2)``
    (a circle the aircraft can hold with bank to spare), is the path
    ``phi = |p - c|^2 / R^2 - 1`` of :mod:`guidance.gvf`, flown clockwise for ``radius_m > 0``
    (sigma = sign(radius_m)) with k_e = 1 and k_d = 1/s: from far away the field points at
    the centre, near the circle along it. Its course rate is turned into a heading rate for
    the wind (:func:`guidance.wind.heading_rate`) and into the coordinated-turn bank at
    ``airspeed_m_s``, clipped to +-``bank_limit_rad``
    (:func:`guidance.fixedwing.bank_for_turn_rate`).

    Parameters
    ----------
    pos_enu_m, vel_enu_m_s : the aircraft's horizontal position (m) and ground velocity (m/s), ENU.
    airspeed_m_s : true airspeed.
    center_enu_m : the point, ENU metres.
    radius_m : loiter radius, positive = clockwise, non-zero.
    bank_limit_rad : the roll limit.
    wind_enu_m_s : horizontal wind (east, north).
    """
    wind_xy = np.asarray(wind_enu_m_s, dtype=float)[:2]
    orbit_bank = max(bank_limit_rad - GUIDED_POINT_BANK_MARGIN_RAD, 0.5 * bank_limit_rad)
    v_max = float(airspeed_m_s) + float(np.hypot(*wind_xy))
    r = max(abs(float(radius_m)), v_max * v_max / (G0_M_S2 * math.tan(orbit_bank)))
    vel = np.asarray(vel_enu_m_s, dtype=float)[:2]
    course = math.atan2(vel[1], vel[0])
    course_rate = gvf.omega_ref(Circle(r, center=(float(center_enu_m[0]), float(center_enu_m[1]))),
                                np.asarray(pos_enu_m, dtype=float)[:2], course, float(np.hypot(*vel)),
                                GUIDED_POINT_KE, GUIDED_POINT_KD_1_S, 1.0 if radius_m > 0 else -1.0)
    heading_rate = wind.heading_rate(course_rate, vel, wind_xy) if wind_xy.any() else course_rate
    return float(bank_for_turn_rate(heading_rate, airspeed_m_s, bank_limit_rad))

