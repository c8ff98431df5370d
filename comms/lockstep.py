"""A lockstep simulated clock over Zenoh: time advances only when every participant is done.

The coordinator publishes ``{prefix}/clock/tick`` (tick number and simulated time), each
participant does its step and publishes ``{prefix}/clock/done/{name}`` with the same tick;
the coordinator publishes the next tick only when all live participants have answered.
Participants hold liveliness tokens ``{prefix}/clock/alive/{name}``: one that dies is
reported lost (within the Zenoh lease) instead of hanging the swarm, and the coordinator
carries on without it.

Readiness: a participant may also announce itself on ``{prefix}/clock/ready/{name}``
(:meth:`LockstepParticipant.announce_ready`, repeated until the first tick arrives) once
everything it needs is in place (a SITL host: its neighbour subscriptions declared and
every peer's seen); a coordinator built with ``require_ready=True`` starts tick 0 only
when every participant is both alive and ready.

Payloads: tick = ``<Qd`` (tick, t_s) followed by an optional opaque body the
coordinator's user supplies (SITL: launch events and the roster of tick k); done =
``<Q`` (tick) followed by an optional opaque report (SITL: the host's aircraft states
of tick k + 1); ready = an opaque report. A tick or done shorter than its header is
dropped and counted. Nothing here sleeps on a fixed time: waits are on events with
timeouts.
"""

from __future__ import annotations

import struct
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import NamedTuple

from comms.zenoh_link import ZenohConfig

_TICK = struct.Struct("<Qd")
_DONE = struct.Struct("<Q")

#: tick number the coordinator publishes when the run is over (participants then stop)
STOP_TICK = 2**64 - 1


class Tick(NamedTuple):
    tick: int
    t_s: float
    body: bytes = b""


class LockstepError(RuntimeError):
    """The clock cannot go on (e.g. no participant answered in time)."""


@dataclass
class TickResult:
    """What one :meth:`LockstepCoordinator.advance` saw."""

    tick: int
    done: set[str] = field(default_factory=set)
    lost: set[str] = field(default_factory=set)  # lost (liveliness) before answering
    late: set[str] = field(default_factory=set)  # alive but not done within the timeout
    reports: dict[str, bytes] = field(default_factory=dict)  # done bodies of this tick


