"""Communication fault models for the neighbour-state exchange, and the channel that applies them.

A scenario declares faults (``[faults]``, see docs/scenarios.md and docs/dropout.md);
:class:`Channel` applies them to every directed link sender j -> receiver i, one
message per sender per guidance tick. The same channel code runs in batch runs (every
aircraft a receiver) and in SITL hosts (their own aircraft the receivers), so the same
scenario and seed drop and delay the same messages in both.

Every random decision is a pure function of (fault seed, rule, receiver, sender,
sequence number) through a counter-based hash, so it does not depend on the order in
which links are processed or on how aircraft are split over processes. Gilbert-Elliott
loss keeps one two-state chain per link, advanced once per message of that link.

Order of application to one message (first that drops it wins, and is counted):
silent sender, partition, rate limit, independent loss, bursty loss; then every
matching delay rule adds its delay. A receiver keeps the newest sample only: a message
older than the one it already holds (overtaken by reordering) is discarded and counted.

MAVLink link cuts (:class:`MavlinkCut`) are not channel faults; the MAVLink layer
applies them (shoal/mavlink_loop.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

INF = math.inf


# --------------------------------------------------------------------------- rules


@dataclass(frozen=True)
class Scope:
    """Which links and when a rule applies. ``None`` means every aircraft.

    senders / receivers : aircraft ids; pairs : (sender, receiver) ids, and when given
    only those links match; the window [from_s, until_s) is on the message's send time.
    """

    senders: tuple[int, ...] | None = None
    receivers: tuple[int, ...] | None = None
    pairs: tuple[tuple[int, int], ...] | None = None
    from_s: float = 0.0
    until_s: float = INF

    def active(self, t_s: float) -> bool:
        return self.from_s <= t_s < self.until_s

    def link_mask(self, receivers: np.ndarray, n: int) -> np.ndarray:
        """(R, N) bool: the links (receiver row, sender column) this scope covers."""
        m = np.ones((len(receivers), n), dtype=bool)
        if self.receivers is not None:
            m &= np.isin(receivers, self.receivers)[:, None]
        if self.senders is not None:
            m &= np.isin(np.arange(n), self.senders)[None, :]
        if self.pairs is not None:
            pm = np.zeros_like(m)
            row = {int(r): k for k, r in enumerate(receivers)}
            for s, r in self.pairs:
                if r in row and 0 <= s < n:
                    pm[row[r], s] = True
            m &= pm
        return m


@dataclass(frozen=True)
class Loss:
    """Independent loss: each message dropped with probability ``p``."""

    p: float
    scope: Scope = Scope()


@dataclass(frozen=True)
class BurstLoss:
    """Gilbert-Elliott loss: per link a good/bad chain, stepped once per message.

    p_enter : P(good -> bad); p_exit : P(bad -> good); loss_good / loss_bad : loss
    probability in each state. Stationary loss rate = (p_enter loss_bad + p_exit
    loss_good) / (p_enter + p_exit); with loss_bad = 1, loss_good = 0 bursts last
    1 / p_exit messages on average.
    """

    p_enter: float
    p_exit: float
    loss_good: float = 0.0
    loss_bad: float = 1.0
    scope: Scope = Scope()

    @property
    def mean_loss(self) -> float:
        s = self.p_enter + self.p_exit
        return (self.p_enter * self.loss_bad + self.p_exit * self.loss_good) / s if s > 0 else self.loss_good


@dataclass(frozen=True)
class Delay:
    """Delay of ``delay_s`` plus jitter: 'uniform' adds U(0, jitter_s); 'normal' adds
    |N(0, jitter_s)| clipped at 3 jitter_s. With ``reorder`` False a link is FIFO (a
    message never arrives before an earlier one of the same link)."""

    delay_s: float = 0.0
    jitter_s: float = 0.0
    distribution: str = "uniform"
    reorder: bool = True
    scope: Scope = Scope()

    @property
    def max_s(self) -> float:
        return self.delay_s + (self.jitter_s if self.distribution == "uniform" else 3.0 * self.jitter_s)


@dataclass(frozen=True)
class RateLimit:
    """At most ``hz`` messages per second per link: a message is sent only if at least
    1 / hz has passed since the last one sent on that link."""

    hz: float
    scope: Scope = Scope()


@dataclass(frozen=True)
class Partition:
    """No message crosses between different ``sides`` (tuples of aircraft ids) in the window."""

    sides: tuple[tuple[int, ...], ...]
    from_s: float = 0.0
    until_s: float = INF


@dataclass(frozen=True)
class Silent:
    """The ``aircraft`` publish nothing in [from_s, until_s) (a dead radio)."""

    aircraft: tuple[int, ...]
    from_s: float = 0.0
    until_s: float = INF


@dataclass(frozen=True)
class MavlinkCut:
    """The companion-autopilot MAVLink link of each of ``aircraft`` is cut (both ways) in
    [at_s, until_s); applied by the MAVLink layer, not by :class:`Channel`."""

    aircraft: tuple[int, ...]
    at_s: float
    until_s: float = INF


@dataclass(frozen=True)
class FaultSpec:
    """Every fault of a scenario; ``seed`` makes them reproducible."""

    seed: int = 0
    rules: tuple = ()
    mavlink_cuts: tuple[MavlinkCut, ...] = ()

    @property
    def max_delay_s(self) -> float:
        """Worst case total delay of one message (every delay rule adds up)."""
        return sum(r.max_s for r in self.rules if isinstance(r, Delay))

    @property
    def link_loss_p(self) -> float:
        """Long-run fraction of one link's messages lost, the rules taken as independent
        (burst loss at its stationary rate), ignoring their scopes and windows: the worst link."""
        kept = 1.0
        for r in self.rules:
            if isinstance(r, Loss):
                kept *= 1.0 - r.p
            elif isinstance(r, BurstLoss):
                kept *= 1.0 - r.mean_loss
        return 1.0 - kept


# --------------------------------------------------------------------------- randomness

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLD = np.uint64(0x9E3779B97F4A7C15)


def _mix(x: np.ndarray) -> np.ndarray:
    """splitmix64 finaliser on uint64 arrays (wrapping arithmetic)."""
    x = x ^ (x >> np.uint64(30))
    x = x * _M1
    x = x ^ (x >> np.uint64(27))
    x = x * _M2
    return x ^ (x >> np.uint64(31))


def uniform(seed: int, rule: int, stream: int, recv: np.ndarray, send: np.ndarray, seq: int) -> np.ndarray:
    """U[0, 1) that depends only on its arguments: (R, 1) x (1, N) -> (R, N)."""
    with np.errstate(over="ignore"):
        h = _mix(np.asarray([seed & 0xFFFFFFFFFFFFFFFF], dtype=np.uint64) + _GOLD)
        for v in (rule, stream, seq):
            h = _mix(h ^ (np.uint64(v & 0xFFFFFFFFFFFFFFFF) + _GOLD))
        r = np.asarray(recv, dtype=np.uint64)[:, None]
        s = np.asarray(send, dtype=np.uint64)[None, :]
        x = _mix(_mix(h ^ (r * _GOLD + np.uint64(1))) ^ (s * _M1 + np.uint64(7)))
    return (x >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


# --------------------------------------------------------------------------- channel


@dataclass
class ChannelCounters:
    """Per-receiver-set totals of what happened to messages (whole run)."""

    published: int = 0  # link-messages offered (sender publishing x receivers)
    dropped_silent: int = 0
    dropped_partition: int = 0
    dropped_rate: int = 0
    dropped_loss: int = 0
    dropped_burst: int = 0
    delivered: int = 0
    discarded_old: int = 0  # arrived after a newer sample of the same sender (reordered)
    superseded: int = 0  # arrived in the same tick as a newer sample of the same sender
    delays_s: list = field(default_factory=list, repr=False)  # only with record=True

    def as_dict(self) -> dict:
        d = {k: v for k, v in self.__dict__.items() if k != "delays_s"}
        dropped = sum(v for k, v in d.items() if k.startswith("dropped_"))
        d["loss_rate"] = dropped / self.published if self.published else 0.0
        return d


class Channel:
    """Applies a :class:`FaultSpec` to the links into ``receivers`` from all ``n`` aircraft.

    Per guidance tick k (time t): :meth:`publish` offers every publishing sender's
    tick-k sample, then :meth:`deliver` returns, per link, the newest sample tick the
    receiver holds at t (``held``: (R, N) int, -1 when nothing yet) and which links
    received something new this tick. Samples wait in a ring of arrival times indexed by
    k mod L, with L covering the largest possible delay.
    """

    def __init__(self, spec: FaultSpec, n: int, receivers: np.ndarray, dt_s: float,
                 record: bool = False) -> None:
        self.spec, self.n, self.dt = spec, n, float(dt_s)
        self.receivers = np.asarray(receivers, dtype=np.int64)
        R = len(self.receivers)
        self.ring = int(math.ceil(spec.max_delay_s / self.dt + 1e-9)) + 2
        self.arrival = np.full((R, n, self.ring), INF)
        self.slot_tick = np.full(self.ring, -1, dtype=np.int64)
        self.held = np.full((R, n), -1, dtype=np.int64)
        self.self_link = self.receivers[:, None] == np.arange(n)[None, :]
        self.counters = ChannelCounters()
        self.record = record
        self.drop_log: list[np.ndarray] = []  # with record: (R, N) bool dropped, per tick
        self._masks: dict[int, np.ndarray] = {}
        self._burst_bad: dict[int, np.ndarray] = {}
        self._last_sent: dict[int, np.ndarray] = {}
        self._fifo_last = np.full((R, n), -INF)
        self._sides: dict[int, np.ndarray] = {}

    @property
    def max_delay_ticks(self) -> int:
        return self.ring - 2

    def _mask(self, idx: int, scope: Scope) -> np.ndarray:
        m = self._masks.get(idx)
        if m is None:
            m = self._masks[idx] = scope.link_mask(self.receivers, self.n) & ~self.self_link
        return m

    def publish(self, k: int, t_s: float, publishing: np.ndarray) -> None:
        """Offer the tick-k samples of the senders where ``publishing`` is True: (N,) for
        every receiver alike, or (R, N) per link (e.g. what each SITL companion received)."""
        spec = self.spec
        c = self.counters
        R, n = self.held.shape
        pub = np.asarray(publishing, dtype=bool)
        offered = (np.broadcast_to(pub[None, :], (R, n)) if pub.ndim == 1 else pub) & ~self.self_link
        alive = offered.copy()
        delay = np.zeros((R, n))
        fifo = False
        senders = np.arange(n)
        for idx, rule in enumerate(spec.rules):
            if isinstance(rule, Silent):
                if rule.from_s <= t_s < rule.until_s:
                    hit = alive & np.isin(senders, rule.aircraft)[None, :]
                    c.dropped_silent += int(hit.sum())
                    alive &= ~hit
            elif isinstance(rule, Partition):
                if rule.from_s <= t_s < rule.until_s:
                    side = self._sides.get(idx)
                    if side is None:
                        side = np.full(n, -1)
                        for s_i, members in enumerate(rule.sides):
                            side[list(members)] = s_i
                        self._sides[idx] = side
                    rs = side[self.receivers][:, None]
                    ss = side[None, :]
                    hit = alive & (rs >= 0) & (ss >= 0) & (rs != ss)
                    c.dropped_partition += int(hit.sum())
                    alive &= ~hit
            elif isinstance(rule, RateLimit):
                if rule.scope.active(t_s):
                    last = self._last_sent.setdefault(idx, np.full((R, n), -INF))
                    m = alive & self._mask(idx, rule.scope)
                    hit = m & (t_s - last < 1.0 / rule.hz - 1e-9)
                    c.dropped_rate += int(hit.sum())
                    alive &= ~hit
                    last[m & ~hit] = t_s
            elif isinstance(rule, Loss):
                if rule.scope.active(t_s) and rule.p > 0:
                    m = alive & self._mask(idx, rule.scope)
                    hit = m & (uniform(spec.seed, idx, 0, self.receivers, senders, k) < rule.p)
                    c.dropped_loss += int(hit.sum())
                    alive &= ~hit
            elif isinstance(rule, BurstLoss):
                if rule.scope.active(t_s):
                    bad = self._burst_bad.setdefault(idx, np.zeros((R, n), dtype=bool))
                    m = alive & self._mask(idx, rule.scope)
                    u_step = uniform(spec.seed, idx, 1, self.receivers, senders, k)
                    u_loss = uniform(spec.seed, idx, 2, self.receivers, senders, k)
                    new_bad = np.where(bad, u_step >= rule.p_exit, u_step < rule.p_enter)
                    bad[m] = new_bad[m]
                    p = np.where(bad, rule.loss_bad, rule.loss_good)
                    hit = m & (u_loss < p)
                    c.dropped_burst += int(hit.sum())
                    alive &= ~hit
            elif isinstance(rule, Delay):
                if rule.scope.active(t_s):
                    m = self._mask(idx, rule.scope)
                    u = uniform(spec.seed, idx, 3, self.receivers, senders, k)
                    if rule.distribution == "uniform":
                        jit = rule.jitter_s * u
                    else:
                        u2 = uniform(spec.seed, idx, 4, self.receivers, senders, k)
                        z = np.sqrt(-2.0 * np.log(np.maximum(1.0 - u, 1e-300))) * np.cos(2 * np.pi * u2)
                        jit = rule.jitter_s * np.minimum(np.abs(z), 3.0)
                    delay += np.where(m, rule.delay_s + jit, 0.0)
                    fifo |= not rule.reorder
        c.published += int(offered.sum())
        arrive = t_s + delay
        if fifo:
            arrive = np.where(alive, np.maximum(arrive, self._fifo_last), arrive)
            self._fifo_last = np.where(alive, arrive, self._fifo_last)
        slot = k % self.ring
        pending = np.isfinite(self.arrival[:, :, slot])
        if pending.any():  # cannot happen: the ring covers the largest delay
            raise RuntimeError(f"fault channel ring of {self.ring} ticks overrun at tick {k}")
        self.arrival[:, :, slot] = np.where(alive, arrive, INF)
        self.slot_tick[slot] = k
        if self.record:
            self.drop_log.append(offered & ~alive)
            c.delays_s.extend(delay[alive].tolist())

    def deliver(self, t_s: float) -> np.ndarray:
        """Deliver everything due by ``t_s``; returns (R, N) bool: links with a newer sample."""
        due = self.arrival <= t_s + 1e-9
        if not due.any():
            return np.zeros(self.held.shape, dtype=bool)
        ticks = np.where(due, self.slot_tick[None, None, :], -1)
        newest = ticks.max(axis=2)
        self.arrival[due] = INF
        fresh = newest > self.held
        old = int((due & (ticks <= self.held[:, :, None])).sum())
        n_new = int((due & (ticks > self.held[:, :, None])).sum())
        c = self.counters
        c.delivered += int(fresh.sum())
        c.discarded_old += old  # overtaken by a newer sample already held (reordering)
        c.superseded += n_new - int(fresh.sum())  # a newer one arrived in the same tick
        self.held = np.where(fresh, newest, self.held)
        return fresh
