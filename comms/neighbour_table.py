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

Plausibility (:class:`Plausibility`, checked on every state before it is stored; a
failing state is dropped and counted in :attr:`NeighbourTable.dropped` under its reason,
never raised to the caller):

=================  ==========================================================================
reason             the state is dropped when
=================  ==========================================================================
(wire reasons)     it does not decode (:func:`comms.neighbour_msg.from_wire`: length, magic,
                   version, flags, non_finite, implausible), ``malformed`` for a payload
                   that is not even bytes
sender_mismatch    the aircraft id inside differs from the one its Zenoh key names (the
                   router's access control ties the key to the sender's certificate, so
                   this binds the payload to the certificate too)
not_in_roster      the id is not one of the swarm's aircraft
time_window        its time is more than ``time_window_s`` away from the receive time (a
                   state from the future would look fresh for ever)
parked_moving      it is parked but moves faster than ``parked_max_speed_m_s``
parked_jump        it is parked while its last state, less than ``PARKED_AFTER_S`` ago,
                   flew faster than ``FLYING_M_S`` (a fixed wing does not stop like that)
time_order         a newer sequence number with a time more than ``TIME_SLACK_S`` older
seq_jump           the sequence number runs ahead faster than ``max_seq_rate_hz`` of its
                   own time (a forged state with a huge sequence number would otherwise
                   make every genuine one "out of order")
jump               the position moved further than ``max_speed_m_s`` x the time between
                   the two states + ``jump_slack_m``
table_full         a new id while the table already holds ``max_ids`` aircraft (the roster
                   size when there is one)
=================  ==========================================================================

