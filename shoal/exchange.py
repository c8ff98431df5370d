"""The modelled neighbour exchange: what each aircraft knows of the others, tick by tick.

Used when a scenario has ``[faults]`` or ``[stale]``. Every tick each flying aircraft
publishes its state (position, course, ground speed, last applied turn rate, whether
it cooperates); :class:`comms.faults.Channel` drops and delays those messages per
directed link; each receiver holds the newest sample it got from each sender, with its
age. :meth:`Exchange.pairs` turns the held samples into what the swarm law uses
(guidance.stale: prediction, distrusted turn rates, widened radius, lost neighbours).

A batch run makes one Exchange with every aircraft a receiver; a SITL host makes one
for its own aircraft, fed with the states it received over Zenoh. The channel's
decisions depend only on (seed, link, tick), so both see the same faults.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from comms.faults import Channel, FaultSpec
from guidance import stale as st

# columns of a published state
X, Y, COURSE, SPEED, OMEGA, KNOWN, COOP = range(7)
N_FIELDS = 7


@dataclass(frozen=True)
class PairSet:
    """Directed pairs (receiver i, sender j) with j's state as i uses it."""

    i: np.ndarray
    j: np.ndarray
    pos: np.ndarray  # (P, 2)
    vel: np.ndarray  # (P, 2)
    omega: np.ndarray
    known: np.ndarray
    r_c3bf_m: np.ndarray  # (P,) i's C3BF working radius towards j, m (widened for staleness)
    age: np.ndarray
    lost: np.ndarray
    spread: np.ndarray | None = None  # omega_j known within +/- spread (guidance.stale)


class Exchange:
    """Neighbour states of ``n`` aircraft as seen by ``receivers`` through a faulty channel."""

    def __init__(self, faults: FaultSpec | None, stale: st.StaleSpec | None, n: int,
                 receivers: np.ndarray, dt_s: float, record: bool = False) -> None:
        self.faults = faults or FaultSpec()
        self.stale = stale or st.StaleSpec()
        self.n = n
        self.receivers = np.asarray(receivers, dtype=np.int64)
        self.dt = float(dt_s)
        self.channel = Channel(self.faults, n, self.receivers, dt_s, record=record)
        L = self.channel.ring
        self.hist = np.zeros((L, n, N_FIELDS))
        self.hist_t = np.full(L, np.nan)
        R = len(self.receivers)
        self.held = np.zeros((R, n, N_FIELDS))
        self.held_t = np.full((R, n), -np.inf)
        self.env_age = np.zeros((R, n))  # per-link persistent age (guidance.stale margin)
        self.env_t = np.zeros((R, n))

    def publish(self, k: int, t_s: float, states: np.ndarray, publishing: np.ndarray) -> None:
        """Tick-k states (N, N_FIELDS) of every aircraft; those ``publishing`` send them."""
        slot = k % self.channel.ring
        self.hist[slot] = states
        self.hist_t[slot] = t_s
        self.channel.publish(k, t_s, publishing)

    def deliver(self, t_s: float) -> None:
        fresh = self.channel.deliver(t_s)
        if not fresh.any():
            return
        r, j = np.nonzero(fresh)
        slot = self.channel.held[r, j] % self.channel.ring
        self.held[r, j] = self.hist[slot, j]
        self.held_t[r, j] = self.hist_t[slot]

    def pairs(self, t_s: float, own_pos: np.ndarray, active: np.ndarray, omega_max: np.ndarray,
              r_c3bf_m: np.ndarray, sensing_range: float) -> PairSet:
        """Pairs for the receivers that are ``active`` ((R,) bool), from what they hold at t.

        own_pos : (R, 2) the receivers' own positions (their own state is always fresh).
        omega_max : (N,) every aircraft's turn-rate limit (the worst case others assume);
        r_c3bf_m : (R,) each receiver's C3BF working radius, m (guidance.core.SwarmSpec).
        """
        R = len(self.receivers)
        heard = np.isfinite(self.held_t) & active[:, None]
        heard[np.arange(R), self.receivers] = False
        ri, j = np.nonzero(heard)
        h = self.held[ri, j]
        age = t_s - self.held_t[ri, j]
        # persistent age: follows the age down at once, rises at most margin_rise (s per s)
        env = np.minimum(age, self.env_age[ri, j] + self.stale.margin_rise * (t_s - self.env_t[ri, j]))
        self.env_age[ri, j] = env
        self.env_t[ri, j] = t_s
        known = (h[:, KNOWN] > 0.5) & (h[:, COOP] > 0.5)
        v = st.apply(self.stale, h[:, X], h[:, Y], h[:, COURSE], h[:, SPEED], h[:, OMEGA], known, age,
                     omega_max[j], r_c3bf_m[ri], own_pos[ri, 0], own_pos[ri, 1], margin_age=env)
        keep = v.keep & (np.hypot(v.x - own_pos[ri, 0], v.y - own_pos[ri, 1]) < sensing_range)
        # a lost neighbour or one that does not cooperate: its turn rate is never trusted
        k = np.flatnonzero(keep)
        return PairSet(i=self.receivers[ri[k]], j=j[k], pos=np.stack((v.x[k], v.y[k]), -1),
                       vel=np.stack((v.vx[k], v.vy[k]), -1), omega=v.omega[k],
                       known=v.known[k] & ~v.lost[k], r_c3bf_m=v.r_c3bf_m[k], age=age[k], lost=v.lost[k],
                       spread=None if v.spread is None else v.spread[k])

    @property
    def forget_after_s(self) -> float:
        s = self.stale
        return s.lost_after_s if (s.enabled and s.lost == "forget") else s.forget_after_s

    def max_age(self, t_s: float) -> np.ndarray:
        """(R,) the oldest held (not forgotten) sample's age per receiver (0 if none)."""
        a = np.where(np.isfinite(self.held_t), t_s - self.held_t, 0.0)
        a[a > self.forget_after_s] = 0.0
        a[np.arange(len(self.receivers)), self.receivers] = 0.0
        return a.max(axis=1) if a.size else np.zeros(len(self.receivers))
