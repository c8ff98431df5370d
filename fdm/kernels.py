"""The JSBSim fleet's per-tick read, compiled with numba.

After every guidance step :class:`fdm.jsbsim_fleet.JsbsimFleet` reads seven properties
per aircraft and turns them into the fleet's state: units, ground velocity and speed,
local ENU position and, once the course is known, the course rate over the step. In
numpy that is some twenty-five operations on ten-element arrays, each paying its
dispatch right after JSBSim's stepping has pushed the interpreter's working set out
of the caches; two compiled calls do it for the price of two (benchmarks/bench_jsbsim.py).

The course itself is left to ``np.arctan2`` between the two: numpy's vectorised
arctangent and libm's differ in the last bit for a few inputs in a hundred, and the
course feeds the guidance, whose swarms amplify a last-bit difference into a different
flight. Keeping numpy's keeps every run bit-identical to the numpy read it replaces.

Compiled once and cached next to this file (``cache=True``).
"""

from __future__ import annotations

import math

from guidance.jit import njit

from fdm.geo import east_north
from guidance.units import FT_TO_M  # frozen into the compiled kernels as a constant

# the properties read per aircraft, in this order (jsbsim_fleet holds their node handles)
READ_PROPERTIES = (
    "position/lat-geod-deg",
    "position/long-gc-deg",
    "position/h-sl-ft",
    "velocities/v-north-fps",
    "velocities/v-east-fps",
    "velocities/vt-fps",
    "attitude/phi-rad",
)
# rows of the fleet's state block
LAT, LON, H_SL, COURSE, GS, VT, PHI, UP, TURN = range(9)
BLOCK_ROWS = 9
# the parked aircraft's columns: the block's rows LAT ... PHI, then the ground velocity
PARKED_VE, PARKED_VN = 9, 10
PARKED_ROWS = 11


@njit(cache=True)
def fleet_read(raw, flying, origin, parked, block, pos, vel):
    """Fill a new state block, position and velocity from one tick's property reads: all
    but the course (COURSE row) and the turn rate (TURN row).

    raw : (7 M,) the ``READ_PROPERTIES`` of the M flying aircraft, aircraft-major.
    flying : (M,) their ids, ascending. origin : (lat0, lon0, h0, k_east, k_north) (fdm.geo).
    parked : (11, N) the parked aircraft's columns (rows LAT ... PHI of the block, then
        the ground velocity east, north); only read when M < N.
    Out: block (9, N) rows ``LAT ... TURN``, pos (N, 2) ENU position (east, north) and
    vel (N, 2) ground velocity (east, north); UP is filled for every aircraft. (Outputs
    are passed in rather than returned: each array handed back from compiled code costs
    a Python call.)
    """
    n = parked.shape[1]
    if flying.shape[0] < n:
        for a in range(n):
            for row in range(PHI + 1):
                block[row, a] = parked[row, a]
            vel[a, 0] = parked[PARKED_VE, a]
            vel[a, 1] = parked[PARKED_VN, a]
    lat0, lon0, h0, k_east, k_north = origin[0], origin[1], origin[2], origin[3], origin[4]
    for m in range(flying.shape[0]):
        a = flying[m]
        b = 7 * m
        vn = raw[b + 3] * FT_TO_M
        ve = raw[b + 4] * FT_TO_M
        block[LAT, a] = raw[b]
        block[LON, a] = raw[b + 1]
        block[H_SL, a] = raw[b + 2] * FT_TO_M
        block[GS, a] = math.hypot(vn, ve)
        block[VT, a] = raw[b + 5] * FT_TO_M
        block[PHI, a] = raw[b + 6]
        vel[a, 0] = ve
        vel[a, 1] = vn
    for a in range(n):
        pos[a, 0], pos[a, 1] = east_north(block[LAT, a], block[LON, a], lat0, lon0, k_east, k_north)
        block[UP, a] = block[H_SL, a] - h0


@njit(cache=True)
def turn_rates(block, flying, prev_course, dt_s):
    """The TURN row: for the flying aircraft the course change since ``prev_course`` (N,),
    wrapped into [-pi, pi), over ``dt_s``; 0 for the parked ones."""
    for a in range(block.shape[1]):
        block[TURN, a] = 0.0
    for m in range(flying.shape[0]):
        a = flying[m]
        block[TURN, a] = ((block[COURSE, a] - prev_course[a] + math.pi) % (2.0 * math.pi) - math.pi) / dt_s
