"""MAVLink 2 message signing: the key, one link's signing state, and ArduPilot's acceptance rules.

Wire format (MAVLink 2, ``mavlink_helpers.h`` of the MAVLink C library, ``mavlink_sign_packet``):
a signed frame has bit 0 of ``incompat_flags`` set (covered by the CRC) and ends in a
13-byte signature block::

    link_id (1) | timestamp (6, little endian, 10 us units since 2015-01-01 00:00 UTC) | sig (6)
    sig = SHA-256(secret_key (32) | header (10) | payload | CRC (2) | link_id | timestamp)[:6]

Key.  The 32-byte secret key is SHA-256 of the passphrase's ASCII bytes, as MAVProxy's
``signing setup PASSPHRASE`` makes it (``MAVProxy/modules/mavproxy_signing.py``,
``passphrase_to_key``), so a passphrase given to MAVProxy and to shoal gives one key.

Acceptance (``mavlink_signature_check`` and ``mavlink_frame_char_buffer`` in the C library's
``mavlink_helpers.h``, which ArduPilot compiles in; ArduPilot's policy in
``libraries/GCS_MAVLink/GCS_Signing.cpp``):

1. the signature must match, else the frame is refused (a bad signature never touches the
   replay state, so a forged frame cannot poison a genuine stream);
2. a *stream* is a (system id, component id, link id) triple; a known stream's timestamp must
   be strictly greater than the last one accepted on it (a replay or reordering is refused);
3. a new stream is accepted only if its timestamp is at most one minute
   (6,000,000 x 10 us) behind the receiver's own timestamp, and only while fewer than 16
   streams are known (``MAVLINK_MAX_SIGNING_STREAMS``; streams are never forgotten);
4. after an accepted frame the receiver's own timestamp is raised to the frame's;
5. unsigned frames (and badly signed ones) are refused unless ArduPilot's
   ``accept_unsigned_callback`` lets them in: always on channel 0 (USB on a flight
   controller, SERIAL0 in SITL), and RADIO_STATUS / RADIO (ids 109, 166) on every channel
   (:data:`ARDUPILOT_UNSIGNED_OK`).

Own timestamp: 10 us units since 2015-01-01 UTC, strictly increasing from one signed frame
to the next and never behind the wall clock (ArduPilot raises its own to GPS time,
``update_signing_timestamp``; MAVProxy raises its every 10 s, ``idle_task``).

pymavlink has its own signing (``MAVLink.signing``), but its ``check_signature`` records a
stream's timestamp *before* checking the signature (a forged frame with a far-future
timestamp then blocks the genuine stream) and keeps no stream limit, so shoal verifies with
the rules above; ``tests/test_mavlink_signing.py`` checks that pymavlink and shoal accept
each other's signed frames.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
import math
import os
import stat
import struct
import threading
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from comms.errors import CommsError
from comms.private_file import write_private_file

#: Unix time of the MAVLink signing epoch, 2015-01-01 00:00:00 UTC (GCS_Signing.cpp, mavproxy_signing.py)
SIGNING_EPOCH_UNIX_S = 1420070400
#: timestamp units per second (10 us)
TIMESTAMP_PER_S = 100_000
#: a new stream may lag the receiver's timestamp by at most this (mavlink_signature_check: 6000*1000, 60 s)
NEW_STREAM_LAG = 6_000 * 1000
#: streams one receiver keeps (MAVLINK_MAX_SIGNING_STREAMS, mavlink_types.h)
MAX_STREAMS = 16
KEY_LEN = 32
SIGNATURE_LEN = 13
IFLAG_SIGNED = 0x01
HEADER_V2 = 10
TIMESTAMP_MAX = (1 << 48) - 1
#: message ids ArduPilot accepts unsigned on every channel (GCS_Signing.cpp ``accept_list``)
ARDUPILOT_UNSIGNED_OK = frozenset({mavlink2.MAVLINK_MSG_ID_RADIO_STATUS, mavlink2.MAVLINK_MSG_ID_RADIO})


class SigningError(CommsError):
    """A key or key file that cannot be used."""


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte secret key of ``passphrase``: SHA-256 of its ASCII bytes (MAVProxy's ``signing setup``)."""
    try:
        raw = passphrase.encode("ascii")
    except UnicodeEncodeError:
        raise SigningError("a signing passphrase must be ASCII (MAVProxy encodes it so)") from None
    if not raw:
        raise SigningError("a signing passphrase must not be empty")
    return hashlib.sha256(raw).digest()


