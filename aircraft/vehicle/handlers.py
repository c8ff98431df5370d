"""What the vehicle does with each MAVLink message it receives: routing, SETUP_SIGNING,
SET_ATTITUDE_TARGET, COMMAND_LONG / COMMAND_INT / SET_MODE, message intervals and MAVLink FTP
(:class:`HandlersMixin`, a part of :class:`aircraft.vehicle.Vehicle`).

Part of :mod:`aircraft.vehicle`.
"""

from __future__ import annotations

import logging
import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from aircraft import param_ranges as pr
from aircraft.vehicle.config import MAX_STREAM_RATE_HZ, STREAMABLE, GuidedPoint
from comms import ardupilot as ap
from comms.ardupilot import PlaneMode
from comms.frames import euler_from_quat
from comms.mavlink_messages import (
    CommandAck,
    CommandInt,
    CommandLong,
    FileTransferProtocol,
    Heartbeat,
    MessageInterval,
    MissionClearAll,
    MissionCount,
    MissionRequest,
    MissionRequestInt,
    MissionRequestList,
    ParamRequestList,
    ParamRequestRead,
    ParamSet,
    Received,
    RequestDataStream,
    SetAttitudeTarget,
    SetMode,
    SetupSigning,
)
from comms.mavlink_signing import NEW_STREAM_LAG, SigningConfig, SigningState
from fdm.geo import geodetic_to_enu

log = logging.getLogger("aircraft.vehicle")  # one logger name for the whole vehicle, as before the split

M = mavlink2

#: distinct (client, text) refusal explanations remembered, so that each is told a client once
REFUSALS_TOLD_MAX = 1024

#: messages a vehicle acts on that carry target_system / target_component
_TARGETED = (SetAttitudeTarget, CommandLong, CommandInt, ParamRequestList, ParamRequestRead, ParamSet,
             RequestDataStream, MissionRequestList, MissionRequestInt, MissionRequest, MissionCount,
             MissionClearAll, FileTransferProtocol)

#: MAVLink FTP opcodes and error codes (MAVLink's FTP specification, "mavlink.io/en/services/ftp"):
#: the vehicle has no file system, so it answers every operation with a NAK "unknown command",
#: except ending or resetting sessions (ACK); a client (MAVProxy fetches parameters by FTP
#: first) then falls back at once to the parameter protocol instead of timing out
FTP_TERMINATE_SESSION = 1
FTP_RESET_SESSIONS = 2
FTP_ACK = 128
FTP_NAK = 129
FTP_ERR_UNKNOWN_COMMAND = 7




def _finite(*xs: float) -> bool:
    return all(math.isfinite(x) for x in xs)


def _as_int(x: float) -> int | None:
    """``x`` as an int if it is a finite whole number, else None."""
    if not math.isfinite(x) or x != math.floor(x):
        return None
    return int(x)



