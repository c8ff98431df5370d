"""A companion's latest-state table of its neighbours, fed by one subscriber.

Thread-safe: the transport's callback thread calls :meth:`NeighbourTable.feed`, the
guidance loop calls :meth:`NeighbourTable.snapshot`. Nothing here reads a clock: the
caller passes the receive time and the current time, so lockstep runs stay
deterministic.

Lockstep reads (:meth:`NeighbourTable.states_at`, :meth:`NeighbourTable.missing`) ask
for exactly one sequence number per neighbour, so what a decision sees does not depend
on the order or the time the states arrived in: the table keeps the last
``history`` sequence numbers per neighbour, including ones that arrive after a newer
state (e.g. fetched on request after the subscription delivered the next one).
"""

from __future__ import annotations

import functools
import threading
from collections import Counter, deque
from dataclasses import dataclass

import numpy as np

from comms.neighbour_msg import NeighbourState, WireError, from_wire


@dataclass(frozen=True)
class Snapshot:
    """Neighbour states as (M,) / (M, 2) arrays; age_s = now - state time."""

    ids: np.ndarray
    group: np.ndarray
    pos_m: np.ndarray
    vel_m_s: np.ndarray
    omega_rad_s: np.ndarray
    omega_known: np.ndarray
    age_s: np.ndarray


