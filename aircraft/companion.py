"""The companion side of one aircraft: a MAVLink client that follows its vehicle and commands bank.

A :class:`Companion` talks to one autopilot -- a simulated :class:`aircraft.vehicle.Vehicle`
or a real ArduPlane -- over UDP, with exactly the messages ArduPlane understands in
GUIDED (the ArduPlane specifics live in :mod:`comms.ardupilot`):

* it sends its own HEARTBEAT at 1 Hz (MAV_TYPE_ONBOARD_CONTROLLER, system id 255 by
  default = ArduPlane's SYSID_MYGCS, so ArduPlane's GCS failsafe sees it alive);
* once it hears the vehicle's HEARTBEAT it asks for the telemetry it needs with
  MAV_CMD_SET_MESSAGE_INTERVAL (falling back to REQUEST_DATA_STREAM for a message the
  autopilot refuses);
* it follows the telemetry into :class:`VehicleView` (ENU position and ground velocity,
  course, airspeed, bank, mode, armed), converting frames with :mod:`comms.frames` and
  positions with :mod:`fdm.geo` about a configured origin;
* it sets modes (MAV_CMD_DO_SET_MODE), arms (MAV_CMD_COMPONENT_ARM_DISARM) and changes
  airspeed (MAV_CMD_DO_CHANGE_SPEED), resending each command until its COMMAND_ACK
  arrives (MAVLink command protocol: ``confirmation`` counts the resends);
* it streams the bank command as SET_ATTITUDE_TARGET roll-only
  (``type_mask`` :data:`comms.ardupilot.ATTITUDE_TARGET_ROLL_ONLY`) at 10-25 Hz;
* with a signing key (``signing_key``) it signs everything it sends (MAVLink 2 signing,
  :mod:`comms.mavlink_signing`), can give the autopilot the key (:meth:`Companion.setup_signing`,
  SETUP_SIGNING: ArduPilot takes it only while disarmed), and once the autopilot's own
  HEARTBEAT arrives correctly signed (:attr:`Companion.signing_confirmed`) it accepts only
  correctly signed frames from then on.

Like the vehicle, :meth:`Companion.step` takes the time step as an argument, never
blocks and never sleeps, so vehicle and companion can run in lockstep;
:meth:`Companion.spin` is the wall-clock loop for real-time use.

From the shell (stream a constant bank to a flying vehicle for 20 s; it sends no arm
command unless given ``--arm``)::

    python -m aircraft.companion --vehicle 127.0.0.1:14550 --sysid 1 --bank-deg 25 --duration 20
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import math
import select
import sys
import time
from dataclasses import dataclass, field
from typing import Callable, TextIO

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from comms import ardupilot as ap
from comms.ardupilot import PlaneMode
from comms.errors import CommsError
from comms.mavlink_link import LinkCounters, UdpLink, parse_host_port
from comms.mavlink_signing import SigningConfig, SigningState
from comms.mavlink_messages import (
    Attitude,
    CommandAck,
    CommandInt,
    CommandLong,
    GlobalPositionInt,
    Heartbeat,
    ParamRequestList,
    ParamRequestRead,
    ParamValue,
    Received,
    RequestDataStream,
    SetupSigning,
    StatusText,
    SystemTime,
    VfrHud,
)
from fdm.flight_controller import FlightMode
from fdm.geo import GeoOrigin, geodetic_to_enu
from guidance.angles import wrap_2pi

M = mavlink2

#: telemetry the companion asks for, (message id, Hz)
DEFAULT_TELEMETRY_HZ: tuple[tuple[int, float], ...] = (
    (M.MAVLINK_MSG_ID_ATTITUDE, 20.0),
    (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 10.0),
    (M.MAVLINK_MSG_ID_VFR_HUD, 5.0),
    (M.MAVLINK_MSG_ID_SYS_STATUS, 1.0),
)

#: which REQUEST_DATA_STREAM group carries a message (the fallback for old autopilots)
_STREAM_OF = {msg: stream for stream, msgs in ap.DATA_STREAM_GROUPS.items()
              if stream != M.MAV_DATA_STREAM_ALL for msg in msgs}


class CompanionError(CommsError):
    """A companion cannot be configured as asked."""


@dataclass(frozen=True)
class CompanionConfig:
    """One companion.

    Parameters
    ----------
    vehicle : ``(host, port)`` of the autopilot's MAVLink UDP port (the companion sends
        there, like ``udpout``), or None to wait for the autopilot to send to ``listen``
        (like ``udpin``: ArduPlane SITL's ``--out``, mavlink-router's UDP client).
    listen : local ``(host, port)`` to bind (port 0 = any free port).
    target_system : the autopilot's system id; 0 = the first autopilot heard.
    target_component : the autopilot's component id (1).
    own_system, own_component : the companion's ids (255 = ArduPlane's SYSID_MYGCS,
        191 = MAV_COMP_ID_ONBOARD_COMPUTER).
    origin_lat_deg, origin_lon_deg, origin_h_m : origin of the ENU frame the view uses.
    command_rate_hz : SET_ATTITUDE_TARGET stream rate, 10..25 Hz.
    heartbeat_rate_hz : own HEARTBEAT rate.
    telemetry_hz : ``(message id, Hz)`` to request once the vehicle is heard.
    command_retry_s, command_attempts : resend a command after this long without an ACK,
        up to this many sends in all.
    url : a connection string (:mod:`comms.mavlink_url`: udpin:, udpout:, tcp:, a serial
        device with its baud rate); when given it replaces ``vehicle`` and ``listen``.
    signing_key : the 32-byte MAVLink 2 signing key (:func:`comms.mavlink_signing.key_from_passphrase`),
        or None to send unsigned.
    signing_link_id : the link id in the companion's signatures.
    """

    vehicle: tuple[str, int] | None = ("127.0.0.1", 14550)
    listen: tuple[str, int] = ("127.0.0.1", 0)
    target_system: int = 1
    target_component: int = ap.AUTOPILOT_COMPONENT
    own_system: int = ap.GCS_SYSID_DEFAULT
    own_component: int = M.MAV_COMP_ID_ONBOARD_COMPUTER
    origin_lat_deg: float = 47.0
    origin_lon_deg: float = 8.0
    origin_h_m: float = 0.0
    command_rate_hz: float = 20.0
    heartbeat_rate_hz: float = 1.0
    telemetry_hz: tuple[tuple[int, float], ...] = DEFAULT_TELEMETRY_HZ
    command_retry_s: float = 1.0
    command_attempts: int = 3
    url: str | None = None
    signing_key: bytes | None = field(default=None, repr=False)
    signing_link_id: int = 0

    def __post_init__(self) -> None:
        def bad(name: str, why: str):
            raise CompanionError(f"CompanionConfig.{name}: {why} (got {getattr(self, name)!r})")

        if not 0 <= self.target_system <= 255:
            bad("target_system", "must be 0..255")
        if not 1 <= self.own_system <= 255:
            bad("own_system", "must be 1..255")
        if not ap.ATTITUDE_TARGET_RATE_MIN_HZ <= self.command_rate_hz <= ap.ATTITUDE_TARGET_RATE_MAX_HZ:
            bad("command_rate_hz", f"must be {ap.ATTITUDE_TARGET_RATE_MIN_HZ:g}..{ap.ATTITUDE_TARGET_RATE_MAX_HZ:g} Hz "
                f"(ArduPlane drops an attitude target after {ap.GUIDED_ATTITUDE_TIMEOUT_S:g} s)")
        if not self.heartbeat_rate_hz > 0.0:
            bad("heartbeat_rate_hz", "must be positive")
        if not self.command_retry_s > 0.0 or self.command_attempts < 1:
            bad("command_retry_s", "retry time must be positive and command_attempts >= 1")
        for msg_id, hz in self.telemetry_hz:
            if not hz > 0.0:
                bad("telemetry_hz", f"rate of message {msg_id} must be positive")
        if self.signing_key is not None:
            try:
                SigningConfig(bytes(self.signing_key), link_id=self.signing_link_id)
            except CommsError as exc:
                bad("signing_key", str(exc))
        if self.url is not None:
            from comms.mavlink_url import UrlError, parse_url

            try:
                parse_url(self.url)
            except UrlError as exc:
                bad("url", str(exc))


@dataclass(frozen=True)
class VehicleView:
    """What the companion knows of its vehicle (ENU about the configured origin, SI, radians).

    ``*_time_s`` are companion-clock times of the last message of each kind (None = never).
    ``pos_enu_m`` is (x east, y north, up above the origin); ``vel_enu_m_s`` the ground
    velocity; ``course_rad`` counter-clockwise from east (NaN while not moving);
    ``bank_rad`` right wing down positive. ``time_boot_s`` is the autopilot's own clock
    (time_boot_ms) of the last position; ``unix_offset_s`` its SYSTEM_TIME unix time minus
    its boot time (None until a SYSTEM_TIME with a set clock arrives), so
    ``time_boot_s + unix_offset_s`` is the position's UTC time (GPS time on an autopilot).
    """

    sysid: int | None = None
    mode: PlaneMode | None = None
    custom_mode: int | None = None
    armed: bool = False
    system_status: int | None = None
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    pos_enu_m: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    vel_enu_m_s: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    course_rad: float = math.nan
    ground_speed_m_s: float = math.nan
    airspeed_m_s: float = math.nan
    bank_rad: float = math.nan
    pitch_rad: float = math.nan
    heading_ned_rad: float = math.nan
    heartbeat_time_s: float | None = None
    position_time_s: float | None = None
    attitude_time_s: float | None = None
    time_boot_s: float = math.nan
    attitude_boot_s: float = math.nan
    relative_alt_m: float = math.nan  # height above the autopilot's home (GLOBAL_POSITION_INT)
    mav_type: int | None = None  # HEARTBEAT type and autopilot of the vehicle
    autopilot: int | None = None
    unix_offset_s: float | None = None

    def updated(self, **changes) -> "VehicleView":
        """A copy with ``changes`` (field: value): what ``dataclasses.replace`` gives, without
        its per-field ``__init__`` (this view has no ``__post_init__``), a few times cheaper:
        the companion makes one per telemetry message."""
        new = object.__new__(type(self))
        d = new.__dict__
        d.update(self.__dict__)
        for k in changes:
            if k not in d:
                raise TypeError(f"VehicleView has no field {k!r}")
        d.update(changes)
        return new

    @property
    def heard(self) -> bool:
        return self.heartbeat_time_s is not None

    @property
    def flight_mode(self) -> FlightMode | None:
        """The shoal FlightMode of the reported ArduPlane mode (None if it has none)."""
        return ap.SIMULATED_MODES.get(self.mode) if self.mode is not None else None


@dataclass
class PendingCommand:
    """A command sent and (possibly) answered. ``result`` is a MAV_RESULT, None until the ACK."""

    command: int
    params: tuple[float, ...]
    sent_time_s: float
    attempts: int = 1
    result: int | None = None
    timed_out: bool = False
    int_msg: object | None = None  # a COMMAND_INT: resent as is
    ack_signed: bool = False  # the answer came correctly signed (MAVLink 2 signing)

    @property
    def done(self) -> bool:
        return self.result is not None or self.timed_out

    @property
    def accepted(self) -> bool:
        return self.result == M.MAV_RESULT_ACCEPTED


@dataclass
class CompanionCounters:
    """What the companion saw and sent."""

    heartbeats_rx: int = 0
    other_systems_rx: int = 0
    acks_rx: int = 0
    acks_unmatched: int = 0
    commands_sent: int = 0
    commands_resent: int = 0
    commands_timed_out: int = 0
    attitude_targets_sent: int = 0
    stream_fallbacks: int = 0
    #: frames from the vehicle whose signature verified, and COMMAND_ACKs among them
    signed_rx: int = 0
    acks_signed: int = 0
    setup_signing_sent: int = 0
    #: messages received from the vehicle, by domain type name ("Attitude", "Heartbeat" ...)
    rx_by_type: dict = dataclasses.field(default_factory=dict)

    def snapshot(self) -> "CompanionCounters":
        return dataclasses.replace(self, rx_by_type=dict(self.rx_by_type))


class Companion:
    """MAVLink client of one vehicle (see the module docstring)."""

    def __init__(self, config: CompanionConfig, recorder=None) -> None:
        """``recorder``: optional callable given every MAVLink frame sent and received,
        e.g. a :class:`comms.tlog.TlogWriter` (the link's .tlog)."""
        self.config = config
        self.counters = CompanionCounters()
        #: signing state (None: unsigned). Frames are checked but let in until the
        #: autopilot is heard signing; then only correctly signed ones are accepted
        self.signing: SigningState | None = None
        if config.signing_key is not None:
            self.signing = SigningState(SigningConfig(bytes(config.signing_key), link_id=config.signing_link_id,
                                                      require_signed=False))
        self._signing_confirmed = False
        if config.url is not None:
            from comms.mavlink_url import open_link

            self.link = open_link(config.url, config.own_system, config.own_component, recorder=recorder,
                                  signing=self.signing)
        else:
            remotes = () if config.vehicle is None else (tuple(config.vehicle),)
            self.link = UdpLink(tuple(config.listen), src_system=config.own_system,
                                src_component=config.own_component, remotes=remotes,
                                learn_peers=config.vehicle is None, recorder=recorder, signing=self.signing)
        self.origin = GeoOrigin(config.origin_lat_deg, config.origin_lon_deg, config.origin_h_m)
        self.target_system = int(config.target_system)
        self.target_component = int(config.target_component)
        self._t = 0.0
        self._view = VehicleView()
        self._next_heartbeat = 0.0
        self._next_command = 0.0
        self._bank_cmd = 0.0
        self._streaming = False
        self._telemetry_requested = False
        self._pending: dict[int, PendingCommand] = {}
        self._interval_requests: dict[int, PendingCommand] = {}
        self.params: dict[str, float] = {}
        self.statustexts: collections.deque[tuple[float, int, str]] = collections.deque(maxlen=64)
        self.acks: collections.deque[CommandAck] = collections.deque(maxlen=64)
        self._closed = False

    # ------------------------------------------------------------------ state
    @property
    def time_s(self) -> float:
        """The companion's clock (advanced by :meth:`step`)."""
        return self._t

    @property
    def view(self) -> VehicleView:
        """The latest :class:`VehicleView` (a frozen snapshot)."""
        return self._view

    @property
    def link_counters(self) -> LinkCounters:
        return self.link.counters

    @property
    def bank_command_rad(self) -> float:
        return self._bank_cmd

    @property
    def streaming(self) -> bool:
        return self._streaming

    @property
    def signing_confirmed(self) -> bool:
        """True once a HEARTBEAT of the autopilot arrived signed with the companion's key
        (from then on unsigned or wrongly signed frames are dropped)."""
        return self._signing_confirmed

    def setup_signing(self) -> None:
        """Send SETUP_SIGNING with the companion's key and its current signing timestamp
        (MAVProxy's ``signing setup``). ArduPilot refuses it while armed and sends no answer:
        watch :attr:`signing_confirmed`."""
        if self.signing is None:
            raise CompanionError("no signing key configured (CompanionConfig.signing_key)")
        self._send(SetupSigning(self._target(), self.target_component, self.signing.key, self.signing.timestamp))
        self.counters.setup_signing_sent += 1

    # ------------------------------------------------------------ commanding
    def set_bank(self, bank_rad: float) -> None:
        """Bank command to stream, radians, right wing down positive (the autopilot clips it)."""
        b = float(bank_rad)
        if not math.isfinite(b):
            raise CompanionError(f"bank command must be finite, got {bank_rad!r}")
        self._bank_cmd = b

    def send_bank_now(self, bank_rad: float) -> None:
        """Set the bank command and send it at once (the stream's next target then follows
        one period later): a fresh decision does not wait for the stream's slot."""
        self.set_bank(bank_rad)
        self._streaming = True
        self._next_command = self._t
        self._send_due()

    def start_streaming(self) -> None:
        """Start sending SET_ATTITUDE_TARGET at ``command_rate_hz`` (the first one at the next step)."""
        if not self._streaming:
            self._streaming = True
            self._next_command = self._t

    def stop_streaming(self) -> None:
        """Stop the attitude targets (the autopilot falls back after its timeout)."""
        self._streaming = False

    def set_mode(self, mode: PlaneMode) -> PendingCommand:
        """MAV_CMD_DO_SET_MODE to ArduPlane mode ``mode``."""
        return self.command(M.MAV_CMD_DO_SET_MODE, (float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(int(mode))))

    def arm(self) -> PendingCommand:
        return self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, (1.0,))

    def disarm(self, force: bool = False) -> PendingCommand:
        return self.command(M.MAV_CMD_COMPONENT_ARM_DISARM, (0.0, float(ap.FORCE_ARM_DISARM_MAGIC) if force else 0.0))

    def change_airspeed(self, airspeed_m_s: float) -> PendingCommand:
        return self.command(M.MAV_CMD_DO_CHANGE_SPEED, (float(M.SPEED_TYPE_AIRSPEED), float(airspeed_m_s), -1.0))

    def request_param(self, name: str) -> None:
        """Ask for one parameter; its value lands in :attr:`params`."""
        self._send(ParamRequestRead(self._target(), self.target_component, name, -1))

    def request_param_list(self) -> None:
        """Ask for every parameter (PARAM_REQUEST_LIST); the values land in :attr:`params`
        (and, with a recorder, in the .tlog: what pymavlink's ``mavparms.py`` reads)."""
        self._send(ParamRequestList(self._target(), self.target_component))

    def command(self, command: int, params: tuple[float, ...] = ()) -> PendingCommand:
        """Send COMMAND_LONG ``command`` (params padded with zeros to 7); resent until ACKed."""
        p = tuple(float(x) for x in params) + (0.0,) * (7 - len(params))
        if len(p) != 7:
            raise CompanionError(f"a command has at most 7 parameters, got {len(params)}")
        pc = PendingCommand(int(command), p, self._t)
        self._pending[pc.command] = pc  # one outstanding per command id (MAVLink command protocol)
        self._send(CommandLong(self._target(), self.target_component, pc.command, p, 0))
        self.counters.commands_sent += 1
        return pc

    def command_int(self, command: int, params: tuple[float, ...], lat_deg: float, lon_deg: float, alt_m: float,
                    frame: int = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) -> PendingCommand:
        """Send COMMAND_INT ``command`` at (lat, lon, alt) (params padded to 4); resent until ACKed.
        ArduPilot takes positional commands such as MAV_CMD_DO_REPOSITION only this way."""
        p = tuple(float(x) for x in params) + (0.0,) * (4 - len(params))
        if len(p) != 4:
            raise CompanionError(f"COMMAND_INT has 4 float parameters, got {len(params)}")
        if not all(math.isfinite(v) for v in (lat_deg, lon_deg, alt_m)):
            raise CompanionError(f"COMMAND_INT position must be finite, got {(lat_deg, lon_deg, alt_m)}")
        msg = CommandInt(self._target(), self.target_component, int(command), p, int(round(lat_deg * 1e7)),
                         int(round(lon_deg * 1e7)), float(alt_m), frame=int(frame))
        pc = PendingCommand(int(command), p, self._t, int_msg=msg)
        self._pending[pc.command] = pc
        self._send(msg)
        self.counters.commands_sent += 1
        return pc

    # ------------------------------------------------------------------- step
    def step(self, dt_s: float) -> None:
        """Advance the clock by ``dt_s``, read every waiting datagram, send what is due."""
        if not dt_s >= 0.0:
            raise CompanionError(f"dt_s must be >= 0, got {dt_s}")
        self._t += float(dt_s)
        self.pump()
        self._send_due()

    def pump(self) -> None:
        """Read every waiting datagram (non-blocking) into the view."""
        for r in self.link.poll():
            self._handle(r)

    def spin(self, duration_s: float | None = None, until: Callable[["Companion"], bool] | None = None,
             step_s: float = 0.01) -> bool:
        """Real-time loop: :meth:`step` on the wall clock until ``until(self)`` is true (returns
        True) or ``duration_s`` has passed (returns False; None = forever)."""
        t_end = None if duration_s is None else time.monotonic() + duration_s
        last = time.monotonic()
        while True:
            now = time.monotonic()
            self.step(now - last)
            last = now
            if until is not None and until(self):
                return True
            if t_end is not None and now >= t_end:
                return False
            timeout = step_s if t_end is None else max(0.0, min(step_s, t_end - now))
            select.select([self.link], [], [], timeout)

    # --------------------------------------------------------------- lifetime
    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.link.close()

    def __enter__(self) -> "Companion":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -------------------------------------------------------------- internals
    def _target(self) -> int:
        return self.target_system

    def _send(self, msg) -> None:
        self.link.send(msg)

    def _send_due(self) -> None:
        t = self._t
        if t >= self._next_heartbeat:
            self._send(Heartbeat(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, M.MAV_STATE_ACTIVE))
            self._next_heartbeat = max(self._next_heartbeat + 1.0 / self.config.heartbeat_rate_hz, t)
        if self._view.heard and not self._telemetry_requested:
            self._telemetry_requested = True
            for msg_id, hz in self.config.telemetry_hz:
                pc = self.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, (float(msg_id), 1e6 / hz))
                # several SET_MESSAGE_INTERVALs share one command id: keep them apart by message
                self._interval_requests[msg_id] = pc
            self._pending.pop(M.MAV_CMD_SET_MESSAGE_INTERVAL, None)
        for pc in list(self._pending.values()):
            if pc.done or t - pc.sent_time_s < self.config.command_retry_s:
                continue
            if pc.attempts >= self.config.command_attempts:
                pc.timed_out = True
                self.counters.commands_timed_out += 1
                del self._pending[pc.command]
                continue
            pc.attempts += 1
            pc.sent_time_s = t
            self._send(pc.int_msg if pc.int_msg is not None else
                       CommandLong(self._target(), self.target_component, pc.command, pc.params, pc.attempts - 1))
            self.counters.commands_resent += 1
        if self._streaming and t >= self._next_command - 1e-9 and self.target_system != 0:
            self._send(ap.roll_only_attitude_target(self._bank_cmd, t, self.target_system, self.target_component))
            self.counters.attitude_targets_sent += 1
            period = 1.0 / self.config.command_rate_hz
            self._next_command += period
            if self._next_command <= t:
                self._next_command = t + period

    def _handle(self, r: Received) -> None:
        m = r.msg
        if self.target_system == 0 and isinstance(m, Heartbeat) and m.autopilot != M.MAV_AUTOPILOT_INVALID:
            self.target_system = r.src_system  # adopt the first autopilot heard
        if r.src_system != self.target_system:
            self.counters.other_systems_rx += 1
            return
        if r.signed:
            self.counters.signed_rx += 1
            if (not self._signing_confirmed and isinstance(m, Heartbeat)
                    and m.autopilot != M.MAV_AUTOPILOT_INVALID):
                self._signing_confirmed = True
                self.signing.require_signed = True  # from now on only signed frames count
        name = type(m).__name__
        self.counters.rx_by_type[name] = self.counters.rx_by_type.get(name, 0) + 1
        v = self._view
        t = self._t
        if isinstance(m, Heartbeat):
            if m.autopilot == M.MAV_AUTOPILOT_INVALID:
                return  # another GCS / companion on the vehicle's system id
            self.counters.heartbeats_rx += 1
            self._view = v.updated(
                sysid=r.src_system, mode=ap.plane_mode_of(m.custom_mode), custom_mode=m.custom_mode,
                armed=m.armed, system_status=m.system_status, heartbeat_time_s=t, mav_type=m.mav_type,
                autopilot=m.autopilot)
        elif isinstance(m, GlobalPositionInt):
            e, n, u = geodetic_to_enu(m.lat_deg, m.lon_deg, m.alt_msl_m, self.origin)
            vn, ve, vd = m.vel_ned_m_s
            vel = (float(ve), float(vn), -float(vd))  # NED -> ENU: (e, n, -d), as comms.frames.ned_to_enu
            gs = math.hypot(vel[0], vel[1])
            self._view = v.updated(
                lat_deg=m.lat_deg, lon_deg=m.lon_deg, pos_enu_m=(float(e), float(n), float(u)),
                vel_enu_m_s=vel, ground_speed_m_s=gs,
                course_rad=math.atan2(vel[1], vel[0]) if gs > 0.05 else math.nan, position_time_s=t,
                time_boot_s=m.time_boot_s, relative_alt_m=m.relative_alt_m)
        elif isinstance(m, Attitude):
            self._view = v.updated(bank_rad=m.roll_rad, pitch_rad=m.pitch_rad,
                                   heading_ned_rad=float(wrap_2pi(m.yaw_rad)), attitude_time_s=t,
                                   attitude_boot_s=m.time_boot_s)
        elif isinstance(m, SystemTime):
            if m.time_unix_s > 1.0e9:  # 0 until the autopilot's clock is set (GPS time)
                self._view = v.updated(unix_offset_s=m.time_unix_s - m.time_boot_s)
        elif isinstance(m, VfrHud):
            self._view = v.updated(airspeed_m_s=m.airspeed_m_s)
        elif isinstance(m, CommandAck):
            self.counters.acks_signed += r.signed
            self._handle_ack(m, r.signed)
        elif isinstance(m, StatusText):
            self.statustexts.append((t, m.severity, m.text))
        elif isinstance(m, ParamValue):
            self.params[m.param_id] = m.value

    def _handle_ack(self, m: CommandAck, signed: bool = False) -> None:
        self.counters.acks_rx += 1
        self.acks.append(m)
        if m.command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            # answered in the order sent: the oldest unanswered request
            for msg_id, pc in self._interval_requests.items():
                if pc.result is None:
                    pc.result = m.result
                    if m.result != M.MAV_RESULT_ACCEPTED:
                        self._fallback_stream(msg_id)
                    return
            self.counters.acks_unmatched += 1
            return
        pc = self._pending.pop(m.command, None)
        if pc is None:
            self.counters.acks_unmatched += 1
            return
        if m.result == M.MAV_RESULT_IN_PROGRESS:
            self._pending[m.command] = pc  # a final ACK follows
            return
        pc.result = m.result
        pc.ack_signed = signed

    def _fallback_stream(self, msg_id: int) -> None:
        stream = _STREAM_OF.get(msg_id)
        hz = dict(self.config.telemetry_hz).get(msg_id)
        if stream is None or hz is None:
            return
        self.counters.stream_fallbacks += 1
        self._send(RequestDataStream(self._target(), self.target_component, stream, max(1, int(round(hz))), True))