def read_passphrase_file(path: Path | str) -> str:
    """The passphrase held in ``path`` (its first line, surrounding whitespace removed).

    Refused (:class:`SigningError`) if the file is missing, empty, or readable or writable by
    group or others (it holds a secret: ``chmod 600``)."""
    p = Path(path)
    # opened without following a symbolic link, then checked on the open file (no race
    # between the check and the read)
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0))
    except OSError as exc:
        why = "is a symbolic link; key files must be regular files" if p.is_symlink() else exc.strerror
        raise SigningError(f"signing key file {p}: {why}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise SigningError(f"signing key file {p}: not a regular file")
        if st.st_mode & 0o077:
            raise SigningError(f"signing key file {p}: mode {stat.S_IMODE(st.st_mode):04o} lets group or others "
                               f"read it; chmod 600 {p}")
        if st.st_size > 1024:
            raise SigningError(f"signing key file {p}: {st.st_size} bytes, expected one line with the passphrase")
        data = os.read(fd, 1025)
    finally:
        os.close(fd)
    try:
        text = data.decode("ascii").strip()
    except UnicodeDecodeError:
        raise SigningError(f"signing key file {p}: not ASCII text (MAVProxy encodes passphrases as ASCII)") from None
    if not text:
        raise SigningError(f"signing key file {p}: empty (expected the passphrase on one line)")
    if "\n" in text:
        raise SigningError(f"signing key file {p}: more than one line (expected the passphrase alone)")
    return text


def key_from_file(path: Path | str) -> bytes:
    """The secret key of the passphrase held in ``path`` (:func:`read_passphrase_file`)."""
    return key_from_passphrase(read_passphrase_file(path))


def write_passphrase_file(path: Path | str, passphrase: str) -> Path:
    """Write ``passphrase`` to ``path``, mode 0600 (for tests and tools; ``shoal keys`` makes the real ones)."""
    key_from_passphrase(passphrase)  # checks it
    return write_private_file(path, (passphrase + "\n").encode(), replace=True)


def timestamp_from_unix(unix_s: float) -> int:
    """Signing timestamp (10 us units since 2015-01-01 UTC) of Unix time ``unix_s`` (0 before the epoch)."""
    if not math.isfinite(unix_s):
        raise SigningError(f"not a time: {unix_s!r}")
    return max(0, min(TIMESTAMP_MAX, int((unix_s - SIGNING_EPOCH_UNIX_S) * TIMESTAMP_PER_S)))


def unix_from_timestamp(ts: int) -> float:
    """Unix time (s) of signing timestamp ``ts``."""
    return SIGNING_EPOCH_UNIX_S + ts / TIMESTAMP_PER_S


class Verdict(enum.Enum):
    """What the receiver did with one frame."""

    SIGNED = "signed"  # signature and timestamp good: accepted, authenticated
    UNSIGNED_ALLOWED = "unsigned_allowed"  # unsigned (or badly signed) but let in by policy
    UNSIGNED = "unsigned"  # refused: no signature
    BAD_SIGNATURE = "bad_signature"  # refused: signature does not match the key
    REPLAY = "replay"  # refused: timestamp not after the stream's last (replayed or reordered)
    STALE = "stale"  # refused: a new stream more than 60 s behind the receiver's time
    STREAMS_FULL = "streams_full"  # refused: a new stream when 16 are known

    @property
    def accepted(self) -> bool:
        return self in (Verdict.SIGNED, Verdict.UNSIGNED_ALLOWED)


@dataclass
class SigningCounters:
    """Frames received by verdict, and signed frames sent (counts since the state was made;
    plain integers, safe to read from another thread).

    ``signed_accepted``: correctly signed and fresh. Refused: ``unsigned_refused``,
    ``bad_signature``, ``replayed`` (timestamp not after the stream's last), ``stale`` (a new
    stream more than 60 s behind), ``streams_full``. ``let_in``: frames with one of those
    faults let in by policy (an ``unsigned_ok`` id, or verification not required), and of
    those ``let_in_bad_signature`` the ones signed with another key.
    """

    signed_accepted: int = 0
    unsigned_refused: int = 0
    bad_signature: int = 0
    replayed: int = 0
    stale: int = 0
    streams_full: int = 0
    let_in: int = 0
    let_in_bad_signature: int = 0
    signed_sent: int = 0

    @property
    def refused(self) -> int:
        return self.unsigned_refused + self.bad_signature + self.replayed + self.stale + self.streams_full

    def snapshot(self) -> "SigningCounters":
        return SigningCounters(**{f.name: getattr(self, f.name) for f in fields(self)})


_COUNTER_OF = {
    Verdict.UNSIGNED: "unsigned_refused", Verdict.BAD_SIGNATURE: "bad_signature", Verdict.REPLAY: "replayed",
    Verdict.STALE: "stale", Verdict.STREAMS_FULL: "streams_full",
}


def signature_of(key: bytes, signed_frame_without_sig: bytes) -> bytes:
    """The 6 signature bytes: SHA-256 of key + frame up to and including link id and timestamp."""
    return hashlib.sha256(key + bytes(signed_frame_without_sig)).digest()[:6]


def frame_is_signed(frame: bytes) -> bool:
    """True for a MAVLink 2 frame with the signed flag (its length is not checked here)."""
    return len(frame) > 2 and frame[0] == 0xFD and bool(frame[2] & IFLAG_SIGNED)


def sign_frame(frame: bytes, key: bytes, link_id: int, timestamp: int) -> bytes:
    """Sign one unsigned MAVLink 2 frame: set the signed flag, recompute the CRC (it covers
    the flags) and append link id, timestamp and signature."""
    if len(frame) < HEADER_V2 + 2 or frame[0] != 0xFD:
        raise SigningError("only MAVLink 2 frames can be signed")
    if frame[2] & IFLAG_SIGNED:
        raise SigningError("frame is already signed")
    msg_id = frame[7] | (frame[8] << 8) | (frame[9] << 16)
    msgtype = mavlink2.mavlink_map.get(msg_id)
    if msgtype is None:
        raise SigningError(f"message id {msg_id} is not in the dialect: its CRC_EXTRA is unknown")
    buf = bytearray(frame[:-2])
    buf[2] |= IFLAG_SIGNED
    crc = mavlink2.x25crc(buf[1:])
    crc.accumulate(struct.pack("B", msgtype.crc_extra))
    buf += struct.pack("<H", crc.crc)
    buf += struct.pack("<BQ", int(link_id) & 0xFF, int(timestamp))[:7]
    buf += signature_of(key, buf)
    return bytes(buf)


@dataclass(frozen=True)
class SigningConfig:
    """How one link signs and verifies.

    Parameters
    ----------
    key : the 32-byte secret key (:func:`key_from_passphrase`).
    link_id : the link id put in every signature sent (ArduPilot: its channel number).
    require_signed : refuse frames that are not correctly signed (else they are let in,
        marked unsigned, and counted).
    unsigned_ok : message ids let in unsigned even when ``require_signed`` (ArduPilot's
        RADIO_STATUS and RADIO: :data:`ARDUPILOT_UNSIGNED_OK`).
    """

    key: bytes
    link_id: int = 0
    require_signed: bool = True
    unsigned_ok: frozenset[int] = ARDUPILOT_UNSIGNED_OK

    def __post_init__(self) -> None:
        if not isinstance(self.key, (bytes, bytearray)) or len(self.key) != KEY_LEN:
            raise SigningError(f"a signing key is {KEY_LEN} bytes")
        if not 0 <= int(self.link_id) <= 255:
            raise SigningError(f"link id must be 0..255, got {self.link_id}")


class SigningState:
    """One link's signing: its key, own timestamp, the streams heard and the counters.

    ``clock`` gives Unix time in seconds (the wall clock by default); the own timestamp is
    never behind it. Signing may be called from several threads (a watchdog's command);
    checking belongs to the thread that reads the link.
    """

    def __init__(self, config: SigningConfig, clock: Callable[[], float] = time.time,
                 initial_timestamp: int = 0) -> None:
        self.counters = SigningCounters()
        self._clock = clock
        self._streams: dict[tuple[int, int, int], int] = {}
        self._ts = int(initial_timestamp)
        self._lock = threading.Lock()
        self.configure(config)

    # ----------------------------------------------------------------- set-up
    def configure(self, config: SigningConfig) -> None:
        self.config = config
        self._key = bytes(config.key)

    def set_key(self, key: bytes, initial_timestamp: int = 0) -> None:
        """A new key (SETUP_SIGNING): the streams are kept (ArduPilot's ``signing_streams``
        live on), the own timestamp rises to ``initial_timestamp`` if that is later."""
        from dataclasses import replace

        self.configure(replace(self.config, key=bytes(key)))
        with self._lock:
            self._ts = max(self._ts, min(int(initial_timestamp), TIMESTAMP_MAX))

    @property
    def key(self) -> bytes:
        return self._key

    @property
    def require_signed(self) -> bool:
        return self.config.require_signed

    @require_signed.setter
    def require_signed(self, value: bool) -> None:
        from dataclasses import replace

        self.config = replace(self.config, require_signed=bool(value))

    # ------------------------------------------------------------------ time
    def _catch_up(self) -> int:
        with self._lock:
            self._ts = min(TIMESTAMP_MAX, max(self._ts, timestamp_from_unix(self._clock())))
            return self._ts

    @property
    def timestamp(self) -> int:
        """The own timestamp now (10 us since 2015-01-01 UTC), at least the wall clock."""
        return self._catch_up()

    def next_timestamp(self) -> int:
        """The timestamp of the next signed frame: later than every one before, never behind the clock."""
        with self._lock:
            self._ts = min(TIMESTAMP_MAX, max(self._ts + 1, timestamp_from_unix(self._clock())))
            return self._ts

    @property
    def streams(self) -> dict[tuple[int, int, int], int]:
        """(sysid, compid, link id) -> last timestamp accepted (a copy)."""
        return dict(self._streams)

    # ------------------------------------------------------------------ send
    def sign(self, frame: bytes) -> bytes:
        """``frame`` (an unsigned MAVLink 2 frame) signed with the next timestamp."""
        with self._lock:
            # 48 bits on the wire: held at the maximum rather than wrapped (a wrapped
            # timestamp would make every peer refuse this link's frames as replays)
            self._ts = ts = min(TIMESTAMP_MAX, max(self._ts + 1, timestamp_from_unix(self._clock())))
            out = sign_frame(frame, self._key, self.config.link_id, ts)
            self.counters.signed_sent += 1
        return out

    # --------------------------------------------------------------- receive
    def check(self, frame: bytes, msg_id: int, src_system: int, src_component: int) -> Verdict:
        """The verdict on one received frame (whole, CRC already checked), counted; a
        :attr:`Verdict.SIGNED` frame updates the stream and the own timestamp."""
        c = self.counters
        v = self._verdict(frame, msg_id, src_system, src_component)
        if v is Verdict.SIGNED:
            c.signed_accepted += 1
            return v
        if not self.config.require_signed or msg_id in self.config.unsigned_ok:
            c.let_in += 1
            c.let_in_bad_signature += v is Verdict.BAD_SIGNATURE
            return Verdict.UNSIGNED_ALLOWED
        name = _COUNTER_OF[v]
        setattr(c, name, getattr(c, name) + 1)
        return v

    def _verdict(self, frame: bytes, msg_id: int, src_system: int, src_component: int) -> Verdict:
        if not frame_is_signed(frame) or len(frame) < HEADER_V2 + 2 + SIGNATURE_LEN:
            return Verdict.UNSIGNED
        if not hmac.compare_digest(signature_of(self._key, frame[:-6]), bytes(frame[-6:])):
            return Verdict.BAD_SIGNATURE
        link_id = frame[-13]
        ts = int.from_bytes(frame[-12:-6], "little")
        stream = (int(src_system), int(src_component), int(link_id))
        last = self._streams.get(stream)
        if last is None:
            if len(self._streams) >= MAX_STREAMS:
                return Verdict.STREAMS_FULL
            if ts + NEW_STREAM_LAG < self._catch_up():
                return Verdict.STALE
        elif ts <= last:
            return Verdict.REPLAY
        self._streams[stream] = ts
        with self._lock:
            self._ts = max(self._ts, ts)
        return Verdict.SIGNED
