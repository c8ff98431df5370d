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

Counters (:class:`LinkCounters`) are plain integers, safe to read from another
thread while the link runs.
"""

from __future__ import annotations

import errno
import socket
import struct
from dataclasses import dataclass, fields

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

    def parse_datagram(self, data: bytes) -> list:
        """Every valid message in one datagram, in order."""
        c = self.counters
        c.datagrams_rx += 1
        c.bytes_rx += len(data)
        out = []
        i = 0
        n = len(data)
        while i < n:
            b = data[i]
            if b != MAGIC_V2 and b != MAGIC_V1:
                c.bytes_skipped += 1
                i += 1
                continue
            length = _frame_length(data, i)
            if length is None or i + length > n:
                c.frames_truncated += 1
                c.bytes_skipped += 1
                i += 1
                continue
            if b == MAGIC_V2 and data[i + 2] & ~IFLAG_SIGNED:
                c.frames_bad_flags += 1
                c.bytes_skipped += 1
                i += 1
                continue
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


class UdpLink:
    """One MAVLink endpoint on a UDP socket bound to ``bind`` (``(host, port)``; port 0 = any free port).

    Parameters
    ----------
    bind : local address to bind.
    src_system, src_component : MAVLink ids put in the header of every frame sent.
    remotes : fixed peers that always get :meth:`send` traffic.
    learn_peers : add the source address of every valid frame to the peers.
    max_peers : learned peers kept (the least recently heard is dropped first).
    max_datagrams_per_poll : bound on the work one :meth:`poll` does.
    recorder : optional callable given every valid frame received and every frame sent
        (raw bytes), e.g. a :class:`comms.tlog.TlogWriter`.
    signing : optional :class:`comms.mavlink_signing.SigningState`: sign everything sent,
        check everything received (see the module docstring).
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
    ) -> None:
        if not 1 <= src_system <= 255 or not 0 <= src_component <= 255:
            raise CommsError(f"MAVLink ids out of range: system {src_system}, component {src_component}")
        self.counters = LinkCounters()
        #: fault injection: while True nothing is sent and everything received is discarded
        #: (counted in ``datagrams_cut``), as if the radio or serial line were unplugged
        self.cut = False
        self._parser = FrameParser(self.counters, signing)
        self._mav = mavlink2.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        self._remotes = tuple((str(h), int(p)) for h, p in remotes)
        self._learn = bool(learn_peers)
        self._max_peers = int(max_peers)
        self._max_poll = int(max_datagrams_per_poll)
        self._learned: dict[tuple[str, int], None] = {}  # insertion order = least recently heard first
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.setblocking(False)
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
    def src_system(self) -> int:
        return self._mav.srcSystem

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
        extra = tuple(a for a in self._learned if a not in self._remotes)
        return self._remotes + extra

    def fileno(self) -> int:
        return self._sock.fileno()

    # ------------------------------------------------------------------ I/O
    def poll(self) -> list[Received]:
        """Read every datagram waiting (at most ``max_datagrams_per_poll``), without blocking."""
        out: list[Received] = []
        if self._closed:
            return out
        for _ in range(self._max_poll):
            try:
                data, addr = self._sock.recvfrom(MAX_DATAGRAM)
            except BlockingIOError:
                break
            except OSError as exc:
                # e.g. ECONNREFUSED reported for an earlier send to a closed port: not fatal
                if exc.errno in (errno.ECONNREFUSED, errno.ECONNRESET, errno.EHOSTUNREACH, errno.ENETUNREACH):
                    continue
                raise
            if self.cut:
                self.counters.datagrams_cut += 1
                continue
            msgs = self._parser.parse_datagram(data)
            if msgs and self._learn:
                self._learned.pop(addr, None)
                self._learned[addr] = None
                while len(self._learned) > self._max_peers:
                    self._learned.pop(next(iter(self._learned)))
            for m in msgs:
                if self.recorder is not None:
                    self.recorder(m.get_msgbuf())
                dom = decode(m)
                if dom is None:
                    self.counters.messages_unused += 1
                    continue
                out.append(Received(dom, m.get_srcSystem(), m.get_srcComponent(), addr, m.get_signed()))
        return out

    def pack(self, msg) -> bytes:
        """One MAVLink 2 frame for domain message ``msg`` (advances the sequence number;
        signed when the link signs)."""
        buf = msg.to_wire().pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        if self._parser.signing is not None:
            buf = self._parser.signing.sign(buf)
        return buf

    def send(self, msg, address: tuple[str, int] | None = None) -> None:
        """Send domain message ``msg`` to ``address``, or to every peer when it is None."""
        if self._closed:
            return
        targets = (address,) if address is not None else self.peers
        if not targets:
            return
        buf = self.pack(msg)
        if self.recorder is not None:
            self.recorder(buf)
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
        self.counters.datagrams_tx += 1
        self.counters.bytes_tx += len(data)

    # ------------------------------------------------------------- lifetime
    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._sock.close()

    @property
    def closed(self) -> bool:
        return self._closed

    def __enter__(self) -> "UdpLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def parse_host_port(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (HOST optional, default 127.0.0.1) for command lines."""
    import argparse

    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit():
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host or "127.0.0.1", int(port)
