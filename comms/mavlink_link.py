"""A MAVLink endpoint on one UDP socket: non-blocking, counted, no threads.

:class:`UdpLink` binds a UDP port, reads every datagram waiting on it when
:meth:`UdpLink.poll` is called (never blocking), splits each datagram into MAVLink
frames itself, and sends MAVLink 2 frames to its peers.

Framing.  A UDP datagram is parsed on its own: bytes are never carried over to the
next datagram, so a frame cut short at the end of a datagram is a truncated frame
(dropped), not the start of one that the next datagram completes.  The splitter
walks the datagram: a byte that is not a MAVLink start marker (0xFD for MAVLink 2,
0xFE for MAVLink 1) is skipped; at a start marker it reads the header, and if the
whole frame is there, its CRC (with the message's CRC_EXTRA) checks out and the
message id is known, the frame is accepted and the walk continues after it;
otherwise that candidate is dropped and counted, and the walk resumes at the next
byte (so a real frame right after garbage is still found).  Every byte of a
datagram ends up either in an accepted frame or in ``bytes_skipped``.

Peers.  Telemetry goes to every *peer*: the fixed ``remotes`` given at
construction (like ArduPilot SITL's ``udpclient`` or MAVProxy's ``--out``) plus
every address a valid MAVLink frame came from (like a UDP server: a ground
station that sends anything, e.g. its own HEARTBEAT, is answered).  Garbage does
not make its sender a peer.

Signing.  Given a :class:`comms.mavlink_signing.SigningState` (``signing=``), the link
signs every frame it sends and checks every frame it receives by ArduPilot's rules
(:mod:`comms.mavlink_signing`); with ``require_signed`` a frame that fails is dropped and
counted (``frames_unauthenticated`` here, the reason in ``signing.counters``), never handed
up and never makes its sender a peer. :attr:`Received.signed` is True only for a frame
whose signature was verified.

Peers are kept in a bounded table (``max_peers``). A sender becomes *known* when one of
its datagrams yields a frame the parser accepts; *fixed* peers (the ``remotes``) and
*authenticated* ones (a frame whose :class:`Received` has ``signed`` True) are never
evicted. A newcomer takes a free slot, or the slot of a peer silent for
``RxBudget.peer_idle_s``; an authenticated newcomer may also take the least recently heard
unauthenticated peer's slot; otherwise it is not admitted (``peers_refused``): its messages
are still delivered, but it gets no telemetry and answers to it are rate-limited. A set of
rogue senders arriving after a ground station can so never push it out of the table.

Budget (:class:`RxBudget`, given to the link as ``rx_budget``).  The receive path does a
bounded amount of work per *tick* (one :meth:`UdpLink.poll`, or, when the owner calls
:meth:`UdpLink.begin_tick` itself, everything between two calls): at most
``max_time_s`` of wall time (the owner charges its own handling with
:meth:`UdpLink.charge`), at most ``max_known_datagrams`` datagrams from known peers
parsed, and -- kept apart -- at most ``max_unknown_datagrams`` from unknown senders;
an unknown sender's datagram above ``max_unknown_datagram_bytes`` is dropped unparsed,
and once the unknown share is spent their datagrams are read and dropped unparsed (a
``recvfrom`` each), so that junk cannot crowd known peers out of the socket buffer.
Answers sent to an address that is not a peer pass a token bucket
(``unknown_answers_per_s``). The splitter finds start markers with ``bytes.find`` and
checks the message id before decoding, so a datagram of junk costs a few microseconds,
and it decodes at most ``max_decode_candidates`` candidate frames per datagram.

Counters (:class:`LinkCounters`) are plain integers, safe to read from another
thread while the link runs.
"""

from __future__ import annotations

import errno
import socket
import struct
import time
from dataclasses import dataclass, fields
from typing import Self

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from comms.errors import CommsError
from comms.mavlink_messages import Received, decode
from comms.mavlink_signing import SigningState, Verdict

MAGIC_V2 = 0xFD
MAGIC_V1 = 0xFE
HEADER_V2 = 10  # magic, len, incompat, compat, seq, sysid, compid, msgid x3
HEADER_V1 = 6  # magic, len, seq, sysid, compid, msgid
CRC_LEN = 2
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01
MAX_DATAGRAM = 65535
#: the longest MAVLink 2 frame: header, 255 payload bytes, CRC, signature
MAX_FRAME = HEADER_V2 + 255 + CRC_LEN + SIGNATURE_LEN
#: receive buffer asked of the kernel (it caps it at net.core.rmem_max)
RCVBUF_BYTES = 4 * 1024 * 1024
_KNOWN_IDS = frozenset(mavlink2.mavlink_map)


