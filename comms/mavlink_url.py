"""Open a MAVLink link from a connection string, as pymavlink and MAVProxy users write them.

=============================  =====================================================
``udpin:HOST:PORT``            bind HOST:PORT and answer whoever sends (the autopilot's
                               ``--out`` / a ``udpclient`` serial port); ``udp:`` is the same
``udpout:HOST:PORT``           send to HOST:PORT from a free local port (the autopilot
                               listens there, e.g. shoal's own vehicle, mavlink-router)
``tcp:HOST:PORT``              TCP client (ArduPilot SITL's SERIAL0 is tcp:5760 + 10 N);
                               reconnects after the connection drops
``/dev/ttyUSB0,57600``         a serial device and its baud rate (MAVProxy's spelling;
``serial:/dev/ttyACM0:115200`` also accepted); 57600 when no rate is given
=============================  =====================================================

Every link has the interface of :class:`comms.mavlink_link.UdpLink` that the companion
uses: ``poll()`` returns the decoded messages waiting (never blocks), ``send(msg)`` sends
one domain message as a MAVLink 2 frame, ``fileno()`` for ``select``, ``counters``,
``cut`` (fault injection) and ``close()``.

A byte stream (TCP, serial) has no datagram boundaries: :class:`StreamLink` keeps the
bytes of a frame cut by a read and completes it with the next read, using pymavlink's
own stream parser; a frame whose CRC fails is dropped and counted (``frames_bad_crc``),
as the UDP link does.

Signing: every link takes an optional :class:`comms.mavlink_signing.SigningState`
(``signing=``) and then signs what it sends and checks what it receives, as
:class:`comms.mavlink_link.UdpLink` does.
"""

from __future__ import annotations

import errno
import os
import socket
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from comms.errors import CommsError
from comms.mavlink_link import LinkBase, LinkCounters, UdpLink
from comms.mavlink_messages import Received, decode
from comms.mavlink_signing import SigningState, Verdict

DEFAULT_BAUD = 57600
RECONNECT_S = 1.0
READ_CHUNK = 65536


class UrlError(CommsError):
    """A connection string that names no link shoal can open."""


@dataclass(frozen=True)
class LinkUrl:
    """A parsed connection string: ``kind`` is udpin, udpout, tcp or serial."""

    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = DEFAULT_BAUD

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"{self.device},{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"