A forged state that passes every check still cannot hold an aircraft's slot for long:
when the newest state held has not been refreshed for ``resync_s`` (receive clock), a
plausible state of that aircraft replaces it whatever its sequence number (counted in
:attr:`NeighbourTable.resyncs`; a restarted sender is taken back the same way).
"""

from __future__ import annotations

import functools
import math
import threading
from collections import Counter, deque
from dataclasses import dataclass

import numpy as np

from comms.neighbour_msg import MAX_SPEED_M_S, NeighbourState, WireError, from_wire

TIME_SLACK_S = 1.0  # a newer state may carry a time this much older (clock steps)
FLYING_M_S = 5.0  # parked_jump: faster than this is flying
PARKED_AFTER_S = 5.0  # parked_jump: ... this recently
SEQ_SLACK = 2  # seq_jump: always allowed beyond the rate


@dataclass(frozen=True)
class Plausibility:
    """What a receiver accepts as a neighbour state (see the module docstring).

    ``roster``: the swarm's aircraft ids (None: any id); ``time_window_s``: the largest
    |state time - receive time| (None: not checked; only meaningful when the table's
    receive clock and the senders' state times are one time base, e.g. UTC in
    ``shoal fly``, the simulated clock in SITL); ``parked_max_speed_m_s``: None where
    parked aircraft move (SITL: aircraft on a mother ship are carried at its speed);
    ``max_seq_rate_hz``: the fastest a sender's sequence number may advance per second of
    its state time (None: not checked); ``max_ids``: bound of the table without a roster.
    """

    roster: frozenset[int] | None = None
    time_window_s: float | None = None
    parked_max_speed_m_s: float | None = None
    max_speed_m_s: float = MAX_SPEED_M_S
    jump_slack_m: float = 50.0
    max_seq_rate_hz: float | None = 200.0
    resync_s: float = 5.0
    max_ids: int = 1024

    def __post_init__(self) -> None:
        if self.roster is not None:
            object.__setattr__(self, "roster", frozenset(int(a) for a in self.roster))
        for name in ("time_window_s", "parked_max_speed_m_s", "max_seq_rate_hz"):
            v = getattr(self, name)
            if v is not None and not (v > 0 and v < float("inf")):
                raise ValueError(f"Plausibility.{name} must be a finite number > 0 or None, got {v!r}")
        for name in ("max_speed_m_s", "jump_slack_m", "resync_s"):
            v = getattr(self, name)
            if not (v > 0 and v < float("inf")):
                raise ValueError(f"Plausibility.{name} must be a finite number > 0, got {v!r}")
        if self.max_ids < 1:
            raise ValueError(f"Plausibility.max_ids must be >= 1, got {self.max_ids}")

    @property
    def capacity(self) -> int:
        return len(self.roster) if self.roster is not None else int(self.max_ids)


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
    plausibility : what is accepted (:class:`Plausibility`; the default checks
        continuity, sequence rate and bounds the table to 1024 aircraft).
    """

    def __init__(self, own_id: int, notify: threading.Condition | None = None, history: int = 8,
                 plausibility: Plausibility | None = None) -> None:
        """``notify``: a condition notified (with :attr:`version` bumped) whenever the
        table changes, so a waiting guidance loop wakes up without polling."""
        self.own_id = own_id
        self.plausibility = plausibility if plausibility is not None else Plausibility()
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
        self.resyncs = 0

    def feed(self, payload: bytes, recv_s: float, sender: int | None = None) -> bool:
        """Decode one payload; True if it updated the table. ``sender``: the aircraft id
        the transport says it came from (its key), which the payload must carry."""
        try:
            s = _decode(bytes(payload))
        except WireError as exc:
            with self._lock:
                self.dropped[exc.reason] += 1
            return False
        except (TypeError, ValueError, OverflowError, MemoryError):
            with self._lock:
                self.dropped["malformed"] += 1
            return False
        if sender is not None and s.aircraft_id != sender:
            with self._lock:
                self.dropped["sender_mismatch"] += 1
            return False
        return self.put(s, recv_s)

    def _implausible(self, s: NeighbourState, recv_s: float, old: NeighbourState | None) -> str | None:
        """The reason ``s`` is not accepted, or None (called with self._lock held)."""
        pl = self.plausibility
        aid = s.aircraft_id
        if pl.roster is not None and aid not in pl.roster:
            return "not_in_roster"
        if pl.time_window_s is not None and not abs(s.t_s - recv_s) <= pl.time_window_s:
            return "time_window"
        if s.parked and pl.parked_max_speed_m_s is not None and \
                max(s.ground_speed_m_s, s.airspeed_m_s) > pl.parked_max_speed_m_s:
            return "parked_moving"
        if old is None:
            if aid not in self._hist and len(self._hist) >= pl.capacity:
                return "table_full"
            return None
        dt = s.t_s - old.t_s
        if not math.isfinite(dt):
            return "time_order"
        if _newer(s.seq, old.seq):
            if dt < -TIME_SLACK_S:
                return "time_order"
            if pl.max_seq_rate_hz is not None:
                dseq = (s.seq - old.seq) & 0xFFFFFFFF
                if dseq > SEQ_SLACK + (max(dt, 0.0) + TIME_SLACK_S) * pl.max_seq_rate_hz:
                    return "seq_jump"
            if s.parked and not old.parked and old.ground_speed_m_s > FLYING_M_S and dt < PARKED_AFTER_S:
                return "parked_jump"
        d = math.sqrt((s.x_m - old.x_m) ** 2 + (s.y_m - old.y_m) ** 2 + (s.z_m - old.z_m) ** 2)
        if d > pl.max_speed_m_s * abs(dt) + pl.jump_slack_m:
            return "jump"
        return None

    def put(self, s: NeighbourState, recv_s: float) -> bool:
        """Insert a decoded state; True if it is now the newest one of its aircraft.

        A state older (by sequence) than the stored one does not replace it (counted
        ``out_of_order``, False) but is still kept for :meth:`states_at` if it falls in
        the history window and is not there yet; a repeat of a sequence number already
        held is counted ``duplicate``; an implausible one is counted under its reason
        (module docstring). If the newest state held is older than ``resync_s`` (receive
        clock), a state that fails only on its order, sequence or position against it
        starts the aircraft's track afresh."""
        if s.aircraft_id == self.own_id:
            return False
        with self._lock:
            aid = s.aircraft_id
            old = self._states.get(aid)
            why = self._implausible(s, recv_s, old)
            if why is not None and old is not None and why in ("time_order", "seq_jump", "jump", "parked_jump") \
                    and self._stale(aid, recv_s) and self._implausible(s, recv_s, None) is None:
                self._forget(aid)  # the held track went quiet: take this aircraft back from here
                self.resyncs += 1
                old, why = None, None
            if why is not None:
                self.dropped[why] += 1
                return False
            h = self._hist.setdefault(aid, deque(maxlen=self._history))
            seq = s.seq
            for x in h:  # (a plain loop: this runs for every delivery)
                if x.seq == seq:
                    self.dropped["duplicate"] += 1
                    return False
            if old is not None and not _newer(s.seq, old.seq):
                if self._stale(aid, recv_s):
                    # the newest held went quiet while older-numbered states keep coming
                    # (a forged high sequence number, or the sender restarted): start afresh
                    self._forget(aid)
                    self.resyncs += 1
                    return self._store(s, recv_s)
                self.dropped["out_of_order"] += 1
                if h and (len(h) < self._history or _newer(s.seq, h[0].seq)):
                    # late but inside the window: keep it for lockstep reads, oldest first
                    items = sorted([*h, s], key=lambda x: -((old.seq - x.seq) & 0xFFFFFFFF))
                    h.clear()
                    h.extend(items[-self._history:])
                    self._index(s)
                    self._bump()
                return False
            return self._store(s, recv_s)

    def _stale(self, aid: int, recv_s: float) -> bool:  # called with self._lock held
        last = self._recv_s.get(aid)
        return last is not None and recv_s - last > self.plausibility.resync_s

    def _forget(self, aid: int) -> None:  # called with self._lock held
        self._states.pop(aid, None)
        self._hist.pop(aid, None)
        self._recv_s.pop(aid, None)
        for ids in self._by_seq.values():
            ids.discard(aid)

    def _store(self, s: NeighbourState, recv_s: float) -> bool:  # called with self._lock held
        aid = s.aircraft_id
        h = self._hist.setdefault(aid, deque(maxlen=self._history))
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
            if len(self._lost) < self.plausibility.capacity or aircraft_id in self._lost:
                self._lost.add(aircraft_id)
            self._forget(aircraft_id)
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

    def latest(self) -> list[NeighbourState]:
        """The newest state held of every aircraft, sorted by id, read under one lock (what
        ``[get(j) for j in known_ids()]`` gives, without a lock per aircraft; a real-time
        companion reads it on every decision)."""
        with self._lock:
            held = self._states
            return [held[j] for j in sorted(held)]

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