class NeighbourTable:
    """Latest valid state per aircraft id; bad payloads are dropped and counted.

    Parameters
    ----------
    own_id : this companion's aircraft id (its own echoes are ignored).
    """

    def __init__(self, own_id: int, notify: threading.Condition | None = None, history: int = 8) -> None:
        """``notify``: a condition notified (with :attr:`version` bumped) whenever the
        table changes, so a waiting guidance loop wakes up without polling."""
        self.own_id = own_id
        self._lock = threading.Lock()
        self._notify = notify
        self._history = int(history)
        self.version = 0
        self._states: dict[int, NeighbourState] = {}
        self._hist: dict[int, deque] = {}  # the last few states per aircraft (lockstep reads)
        self._by_seq: dict[int, set[int]] = {}  # seq -> ids holding it (recent seqs only)
        self._recv_s: dict[int, float] = {}
        self._lost: set[int] = set()
        self.dropped: Counter[str] = Counter()
        self.accepted = 0

    def feed(self, payload: bytes, recv_s: float) -> bool:
        """Decode one payload; True if it updated the table."""
        try:
            s = _decode(bytes(payload))
        except WireError as exc:
            with self._lock:
                self.dropped[exc.reason] += 1
            return False
        return self.put(s, recv_s)

    def put(self, s: NeighbourState, recv_s: float) -> bool:
        """Insert a decoded state; True if it is now the newest one of its aircraft.

        A state older (by sequence) than the stored one does not replace it (counted
        ``out_of_order``, False) but is still kept for :meth:`states_at` if it falls in
        the history window and is not there yet; a repeat of a sequence number already
        held is counted ``duplicate``."""
        if s.aircraft_id == self.own_id:
            return False
        with self._lock:
            aid = s.aircraft_id
            h = self._hist.setdefault(aid, deque(maxlen=self._history))
            if any(x.seq == s.seq for x in h):
                self.dropped["duplicate"] += 1
                return False
            old = self._states.get(aid)
            if old is not None and not _newer(s.seq, old.seq):
                self.dropped["out_of_order"] += 1
                if h and (len(h) < self._history or _newer(s.seq, h[0].seq)):
                    # late but inside the window: keep it for lockstep reads, oldest first
                    items = sorted([*h, s], key=lambda x: -((old.seq - x.seq) & 0xFFFFFFFF))
                    h.clear()
                    h.extend(items[-self._history:])
                    self._index(s)
                    self._bump()
                return False
            self._states[aid] = s
            h.append(s)
            self._index(s)
            self._recv_s[aid] = recv_s
            self._lost.discard(aid)
            self.accepted += 1
            self._bump()
            return True

    def _index(self, s: NeighbourState) -> None:  # called with self._lock held
        ids = self._by_seq.get(s.seq)
        if ids is None:
            ids = self._by_seq[s.seq] = set()
            while len(self._by_seq) > 4 * self._history:
                self._by_seq.pop(next(iter(self._by_seq)))  # the oldest seq seen
        ids.add(s.aircraft_id)

    def _bump(self) -> None:  # called with self._lock held
        self.version += 1
        if self._notify is not None:
            with self._notify:
                self._notify.notify_all()

    def mark_lost(self, aircraft_id: int) -> None:
        """Liveliness says the aircraft is gone: forget its state until it speaks again."""
        with self._lock:
            self._lost.add(aircraft_id)
            self._states.pop(aircraft_id, None)
            self._hist.pop(aircraft_id, None)
            self._recv_s.pop(aircraft_id, None)
            for ids in self._by_seq.values():
                ids.discard(aircraft_id)
            self._bump()

    def state_at(self, aircraft_id: int, seq: int) -> NeighbourState | None:
        """That aircraft's state with exactly sequence number ``seq``, if held."""
        with self._lock:
            for x in self._hist.get(aircraft_id, ()):
                if x.seq == seq & 0xFFFFFFFF:
                    return x
        return None

    def missing(self, seq: int, ids) -> list[int]:
        """Which of ``ids`` (sorted) have no state with sequence ``seq`` and are not lost."""
        with self._lock:
            have = self._by_seq.get(seq & 0xFFFFFFFF, ())
            return sorted(i for i in ids if i not in have and i not in self._lost)

    def states_at(self, seq: int, ids) -> list[NeighbourState]:
        """The states with sequence ``seq`` of those of ``ids`` that have one, sorted by id."""
        want = seq & 0xFFFFFFFF
        out = []
        with self._lock:
            for i in sorted(ids):
                for x in self._hist.get(i, ()):
                    if x.seq == want:
                        out.append(x)
                        break
        return out

    @property
    def lost(self) -> set[int]:
        with self._lock:
            return set(self._lost)

    def known_ids(self) -> list[int]:
        with self._lock:
            return sorted(self._states)

    def recv_time(self, aircraft_id: int) -> float | None:
        """The receive time (the table's clock) of the newest state held of an aircraft."""
        with self._lock:
            return self._recv_s.get(aircraft_id)

    def get(self, aircraft_id: int) -> NeighbourState | None:
        with self._lock:
            return self._states.get(aircraft_id)

    def snapshot(self, now_s: float, max_age_s: float = float("inf"),
                 at_seq: int | None = None) -> Snapshot:
        """Every neighbour whose state is at most ``max_age_s`` old at ``now_s``.

        ``at_seq``: take each neighbour's state with that sequence number, or its newest
        older one (lockstep runs read tick k's states even when tick k + 1's arrive).
        """
        with self._lock:
            if at_seq is None:
                pool = list(self._states.values())
            else:
                pool = []
                for h in self._hist.values():
                    older = [x for x in h if not _newer(x.seq, at_seq)]
                    if older:
                        pool.append(older[-1])
            states = [s for s in pool if now_s - s.t_s <= max_age_s]
        states.sort(key=lambda s: s.aircraft_id)
        m = len(states)
        course = np.array([s.course_rad for s in states], dtype=float)
        speed = np.array([s.ground_speed_m_s for s in states], dtype=float)
        return Snapshot(
            ids=np.array([s.aircraft_id for s in states], dtype=np.int64),
            group=np.array([s.group for s in states], dtype=np.int64),
            pos_m=np.array([(s.x_m, s.y_m) for s in states], dtype=float).reshape(m, 2),
            vel_m_s=(speed[:, None] * np.stack((np.cos(course), np.sin(course)), -1)).reshape(m, 2),
            omega_rad_s=np.array([s.omega_rad_s for s in states], dtype=float),
            omega_known=np.array([s.omega_known for s in states], dtype=bool),
            age_s=np.array([now_s - s.t_s for s in states], dtype=float),
        )


@functools.lru_cache(maxsize=8192)
def _decode(data: bytes) -> NeighbourState:
    """from_wire, shared by every table of the process: a host whose 25 companions all
    receive the same state decodes and checks it once (states are immutable; a payload
    that fails raises every time, failures are not cached)."""
    return from_wire(data)


def _newer(seq: int, than: int) -> bool:
    """Serial-number arithmetic on u32 (RFC 1982): seq is after ``than``."""
    diff = (seq - than) & 0xFFFFFFFF
    return 0 < diff < 0x80000000