# -------------------------------------------------------------------------- CLI
def main(config: CompanionConfig, bank_rad: float, duration_s: float, mode: PlaneMode = PlaneMode.GUIDED,
         arm: bool = False, connect_timeout_s: float = 10.0, out: TextIO = sys.stdout) -> int:
    """Connect, arm only if ``arm``, set ``mode``, stream ``bank_rad`` for ``duration_s``, report once a second.

    Returns 0 on success, 1 if the vehicle was not heard or refused a command."""
    with Companion(config) as c:
        if not c.spin(connect_timeout_s, until=lambda s: s.view.heard and s.view.position_time_s is not None):
            out.write(f"no vehicle heard within {connect_timeout_s:g} s\n")
            return 1
        out.write(f"vehicle {c.view.sysid}: mode {c.view.mode.name if c.view.mode else c.view.custom_mode}, "
                  f"{'armed' if c.view.armed else 'disarmed'}\n")
        for pending, what in ((c.arm() if arm else None, "arm"), (c.set_mode(mode), f"mode {mode.name}")):
            if pending is None:
                continue
            c.spin(connect_timeout_s, until=lambda s, p=pending: p.done)
            if not pending.accepted:
                out.write(f"{what} refused: result {pending.result}\n")
                return 1
        c.set_bank(bank_rad)
        c.start_streaming()
        t_end = time.monotonic() + duration_s
        while time.monotonic() < t_end:
            c.spin(min(1.0, max(0.0, t_end - time.monotonic())))
            v = c.view
            x, y, up = v.pos_enu_m
            out.write(f"t={c.time_s:6.1f}  mode {v.mode.name if v.mode else v.custom_mode:<14} "
                      f"x={x:8.1f} y={y:8.1f} up={up:6.1f} m  course={math.degrees(v.course_rad):7.1f} deg  "
                      f"bank={math.degrees(v.bank_rad):6.1f} deg  airspeed={v.airspeed_m_s:5.1f} m/s\n")
            out.flush()
        c.stop_streaming()
    return 0