@dataclass(frozen=True)
class RxBudget:
    """The work one tick of :meth:`UdpLink.poll` may do (see the module docstring).

    Parameters
    ----------
    max_time_s : wall time the receive path (reading, parsing, and what the owner charges
        with :meth:`UdpLink.charge`) may take per tick.
    max_known_datagrams : datagrams from fixed, authenticated or known peers parsed per tick;
        when it is spent the rest wait in the socket for the next tick.
    max_unknown_datagrams : datagrams from unknown senders parsed per tick; beyond it they
        are read and dropped unparsed.
    max_unknown_datagram_bytes : an unknown sender's datagram longer than this is dropped
        unparsed (a first datagram holds one frame or a few: 280 bytes at most each).
    max_drain_datagrams : datagrams read per tick in all (parsed or dropped).
    max_decode_candidates : candidate frames (start marker, known id, whole frame in the
        datagram) decoded per datagram; the rest of a datagram past it is skipped.
    unknown_answers_per_s, unknown_answers_burst : token bucket for frames sent to an
        address that is not a peer (answers to unknown or refused senders).
    peer_idle_s : a learned peer silent this long may lose its slot to a newcomer.
    """

    max_time_s: float = 0.004
    max_known_datagrams: int = 64
    max_unknown_datagrams: int = 16
    max_unknown_datagram_bytes: int = 4 * MAX_FRAME
    max_drain_datagrams: int = 2048
    max_decode_candidates: int = 64
    unknown_answers_per_s: float = 10.0
    unknown_answers_burst: int = 20
    peer_idle_s: float = 10.0

    def __post_init__(self) -> None:
        for name in ("max_time_s", "unknown_answers_per_s", "peer_idle_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0.0 and v < float("inf")):
                raise CommsError(f"RxBudget.{name} must be a positive finite number, got {v!r}")
        for name in ("max_known_datagrams", "max_unknown_datagrams", "max_unknown_datagram_bytes",
                     "max_drain_datagrams", "max_decode_candidates", "unknown_answers_burst"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise CommsError(f"RxBudget.{name} must be a whole number >= 1, got {v!r}")


#: no budget: what a link without ``rx_budget`` does (every poll reads up to
#: ``max_datagrams_per_poll`` datagrams of anyone, as before)
UNBUDGETED = None


@dataclass
class LinkCounters:
    """What a link received and sent, and what it dropped (counts since it opened).

    ``bytes_skipped``: bytes outside any accepted frame (garbage, and the bytes of
    dropped candidates); ``frames_truncated``: a start marker whose frame does not fit
    in the rest of its datagram; ``frames_bad_crc``; ``frames_unknown_id``: a message
    id the dialect does not know (its CRC cannot be checked); ``frames_bad_flags``:
    MAVLink 2 incompatibility flags other than "signed"; ``frames_undecodable``: a
    frame pymavlink could not unpack.  ``messages_unused``: well-formed messages of a
    type shoal does not use (not an error; not dropped by the link, just not handled).
    ``frames_unauthenticated``: well-formed frames a signing link refused (unsigned, badly
    signed, replayed or stale; the link's ``signing.counters`` say which).
    """

    datagrams_rx: int = 0
    bytes_rx: int = 0
    frames_rx: int = 0
    bytes_skipped: int = 0
    frames_truncated: int = 0
    frames_bad_crc: int = 0
    frames_unknown_id: int = 0
    frames_bad_flags: int = 0
    frames_undecodable: int = 0
    messages_unused: int = 0
    frames_unauthenticated: int = 0
    datagrams_tx: int = 0
    bytes_tx: int = 0
    send_errors: int = 0
    datagrams_cut: int = 0  # sent or arrived while the link was cut (fault injection)
    datagrams_unknown_dropped: int = 0  # from unknown senders, dropped unparsed (budget or size)
    datagrams_abandoned: int = 0  # parsing stopped at max_decode_candidates
    ticks_over_budget: int = 0  # ticks whose time or datagram budget ran out
    peers_refused: int = 0  # valid frames from a newcomer the full peer table did not admit
    peers_evicted: int = 0
    answers_rate_limited: int = 0  # frames to a non-peer address not sent (token bucket empty)

    @property
    def frames_dropped(self) -> int:
        """Every candidate frame dropped for being malformed."""
        return (self.frames_truncated + self.frames_bad_crc + self.frames_unknown_id
                + self.frames_bad_flags + self.frames_undecodable)

    def snapshot(self) -> "LinkCounters":
        return LinkCounters(**{f.name: getattr(self, f.name) for f in fields(self)})


def _frame_length(buf: bytes, i: int) -> int | None:
    """Total length of the frame starting at ``buf[i]`` (a start marker), or None when
    not even its header fits."""
    n = len(buf) - i
    if buf[i] == MAGIC_V2:
        if n < 3:
            return None
        sig = SIGNATURE_LEN if buf[i + 2] & IFLAG_SIGNED else 0
        return HEADER_V2 + buf[i + 1] + CRC_LEN + sig
    if n < 2:
        return None
    return HEADER_V1 + buf[i + 1] + CRC_LEN


class FrameParser:
    """Splits datagrams into decoded pymavlink messages, counting what it drops.

    With ``signing`` every well-formed frame is also checked (:meth:`SigningState.check`):
    refused ones are dropped; a message whose signature verified has ``get_signed()`` True."""

    def __init__(self, counters: LinkCounters | None = None, signing: SigningState | None = None) -> None:
        self.counters = counters if counters is not None else LinkCounters()
        self.signing = signing
        # a decoder only (never sends): no source ids needed
        self._mav = mavlink2.MAVLink(None)

    def parse_datagram(self, data: bytes, max_candidates: int | None = None) -> list:
        """Every valid message in one datagram, in order.

        ``max_candidates``: decode at most this many candidate frames (a start marker with a
        known message id whose frame fits in the datagram); the rest of the datagram past
        the last one is counted as skipped (``datagrams_abandoned``)."""
        c = self.counters
        c.datagrams_rx += 1
        n = len(data)
        c.bytes_rx += n
        out = []
        i = 0
        tried = 0
        find = data.find
        while i < n:
            a = find(b"\xfd", i)
            b = find(b"\xfe", i)
            j = a if b < 0 else b if a < 0 else (a if a < b else b)
            if j < 0:
                c.bytes_skipped += n - i
                break
            c.bytes_skipped += j - i
            i = j
            magic = data[i]
            length = _frame_length(data, i)
            if length is None or i + length > n:
                c.frames_truncated += 1
                c.bytes_skipped += 1
                i += 1
                continue
            if magic == MAGIC_V2:
                if data[i + 2] & ~IFLAG_SIGNED:
                    c.frames_bad_flags += 1
                    c.bytes_skipped += 1
                    i += 1
                    continue
                msg_id = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
            else:
                msg_id = data[i + 5]
            if msg_id not in _KNOWN_IDS:  # pymavlink cannot check its CRC: an unknown id
                c.frames_unknown_id += 1
                c.bytes_skipped += 1
                i += 1
                continue
            if max_candidates is not None and tried >= max_candidates:
                c.datagrams_abandoned += 1
                c.bytes_skipped += n - i
                break
            tried += 1
            frame = bytearray(data[i:i + length])
            try:
                msg = self._mav.decode(frame)
            except mavlink2.MAVError as exc:
                if "CRC" in str(exc.message):
                    c.frames_bad_crc += 1
                else:
                    c.frames_undecodable += 1
                c.bytes_skipped += 1
                i += 1
                continue
            except (struct.error, ValueError, TypeError, IndexError):
                c.frames_undecodable += 1
                c.bytes_skipped += 1
                i += 1
                continue
            if isinstance(msg, mavlink2.MAVLink_unknown) or msg.get_type() == "BAD_DATA":
                c.frames_unknown_id += 1
                c.bytes_skipped += 1
                i += 1
                continue
            if self.signing is not None:
                verdict = self.signing.check(frame, msg.get_msgId(), msg.get_srcSystem(), msg.get_srcComponent())
                if not verdict.accepted:  # a whole, well-formed frame: skipped as a whole
                    c.frames_unauthenticated += 1
                    c.bytes_skipped += length
                    i += length
                    continue
                msg._signed = verdict is Verdict.SIGNED  # pymavlink's flag, read by get_signed()
            c.frames_rx += 1
            out.append(msg)
            i += length
        return out


class _Peer:
    """A learned peer: when it was last heard (monotonic s) and whether it has authenticated."""

    __slots__ = ("last_heard_s", "authenticated")

    def __init__(self, now_s: float) -> None:
        self.last_heard_s = now_s
        self.authenticated = False


class LinkBase:
    """What every MAVLink link shares (:class:`UdpLink`, :class:`comms.mavlink_url.StreamLink`).

    A domain message becomes one MAVLink 2 frame with the link's ids and next sequence number,
    signed when the link signs (:meth:`pack`), handed to the ``recorder`` before it is sent;
    the bytes sent are counted; the link closes once, also as a context manager. A subclass
    sets ``_mav`` (its pymavlink encoder), ``_closed``, ``counters``, ``recorder`` and a
    ``signing`` attribute or property, and defines :meth:`close`.
    """

    _mav: mavlink2.MAVLink
    _closed: bool
    counters: LinkCounters
    signing: SigningState | None

    @property
    def src_system(self) -> int:
        return self._mav.srcSystem

    def pack(self, msg) -> bytes:
        """One MAVLink 2 frame for domain message ``msg`` (advances the sequence number;
        signed when the link signs)."""
        buf = msg.to_wire().pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        if self.signing is not None:
            buf = self.signing.sign(buf)
        return buf

    def _pack_and_record(self, msg) -> bytes:
        buf = self.pack(msg)
        if self.recorder is not None:
            self.recorder(buf)
        return buf

    def _count_tx(self, n_bytes: int) -> None:
        self.counters.datagrams_tx += 1
        self.counters.bytes_tx += n_bytes

    def close(self) -> None:
        raise NotImplementedError

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class UdpLink(LinkBase):
    """One MAVLink endpoint on a UDP socket bound to ``bind`` (``(host, port)``; port 0 = any free port).

    Parameters
    ----------
    bind : local address to bind.
    src_system, src_component : MAVLink ids put in the header of every frame sent.
    remotes : fixed peers that always get :meth:`send` traffic (never evicted).
    learn_peers : add the source address of every valid frame to the peers.
    max_peers : learned peers kept (see the module docstring for who gets a slot).
    max_datagrams_per_poll : bound on the datagrams one :meth:`poll` reads without ``rx_budget``.
    recorder : optional callable given every valid frame received and every frame sent
        (raw bytes), e.g. a :class:`comms.tlog.TlogWriter`.
    signing : optional :class:`comms.mavlink_signing.SigningState`: sign everything sent,
        check everything received (see the module docstring).
    rx_budget : :class:`RxBudget`, or None for no budget beyond ``max_datagrams_per_poll``
        (peers are still kept as the module docstring says).
    """

    def __init__(
        self,
        bind: tuple[str, int] = ("127.0.0.1", 0),
        src_system: int = 1,
        src_component: int = 1,
        remotes: tuple[tuple[str, int], ...] = (),
        learn_peers: bool = True,
        max_peers: int = 8,
        max_datagrams_per_poll: int = 512,
        recorder=None,
        signing: SigningState | None = None,
        rx_budget: RxBudget | None = None,
    ) -> None:
        if not 1 <= src_system <= 255 or not 0 <= src_component <= 255:
            raise CommsError(f"MAVLink ids out of range: system {src_system}, component {src_component}")
        if rx_budget is not None and not isinstance(rx_budget, RxBudget):
            raise CommsError(f"rx_budget must be an RxBudget or None, got {type(rx_budget).__name__}")
        self.counters = LinkCounters()
        #: fault injection: while True nothing is sent and everything received is discarded
        #: (counted in ``datagrams_cut``), as if the radio or serial line were unplugged
        self.cut = False
        self._parser = FrameParser(self.counters, signing)
        self._mav = mavlink2.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        self._remotes = tuple((str(h), int(p)) for h, p in remotes)
        self._fixed = frozenset(self._remotes)
        self._learn = bool(learn_peers)
        self._max_peers = int(max_peers)
        self._max_poll = int(max_datagrams_per_poll)
        self._budget = rx_budget
        self._peer_idle_s = rx_budget.peer_idle_s if rx_budget is not None else RxBudget().peer_idle_s
        self._learned: dict[tuple[str, int], _Peer] = {}
        #: when False the owner calls :meth:`begin_tick` (e.g. once per simulation step) and
        #: every poll in between draws on one budget; when True each poll is a tick
        self.auto_tick = True
        #: when False the wall-time part of the budget is not enforced (the datagram budgets
        #: still are): for a link stepped in lockstep, whose results must not depend on the
        #: machine's load
        self.enforce_time = True
        self._tick_t0 = 0.0
        self._tick_time_s = 0.0
        self._tick_known = 0
        self._tick_unknown = 0
        self._tick_drained = 0
        self._tick_spent = False
        # answers to non-peers: a token bucket on the wall clock
        self._answer_tokens = float(rx_budget.unknown_answers_burst) if rx_budget is not None else 0.0
        self._answer_t = time.monotonic()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.setblocking(False)
            if rx_budget is not None:
                try:
                    self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
                except OSError:
                    pass  # the kernel's default buffer then
            self._sock.bind(bind)
        except OSError as exc:
            self._sock.close()
            raise CommsError(f"cannot bind UDP {bind[0]}:{bind[1]}: {exc}") from exc
        self._closed = False
        self.recorder = recorder

    # ------------------------------------------------------------------ info
    @property
    def address(self) -> tuple[str, int]:
        """The bound local ``(host, port)``."""
        return self._sock.getsockname()

    @property
    def signing(self) -> SigningState | None:
        """The link's signing state (None: frames are sent unsigned and none is checked)."""
        return self._parser.signing

    @signing.setter
    def signing(self, state: SigningState | None) -> None:
        self._parser.signing = state

    @property
    def peers(self) -> tuple[tuple[str, int], ...]:
        """Where :meth:`send` goes without an address: fixed remotes, then learned peers."""
        extra = tuple(a for a in self._learned if a not in self._fixed)
        return self._remotes + extra

    def is_peer(self, address: tuple[str, int]) -> bool:
        """True for a fixed remote or a learned peer."""
        return address in self._fixed or address in self._learned

    def is_authenticated(self, address: tuple[str, int]) -> bool:
        p = self._learned.get(address)
        return p is not None and p.authenticated

    def fileno(self) -> int:
        return self._sock.fileno()

    # ---------------------------------------------------------------- budget
    @property
    def rx_budget(self) -> RxBudget | None:
        return self._budget

    def begin_tick(self) -> None:
        """Start a new tick of the receive budget (only with ``auto_tick`` False)."""
        self._tick_time_s = 0.0
        self._tick_known = 0
        self._tick_unknown = 0
        self._tick_drained = 0
        self._tick_spent = False

    def charge(self, seconds: float) -> None:
        """Count ``seconds`` of the owner's handling of received messages against this tick."""
        if self._budget is not None and seconds > 0.0 and self.enforce_time:
            self._tick_time_s += seconds
            if self._tick_time_s >= self._budget.max_time_s:
                self._spend()

    @property
    def budget_spent(self) -> bool:
        """True when this tick's budget is used up: further polls in the tick read nothing."""
        return self._tick_spent

    def _spend(self) -> None:
        if not self._tick_spent:
            self._tick_spent = True
            self.counters.ticks_over_budget += 1

    # ------------------------------------------------------------------ I/O
    def poll(self) -> list[Received]:
        """Read the datagrams waiting, within the budget (see :class:`RxBudget`), without blocking."""
        out: list[Received] = []
        if self._closed:
            return out
        budget = self._budget
        if budget is None:
            for _ in range(self._max_poll):
                if not self._read_one(out, None):
                    break
            return out
        if self.auto_tick:
            self.begin_tick()
        if self._tick_spent:
            return out
        t0 = time.perf_counter()
        limit_s = budget.max_time_s - self._tick_time_s
        try:
            while True:
                if self._tick_drained >= budget.max_drain_datagrams or self._tick_known >= budget.max_known_datagrams:
                    self._spend()
                    break
                if self.enforce_time and time.perf_counter() - t0 >= limit_s:
                    self._spend()
                    break
                if not self._read_one(out, budget):
                    break
        finally:
            self._tick_time_s += time.perf_counter() - t0
        return out

    def _read_one(self, out: list, budget: RxBudget | None) -> bool:
        """Read one datagram and parse it (or drop it) into ``out``; False when none is waiting."""
        while True:
            try:
                data, addr = self._sock.recvfrom(MAX_DATAGRAM)
                break
            except BlockingIOError:
                return False
            except OSError as exc:
                # e.g. ECONNREFUSED reported for an earlier send to a closed port: not fatal
                if exc.errno in (errno.ECONNREFUSED, errno.ECONNRESET, errno.EHOSTUNREACH, errno.ENETUNREACH):
                    continue
                raise
        c = self.counters
        if self.cut:
            c.datagrams_cut += 1
            return True
        max_candidates = None
        if budget is not None:
            self._tick_drained += 1
            known = addr in self._fixed or addr in self._learned
            if known:
                self._tick_known += 1
                max_candidates = budget.max_decode_candidates
            else:
                if self._tick_unknown >= budget.max_unknown_datagrams or len(data) > budget.max_unknown_datagram_bytes:
                    c.datagrams_rx += 1
                    c.bytes_rx += len(data)
                    c.bytes_skipped += len(data)
                    c.datagrams_unknown_dropped += 1
                    return True
                self._tick_unknown += 1
                max_candidates = max(1, budget.max_decode_candidates // 8)
        msgs = self._parser.parse_datagram(data, max_candidates)
        if not msgs:
            return True
        authenticated = False
        for m in msgs:
            if self.recorder is not None:
                self.recorder(m.get_msgbuf())
            dom = decode(m)
            if dom is None:
                self.counters.messages_unused += 1
                continue
            rec = Received(dom, m.get_srcSystem(), m.get_srcComponent(), addr, m.get_signed())
            authenticated = authenticated or rec.signed
            out.append(rec)
        signing = self._parser.signing
        if self._learn and (authenticated or signing is None or not signing.require_signed):
            # under signing only a verified frame makes (or refreshes) a peer: RADIO_STATUS,
            # which ArduPilot's rules let in unsigned, gets no telemetry and no budget
            self._admit(addr, authenticated)
        return True

    def _admit(self, addr: tuple[str, int], authenticated: bool) -> None:
        """A valid frame came from ``addr``: refresh it, or give it a slot if one may be had."""
        if addr in self._fixed:
            return
        now = time.monotonic()
        p = self._learned.get(addr)
        if p is not None:
            p.last_heard_s = now
            p.authenticated = p.authenticated or authenticated
            self._learned[addr] = self._learned.pop(addr)  # order = least recently heard first
            return
        if len(self._learned) >= self._max_peers:
            victim = None
            for a, q in self._learned.items():  # least recently heard first
                if not q.authenticated and now - q.last_heard_s > self._peer_idle_s:
                    victim = a
                    break
            if victim is None and authenticated:
                victim = next((a for a, q in self._learned.items() if not q.authenticated), None)
            if victim is None and authenticated:  # a restarted companion on a new port
                victim = next((a for a, q in self._learned.items()
                               if now - q.last_heard_s > self._peer_idle_s), None)
            if victim is None:
                self.counters.peers_refused += 1
                return
            del self._learned[victim]
            self.counters.peers_evicted += 1
        p = _Peer(now)
        p.authenticated = authenticated
        self._learned[addr] = p

    def _answer_allowed(self) -> bool:
        b = self._budget
        if b is None:
            return True
        now = time.monotonic()
        self._answer_tokens = min(float(b.unknown_answers_burst),
                                  self._answer_tokens + (now - self._answer_t) * b.unknown_answers_per_s)
        self._answer_t = now
        if self._answer_tokens >= 1.0:
            self._answer_tokens -= 1.0
            return True
        self.counters.answers_rate_limited += 1
        return False

    def send(self, msg, address: tuple[str, int] | None = None) -> None:
        """Send domain message ``msg`` to ``address``, or to every peer when it is None."""
        if self._closed:
            return
        if address is not None and not self.is_peer(address) and not self._answer_allowed():
            return  # an answer to an unknown (or refused) sender, over its rate
        targets = (address,) if address is not None else self.peers
        if not targets:
            return
        buf = self._pack_and_record(msg)
        for addr in targets:
            self.send_bytes(buf, addr)

    def send_bytes(self, data: bytes, address: tuple[str, int]) -> None:
        """Send raw bytes (counted; a send error is counted, not raised)."""
        if self.cut:
            self.counters.datagrams_cut += 1
            return
        try:
            self._sock.sendto(data, address)
        except OSError:
            self.counters.send_errors += 1
            return
        self._count_tx(len(data))

    # ------------------------------------------------------------- lifetime
    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._sock.close()


def parse_host_port(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (HOST optional, default 127.0.0.1) for command lines."""
    import argparse

    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit():
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host or "127.0.0.1", int(port)
