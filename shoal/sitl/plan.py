"""What the SITL launcher and its hosts agree on: which scenarios SITL flies
(:func:`check_scenario`), the body of a tick message (:class:`TickPlan`) and the hosts' reports
(:func:`decode_states`).

Part of :mod:`shoal.sitl` (its package docstring describes the lockstep protocol).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

import numpy as np

from comms.neighbour_msg import SIZE, WireError, from_wire
from shoal.errors import ShoalError
from shoal.scenario import Backend, Scenario


def check_scenario(sc: Scenario) -> None:
    if sc.backend is not Backend.JSBSIM:
        raise ShoalError(f"{sc.source}: --mode sitl needs backend = 'jsbsim'")
    if sc.faults is not None and sc.faults.mavlink_cuts:
        raise ShoalError(f"{sc.source}: [faults.mavlink_cut] is applied with MAVLink in the loop in batch "
                         f"runs (--mavlink); SITL does not apply it yet")


# ---------------------------------------------------------------------- tick body

# the body of a tick message (after comms.lockstep's <Qd header), little-endian:
#   u8 version (1), u8 flags (bit 0: spatially keyed), u16 n_launch, u16 n_roster,
#   n_launch x u16 aircraft launched at this tick,
#   n_roster x (i16 cx, i16 cy): per aircraft id 0..n-1, its cell at this tick
#   (0, 0 when all-to-all), or (ABSENT, ABSENT) when it has no state of this tick
_BODY = struct.Struct("<BBHH")
_BODY_VERSION = 1
ABSENT = -32768


@dataclass(frozen=True)
class TickPlan:
    """What the launcher tells every host at tick k."""

    launches: tuple[int, ...]
    present: np.ndarray  # (n,) bool: has a tick-k state
    cells: np.ndarray  # (n, 2) int: cell at tick k (spatial), 0 otherwise
    spatial: bool
    #: expected() per aircraft, worked out once per plan (a host asks for each of its
    #: aircraft twice a tick: to wait for the states, then to read them)
    _expected: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def expected(self, aid: int) -> list[int]:
        """The aircraft whose tick-k state companion ``aid`` must have before deciding."""
        got = self._expected.get(aid)
        if got is None:
            ids = np.flatnonzero(self.present)
            if self.spatial:
                c = self.cells[aid]
                near = np.all(np.abs(self.cells[ids] - c) <= 1, axis=1)
                ids = ids[near]
            got = self._expected[aid] = tuple(int(j) for j in ids if j != aid)
        return list(got)


def encode_plan(plan: TickPlan) -> bytes:
    n = len(plan.present)
    cells = np.where(plan.present[:, None], plan.cells, ABSENT).astype("<i2")
    return (_BODY.pack(_BODY_VERSION, 1 if plan.spatial else 0, len(plan.launches), n)
            + np.asarray(plan.launches, dtype="<u2").tobytes() + cells.tobytes())


def decode_plan(data: bytes, n: int) -> TickPlan:
    version, flags, n_launch, n_roster = _BODY.unpack_from(data)
    if version != _BODY_VERSION or n_roster != n:
        raise ShoalError(f"tick body version {version} / roster {n_roster}: expected "
                         f"{_BODY_VERSION} / {n}")
    off = _BODY.size
    launches = tuple(int(x) for x in np.frombuffer(data, "<u2", n_launch, off))
    off += 2 * n_launch
    cells = np.frombuffer(data, "<i2", 2 * n, off).reshape(n, 2).astype(np.int64)
    present = cells[:, 0] != ABSENT
    return TickPlan(launches, present, np.where(present[:, None], cells, 0), bool(flags & 1))


def decode_states(report: bytes) -> list:
    out = []
    for off in range(0, len(report) - SIZE + 1, SIZE):
        try:
            out.append(from_wire(report[off:off + SIZE]))
        except WireError:
            pass
    return out

