"""A companion's latest-state table of its neighbours, fed by one subscriber.

Thread-safe: the transport's callback thread calls :meth:`NeighbourTable.feed`, the
guidance loop calls :meth:`NeighbourTable.snapshot`. Nothing here reads a clock: the
caller passes the receive time and the current time, so lockstep runs stay
deterministic.
"""

from __future__ import annotations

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

    def __init__(self, own_id: int) -> None:
        self.own_id = own_id
        self._lock = threading.Lock()
        self._states: dict[int, NeighbourState] = {}
        self._hist: dict[int, deque] = {}  # the last few states per aircraft (lockstep reads)
        self._recv_s: dict[int, float] = {}
        self._lost: set[int] = set()
        self.dropped: Counter[str] = Counter()
        self.accepted = 0

    def feed(self, payload: bytes, recv_s: float) -> bool:
        """Decode one payload; True if it updated the table."""
        try:
            s = from_wire(bytes(payload))
        except WireError as exc:
            with self._lock:
                self.dropped[exc.reason] += 1
            return False
        return self.put(s, recv_s)

    def put(self, s: NeighbourState, recv_s: float) -> bool:
        """Insert a decoded state; older (by sequence) states than the stored one are dropped."""
        if s.aircraft_id == self.own_id:
            return False
        with self._lock:
            old = self._states.get(s.aircraft_id)
            if old is not None and not _newer(s.seq, old.seq):
                self.dropped["out_of_order"] += 1
                return False
            self._states[s.aircraft_id] = s
            self._hist.setdefault(s.aircraft_id, deque(maxlen=4)).append(s)
            self._recv_s[s.aircraft_id] = recv_s
            self._lost.discard(s.aircraft_id)
            self.accepted += 1
            return True

    def mark_lost(self, aircraft_id: int) -> None:
        """Liveliness says the aircraft is gone: forget its state until it speaks again."""
        with self._lock:
            self._lost.add(aircraft_id)
            self._states.pop(aircraft_id, None)
            self._hist.pop(aircraft_id, None)
            self._recv_s.pop(aircraft_id, None)

    @property
    def lost(self) -> set[int]:
        with self._lock:
            return set(self._lost)

    def known_ids(self) -> list[int]:
        with self._lock:
            return sorted(self._states)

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


def _newer(seq: int, than: int) -> bool:
    """Serial-number arithmetic on u32 (RFC 1982): seq is after ``than``."""
    diff = (seq - than) & 0xFFFFFFFF
    return 0 < diff < 0x80000000
