"""The swarm law for aircraft in a constant wind: what the bank turns, and at what rate.

A fixed wing at true airspeed V_a and air-relative heading psi flies over the ground at

    v_g = V_a a + w,   a = (cos psi, sin psi),   w the (mean) wind, ENU, m/s

and its bank turns the *air* velocity: psi_dot = -g tan(bank) / V_a (guidance.fixedwing),
so d v_g/dt = V_a psi_dot (-sin psi, cos psi) = -psi_dot E (v_g - w), E = [[0, 1], [-1, 0]].
The swarm law therefore takes the heading rate psi_dot as its control, whose limit is
the airframe's own, g tan(bank_max) / V_a, whatever the wind:

* C3BF (guidance.c3bf): p and v = v_j - v_i are the same whether measured in the air or
  over the ground (w cancels), so h, rho and Lf h keep their still-air form on ground
  velocities; the control directions become Lg h^i = c . E (v_i - w) and
  Lg h^j = -c . E (v_j - w).
* GVF (guidance.gvf): the field and the heading controller steer the course chi of the
  ground velocity, and their turn rate chi_dot_ref is a course rate. A heading rate
  psi_dot turns the course at

      chi_dot = (v_g x v_g_dot) / |v_g|^2 = psi_dot V_a (a . v_g) / |v_g|^2
              = psi_dot (v_a . v_g) / |v_g|^2,      v_a = v_g - w,

  so the feed-forward and the heading term ask for psi_dot_ref = chi_dot_ref |v_g|^2 /
  (v_a . v_g). v_a . v_g = V_a^2 + V_a a . w > 0 whenever |w| < V_a (the scenario schema
  holds the wind below the slowest airspeed). Ground speed is not constant around the
  orbit: |v_g| is taken at the present state every tick.
* Neighbours' rates: what is measured (and exchanged) is the course rate over the last
  step; :func:`heading_rate` turns it into the heading rate the C3BF's Lg h^j multiplies.
* Looking ahead (guidance.lead_s): at a constant heading rate the ground track is a
  trochoid, an exact air-relative arc plus the drift w t (:func:`predict`).

In still air (w = 0) every relation here is the identity; callers skip them so that
still-air runs stay bit-identical to the seed's arithmetic.
"""

from __future__ import annotations

import math

import numpy as np

from guidance.stale import predict as predict_arc


def air_velocity(vel_g: np.ndarray, wind: np.ndarray) -> np.ndarray:
    """v_a = v_g - w for ground velocities (..., 2)."""
    return np.asarray(vel_g, dtype=float) - np.asarray(wind, dtype=float)


def heading_for_course(course_rad: float, airspeed_m_s: float, wind_e_m_s: float, wind_n_m_s: float) -> float:
    """The wind triangle: the air-relative heading (rad, ENU, counter-clockwise from east)
    whose air velocity plus the wind (east, north; m/s) lies along ``course_rad``,
    psi = chi + asin(-w_cross / V_a) with w_cross the wind across the course (positive to
    its left). Raises ValueError when the crosswind is not below the airspeed."""
    cross = -wind_e_m_s * math.sin(course_rad) + wind_n_m_s * math.cos(course_rad)
    if abs(cross) >= airspeed_m_s:
        raise ValueError(f"crosswind {cross:.1f} m/s exceeds airspeed {airspeed_m_s} m/s")
    return course_rad + math.asin(-cross / airspeed_m_s)


def _ratio(vel_g: np.ndarray, wind: np.ndarray) -> np.ndarray:
    """(v_a . v_g) / |v_g|^2, the course rate per unit heading rate, (...,)."""
    vel_g = np.asarray(vel_g, dtype=float)
    va = air_velocity(vel_g, wind)
    vg2 = np.maximum(np.sum(vel_g * vel_g, axis=-1), 1e-12)
    return np.sum(va * vel_g, axis=-1) / vg2


def heading_rate(course_rate: np.ndarray, vel_g: np.ndarray, wind: np.ndarray) -> np.ndarray:
    """psi_dot = chi_dot |v_g|^2 / (v_a . v_g): the heading rate that turns the course at
    ``course_rate`` (rad/s) for ground velocities ``vel_g`` (..., 2) in wind ``wind`` (2,)."""
    return np.asarray(course_rate, dtype=float) / np.maximum(_ratio(vel_g, wind), 1e-6)


def course_rate(heading_rate_rad_s: np.ndarray, vel_g: np.ndarray, wind: np.ndarray) -> np.ndarray:
    """chi_dot = psi_dot (v_a . v_g) / |v_g|^2, the inverse of :func:`heading_rate`."""
    return np.asarray(heading_rate_rad_s, dtype=float) * _ratio(vel_g, wind)


def predict(pos: np.ndarray, vel_g: np.ndarray, psi_dot: np.ndarray, wind: np.ndarray, lead_s: float,
            turning: np.ndarray | bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Positions and ground velocities ``lead_s`` later for aircraft at heading rate
    ``psi_dot`` (N,) in a constant wind: the exact arc of the air velocity plus w lead_s.
    pos, vel_g : (N, 2). Returns (pos (N, 2), vel_g (N, 2))."""
    wind = np.asarray(wind, dtype=float)
    va = air_velocity(vel_g, wind)
    psi = np.arctan2(va[:, 1], va[:, 0])
    v_air = np.hypot(va[:, 0], va[:, 1])
    x, y, psi1 = predict_arc(pos[:, 0], pos[:, 1], psi, v_air, psi_dot, lead_s, turning)
    pos1 = np.column_stack((x + wind[0] * lead_s, y + wind[1] * lead_s))
    vel1 = v_air[:, None] * np.column_stack((np.cos(psi1), np.sin(psi1))) + wind
    return pos1, vel1
