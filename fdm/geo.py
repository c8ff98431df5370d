"""Geodetic <-> local ENU conversion: the one place the project does it.

A *local flat-earth* map around a geodetic origin (WGS-84):

    north = (lat - lat0) * M(lat0)
    east  = (lon - lon0) * N(lat0) * cos(lat0)
    up    = h - h0

with M the meridian radius of curvature and N the prime-vertical radius of
curvature at the origin latitude.  The pair below are exact inverses of each
other (round trip to floating-point precision).  The map is a tangent-plane
approximation: its scale error grows with distance from the origin, about
``d * tan(lat0) / R`` relative (roughly 1e-3 at 6 km and 45 deg latitude),
which is negligible for a swarm a few kilometres across.  Altitude is kept
separate from the horizontal map on purpose: ``up`` is height above the
origin's height, which is what the altitude hold flies, not the ENU z of a
curved earth.

Angles in degrees on the geodetic side, metres on the ENU side; every
function accepts scalars or numpy arrays (broadcast together).

The geodetic -> ENU map is written once, as the compiled scalar :func:`east_north`,
which :func:`geodetic_to_enu` broadcasts and the JSBSim fleet's per-tick read
(:mod:`fdm.kernels`) calls inline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
from guidance.jit import guvectorize, njit

WGS84_A_M = 6378137.0  # semi-major axis
WGS84_F = 1.0 / 298.257223563  # flattening
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared


@dataclass(frozen=True)
class GeoOrigin:
    """Geodetic origin of the local ENU frame."""

    lat_deg: float
    lon_deg: float
    h_m: float = 0.0

    def __post_init__(self) -> None:
        if not -89.0 <= self.lat_deg <= 89.0:
            raise ValueError(f"origin latitude {self.lat_deg} outside +-89 deg")

    @cached_property
    def metres_per_rad(self) -> tuple[float, float]:
        """(east, north) metres per radian of longitude / latitude at the origin."""
        lat0 = np.radians(self.lat_deg)
        s = np.sin(lat0)
        w = np.sqrt(1.0 - WGS84_E2 * s * s)
        n_radius = WGS84_A_M / w
        m_radius = WGS84_A_M * (1.0 - WGS84_E2) / w**3
        return float(n_radius * np.cos(lat0)), float(m_radius)


@njit(cache=True, inline="always")
def east_north(lat_deg, lon_deg, lat0_deg, lon0_deg, k_east, k_north):
    """(east, north) metres of (lat, lon) about (lat0, lon0), with ``k_east``, ``k_north``
    the origin's :attr:`GeoOrigin.metres_per_rad`; the longitude difference is wrapped
    into [-180, 180) so that the map is continuous across the antimeridian."""
    dlon = (lon_deg - lon0_deg + 180.0) % 360.0 - 180.0
    return math.radians(dlon) * k_east, math.radians(lat_deg - lat0_deg) * k_north


def _east_north_into(lat_deg, lon_deg, lat0_deg, lon0_deg, k_east, k_north, east, north):
    east[0], north[0] = east_north(lat_deg, lon_deg, lat0_deg, lon0_deg, k_east, k_north)


@lru_cache(maxsize=None)
def _east_north_ufunc():
    """:func:`east_north` as a broadcasting ufunc, compiled (or loaded from numba's cache) on
    first use rather than on import: an eager signature costs ~0.2 s at import, paid by every
    command that imports this module without converting a coordinate."""
    return guvectorize(["void(float64, float64, float64, float64, float64, float64, float64[:], float64[:])"],
                       "(),(),(),(),(),()->(),()", nopython=True, cache=True)(_east_north_into)


def geodetic_to_enu(lat_deg, lon_deg, h_m, origin: GeoOrigin):
    """(lat, lon, h) -> (east, north, up) in metres about ``origin``."""
    k_east, k_north = origin.metres_per_rad
    east, north = _east_north_ufunc()(np.asarray(lat_deg, dtype=float), np.asarray(lon_deg, dtype=float),
                                    origin.lat_deg, origin.lon_deg, k_east, k_north)
    return east, north, np.asarray(h_m, dtype=float) - origin.h_m


def enu_to_geodetic(east_m, north_m, up_m, origin: GeoOrigin):
    """(east, north, up) in metres about ``origin`` -> (lat, lon, h)."""
    k_east, k_north = origin.metres_per_rad
    lat = origin.lat_deg + np.degrees(np.asarray(north_m, dtype=float) / k_north)
    lon = origin.lon_deg + np.degrees(np.asarray(east_m, dtype=float) / k_east)
    lon = (lon + 180.0) % 360.0 - 180.0
    return lat, lon, np.asarray(up_m, dtype=float) + origin.h_m