def _host_port(text: str, url: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise UrlError(f"MAVLink URL {url!r}: expected HOST:PORT after the scheme, got {text!r}")
    return host or "127.0.0.1", int(port)


def parse_url(url: str) -> LinkUrl:
    """Parse a connection string (see the module docstring); raises :class:`UrlError`."""
    text = url.strip()
    scheme, sep, rest = text.partition(":")
    if sep and scheme in ("udpin", "udp", "udpout", "tcp"):
        host, port = _host_port(rest, url)
        if scheme in ("udpout", "tcp") and port == 0:
            raise UrlError(f"MAVLink URL {url!r}: {scheme} needs the remote port, got 0")
        return LinkUrl("udpin" if scheme == "udp" else scheme, host, port)
    if sep and scheme == "serial":
        dev, sep2, baud = rest.rpartition(":")
        if not sep2:
            dev, baud = rest, str(DEFAULT_BAUD)
        return _serial(dev, baud, url)
    if text.startswith("/") or text.upper().startswith("COM"):
        dev, sep2, baud = text.partition(",")
        return _serial(dev, baud if sep2 else str(DEFAULT_BAUD), url)
    raise UrlError(f"MAVLink URL {url!r}: expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT "
                   f"or a serial device such as /dev/ttyUSB0,57600")


def _serial(dev: str, baud: str, url: str) -> LinkUrl:
    if not dev:
        raise UrlError(f"MAVLink URL {url!r}: no serial device")
    if not baud.isdigit() or int(baud) <= 0:
        raise UrlError(f"MAVLink URL {url!r}: baud rate must be a positive integer, got {baud!r}")
    return LinkUrl("serial", device=dev, baud=int(baud))


def open_link(url: str | LinkUrl, src_system: int, src_component: int, recorder=None,
              signing: SigningState | None = None):
    """Open the link a connection string names (a :class:`UdpLink` or a :class:`StreamLink`),
    signing and checking frames with ``signing`` when given."""
    u = parse_url(url) if isinstance(url, str) else url
    if u.kind == "udpin":
        return UdpLink((u.host, u.port), src_system=src_system, src_component=src_component,
                       learn_peers=True, recorder=recorder, signing=signing)
    if u.kind == "udpout":
        return UdpLink(("0.0.0.0" if u.host not in ("127.0.0.1", "localhost") else "127.0.0.1", 0),
                       src_system=src_system, src_component=src_component, remotes=((u.host, u.port),),
                       learn_peers=False, recorder=recorder, signing=signing)
    return StreamLink(u, src_system=src_system, src_component=src_component, recorder=recorder, signing=signing)


def _baud_constant(baud: int) -> int:
    import termios

    name = f"B{baud}"
    if not hasattr(termios, name):
        raise UrlError(f"serial baud rate {baud} is not one this system supports")
    return getattr(termios, name)


class StreamLink(LinkBase):
    """MAVLink over a byte stream: a TCP connection (reconnected when it drops) or a serial line."""

    def __init__(self, url: LinkUrl, src_system: int = 255, src_component: int = 191, recorder=None,
                 signing: SigningState | None = None) -> None:
        if url.kind not in ("tcp", "serial"):
            raise UrlError(f"StreamLink carries tcp or serial, not {url.kind}")
        self.url = url
        self.signing = signing
        self.counters = LinkCounters()
        self.cut = False
        self.recorder = recorder
        self.reconnects = 0
        self._mav = mavlink2.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
        self._mav.robust_parsing = True
        self._sock: socket.socket | None = None
        self._fd: int | None = None
        self._closed = False
        self._next_try = 0.0
        self._open(first=True)

    # ----------------------------------------------------------------- opening
    def _open(self, first: bool = False) -> None:
        if self.url.kind == "serial":
            self._fd = self._open_serial()
            return
        try:
            s = socket.create_connection((self.url.host, self.url.port), timeout=2.0)
        except OSError as exc:
            if first:
                raise CommsError(f"cannot connect to MAVLink at tcp:{self.url.host}:{self.url.port}: {exc}") from exc
            self._next_try = time.monotonic() + RECONNECT_S
            return
        s.setblocking(False)
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = s
        self._mav = _fresh_parser(self._mav)
        if not first:
            self.reconnects += 1

    def _open_serial(self) -> int:
        import termios
        import tty

        try:
            fd = os.open(self.url.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as exc:
            raise CommsError(f"cannot open serial device {self.url.device}: {exc}") from exc
        try:
            tty.setraw(fd)
            attrs = termios.tcgetattr(fd)
            speed = _baud_constant(self.url.baud)
            attrs[4] = attrs[5] = speed  # ispeed, ospeed
            termios.tcsetattr(fd, termios.TCSANOW, attrs)
        except (termios.error, UrlError) as exc:
            os.close(fd)
            raise CommsError(f"cannot configure serial device {self.url.device} at {self.url.baud} baud: {exc}") from exc
        return fd

    # -------------------------------------------------------------------- info
    @property
    def connected(self) -> bool:
        return self._fd is not None or self._sock is not None

    @property
    def address(self) -> tuple[str, int]:
        return (self.url.host, self.url.port) if self.url.kind == "tcp" else (self.url.device, 0)

    def fileno(self) -> int:
        if self._sock is not None:
            return self._sock.fileno()
        if self._fd is not None:
            return self._fd
        return -1

    # --------------------------------------------------------------------- I/O
    def _read(self) -> bytes | None:
        """Bytes waiting ('' = none), None when the stream ended."""
        try:
            if self._sock is not None:
                data = self._sock.recv(READ_CHUNK)
                return data if data else None
            return os.read(self._fd, READ_CHUNK)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError as exc:
            if exc.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
                return b""
            return None

    def _drop_connection(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
            self._next_try = time.monotonic() + RECONNECT_S

    def poll(self) -> list[Received]:
        """Decode every complete frame waiting, without blocking (reconnecting TCP when due)."""
        out: list[Received] = []
        if self._closed:
            return out
        if not self.connected:
            if self.url.kind == "tcp" and time.monotonic() >= self._next_try:
                self._open()
            if not self.connected:
                return out
        for _ in range(64):
            data = self._read()
            if data is None:
                self._drop_connection()
                break
            if not data:
                break
            if self.cut:
                self.counters.datagrams_cut += 1
                continue
            self.counters.datagrams_rx += 1
            self.counters.bytes_rx += len(data)
            try:
                msgs = self._mav.parse_buffer(data) or []
            except Exception:  # pymavlink raises on a frame it cannot unpack
                self.counters.frames_undecodable += 1
                self._mav = _fresh_parser(self._mav)
                continue
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    if "invalid MAVLink CRC" in str(getattr(m, "reason", "")):
                        self.counters.frames_bad_crc += 1
                    else:
                        self.counters.bytes_skipped += len(m.get_msgbuf() or b"")
                    continue
                signed = False
                if self.signing is not None:
                    verdict = self.signing.check(bytes(m.get_msgbuf()), m.get_msgId(), m.get_srcSystem(),
                                                 m.get_srcComponent())
                    if not verdict.accepted:
                        self.counters.frames_unauthenticated += 1
                        continue
                    signed = verdict is Verdict.SIGNED
                self.counters.frames_rx += 1
                if self.recorder is not None:
                    self.recorder(m.get_msgbuf())
                dom = decode(m)
                if dom is None:
                    self.counters.messages_unused += 1
                    continue
                out.append(Received(dom, m.get_srcSystem(), m.get_srcComponent(), self.address, signed))
        return out

    def send(self, msg, address=None) -> None:
        """Send one domain message (dropped and counted while disconnected or cut)."""
        if self._closed:
            return
        buf = self._pack_and_record(msg)
        if self.cut:
            self.counters.datagrams_cut += 1
            return
        try:
            if self._sock is not None:
                self._sock.sendall(buf)
            elif self._fd is not None:
                os.write(self._fd, buf)
            else:
                self.counters.send_errors += 1
                return
        except (BlockingIOError, InterruptedError):
            self.counters.send_errors += 1
            return
        except OSError:
            self.counters.send_errors += 1
            self._drop_connection()
            return
        self._count_tx(len(buf))

    # ---------------------------------------------------------------- lifetime
    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def _fresh_parser(old) -> "mavlink2.MAVLink":
    """A new stream parser with the old one's ids and sequence (after a reconnect or a bad frame)."""
    m = mavlink2.MAVLink(None, srcSystem=old.srcSystem, srcComponent=old.srcComponent)
    m.robust_parsing = True
    m.seq = old.seq
    return m
