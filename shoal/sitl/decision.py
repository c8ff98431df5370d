"""One companion's guidance decision at a tick, from its own state and the neighbour states it
holds (:func:`decide_companion`, :func:`decide_from_pairs`); also used by ``shoal fly``.

Part of :mod:`shoal.sitl`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from shoal.exchange import PairSet


@dataclass(frozen=True)
class OwnState:
    """What a companion knows of its own aircraft at tick k (its telemetry; ENU, SI)."""

    x: float
    y: float
    z: float
    course: float
    speed: float  # ground speed
    airspeed: float
    bank: float
    lat: float
    lon: float
    omega_last: float  # course rate flown over the last step
    parked: bool = False


@dataclass(frozen=True)
class CompanionDecision:
    omega: float
    omega_ref: float
    u_safe: float
    n_constraints: int


def decide_companion(core, aid: int, own: OwnState, neighbours, launched_now=()) -> CompanionDecision:
    """One companion's guidance decision at tick k, from its own state and the
    neighbour states it holds.

    ``neighbours``: the neighbour states (:class:`comms.neighbour_msg.NeighbourState`)
    the companion holds for tick k, in any order (they are taken sorted by id); parked
    ones are not neighbours unless launched at this tick (``launched_now``). ``core``:
    the scenario's :class:`guidance.core.GuidanceCore`, used read-only.

    The law is ``GuidanceCore.decide_pairs`` (the batch runner's law from each robot's
    own view of its neighbours: GVF, C3BF over the pairs (aid, j) with j within the
    sensing range, group relations, U-turn guard) with aid the only active robot, so
    everything is computed on arrays whose shape and contents depend only on the
    arguments: never on which host the aircraft is on, on the process's other aircraft,
    or on arrival order or timing. A comms-fault model can sit between the neighbour
    table and this function by filtering or altering ``neighbours``.
    """
    if own.parked:
        return CompanionDecision(0.0, 0.0, 0.0, 0)
    sp = core.spec
    n = sp.n
    launched = set(launched_now)
    rows = [(s.aircraft_id, s.x_m, s.y_m, s.course_rad, s.ground_speed_m_s, s.omega_rad_s) for s in neighbours
            if s.aircraft_id != aid and 0 <= s.aircraft_id < n and (not s.parked or s.aircraft_id in launched)]
    a = np.array(rows, dtype=float).reshape(-1, 6)
    if core.single_fast:  # one compiled call: the same numbers (tests/test_decide_single.py), in any order
        return CompanionDecision(*core.decide_states(aid, own.x, own.y, own.course, own.speed, own.omega_last, a))
    a = a[np.argsort(a[:, 0], kind="stable")]
    rng = core.neighbours.radius
    if math.isfinite(rng) and len(a):
        dx, dy = a[:, 1] - own.x, a[:, 2] - own.y
        a = a[dx * dx + dy * dy <= rng * rng]
    m = len(a)
    jid = a[:, 0].astype(np.int64)
    crs, spd = a[:, 3], a[:, 4]
    vj = (spd[:, None] * np.stack((np.cos(crs), np.sin(crs)), -1)).reshape(m, 2)
    pairs = PairSet(i=np.full(m, aid, dtype=np.int64), j=jid, pos=a[:, 1:3], vel=vj, omega=a[:, 5],
                    known=np.ones(m, dtype=bool), r_c3bf_m=np.full(m, sp.r_c3bf_m[aid]), age=np.zeros(m),
                    lost=np.zeros(m, dtype=bool))
    return decide_from_pairs(core, aid, own, pairs)


def decide_from_pairs(core, aid: int, own: OwnState, pairs) -> CompanionDecision:
    """The decision of :func:`decide_companion` from an already built
    :class:`shoal.exchange.PairSet` whose pairs all have i = aid (the comms-fault path:
    the pairs come from :class:`shoal.exchange.Exchange`, as in a batch run)."""
    if own.parked:
        return CompanionDecision(0.0, 0.0, 0.0, 0)
    return CompanionDecision(*core.decide_single(aid, own.x, own.y, own.course, own.speed, own.omega_last, pairs))