def build_parser() -> argparse.ArgumentParser:
    d = CompanionConfig()
    p = argparse.ArgumentParser(prog="python -m aircraft.companion",
                                description="MAVLink companion: follow one vehicle, set GUIDED, stream a bank command.")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--vehicle", type=parse_host_port, default=d.vehicle, metavar="HOST:PORT",
                   help="the autopilot's UDP port to send to (default 127.0.0.1:14550)")
    g.add_argument("--listen", type=parse_host_port, default=None, metavar="HOST:PORT",
                   help="instead, bind here and wait for the autopilot to send (e.g. SITL --out)")
    p.add_argument("--sysid", type=int, default=d.target_system, help="autopilot system id (0 = first heard)")
    p.add_argument("--lat", type=float, default=d.origin_lat_deg, help="ENU origin latitude, deg")
    p.add_argument("--lon", type=float, default=d.origin_lon_deg, help="ENU origin longitude, deg")
    p.add_argument("--origin-alt", type=float, default=d.origin_h_m, help="ENU origin height above MSL, m")
    p.add_argument("--rate", type=float, default=d.command_rate_hz, help="attitude target rate, Hz (10-25)")
    p.add_argument("--bank-deg", type=float, default=0.0, help="bank to command, deg, right wing down positive")
    p.add_argument("--mode", default="GUIDED", help="mode to set (default GUIDED)")
    p.add_argument("--arm", action="store_true",
                   help="send an arm command before setting the mode (default: none; the aircraft is "
                        "expected to be flying, armed, already)")
    p.add_argument("--duration", type=float, default=10.0, help="seconds of streaming")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="sign every frame with the MAVLink 2 key of the passphrase in FILE (mode 0600; "
                        "the key is its SHA-256, as MAVProxy's 'signing setup')")
    return p


def cli(argv: list[str] | None = None) -> int:
    parser = build_parser()
    a = parser.parse_args(argv)
    try:
        from comms.mavlink_signing import key_from_file

        config = CompanionConfig(
            vehicle=None if a.listen is not None else a.vehicle,
            listen=a.listen if a.listen is not None else ("0.0.0.0", 0),
            target_system=a.sysid, origin_lat_deg=a.lat, origin_lon_deg=a.lon, origin_h_m=a.origin_alt,
            command_rate_hz=a.rate, signing_key=None if a.signing_key is None else key_from_file(a.signing_key))
        mode = PlaneMode.parse(a.mode)
    except (ValueError, CommsError) as exc:
        parser.error(str(exc))
    try:
        return main(config, math.radians(a.bank_deg), a.duration, mode=mode, arm=a.arm)
    except KeyboardInterrupt:
        return 130
    except CommsError as exc:
        sys.stderr.write(f"shoal companion: {exc}\n")
        return 2


if __name__ == "__main__":
    sys.exit(cli())
