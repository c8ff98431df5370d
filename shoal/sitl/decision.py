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
    nb = sorted((s for s in neighbours if s.aircraft_id != aid and 0 <= s.aircraft_id < n
                 and (not s.parked or s.aircraft_id in launched)), key=lambda s: s.aircraft_id)
    jid = np.array([s.aircraft_id for s in nb], dtype=np.int64)
    pj = np.array([(s.x_m, s.y_m) for s in nb], dtype=float).reshape(-1, 2)
    crs = np.array([s.course_rad for s in nb], dtype=float)
    spd = np.array([s.ground_speed_m_s for s in nb], dtype=float)
    wj = np.array([s.omega_rad_s for s in nb], dtype=float)
    rng = core.neighbours.radius
    if math.isfinite(rng) and jid.size:
        dx, dy = pj[:, 0] - own.x, pj[:, 1] - own.y
        keep = dx * dx + dy * dy <= rng * rng
        jid, pj, crs, spd, wj = jid[keep], pj[keep], crs[keep], spd[keep], wj[keep]
    m = jid.size
    vj = (spd[:, None] * np.stack((np.cos(crs), np.sin(crs)), -1)).reshape(m, 2)
    pairs = PairSet(i=np.full(m, aid, dtype=np.int64), j=jid, pos=pj, vel=vj, omega=wj,
                    known=np.ones(m, dtype=bool), r_c3bf_m=np.full(m, sp.r_c3bf_m[aid]), age=np.zeros(m),
                    lost=np.zeros(m, dtype=bool))
    return decide_from_pairs(core, aid, own, pairs)


def decide_from_pairs(core, aid: int, own: OwnState, pairs) -> CompanionDecision:
    """The decision of :func:`decide_companion` from an already built
    :class:`shoal.exchange.PairSet` whose pairs all have i = aid (the comms-fault path:
    the pairs come from :class:`shoal.exchange.Exchange`, as in a batch run)."""
    if own.parked:
        return CompanionDecision(0.0, 0.0, 0.0, 0)
    dec = core.decide_one(aid, own.x, own.y, own.course, own.speed, own.omega_last, pairs)
    return CompanionDecision(float(dec.omega[aid]), float(dec.omega_ref[aid]), float(dec.u_safe[aid]),
                             int(dec.n_active[aid]))

