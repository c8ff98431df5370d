"""Everything ArduPlane-specific that shoal relies on, in one place.

Both sides use this module: the simulated vehicle (:mod:`aircraft.vehicle`)
imitates these behaviours, and the companion (:mod:`aircraft.companion`) relies on
them, so that the companion drives a real ArduPlane in GUIDED mode with exactly the
messages it sends to a simulated one.  Generic MAVLink (message ids, MAV_CMD and
MAV_RESULT numbers) comes from pymavlink's generated ``common``/``ardupilotmega``
definitions and is not repeated here.

Sources (public ArduPilot code and the MAVLink definitions):

* mode numbers: ``ArduPlane/mode.h`` (``Mode::Number``), the same as the
  ``PLANE_MODE`` enum of ``message_definitions/v1.0/ardupilotmega.xml``;
* ``base_mode`` bits: ``GCS_MAVLINK_Plane::base_mode()`` in ``ArduPlane/GCS_Mavlink.cpp``;
* SET_ATTITUDE_TARGET: ``handle_set_attitude_target`` in ``ArduPlane/GCS_Mavlink.cpp``
  (ArduPlane inverts the type mask and reads the three "body rate ignore" bits as
  "use this Euler angle of ``q``" -- see :func:`attitude_target_fields`);
* the 3 s guided attitude timeout: ``Plane::calc_nav_roll`` (``ArduPlane/Attitude.cpp``)
  and ``ModeGuided::update`` (``ArduPlane/mode_guided.cpp``) use an external roll for
  3000 ms after the last SET_ATTITUDE_TARGET, then fall back to navigating (loitering
  about) the guided waypoint, *without* a mode change (measured on the ArduPlane
  4.7.0-dev SITL: the last roll held 3.05-3.10 s, then GUIDED kept, no STATUSTEXT, back
  to the point where GUIDED was entered); with no target since the mode was entered it
  navigates at once (``Mode::enter`` zeroes ``guided_state.last_forced_rpy_ms``);
* the guided waypoint: ``ModeGuided::_enter`` sets it to the current location;
  ``ModeGuided::navigate`` loiters about it with ``update_loiter`` at ``WP_LOITER_RAD``
  (default 60 m, negative = counter-clockwise) unless MAV_CMD_DO_REPOSITION gave a radius;
* MAV_CMD_DO_REPOSITION: ``GCS_MAVLINK_Plane::handle_command_int_do_reposition``
  (``ArduPlane/GCS_Mavlink.cpp``): DENIED for a bad latitude/longitude; in GUIDED, or
  with param2 bit MAV_DO_REPOSITION_FLAGS_CHANGE_MODE (which switches to GUIDED), the
  point becomes the guided waypoint and the answer is ACCEPTED; otherwise FAILED (not
  DENIED: the parameters are fine, the mode is not). param3 > 0 is the loiter radius and
  param4 non-zero makes it counter-clockwise;
* MAV_CMD_DO_CHANGE_ALTITUDE: ``GCS_MAVLINK_Plane::handle_command_int_DO_CHANGE_ALTITUDE``:
  param1 the altitude, param2 its MAV_FRAME (DENIED for a frame it cannot convert),
  ACCEPTED in any mode; measured on the SITL: climbs and descends at 3.7 m/s;
* SYSTEM_TIME is in the EXTRA3 stream group (``STREAM_EXTRA3_msgs``);
* the SET_MODE answer: ``GCS_MAVLINK::handle_set_mode`` (``libraries/GCS_MAVLink/GCS_Common.cpp``)
  sends a COMMAND_ACK whose ``command`` is the SET_MODE message id, 11;
* stream groups of REQUEST_DATA_STREAM: the ``STREAM_*_msgs`` tables of ``GCS_Common.cpp``;
* force arm/disarm magic 21196: MAV_CMD_COMPONENT_ARM_DISARM, param2, in ``common.xml``;
  a GCS disarm while flying is refused unless forced: ``AP_Arming_Plane::disarm``
  (``ArduPlane/AP_Arming_Plane.cpp``);
* parameter names: ``ArduPlane/Parameters.cpp`` and the ArduPlane parameter list; the
  4.4+ names first, then the older ones (``ROLL_LIMIT_DEG`` was ``LIM_ROLL_CD``,
  ``AIRSPEED_CRUISE`` was ``TRIM_ARSPD_CM``, ``AIRSPEED_MIN``/``MAX`` were ``ARSPD_FBW_MIN``/``MAX``);
  4.7 moved the system ids into the ``MAV_`` namespace (``SYSID_THISMAV`` -> ``MAV_SYSID``,
  ``SYSID_MYGCS`` -> ``MAV_GCS_SYSID``: the "PARAMETER_CONVERSION - Added: Mar-2025" block of
  ``convert_old_parameters`` in the vehicles' ``Parameters.cpp``; the 4.7.0-dev SITL answers
  the new names only).

Ground-station-facing behaviour (issue 15), each from the file named:

* SYS_STATUS health bits: ``GCS::update_sensor_status_flags`` (``libraries/GCS_MAVLink/GCS_Common.cpp``):
  MAV_SYS_STATUS_PREARM_CHECK is always *present*, *enabled* while any arming check is on
  (``ARMING_CHECK`` non-zero) and *healthy* while armed or the pre-arm checks pass;
  MAV_SYS_STATUS_GEOFENCE is *present* only when a fence is (``AC_Fence::sys_status_present``
  = ``present()``: a circle or altitude fence enabled in ``FENCE_TYPE``, or a polygon fence
  uploaded), *enabled* when present, not report-only and enabled, and *healthy* whenever it
  has not failed -- and a fence that is not present has not failed (``sys_status_failed``), so
  an ArduPlane without a fence reports the geofence bit healthy (MAVProxy's fence module
  prints "fence breach" when that bit goes from healthy to unhealthy, ``mavproxy_fence.py``);
* what MAVSDK needs for ``health_all_ok`` (``TelemetryImpl::process_sys_status`` in MAVSDK's
  ``telemetry_impl.cpp``): gyro, accel and mag calibration = the sensor's present and health
  bits; global and local position = GPS present and healthy; armable = the PREARM_CHECK
  health bit; home position = a HOME_POSITION received;
* HOME_POSITION: ``GCS_MAVLINK::send_home_position`` (GCS_Common.cpp): lat/lon/alt of home,
  x/y/z = home in the local frame (NEU from the EKF origin turned to NED), q = identity,
  approach = 0, time = boot time; answered to MAV_CMD_GET_HOME_POSITION and to
  MAV_CMD_REQUEST_MESSAGE(242); ArduPilot streams it in no SRn group (it is sent when home is
  set, when asked, or at a rate set by SET_MESSAGE_INTERVAL: QGroundControl's "Stream
  HOME_POSITION on ArduPilot", mavlink/qgroundcontrol#7831), so MAVSDK's ``telemetry.home()``
  stream needs ``set_rate_home`` (MAVSDK asks for it once, until ``is_home_position_ok``);
* EXTENDED_SYS_STATE: ``GCS_MAVLINK_Plane::landed_state`` (``ArduPlane/GCS_Mavlink.cpp``) is
  IN_AIR while flying; ``vtol_state`` UNDEFINED for a plane without a quadplane;
* AUTOPILOT_VERSION capabilities: ``GCS_MAVLINK_Plane::capabilities`` (MISSION_FLOAT,
  COMMAND_INT, MISSION_INT, SET_POSITION_TARGET_GLOBAL_INT, SET_ATTITUDE_TARGET, plus the
  common ones of ``GCS_MAVLINK::capabilities``: PARAM_ENCODE_C_CAST, MAVLINK2, FTP, fence and
  rally missions, COMPASS_CALIBRATION, FLIGHT_TERMINATION ...); shoal claims only those of
  them it implements (:data:`CAPABILITIES`);
* MAV_CMD_DO_CHANGE_SPEED: ``Plane::do_change_speed`` (``ArduPlane/commands_logic.cpp``): type 0
  (airspeed) sets the target within AIRSPEED_MIN..MAX (-2 = back to the default), type 1
  (ground speed) *sets the minimum ground speed* (``MIN_GROUNDSPEED``, m/s since 4.5; it was
  ``MIN_GNDSPD_CM``) and is always accepted, each with an INFO STATUSTEXT ("Set airspeed %u
  m/s", "Set groundspeed %u"); the minimum ground speed then raises the airspeed target by the
  ground-speed undershoot, up to AIRSPEED_MAX (``Plane::calc_airspeed_errors``,
  ``calc_gndspeed_undershoot`` in ``ArduPlane/Attitude.cpp``/``ArduPlane.cpp``). Departure:
  ArduPlane applies the undershoot only in its auto-throttle modes (not CIRCLE) and measures
  ground speed along the yaw (``gs . cos(course - heading)``); shoal's vehicle applies it in
  every mode and uses the ground-speed magnitude, which understates the undershoot in a
  crosswind and in turns;
* RTL: ``ModeRTL`` / ``Plane::do_RTL`` (``ArduPlane/mode_rtl.cpp``, ``commands_logic.cpp``): fly to
  home at ``RTL_ALTITUDE`` (m above home, default 100, -1 = the current altitude; it was
  ``ALT_HOLD_RTL`` in cm), then loiter about it at ``RTL_RADIUS`` (0 = ``WP_LOITER_RAD``;
  negative = counter-clockwise); MAV_CMD_NAV_RETURN_TO_LAUNCH switches to RTL
  (``GCS_MAVLINK_Plane::handle_command_int_packet``);
* the mission protocol: ArduPlane's mission always holds home as item 0
  (``AP_Mission``: "command 0 is home"), so a vehicle with no mission answers
  MISSION_REQUEST_LIST with MISSION_COUNT 1 and item 0 = home (MAV_CMD_NAV_WAYPOINT, frame
  GLOBAL, altitude above sea level); MISSION_CURRENT is in the EXTENDED_STATUS stream group
  (``STREAM_EXTENDED_STATUS_msgs``: MSG_CURRENT_WAYPOINT);
* a refused PARAM_SET: ArduPilot answers a PARAM_SET only with PARAM_VALUE (the value now in
  force); MAVSDK's ``MavlinkParameterClient::process_param_value`` re-sends a set whose
  PARAM_VALUE does not match, and after its retries reports ``Result::Timeout``. MAVSDK 3.x
  also reads PARAM_ERROR (id 345, development.xml), which ArduPilot does not send: shoal sends
  it to the asking client beside the PARAM_VALUE, so MAVSDK reports the refusal
  (``VALUE_OUT_OF_RANGE``, ``READ_ONLY``, ``DOES_NOT_EXIST``), with one STATUSTEXT saying why
  (once per client and parameter). Clients that do not know PARAM_ERROR ignore it.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from comms.frames import quat_from_euler
from comms.mavlink_messages import SetAttitudeTarget
from fdm.flight_controller import FlightMode

# ---------------------------------------------------------------------------- identity
MAV_TYPE = mavlink2.MAV_TYPE_FIXED_WING
MAV_AUTOPILOT = mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
AUTOPILOT_COMPONENT = mavlink2.MAV_COMP_ID_AUTOPILOT1  # 1
#: ArduPlane's default MAV_GCS_SYSID (SYSID_MYGCS before 4.7): the system id whose HEARTBEATs
#: count for the GCS failsafe
GCS_SYSID_DEFAULT = 255


class PlaneMode(enum.IntEnum):
    """ArduPlane flight modes, numbered as HEARTBEAT ``custom_mode`` carries them."""

    MANUAL = 0
    CIRCLE = 1
    STABILIZE = 2
    TRAINING = 3
    ACRO = 4
    FLY_BY_WIRE_A = 5
    FLY_BY_WIRE_B = 6
    CRUISE = 7
    AUTOTUNE = 8
    AUTO = 10
    RTL = 11
    LOITER = 12
    TAKEOFF = 13
    AVOID_ADSB = 14
    GUIDED = 15
    INITIALISING = 16
    QSTABILIZE = 17
    QHOVER = 18
    QLOITER = 19
    QLAND = 20
    QRTL = 21
    QAUTOTUNE = 22
    QACRO = 23
    THERMAL = 24
    LOITER_ALT_QLAND = 25
    AUTOLAND = 26

    @classmethod
    def parse(cls, text: str) -> "PlaneMode":
        """``"guided"``, ``"FBWB"``, ``"15"`` -> :class:`PlaneMode`; raises ``ValueError``."""
        t = text.strip().upper().replace("-", "_")
        aliases = {"FBWA": "FLY_BY_WIRE_A", "FBWB": "FLY_BY_WIRE_B", "INITIALIZING": "INITIALISING"}
        t = aliases.get(t, t)
        if t.isdigit() and int(t) in cls._value2member_map_:
            return cls(int(t))
        try:
            return cls[t]
        except KeyError:
            raise ValueError(f"unknown ArduPlane mode {text!r}; expected one of "
                             f"{[m.name for m in cls]} or their numbers") from None


#: the ArduPlane modes the simulated vehicle flies, and the FlightMode each one is
#: (no pilot, so FBWA/FBWB/CRUISE with centred sticks are wings level holding height
#: and speed; CIRCLE and LOITER a constant-bank circle)
SIMULATED_MODES: dict[PlaneMode, FlightMode] = {
    PlaneMode.GUIDED: FlightMode.GUIDED,
    PlaneMode.LOITER: FlightMode.LOITER,
    PlaneMode.CIRCLE: FlightMode.LOITER,
    PlaneMode.FLY_BY_WIRE_A: FlightMode.WINGS_LEVEL,
    PlaneMode.FLY_BY_WIRE_B: FlightMode.WINGS_LEVEL,
    PlaneMode.CRUISE: FlightMode.WINGS_LEVEL,
}

#: ArduPlane modes in which the simulated vehicle navigates by itself (its own bank command
#: through the controller's GUIDED law): RTL flies home and loiters about it
SELF_NAVIGATED_MODES: dict[PlaneMode, FlightMode] = {
    PlaneMode.RTL: FlightMode.GUIDED,
}
#: every ArduPlane mode the simulated vehicle flies
FLOWN_MODES: dict[PlaneMode, FlightMode] = {**SIMULATED_MODES, **SELF_NAVIGATED_MODES}

#: the ArduPlane mode reported for a FlightMode the vehicle entered by itself (fallback)
REPORTED_MODE: dict[FlightMode, PlaneMode] = {
    FlightMode.GUIDED: PlaneMode.GUIDED,
    FlightMode.LOITER: PlaneMode.LOITER,
    FlightMode.WINGS_LEVEL: PlaneMode.FLY_BY_WIRE_B,
}

_MANUAL_INPUT_MODES = {PlaneMode.MANUAL, PlaneMode.TRAINING, PlaneMode.ACRO, PlaneMode.QACRO}
_STABILIZE_MODES = {PlaneMode.STABILIZE, PlaneMode.FLY_BY_WIRE_A, PlaneMode.AUTOTUNE, PlaneMode.FLY_BY_WIRE_B,
                    PlaneMode.QSTABILIZE, PlaneMode.QHOVER, PlaneMode.QLOITER, PlaneMode.QLAND,
                    PlaneMode.CRUISE, PlaneMode.QAUTOTUNE}
_GUIDED_MODES = {PlaneMode.AUTO, PlaneMode.RTL, PlaneMode.LOITER, PlaneMode.AVOID_ADSB, PlaneMode.GUIDED,
                 PlaneMode.CIRCLE, PlaneMode.TAKEOFF, PlaneMode.QRTL}


def base_mode_for(mode: PlaneMode, armed: bool) -> int:
    """HEARTBEAT ``base_mode`` as ArduPlane computes it for ``mode``."""
    if mode in _MANUAL_INPUT_MODES:
        bits = mavlink2.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    elif mode in _STABILIZE_MODES:
        bits = mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED
    elif mode in _GUIDED_MODES:
        bits = mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED
    else:
        bits = 0
    if mode not in (PlaneMode.MANUAL, PlaneMode.INITIALISING):
        bits |= mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED
    if armed:
        bits |= mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    return bits | mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def plane_mode_of(custom_mode: int) -> PlaneMode | None:
    """HEARTBEAT ``custom_mode`` -> :class:`PlaneMode`, None for a number ArduPlane does not use."""
    try:
        return PlaneMode(int(custom_mode))
    except ValueError:
        return None


# ------------------------------------------------------------------ attitude target
#: SET_ATTITUDE_TARGET type mask for "roll from q, nothing else" *as ArduPlane reads it*:
#: bits 1, 2 (pitch/yaw "rate ignore": ArduPlane takes them as "ignore this angle"),
#: 6 (throttle ignore) and 7 (attitude ignore) set, bit 0 clear.  A generic MAVLink
#: autopilot would read the same mask as "body roll rate only".
ATTITUDE_TARGET_ROLL_ONLY = 0b11000110

#: ArduPlane flies an external roll for this long after the last SET_ATTITUDE_TARGET
GUIDED_ATTITUDE_TIMEOUT_S = 3.0

#: streaming rates a companion should use (ArduPlane docs: 10-25 Hz for attitude targets)
ATTITUDE_TARGET_RATE_MIN_HZ = 10.0
ATTITUDE_TARGET_RATE_MAX_HZ = 25.0


@dataclass(frozen=True)
class AttitudeTargetUse:
    """Which parts of a SET_ATTITUDE_TARGET ArduPlane acts on."""

    roll: bool
    pitch: bool
    yaw: bool
    throttle: bool


def attitude_target_fields(type_mask: int) -> AttitudeTargetUse:
    """ArduPlane's reading of a SET_ATTITUDE_TARGET ``type_mask``.

    ArduPlane inverts the mask; the "attitude" bit (7) and the three rate bits (0-2)
    then select Euler angles of ``q``: roll if bit 0 is used, or all three if bit 7 is
    used and no rate bit is; throttle if bit 6 is used.  Body rates are never flown.
    """
    inv = (~int(type_mask)) & 0xFF
    att = inv & 0b10000111
    all_angles = att == 0b10000000
    return AttitudeTargetUse(
        roll=bool(att & 0b00000001) or all_angles,
        pitch=bool(att & 0b00000010) or all_angles,
        yaw=bool(att & 0b00000100) or all_angles,
        throttle=bool(inv & 0b01000000),
    )


def roll_only_attitude_target(bank_rad: float, time_boot_s: float, target_system: int,
                              target_component: int = AUTOPILOT_COMPONENT) -> SetAttitudeTarget:
    """The SET_ATTITUDE_TARGET a companion streams for a bank command (right wing down positive).

    ``q`` carries the roll alone (pitch and yaw zero; ArduPlane ignores them with
    :data:`ATTITUDE_TARGET_ROLL_ONLY`), body rates and thrust are zero.
    """
    return SetAttitudeTarget(
        time_boot_s=time_boot_s, target_system=target_system, target_component=target_component,
        type_mask=ATTITUDE_TARGET_ROLL_ONLY, q=quat_from_euler(float(bank_rad), 0.0, 0.0))


# ------------------------------------------------------------------------ commands
#: MAV_CMD_COMPONENT_ARM_DISARM param2 that forces arming/disarming past the checks
FORCE_ARM_DISARM_MAGIC = 21196
#: COMMAND_ACK.command ArduPilot uses to answer a SET_MODE message (its message id)
SET_MODE_ACK_COMMAND = mavlink2.MAVLINK_MSG_ID_SET_MODE

#: MAV_CMD_DO_REPOSITION param2 bit: switch to GUIDED (else the command needs GUIDED already)
REPOSITION_CHANGE_MODE = mavlink2.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
#: MAV_FRAMEs of a position command's altitude as ArduPlane converts them
#: (``mavlink_coordinate_frame_to_location_alt_frame``), without the terrain frames:
#: True = relative to home, False = above mean sea level
ALTITUDE_FRAME_RELATIVE: dict[int, bool] = {
    mavlink2.MAV_FRAME_GLOBAL: False,
    mavlink2.MAV_FRAME_GLOBAL_INT: False,
    mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT: True,
    mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: True,
}

#: ArduPlane's default WP_LOITER_RAD (m; positive = clockwise)
LOITER_RADIUS_DEFAULT_M = 60.0

#: REQUEST_DATA_STREAM groups (ArduPilot's STREAM_*_msgs), restricted to the messages shoal sends.
#: EXTENDED_SYS_STATE: its place in ArduPlane's tables was not confirmed from the source at hand;
#: shoal puts it with SYS_STATUS (both state messages at 1 Hz)
DATA_STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    mavlink2.MAV_DATA_STREAM_EXTENDED_STATUS: (mavlink2.MAVLINK_MSG_ID_SYS_STATUS, mavlink2.MAVLINK_MSG_ID_GPS_RAW_INT,
                                               mavlink2.MAVLINK_MSG_ID_MISSION_CURRENT,
                                               mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE),
    mavlink2.MAV_DATA_STREAM_POSITION: (mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
                                        mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    mavlink2.MAV_DATA_STREAM_EXTRA1: (mavlink2.MAVLINK_MSG_ID_ATTITUDE,),
    mavlink2.MAV_DATA_STREAM_EXTRA2: (mavlink2.MAVLINK_MSG_ID_VFR_HUD,),
    mavlink2.MAV_DATA_STREAM_EXTRA3: (mavlink2.MAVLINK_MSG_ID_SYSTEM_TIME,),
}
DATA_STREAM_GROUPS[mavlink2.MAV_DATA_STREAM_ALL] = tuple(
    m for group in list(DATA_STREAM_GROUPS.values()) for m in group)


# ------------------------------------------------------------------- health, identity
#: AUTOPILOT_VERSION capabilities: ArduPlane's (``GCS_MAVLINK_Plane::capabilities`` and the
#: common ``GCS_MAVLINK::capabilities``) that the simulated vehicle implements. Left out on
#: purpose: FTP, MISSION_FENCE, MISSION_RALLY, COMPASS_CALIBRATION, FLIGHT_TERMINATION,
#: SET_POSITION_TARGET_GLOBAL_INT (not implemented; a client would try them and wait). ArduPilot
#: encodes parameters by C cast (PARAM_ENCODE_C_CAST), not bytewise (PARAM_ENCODE_BYTEWISE)
CAPABILITIES = (mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT
                | mavlink2.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | mavlink2.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                | mavlink2.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST | mavlink2.MAV_PROTOCOL_CAPABILITY_MAVLINK2)

#: the sensors and controllers a flying ArduPlane with GPS, compass, barometer and airspeed
#: sensor reports present, enabled and healthy (``GCS::update_sensor_status_flags`` and
#: ``GCS_MAVLINK_Plane``'s ``update_vehicle_sensor_status_flags``)
SENSORS_ALL_HEALTHY = (
    mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink2.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE | mavlink2.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink2.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | mavlink2.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink2.MAV_SYS_STATUS_SENSOR_YAW_POSITION | mavlink2.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink2.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | mavlink2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink2.MAV_SYS_STATUS_AHRS)

#: ArduPlane's default ARMING_CHECK: 1 = all checks
ARMING_CHECK_ALL = 1


@dataclass(frozen=True)
class SensorFlags:
    """SYS_STATUS's three sensor bitmasks (MAV_SYS_STATUS_SENSOR bits)."""

    present: int
    enabled: int
    health: int


