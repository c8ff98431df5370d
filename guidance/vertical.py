"""Last-resort vertical separation: when the planar barrier has failed, two aircraft part in height.

The swarm law is planar, and on a fixed wing its guarantee can be void: the combined
constraint may ask for more turn than the bank limit allows (guidance.swarm.infeasible),
and the roll response applies it late. Real fixed-wing swarms keep altitude separation for
exactly this (TCAS resolves in the vertical for the same reason). This layer watches every
pair the law considers and, when the planar barrier of radius r_c = r + margin has failed,
moves the two aircraft onto different altitude layers; the planar law keeps running
unchanged for every pair meanwhile. Safety is then judged on the 3D distance
(shoal.analysis).

Trigger, per pair (i, j) the law considers (listed either way): the straight-line closest approach
(p = p_j - p_i, v = v_j - v_i, t* = -p.v / |v|^2, d* = |p + v t*|) comes within
``lookahead_s`` (0 <= t* <= lookahead) and closer than r_c (d* < r_c), or the pair is already
inside r_c. While the C3BF holds (h >= 0 for radius r_c) the relative velocity lies
outside the collision cone of the adaptive radius rho >= r_c, so d* >= r_c: the trigger fires
only where the planar barrier is already broken at r_c, never in a nominal overtake.

A triggered pair already on different layers keeps them (both holds are extended);
``triggers`` counts every triggered pair-tick, on one layer or not.

Resolution: layers are whole multiples of ``layer_m`` (> r, so that one layer apart is
safe) in {-1, 0, +1}. On one layer L: both on 0 -> the faster of the two (the overtaker;
the lower id at equal speeds) climbs to +1 and the other descends to -1; both on +1 or
-1 -> the slower returns to 0. Each aircraft that moved, or is in a triggered pair,
holds its layer for ``hold_s``; after that it returns to 0 once no aircraft on layer 0
would trigger with it (the same test) and none is within 2 r_c.

Pure numpy and explicit state: :class:`VerticalLayers` holds the layer and hold time of
each aircraft; :meth:`VerticalLayers.update` is one tick.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class VerticalSpec:
    """layer_m: layer spacing (m, > the safety radius); lookahead_s: the closest-approach
    horizon (s); hold_s: how long a resolution is held at least (s)."""

    layer_m: float
    lookahead_s: float = 6.0
    hold_s: float = 10.0

    def __post_init__(self) -> None:
        for name in ("layer_m", "lookahead_s", "hold_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")


def closest_approach(p: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(t*, d*) of relative positions p and velocities v (P, 2) on straight lines; t* < 0
    (opening) gives d* = |p| at t* = 0 instead."""
    vv = np.sum(v * v, axis=-1)
    t = np.where(vv > 1e-12, -np.sum(p * v, axis=-1) / np.maximum(vv, 1e-12), 0.0)
    t = np.maximum(t, 0.0)
    d = np.hypot(p[:, 0] + v[:, 0] * t, p[:, 1] + v[:, 1] * t)
    return t, d


class VerticalLayers:
    """The layer assignment of N aircraft, updated once a guidance tick."""

    def __init__(self, n: int, spec: VerticalSpec, radius_m: np.ndarray) -> None:
        self.spec = spec
        self.radius = np.broadcast_to(np.asarray(radius_m, dtype=float), (n,)).copy()
        self.layer = np.zeros(n, dtype=np.int64)
        self.hold_until = np.full(n, -np.inf)
        self.resolutions = 0  # aircraft moved off a layer by a trigger
        self.triggers = 0  # pair-ticks that triggered

    @property
    def offsets_m(self) -> np.ndarray:
        """(N,) altitude offsets from the common altitude (m)."""
        return self.layer * self.spec.layer_m

    def _triggered(self, pos, vel, i, j) -> np.ndarray:
        p = pos[j] - pos[i]
        v = vel[j] - vel[i]
        t, d = closest_approach(p, v)
        rc = np.maximum(self.radius[i], self.radius[j])
        return (t <= self.spec.lookahead_s) & (d < rc)

    def update(self, t_s: float, pos: np.ndarray, vel: np.ndarray, active: np.ndarray,
               pair_i: np.ndarray, pair_j: np.ndarray) -> np.ndarray:
        """One tick: pos, vel (N, 2) ground positions and velocities, active (N,) bool, the
        directed pairs the law considered. Returns the (N,) altitude offsets (m)."""
        sp = self.spec
        keep = active[pair_i] & active[pair_j] & (pair_i != pair_j)
        # each unordered pair once, whichever way (or both ways) the law listed it
        lo, hi = np.minimum(pair_i[keep], pair_j[keep]), np.maximum(pair_i[keep], pair_j[keep])
        if lo.size:
            lo, hi = np.unique(np.stack((lo, hi)), axis=1)
        i, j = lo, hi
        if i.size:
            hit = self._triggered(pos, vel, i, j)
            speed2 = np.sum(vel * vel, axis=1)
            for a, b in zip(i[hit].tolist(), j[hit].tolist()):
                self.triggers += 1
                if speed2[b] > speed2[a]:
                    a, b = b, a  # a: the faster
                la, lb = self.layer[a], self.layer[b]
                if la == lb:
                    if la == 0:
                        self.layer[a], self.layer[b] = 1, -1
                        self.resolutions += 2
                    else:
                        self.layer[b] = 0
                        self.resolutions += 1
                self.hold_until[a] = self.hold_until[b] = t_s + sp.hold_s
        # returns to the common altitude
        away = np.flatnonzero((self.layer != 0) & (self.hold_until <= t_s) & active)
        for a in away.tolist():
            others = np.flatnonzero((self.layer == 0) & active)
            others = others[others != a]
            if others.size:
                p = pos[others] - pos[a]
                v = vel[others] - vel[a]
                tt, d = closest_approach(p, v)
                rc = np.maximum(self.radius[a], self.radius[others])
                if np.any(((tt <= sp.lookahead_s) & (d < rc)) | (np.hypot(p[:, 0], p[:, 1]) < 2.0 * rc)):
                    continue
            self.layer[a] = 0
        self.layer[~active] = 0
        return self.offsets_m