class LockstepCoordinator:
    """Drives the clock for a known set of participant names."""

    def __init__(self, config: ZenohConfig, participants: set[str] | list[str],
                 require_ready: bool = False) -> None:
        import zenoh

        self.prefix = config.prefix
        self.expected = set(participants)
        self.require_ready = require_ready
        self.alive: set[str] = set()
        self.lost: set[str] = set()
        self.ready: dict[str, bytes] = {}  # participant -> its ready report
        self.dropped: Counter[str] = Counter()
        self._cv = threading.Condition()
        self._done: dict[str, tuple[int, bytes]] = {}
        self._session = zenoh.open(config.to_zenoh())
        try:
            self._pub = self._session.declare_publisher(f"{self.prefix}/clock/tick")
            self._sub = self._session.declare_subscriber(f"{self.prefix}/clock/done/*", self._on_done)
            self._ready_sub = self._session.declare_subscriber(f"{self.prefix}/clock/ready/*", self._on_ready)
            self._live = self._session.liveliness().declare_subscriber(
                f"{self.prefix}/clock/alive/*", self._on_alive, history=True)
        except Exception:
            self._session.close()
            raise

    def _on_done(self, sample) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        data = sample.payload.to_bytes()
        if name not in self.expected or len(data) < _DONE.size:
            self.dropped["bad_done"] += 1
            return
        (tick,) = _DONE.unpack_from(data)
        with self._cv:
            if tick > self._done.get(name, (-1, b""))[0]:
                self._done[name] = (tick, data[_DONE.size:])
            self._cv.notify_all()

    def _on_ready(self, sample) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        if name not in self.expected:
            self.dropped["bad_ready"] += 1
            return
        with self._cv:
            self.ready.setdefault(name, sample.payload.to_bytes())
            self._cv.notify_all()

    def _on_alive(self, sample) -> None:
        name = str(sample.key_expr).rsplit("/", 1)[-1]
        if name not in self.expected:
            return
        with self._cv:
            if str(sample.kind).endswith("DELETE"):
                self.alive.discard(name)
                self.lost.add(name)
            else:
                self.alive.add(name)
            self._cv.notify_all()

    def wait_for_participants(self, timeout_s: float) -> set[str]:
        """Block until every expected participant is alive (and, with ``require_ready``,
        has announced itself ready); returns the missing ones."""

        def have() -> set[str]:
            ok = set(self.alive)
            if self.require_ready:
                ok &= set(self.ready)
            return ok

        with self._cv:
            self._cv.wait_for(lambda: self.expected <= have(), timeout=timeout_s)
            return self.expected - have()

    def advance(self, tick: int, t_s: float, timeout_s: float = 10.0,
                resend_s: float = 0.5, body: bytes = b"") -> TickResult:
        """Publish ``tick`` (with ``body``) and wait until every live participant reports
        it done; their reports are in the result.

        The tick is published again every ``resend_s`` while someone is still waiting
        (participants ignore a tick they have seen), so one lost sample cannot stall
        the clock."""
        payload = _TICK.pack(tick, t_s) + bytes(body)
        self._pub.put(payload)

        def done_now() -> set[str]:
            return {n for n, (k, _) in self._done.items() if k >= tick}

        def finished() -> bool:
            return not ((self.expected - self.lost) - done_now())

        deadline = time.monotonic() + timeout_s
        with self._cv:
            while not finished():
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                if not self._cv.wait_for(finished, timeout=min(resend_s, left)):
                    self._pub.put(payload)
            done = done_now()
            res = TickResult(tick, done=done, lost=(self.lost & self.expected) - done,
                             late=(self.expected - self.lost) - done,
                             reports={n: b for n, (k, b) in self._done.items() if k == tick})
        if not res.done and res.late:
            raise LockstepError(f"tick {tick}: no participant answered within {timeout_s:g} s "
                                f"(waiting for {sorted(res.late)})")
        return res

    def stop(self) -> None:
        """Tell every participant the run is over (no answer expected)."""
        self._pub.put(_TICK.pack(STOP_TICK, float("nan")))

    def close(self) -> None:
        if self._session is not None:
            try:
                self._live.undeclare()
                self._ready_sub.undeclare()
                self._sub.undeclare()
                self._pub.undeclare()
            finally:
                self._session.close()
                self._session = None

    def __enter__(self) -> "LockstepCoordinator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class LockstepParticipant:
    """One process (or aircraft host) that steps when the coordinator says so."""

    def __init__(self, config: ZenohConfig, name: str) -> None:
        import zenoh

        if not name or "/" in name or any(c in name for c in "*$#?"):
            raise ValueError(f"participant name {name!r} must be one plain key chunk")
        self.name = name
        self.prefix = config.prefix
        self.dropped: Counter[str] = Counter()
        self._cv = threading.Condition()
        self._latest: Tick | None = None
        self._session = zenoh.open(config.to_zenoh())
        try:
            # subscribe before announcing ourselves, so no tick can slip past
            self._sub = self._session.declare_subscriber(f"{self.prefix}/clock/tick", self._on_tick)
            self._pub = self._session.declare_publisher(f"{self.prefix}/clock/done/{name}")
            self._ready_pub = self._session.declare_publisher(f"{self.prefix}/clock/ready/{name}")
            self._token = self._session.liveliness().declare_token(f"{self.prefix}/clock/alive/{name}")
        except Exception:
            self._session.close()
            raise

    def _on_tick(self, sample) -> None:
        data = sample.payload.to_bytes()
        if len(data) < _TICK.size:
            self.dropped["bad_tick"] += 1
            return
        tick, t_s = _TICK.unpack_from(data)
        with self._cv:
            if self._latest is None or tick > self._latest.tick:
                self._latest = Tick(tick, t_s, data[_TICK.size:])
                self._cv.notify_all()

    def wait(self, after: int, timeout_s: float) -> Tick | None:
        """The first tick greater than ``after`` (number, time, body), or None on timeout."""
        with self._cv:
            ok = self._cv.wait_for(lambda: self._latest is not None and self._latest.tick > after,
                                   timeout=timeout_s)
            return self._latest if ok else None

    def wait_tick(self, after: int, timeout_s: float) -> tuple[int, float] | None:
        """The first tick number greater than ``after`` (with its time), or None on timeout."""
        got = self.wait(after, timeout_s)
        return None if got is None else (got.tick, got.t_s)

    def announce_ready(self, report: bytes, timeout_s: float, every_s: float = 0.5) -> Tick | None:
        """Tell the coordinator we are ready (with ``report``), again every ``every_s``
        until the first tick arrives; returns that tick (None on timeout)."""
        deadline = time.monotonic() + timeout_s
        while True:
            self._ready_pub.put(bytes(report))
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            got = self.wait(-1, min(every_s, left))
            if got is not None:
                return got

    def done(self, tick: int, report: bytes = b"") -> None:
        self._pub.put(_DONE.pack(tick) + bytes(report))

    def close(self) -> None:
        if self._session is not None:
            try:
                self._sub.undeclare()
                self._pub.undeclare()
                self._ready_pub.undeclare()
                self._token.undeclare()
            finally:
                self._session.close()
                self._session = None

    def __enter__(self) -> "LockstepParticipant":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