def sensor_flags(arming_check: int, armed: bool, prearm_ok: bool, fence_present: bool = False,
                 fence_enabled: bool = False, fence_breached: bool = False) -> SensorFlags:
    """SYS_STATUS bits as ArduPilot's ``GCS::update_sensor_status_flags`` sets them (module
    docstring): :data:`SENSORS_ALL_HEALTHY` all three; PREARM_CHECK present, enabled if
    ``arming_check`` is non-zero, healthy (when enabled) if armed or ``prearm_ok``; GEOFENCE
    present if ``fence_present``, enabled if also ``fence_enabled``, healthy unless a present
    fence is breached."""
    present = enabled = health = SENSORS_ALL_HEALTHY
    prearm = mavlink2.MAV_SYS_STATUS_PREARM_CHECK
    present |= prearm
    if arming_check:
        enabled |= prearm
        if armed or prearm_ok:
            health |= prearm
    fence = mavlink2.MAV_SYS_STATUS_GEOFENCE
    if fence_present:
        present |= fence
        if fence_enabled:
            enabled |= fence
    if not (fence_present and fence_breached):
        health |= fence
    return SensorFlags(present, enabled, health)


#: EXTENDED_SYS_STATE of a flying fixed wing (``GCS_MAVLINK_Plane::landed_state``)
VTOL_STATE = mavlink2.MAV_VTOL_STATE_UNDEFINED
LANDED_STATE_FLYING = mavlink2.MAV_LANDED_STATE_IN_AIR

#: MISSION_CURRENT of an ArduPlane whose mission holds home only
MISSION_STATE_EMPTY = mavlink2.MISSION_STATE_NO_MISSION


# ---------------------------------------------------------------------- parameters
@dataclass(frozen=True)
class ParamName:
    """An ArduPlane parameter under its names, newest first, each with the factor
    that turns its value into SI (radians, m/s)."""

    names: tuple[tuple[str, float], ...]

    @property
    def name(self) -> str:
        """The current (ArduPlane 4.4+) name."""
        return self.names[0][0]

    def to_si(self, name: str, value: float) -> float:
        for n, k in self.names:
            if n == name:
                return value * k
        raise KeyError(name)


MAV_SYSID = ParamName((("MAV_SYSID", 1.0), ("SYSID_THISMAV", 1.0)))
MAV_GCS_SYSID = ParamName((("MAV_GCS_SYSID", 1.0), ("SYSID_MYGCS", 1.0)))
WP_LOITER_RAD = ParamName((("WP_LOITER_RAD", 1.0),))
ROLL_LIMIT = ParamName((("ROLL_LIMIT_DEG", math.radians(1.0)), ("LIM_ROLL_CD", math.radians(0.01))))
AIRSPEED_CRUISE = ParamName((("AIRSPEED_CRUISE", 1.0), ("TRIM_ARSPD_CM", 0.01)))
AIRSPEED_MIN = ParamName((("AIRSPEED_MIN", 1.0), ("ARSPD_FBW_MIN", 1.0)))
AIRSPEED_MAX = ParamName((("AIRSPEED_MAX", 1.0), ("ARSPD_FBW_MAX", 1.0)))
ARMING_CHECK = ParamName((("ARMING_CHECK", 1.0),))
#: minimum ground speed, m/s (MAV_CMD_DO_CHANGE_SPEED type 1 sets it); 0 = off
MIN_GROUNDSPEED = ParamName((("MIN_GROUNDSPEED", 1.0), ("MIN_GNDSPD_CM", 0.01)))
#: RTL altitude above home, m (-1 = the altitude when RTL was entered); ArduPlane's default 100 m
RTL_ALTITUDE = ParamName((("RTL_ALTITUDE", 1.0), ("ALT_HOLD_RTL", 0.01)))
RTL_ALTITUDE_DEFAULT_M = 100.0
#: RTL loiter radius, m (0 = WP_LOITER_RAD; negative = counter-clockwise)
RTL_RADIUS = ParamName((("RTL_RADIUS", 1.0),))