class HandlersMixin:
    """The receiving side of :class:`aircraft.vehicle.Vehicle` (its state is the vehicle's)."""

    def _addressed_to_me(self, system: int, component: int | None) -> bool:
        if system not in (0, self.sysid):
            return False
        return component is None or component in (0, self.compid)

    def _handle(self, r: Received, now_s: float) -> None:
        m = r.msg
        if isinstance(m, SetupSigning):
            if not self._addressed_to_me(m.target_system, m.target_component):
                self.counters.wrong_target += 1  # ArduPilot's routing: not for this system
                return
            self._handle_setup_signing(m, r)
            return
        if isinstance(m, Heartbeat):
            if m.autopilot == M.MAV_AUTOPILOT_INVALID:
                self.counters.gcs_heartbeats_rx += 1
            return
        if isinstance(m, SetMode):
            if not self._addressed_to_me(m.target_system, None):
                self.counters.wrong_target += 1
                return
            self.counters.commands_rx += 1
            result, why = self._do_set_mode(float(m.base_mode), float(m.custom_mode))
            self._ack(ap.SET_MODE_ACK_COMMAND, result, why, r)
            return
        if not isinstance(m, _TARGETED):
            return  # telemetry of other systems, ACKs ...: nothing for a vehicle to do
        if not self._addressed_to_me(m.target_system, m.target_component):
            self.counters.wrong_target += 1
            return
        if isinstance(m, SetAttitudeTarget):
            self._handle_attitude_target(m, now_s)
        elif isinstance(m, CommandLong):
            self.counters.commands_rx += 1
            result, why = self._command(m.command, tuple(float(p) for p in m.params), r)
            self._ack(m.command, result, why, r)
        elif isinstance(m, CommandInt):
            self.counters.commands_rx += 1
            # x, y are degE7 on the wire: handed on in degrees, like COMMAND_LONG's param5/6
            p = tuple(float(v) for v in m.params) + (m.x * 1e-7, m.y * 1e-7, float(m.z))
            result, why = self._command(m.command, p, r, frame=m.frame)
            self._ack(m.command, result, why, r)
        elif isinstance(m, ParamRequestList):
            for i in range(len(self._params)):
                self._send_param(i, r.address)
        elif isinstance(m, ParamRequestRead):
            i = m.param_index if m.param_index >= 0 else self._param_index.get(m.param_id)
            if i is None or not 0 <= i < len(self._params):
                self.counters.param_unknown += 1
                self._explain_refusal(f"Unknown parameter {m.param_id or m.param_index}", r)
            else:
                self._send_param(i, r.address)
        elif isinstance(m, ParamSet):
            self._handle_param_set(m, r)
        elif isinstance(m, RequestDataStream):
            self._handle_data_stream(m)
        elif isinstance(m, (MissionRequestList, MissionRequestInt, MissionRequest, MissionCount, MissionClearAll)):
            self._handle_mission(m, r)
        elif isinstance(m, FileTransferProtocol):
            self._handle_ftp(m, r)

    # ---------------------------------------------------------------- signing
    @property
    def signing(self) -> SigningState | None:
        """The link's signing state while signing is on, else None."""
        return self.link.signing

    def _count_signing(self) -> None:
        st = self._signing
        if st is None:
            return
        sc, c = st.counters, self.counters
        c.signed_rx = sc.signed_accepted
        c.unsigned_refused = sc.unsigned_refused
        c.bad_signature = sc.bad_signature
        c.replayed = sc.replayed + sc.stale + sc.streams_full

    def _handle_setup_signing(self, m: SetupSigning, r: Received) -> None:
        """SETUP_SIGNING as ArduPilot's ``GCS_MAVLINK::handle_setup_signing`` (GCS_Signing.cpp):
        refused while armed; otherwise the key takes effect at once, and an all-zero key with
        timestamp 0 turns signing off. Like ``load_signing_key``, the own timestamp starts
        60 s past the one given. No COMMAND_ACK (ArduPilot sends none)."""
        if self.armed:
            self.counters.setup_signing_refused += 1
            self._statustext(M.MAV_SEVERITY_WARNING, "ERROR: Won't setup signing when armed")
            return
        if self.link.signing is not None and not r.signed:  # the link refuses these already
            self.counters.setup_signing_refused += 1
            return
        self.counters.setup_signing_accepted += 1
        if m.disables:
            self.link.signing = None
            log.info("vehicle %d: signing turned off by SETUP_SIGNING", self.sysid)
            return
        start = int(m.initial_timestamp) + NEW_STREAM_LAG
        if self._signing is None:
            self._signing = SigningState(SigningConfig(bytes(m.secret_key)), initial_timestamp=start)
        else:
            self._signing.set_key(bytes(m.secret_key), start)
        self.link.signing = self._signing
        log.info("vehicle %d: signing key set by SETUP_SIGNING", self.sysid)

    def _handle_attitude_target(self, m: SetAttitudeTarget, now_s: float) -> None:
        c = self.counters
        c.attitude_targets_rx += 1
        if self.plane_mode is not PlaneMode.GUIDED:
            c.attitude_targets_ignored += 1  # ArduPlane acts on it in GUIDED only
            return
        if not ap.attitude_target_fields(m.type_mask).roll:
            c.attitude_targets_ignored += 1
            return
        try:
            roll, _, _ = euler_from_quat(m.q)
        except ValueError:
            c.attitude_targets_malformed += 1
            return
        self._ctrl.set_bank_command(roll)
        self._last_target_s = now_s
        self.navigating = False  # a target is followed at once
        c.attitude_targets_applied += 1
        if self.on_attitude_target is not None:
            self.on_attitude_target(roll, now_s)

    # --------------------------------------------------------------- commands
    def _ack(self, command: int, result: int, why: str | None, r: Received) -> None:
        if result == M.MAV_RESULT_ACCEPTED:
            self.counters.commands_accepted += 1
        else:
            self.counters.commands_rejected += 1
        self.link.send(CommandAck(command, result, r.src_system, r.src_component), r.address)
        if result != M.MAV_RESULT_ACCEPTED and why:
            self._explain_refusal(why, r)

    def _explain_refusal(self, why: str, r: Received) -> None:
        """Say why something was refused, in a STATUSTEXT to the client that asked, once per
        (client, text): a client repeating a refused request (MAVSDK asks again every few
        seconds) gets the COMMAND_ACK or PARAM_VALUE each time, the text only the first time.
        ArduPilot itself sends no text for most refusals; one is kept here because a bare
        result code does not say which limit was hit."""
        key = (r.address, why)
        if key in self._refusals_told:
            self.counters.statustexts_repeated += 1
            return
        if len(self._refusals_told) >= REFUSALS_TOLD_MAX:
            self._refusals_told.clear()
        self._refusals_told.add(key)
        self._statustext(M.MAV_SEVERITY_WARNING, why, r.address)

    def _command(self, command: int, p: tuple[float, ...], r: Received,
                 frame: int | None = None) -> tuple[int, str | None]:
        """Carry out one MAV_CMD; returns (MAV_RESULT, reason for a refusal).

        ``p`` are param1..7 (latitude and longitude in degrees); ``frame`` is COMMAND_INT's
        MAV_FRAME, None for a COMMAND_LONG (whose altitude is taken relative to home)."""
        if command == M.MAV_CMD_DO_SET_MODE:
            return self._do_set_mode(p[0], p[1])
        if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
            return self._do_arm(p[0], p[1])
        if command == M.MAV_CMD_DO_CHANGE_SPEED:
            return self._do_change_speed(p[0], p[1])
        if command == M.MAV_CMD_DO_CHANGE_ALTITUDE:
            return self._do_change_altitude(p[0], p[1])
        if command == M.MAV_CMD_DO_REPOSITION:
            return self._do_reposition(p, frame)
        if command == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._do_set_interval(p[0], p[1])
        if command == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = _as_int(p[0])
            if msg_id is None:
                return M.MAV_RESULT_DENIED, f"GET_MESSAGE_INTERVAL: bad message id {p[0]}"
            iv = self._intervals.get(msg_id, 0.0) if msg_id in STREAMABLE else 0.0
            self.link.send(MessageInterval(msg_id, iv), r.address)
            return M.MAV_RESULT_ACCEPTED, None
        if command == M.MAV_CMD_REQUEST_MESSAGE:
            msg_id = _as_int(p[0])
            if msg_id in STREAMABLE or msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
                self._send_message(msg_id, self.time_s, address=r.address)
                return M.MAV_RESULT_ACCEPTED, None
            return M.MAV_RESULT_DENIED, f"REQUEST_MESSAGE: cannot send message {p[0]:g}"
        if command == M.MAV_CMD_GET_HOME_POSITION:  # deprecated for REQUEST_MESSAGE(242); ArduPilot answers both
            self._send_message(M.MAVLINK_MSG_ID_HOME_POSITION, self.time_s, address=r.address)
            return M.MAV_RESULT_ACCEPTED, None
        if command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._enter_mode(PlaneMode.RTL, failsafe=False)
            return M.MAV_RESULT_ACCEPTED, None
        if command == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            if p[0] != 1.0:
                return M.MAV_RESULT_DENIED, "REQUEST_AUTOPILOT_CAPABILITIES: param1 must be 1"
            self._send_message(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, self.time_s, address=r.address)
            return M.MAV_RESULT_ACCEPTED, None
        return M.MAV_RESULT_UNSUPPORTED, f"Unsupported command {command}"

    def _do_set_mode(self, base_mode: float, custom_mode: float) -> tuple[int, str | None]:
        base = _as_int(base_mode)
        num = _as_int(custom_mode)
        if base is None or num is None:
            return M.MAV_RESULT_DENIED, "Set mode: non-integer mode"
        if not base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return M.MAV_RESULT_DENIED, "Set mode: custom mode flag not set"
        mode = ap.plane_mode_of(num)
        if mode is None:
            return M.MAV_RESULT_DENIED, f"Set mode: unknown mode {num}"
        if mode not in ap.FLOWN_MODES:
            return M.MAV_RESULT_FAILED, f"Set mode: {mode.name} not simulated"
        self._enter_mode(mode, failsafe=False)
        return M.MAV_RESULT_ACCEPTED, None

    def _do_arm(self, p1: float, p2: float) -> tuple[int, str | None]:
        force = p2 == ap.FORCE_ARM_DISARM_MAGIC
        if p1 == 1.0:
            if not self.armed:
                self._set_armed(True)
            return M.MAV_RESULT_ACCEPTED, None
        if p1 == 0.0:
            if not self.armed:
                return M.MAV_RESULT_ACCEPTED, None
            if not force:  # the simulated aircraft is always flying
                return M.MAV_RESULT_FAILED, "Disarm refused: flying (force: 21196)"
            self._set_armed(False)
            return M.MAV_RESULT_ACCEPTED, None
        return M.MAV_RESULT_DENIED, f"Arm/disarm: param1 must be 0 or 1, got {p1}"

    def _do_change_speed(self, speed_type: float, speed: float) -> tuple[int, str | None]:
        """MAV_CMD_DO_CHANGE_SPEED as ArduPlane's ``Plane::do_change_speed`` (:mod:`comms.ardupilot`):
        type 0 the airspeed (AIRSPEED_MIN..MAX; -2 = the default), type 1 the *minimum ground
        speed* (MIN_GROUNDSPEED; the airspeed target is raised while the ground speed is below
        it); -1 = no change."""
        kind = _as_int(speed_type)
        if kind not in (M.SPEED_TYPE_AIRSPEED, M.SPEED_TYPE_GROUNDSPEED):
            return M.MAV_RESULT_DENIED, f"Change speed: type {speed_type:g} not supported (0 air, 1 ground)"
        if speed == -1.0:  # "no change"
            return M.MAV_RESULT_ACCEPTED, None
        if kind == M.SPEED_TYPE_GROUNDSPEED:
            err = pr.MIN_GROUNDSPEED_M_S.error(speed) if math.isfinite(speed) else "not finite"
            if err is not None:
                return M.MAV_RESULT_DENIED, f"Change speed: ground speed {speed:g} {err}"
            self.min_groundspeed_m_s = float(speed)
            self._statustext(M.MAV_SEVERITY_INFO, f"Set groundspeed {int(speed)}")
            self._update_speed_target()
            return M.MAV_RESULT_ACCEPTED, None
        if speed == -2.0:  # "return to default"
            speed = self._airspeed_default
        if not (math.isfinite(speed) and self.airspeed_min_m_s <= speed <= self.airspeed_max_m_s):
            return M.MAV_RESULT_DENIED, (f"Change speed: {speed:g} outside "
                                         f"{self.airspeed_min_m_s:g}..{self.airspeed_max_m_s:g} m/s")
        self.cruise_airspeed_m_s = float(speed)
        self._update_speed_target()
        self._statustext(M.MAV_SEVERITY_INFO, f"Set airspeed {int(speed)} m/s")
        return M.MAV_RESULT_ACCEPTED, None

    def _do_change_altitude(self, alt: float, frame_f: float) -> tuple[int, str | None]:
        """MAV_CMD_DO_CHANGE_ALTITUDE: param1 the altitude (m), param2 its MAV_FRAME; in any mode."""
        relative = ap.ALTITUDE_FRAME_RELATIVE.get(_as_int(frame_f))
        if relative is None:
            return M.MAV_RESULT_DENIED, (f"Change altitude: frame {frame_f:g} not supported "
                                         f"(0 = above sea level, 3 = above home)")
        up = float(alt) if relative else float(alt) - self.config.origin_h_m
        err = self._altitude_error(up)
        if err is not None:
            return M.MAV_RESULT_DENIED, f"Change altitude: {err}"
        self._set_hold_altitude(up)
        return M.MAV_RESULT_ACCEPTED, None

    def _do_reposition(self, p: tuple[float, ...], frame: int | None) -> tuple[int, str | None]:
        """MAV_CMD_DO_REPOSITION, as ArduPlane's ``handle_command_int_do_reposition``: param5/6
        the guided point (deg), param7 its altitude (NaN or 0: keep the one held), param3 > 0
        the loiter radius (param4 non-zero: counter-clockwise), param2 bit 1 switches to GUIDED."""
        lat, lon, alt = p[4], p[5], p[6]
        if not (_finite(lat, lon) and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return M.MAV_RESULT_DENIED, f"Reposition: bad latitude/longitude {lat:g}, {lon:g}"
        up = None
        if math.isfinite(alt) and alt != 0.0:
            relative = True if frame is None else ap.ALTITUDE_FRAME_RELATIVE.get(int(frame))
            if relative is None:
                return M.MAV_RESULT_DENIED, f"Reposition: frame {frame} not supported (0, 3, 5, 6)"
            up = float(alt) if relative else float(alt) - self.config.origin_h_m
            err = self._altitude_error(up)
            if err is not None:
                return M.MAV_RESULT_DENIED, f"Reposition: {err}"
        change_mode = math.isfinite(p[1]) and bool(int(p[1]) & ap.REPOSITION_CHANGE_MODE)
        if self.plane_mode is not PlaneMode.GUIDED:
            if not change_mode:
                return M.MAV_RESULT_FAILED, "Reposition: not in GUIDED (param2 = 1 switches to it)"
            self._enter_mode(PlaneMode.GUIDED, failsafe=False)
        e, n, _ = geodetic_to_enu(lat, lon, self.config.origin_h_m, self._origin)
        radius = self.guided_point.radius_m
        if math.isfinite(p[2]) and p[2] > 0.0:
            radius = float(p[2]) * (-1.0 if math.isfinite(p[3]) and p[3] != 0.0 else 1.0)
        self.guided_point = GuidedPoint(float(e), float(n), radius)
        if up is not None:
            self._set_hold_altitude(up)
        return M.MAV_RESULT_ACCEPTED, None

    def _do_set_interval(self, msg_id_f: float, interval_us: float) -> tuple[int, str | None]:
        msg_id = _as_int(msg_id_f)
        if msg_id not in STREAMABLE:
            return M.MAV_RESULT_DENIED, f"Message interval: message {msg_id_f} not streamed"
        if not math.isfinite(interval_us):
            return M.MAV_RESULT_DENIED, "Message interval: non-finite interval"
        if interval_us == -1.0:
            self._set_interval(msg_id, None)
        elif interval_us == 0.0:
            self._set_interval(msg_id, self._default_interval.get(msg_id))
        elif interval_us > 0.0:
            self._set_interval(msg_id, max(interval_us * 1e-6, 1.0 / MAX_STREAM_RATE_HZ))
        else:
            return M.MAV_RESULT_DENIED, f"Message interval: bad interval {interval_us} us"
        return M.MAV_RESULT_ACCEPTED, None

    def _set_interval(self, msg_id: int, interval_s: float | None) -> None:
        self._intervals[msg_id] = interval_s
        self._next_due[msg_id] = self.time_s  # first one at the next publish

    def _handle_data_stream(self, m: RequestDataStream) -> None:
        group = ap.DATA_STREAM_GROUPS.get(m.stream_id)
        if group is None:
            return  # a stream of messages this vehicle does not have
        iv = 1.0 / min(float(m.rate_hz), MAX_STREAM_RATE_HZ) if (m.start and m.rate_hz > 0) else None
        for msg_id in group:
            self._set_interval(msg_id, iv)

    def _handle_ftp(self, m: FileTransferProtocol, r: Received) -> None:
        """MAVLink FTP: no files here -- a NAK (unknown command) to each operation, an ACK to
        the end or reset of a session; the reply's ``seq`` is the request's + 1 (the FTP spec).
        A reply (ACK 128, NAK 129) is never answered: a server answers requests only, and two
        vehicles answering each other's replies would loop for ever on one spoofed frame."""
        if m.opcode >= FTP_ACK:
            self.counters.ftp_replies_ignored += 1
            return
        if m.opcode in (FTP_TERMINATE_SESSION, FTP_RESET_SESSIONS):
            opcode, data = FTP_ACK, b""
        else:
            opcode, data = FTP_NAK, bytes([FTP_ERR_UNKNOWN_COMMAND])
        self.link.send(FileTransferProtocol(0, r.src_system, r.src_component, (m.seq + 1) & 0xFFFF, m.session,
                                            opcode, m.opcode, 0, data), r.address)

