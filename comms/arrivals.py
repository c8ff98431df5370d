"""Deciding when a neighbour's state arrives, not only on the companion's own report.

A real-time companion (``shoal fly``) decides whenever its autopilot's position report
comes in (20 Hz). A neighbour state that arrives just after a decision would then wait
up to a whole report period (50 ms) before any bank target uses it. Two parts remove
that wait without polling:

* :class:`WakePipe`: the condition a :class:`comms.neighbour_table.NeighbourTable` notifies
  on every change. It writes one byte to a pipe, so the companion's main loop, which waits
  in ``select`` on its MAVLink socket, wakes on a neighbour state as it wakes on
  telemetry. One byte is pending at most, however many states come in before the loop
  reads it.
* :class:`ArrivalTrigger`: says whether the table holds a state that no decision has
  considered yet, from a neighbour within sensing range of the aircraft's own position.
  It also caps the rate of these decisions: one waits until ``1 / max_hz`` after the last
  decision of either kind; the wait is a deadline for the main loop's ``select``, not a
  poll. Decisions on the own reports are not held back, so the targets sent are at most
  ``max_hz`` plus the report rate a second.

Why a cap: each decision sends a bank target (SET_ATTITUDE_TARGET, 51 bytes in MAVLink 2,
64 signed) to the autopilot. With 10-20 neighbours at 20 Hz, deciding on every arrival
would send 200-400 a second. The cap bounds that, and bounds how long a new state can
wait, to ``1 / max_hz`` plus the decision itself.
"""

from __future__ import annotations

import math
import os
import threading


class WakePipe(threading.Condition):
    """A condition whose ``notify_all`` also makes a pipe readable (for ``select``).

    :meth:`fileno` is the read end; :meth:`drain` empties it and re-arms the write, so
    at most one byte is ever pending."""

    def __init__(self) -> None:
        super().__init__()
        self._r, self._w = os.pipe()
        os.set_blocking(self._r, False)
        os.set_blocking(self._w, False)
        self._armed = True
        self.count = 0  # notifications so far

    def notify_all(self) -> None:  # called with the condition held (NeighbourTable._bump)
        self.count += 1
        super().notify_all()
        if self._armed and self._w >= 0:
            self._armed = False
            try:
                os.write(self._w, b"\0")
            except (BlockingIOError, OSError):
                pass  # already readable, or closed at exit: the loop wakes anyway

    def fileno(self) -> int:
        return self._r

    def drain(self) -> None:
        """Read what is pending; the next notification writes again."""
        with self:
            try:
                while os.read(self._r, 64):
                    pass
            except (BlockingIOError, OSError):
                pass
            self._armed = True

    def close(self) -> None:
        with self:
            for fd in (self._r, self._w):
                if fd >= 0:
                    try:
                        os.close(fd)
                    except OSError:
                        pass
            self._r = self._w = -1


class ArrivalTrigger:
    """When to decide on a neighbour's arrival (see the module docstring).

    ``range_m``: the sensing range (a state from farther away changes no decision);
    ``max_hz``: decisions on arrivals come at least ``1 / max_hz`` after the last decision."""

    def __init__(self, range_m: float, max_hz: float) -> None:
        if not (max_hz > 0 and math.isfinite(max_hz)):
            raise ValueError(f"max decision rate must be a finite rate > 0 Hz, got {max_hz!r}")
        self.range2 = float(range_m) ** 2 if math.isfinite(range_m) else math.inf
        self.min_interval_s = 1.0 / float(max_hz)
        self.last_s = -math.inf  # the last decision (any trigger), monotonic s
        self._seen_version = -1
        self._considered: dict[int, int] = {}  # neighbour id -> seq of its state at the last decision
        self._pending = False
        self._deferring = False
        self.deferred = 0  # times news waited for the cap (once per wait, however many wake-ups)

    def news(self, table, own_x: float, own_y: float) -> bool:
        """Does ``table`` hold an in-range state that no decision has considered?"""
        if self._pending:
            return True
        v = table.version
        if v == self._seen_version:
            return False
        self._seen_version = v
        seen = self._considered
        r2 = self.range2
        for s in table.latest():
            if seen.get(s.aircraft_id) == s.seq:
                continue
            if (s.x_m - own_x) ** 2 + (s.y_m - own_y) ** 2 <= r2:
                self._pending = True
                return True
        return False

    def wait_s(self, now_s: float) -> float:
        """How long until a decision may be made (0: now); a wait is counted in :attr:`deferred`."""
        left = max(0.0, self.last_s + self.min_interval_s - now_s)
        if left > 0.0 and not self._deferring:
            self._deferring = True
            self.deferred += 1
        return left

    def decided(self, now_s: float, version: int, states) -> None:
        """A decision was made at ``now_s`` from ``states`` (the neighbour states it read,
        with ``version`` the table's version read before them): each of them is considered,
        even one the decision left out (stale, or out of range): it is no news. A state that
        came in while the decision ran is newer than the version and still counts."""
        self.last_s = now_s
        self._pending = False
        self._deferring = False
        self._seen_version = version
        for s in states:
            self._considered[s.aircraft_id] = s.seq
