"""ENU <-> NED and heading conventions: the one place where shoal's frames meet MAVLink's.

==========  ========================================  ==========================================
quantity    shoal (domain)                            MAVLink (wire)
==========  ========================================  ==========================================
position    local ENU: x east, y north, z up, m       local NED: x north, y east, z down, m
velocity    ENU, m/s                                  NED, m/s
course      ``course_rad``: counter-clockwise from    ``course_ned_rad`` / heading: clockwise from
            east (+x), radians                        north, radians in [0, 2 pi)
bank        right wing down positive                  roll: right wing down positive (FRD body
                                                      axes): the same number, nothing to convert
attitude    --                                        body FRD relative to NED, Z-Y-X Euler angles
                                                      (yaw, then pitch, then roll); quaternion
                                                      ``(w, x, y, z)``
==========  ========================================  ==========================================

Geodetic <-> ENU stays in :mod:`fdm.geo`; everything else about frames is here.
Every function takes scalars or numpy arrays (``(..., 3)`` for vectors) and the
``*_to_*`` pairs are exact inverses (round trip to floating-point precision;
see ``tests/test_mavlink_frames.py``).
"""

from __future__ import annotations

import math

import numpy as np

from guidance.angles import wrap_2pi, wrap_pi


def enu_to_ned(vec_enu):
    """(..., 3) ENU vector -> (..., 3) NED vector: (e, n, u) -> (n, e, -u)."""
    v = np.asarray(vec_enu, dtype=float)
    return np.stack((v[..., 1], v[..., 0], -v[..., 2]), axis=-1)


def ned_to_enu(vec_ned):
    """(..., 3) NED vector -> (..., 3) ENU vector: (n, e, d) -> (e, n, -d)."""
    v = np.asarray(vec_ned, dtype=float)
    return np.stack((v[..., 1], v[..., 0], -v[..., 2]), axis=-1)


def course_enu_to_ned(course_rad):
    """ENU course (rad, counter-clockwise from east) -> NED course/heading (rad, clockwise
    from north, in [0, 2 pi))."""
    return wrap_2pi(0.5 * math.pi - np.asarray(course_rad, dtype=float))


def course_ned_to_enu(course_ned_rad):
    """NED course/heading (rad, clockwise from north) -> ENU course (rad, counter-clockwise
    from east, in [-pi, pi))."""
    return wrap_pi(0.5 * math.pi - np.asarray(course_ned_rad, dtype=float))


def quat_from_euler(roll_rad, pitch_rad, yaw_rad) -> tuple[float, float, float, float]:
    """Z-Y-X Euler angles (NED / FRD, radians) -> unit quaternion ``(w, x, y, z)``."""
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def euler_from_quat(q) -> tuple[float, float, float]:
    """Quaternion ``(w, x, y, z)`` (normalised here) -> Z-Y-X Euler angles (roll, pitch, yaw),
    radians, roll and yaw in [-pi, pi], pitch in [-pi/2, pi/2].

    Raises ``ValueError`` for a zero or non-finite quaternion.
    """
    w, x, y, z = (float(c) for c in q)
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(norm) or norm < 1e-9:
        raise ValueError(f"not a rotation quaternion: {tuple(q)}")
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw
