"""Angle wrapping: the one home of it.

Two conventions for the half-open interval of length 2 pi around 0, each kept with the
exact arithmetic its callers' logs were recorded with:

* :func:`wrap_pi` into [-pi, pi), :func:`wrap_2pi` into [0, 2 pi) (comms.frames' heading
  conversions; a float for a scalar, an array otherwise);
* :func:`wrap_pi_incl_pi` into (-pi, pi] (the unicycle's course; always an array).
"""

from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi


def _scalar_or_array(a: np.ndarray):
    return float(a) if a.ndim == 0 else a


def wrap_2pi(angle_rad):
    """Angle wrapped into [0, 2 pi) (float for a scalar, array otherwise)."""
    if type(angle_rad) is float:  # the same doubles as np.mod (Python's float % is its rule), 20x cheaper
        a = angle_rad % TWO_PI
        return 0.0 if a >= TWO_PI else a
    a = np.mod(np.asarray(angle_rad, dtype=float), TWO_PI)
    # np.mod can round up to exactly 2 pi for tiny negative inputs
    return _scalar_or_array(np.where(a >= TWO_PI, 0.0, a))


def wrap_pi(angle_rad):
    """Angle wrapped into [-pi, pi) (float for a scalar, array otherwise)."""
    if type(angle_rad) is float:
        a = (angle_rad + math.pi) % TWO_PI
        return (0.0 if a >= TWO_PI else a) - math.pi
    a = np.mod(np.asarray(angle_rad, dtype=float) + math.pi, TWO_PI)
    return _scalar_or_array(np.where(a >= TWO_PI, 0.0, a) - math.pi)


def wrap_pi_incl_pi(angle_rad: np.ndarray) -> np.ndarray:
    """Angles wrapped into (-pi, pi] (an array)."""
    return np.pi - np.mod(np.pi - np.asarray(angle_rad, dtype=float), 2 * np.pi)
