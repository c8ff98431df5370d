"""Last-resort vertical separation: when the planar barrier has failed, two aircraft part in height.

The swarm law is planar, and on a fixed wing its guarantee can be void: the combined
constraint may ask for more turn than the bank limit allows (guidance.swarm_law.infeasible),
and the roll response applies it late. Real fixed-wing swarms keep altitude separation for
exactly this (TCAS resolves in the vertical for the same reason). This layer watches every
pair the law considers and, when the planar barrier of radius r_c = r + margin has failed,
moves the two aircraft onto different altitude layers; the planar law keeps running
unchanged for every pair meanwhile. Safety is then judged on the 3D distance
(shoal.analysis).

Trigger, per pair (i, j) the law considers (listed either way), either of:

* the straight-line closest approach (p = p_j - p_i, v = v_j - v_i, t* = -p.v / |v|^2,
  d* = |p + v t*|) comes within ``lookahead_s`` (0 <= t* <= lookahead) and closer than r_c
  (d* < r_c), or the pair is already inside r_c. While the C3BF holds (h >= 0 for radius
  r_c) the relative velocity lies outside the collision cone of the adaptive radius
  rho >= r_c, so d* >= r_c: this part fires only where the planar barrier is already
  broken at r_c, never in a nominal overtake;
* flown along their present turns (each aircraft's measured turn rate held, the exact
  arc, in wind the trochoid; sampled every 0.5 s up to the look-ahead), the two come
  closer than r_c. Two aircraft turning side by side at their limits (a U-turn back to the
  path, far outside it) have almost no relative velocity and converge only through their
  different turn radii; the straight line misses them until too late (found on the
  held-out shuffles, docs/envelope.md). This part can fire in a turn that the C3BF is
  about to correct: a harmless early resolution.

A triggered pair already on different layers keeps them (both holds are extended);
``triggers`` counts every triggered pair-tick, on one layer or not.

Resolution: layers are whole multiples of ``layer_m`` (> r, so that one layer apart is
safe) in {-1, 0, +1}. On one layer L: both on 0 -> the faster of the two (the overtaker;
the lower id at equal speeds) climbs to +1 and the other descends to -1, or the other way
round where that meets fewer aircraft on the new layers (the same test); both on +1 or -1
-> the slower returns to 0 (the faster, if only the slower would meet someone there).
Each aircraft that moved, or is in a triggered pair, holds its layer for ``hold_s``; after
that it returns to 0 once no aircraft on layer 0 or on its own layer (it passes through
both) would trigger with it and none is within 2 r_c.

Pure numpy and explicit state: :class:`VerticalLayers` holds the layer and hold time of
each aircraft; :meth:`VerticalLayers.update` is one tick.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from guidance.wind import heading_rate, predict as predict_trochoid


@dataclass(frozen=True)
class VerticalSpec:
    """layer_m: layer spacing (m, > the safety radius); lookahead_s: the closest-approach
    horizon (s); hold_s: how long a resolution is held at least (s)."""

    layer_m: float
    lookahead_s: float = 6.0
    hold_s: float = 30.0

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
    """The layer assignment of N aircraft, updated once a guidance tick.

    r_c3bf_m : (N,) or scalar, the C3BF's working radius (guidance.core.SwarmSpec.r_c3bf_m)."""

    def __init__(self, n: int, spec: VerticalSpec, r_c3bf_m: np.ndarray, wind_m_s=(0.0, 0.0)) -> None:
        self.spec = spec
        self.wind = np.array(wind_m_s, dtype=float)
        self.windy = bool(np.any(self.wind != 0.0))
        # the look-ahead's sample times along the turns (0.5 s apart, the horizon included)
        self._taus = np.linspace(0.0, spec.lookahead_s, int(np.ceil(spec.lookahead_s / 0.5)) + 1)[1:]
        self.r_c3bf_m = np.broadcast_to(np.asarray(r_c3bf_m, dtype=float), (n,)).copy()
        self.layer = np.zeros(n, dtype=np.int64)
        self.hold_until = np.full(n, -np.inf)
        self.resolutions = 0  # aircraft moved off a layer by a trigger
        self.triggers = 0  # pair-ticks that triggered

    @property
    def offsets_m(self) -> np.ndarray:
        """(N,) altitude offsets from the common altitude (m)."""
        return self.layer * self.spec.layer_m

    def _ahead(self, pos, vel, turn_rate):
        """(K, N, 2) positions at the look-ahead's sample times, each aircraft flown along its
        present turn (course rate ``turn_rate``; in wind the trochoid of its heading rate)."""
        # in still air the heading rate is the course rate and the trochoid is the ground arc
        psi_dot = heading_rate(turn_rate, vel, self.wind) if self.windy else turn_rate
        out = np.empty((len(self._taus), len(pos), 2))
        for k, tau in enumerate(self._taus):
            out[k] = predict_trochoid(pos, vel, psi_dot, self.wind, float(tau))[0]
        return out

    def _triggered(self, pos, vel, i, j, ahead=None) -> np.ndarray:
        p = pos[j] - pos[i]
        v = vel[j] - vel[i]
        t, d = closest_approach(p, v)
        rc = np.maximum(self.r_c3bf_m[i], self.r_c3bf_m[j])
        hit = (t <= self.spec.lookahead_s) & (d < rc)
        if ahead is not None:  # along the turns: two aircraft turning side by side converge
            dd = ahead[:, j, :] - ahead[:, i, :]
            hit |= np.min(np.hypot(dd[..., 0], dd[..., 1]), axis=0) < rc
        return hit

    def _clash(self, a: int, layer: int, pos, vel, active, ahead, also: int | None = None,
               near: float = 0.0) -> int:
        """How many aircraft on ``layer`` (or on ``also``) aircraft ``a`` would trigger with,
        or pass within ``near`` x r_c of now: the test before moving ``a`` onto that layer."""
        on = (self.layer == layer) if also is None else ((self.layer == layer) | (self.layer == also))
        others = np.flatnonzero(on & active)
        others = others[others != a]
        if others.size == 0:
            return 0
        hit = self._triggered(pos, vel, np.full(others.size, a), others, ahead)
        if near > 0.0:
            p = pos[others] - pos[a]
            hit |= np.hypot(p[:, 0], p[:, 1]) < near * np.maximum(self.r_c3bf_m[a], self.r_c3bf_m[others])
        return int(hit.sum())

    def update(self, t_s: float, pos: np.ndarray, vel: np.ndarray, active: np.ndarray,
               pair_i: np.ndarray, pair_j: np.ndarray, turn_rate: np.ndarray | None = None) -> np.ndarray:
        """One tick: pos, vel (N, 2) ground positions and velocities, active (N,) bool, the
        directed pairs the law considered, and (optional) each aircraft's measured course
        rate, with which the trigger also looks along the turns. Returns the (N,) altitude
        offsets (m)."""
        sp = self.spec
        keep = active[pair_i] & active[pair_j] & (pair_i != pair_j)
        # each unordered pair once, whichever way (or both ways) the law listed it
        lo, hi = np.minimum(pair_i[keep], pair_j[keep]), np.maximum(pair_i[keep], pair_j[keep])
        if lo.size:
            lo, hi = np.unique(np.stack((lo, hi)), axis=1)
        i, j = lo, hi
        ahead = None if turn_rate is None else self._ahead(pos, vel, np.asarray(turn_rate, dtype=float))
        if i.size:
            hit = self._triggered(pos, vel, i, j, ahead)
            speed2 = np.sum(vel * vel, axis=1)
            for a, b in zip(i[hit].tolist(), j[hit].tolist()):
                self.triggers += 1
                if speed2[b] > speed2[a]:
                    a, b = b, a  # a: the faster
                la, lb = self.layer[a], self.layer[b]
                if la == lb:
                    if la == 0:
                        # up / down, or down / up where the first would meet someone on its new layer
                        up_down = self._clash(a, 1, pos, vel, active, ahead) + self._clash(b, -1, pos, vel, active, ahead)
                        down_up = self._clash(a, -1, pos, vel, active, ahead) + self._clash(b, 1, pos, vel, active, ahead)
                        self.layer[a], self.layer[b] = (1, -1) if up_down <= down_up else (-1, 1)
                        self.resolutions += 2
                    else:
                        mover = a if self._clash(b, 0, pos, vel, active, ahead) and not \
                            self._clash(a, 0, pos, vel, active, ahead) else b
                        self.layer[mover] = 0
                        self.resolutions += 1
                self.hold_until[a] = self.hold_until[b] = t_s + sp.hold_s
        # returns to the common altitude: the transit passes its own layer and ends on 0
        away = np.flatnonzero((self.layer != 0) & (self.hold_until <= t_s) & active)
        for a in away.tolist():
            if not self._clash(a, 0, pos, vel, active, ahead, also=int(self.layer[a]), near=2.0):
                self.layer[a] = 0
        self.layer[~active] = 0
        return self.offsets_m
