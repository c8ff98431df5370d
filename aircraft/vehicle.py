"""A simulated aircraft as a MAVLink vehicle: JSBSim + flight controller + an ArduPlane-like endpoint.

One :class:`Vehicle` owns one aircraft of a :class:`fdm.jsbsim_fleet.JsbsimFleet`
(its own one-aircraft fleet, or index ``i`` of a shared one) and one UDP port
(:class:`comms.mavlink_link.UdpLink`).  To a ground station or a companion it looks
like ArduPlane (the ArduPlane specifics are in :mod:`comms.ardupilot`):

* HEARTBEAT at 1 Hz: MAV_TYPE_FIXED_WING, MAV_AUTOPILOT_ARDUPILOTMEGA, ``custom_mode`` an
  ArduPlane mode number, ``base_mode`` as ArduPlane computes it (custom mode enabled,
  armed flag), ``system_status`` STANDBY / ACTIVE / CRITICAL (mode-change fallback active);
* SYS_STATUS, SYSTEM_TIME, ATTITUDE, GLOBAL_POSITION_INT, LOCAL_POSITION_NED, VFR_HUD,
  GPS_RAW_INT, EXTENDED_SYS_STATE (in air), MISSION_CURRENT at configurable rates, changed by
  MAV_CMD_SET_MESSAGE_INTERVAL or REQUEST_DATA_STREAM; SYSTEM_TIME's unix time is
  ``epoch_unix_s`` + the simulated time (by default the wall clock at the vehicle's start, so
  vehicles started on one machine and run in real time share one time base);
* what a ground station looks for (issue 15; the ArduPlane sources in :mod:`comms.ardupilot`):
  SYS_STATUS health bits as ArduPlane sets them (pre-arm present/enabled/healthy, the
  geofence bit healthy with no fence, so MAVProxy sees no breach and MAVSDK's
  ``health_all_ok`` holds); :attr:`Vehicle.home` -- where the vehicle started, at the origin's
  height -- as HOME_POSITION on MAV_CMD_REQUEST_MESSAGE(242), MAV_CMD_GET_HOME_POSITION or a
  message interval (like ArduPlane it does not stream it unasked); AUTOPILOT_VERSION with
  ArduPlane's capabilities (those implemented); the ``ARMING_CHECK``, ``MIN_GROUNDSPEED``,
  ``RTL_ALTITUDE`` and ``RTL_RADIUS`` parameters; the mission protocol (download: home as
  item 0; uploads refused with MAV_MISSION_DENIED); MAVLink FTP refused at once with a NAK;
* COMMAND_LONG / COMMAND_INT always answered by a COMMAND_ACK (UNSUPPORTED for a command
  it does not know, DENIED for bad parameters, FAILED when it cannot do it), SET_MODE
  answered like ArduPilot does (a COMMAND_ACK for "command" 11); a refusal is explained by a
  STATUSTEXT to the client that asked, once per client and reason (a client that asks again
  every few seconds gets an ACK each time, not a flood of texts);
* modes: GUIDED (bank from SET_ATTITUDE_TARGET), LOITER / CIRCLE (constant-bank circle),
  FBWA / FBWB / CRUISE (wings level), RTL (flies home at RTL_ALTITUDE and circles it at
  RTL_RADIUS, or WP_LOITER_RAD; also on MAV_CMD_NAV_RETURN_TO_LAUNCH), all holding height and
  airspeed;
* in GUIDED, SET_ATTITUDE_TARGET's roll (read from ``q`` the way ArduPlane reads it)
  becomes the bank command; pitch, yaw and thrust stay with the vehicle's own height and
  speed loops. MAV_CMD_DO_CHANGE_SPEED changes the airspeed setpoint (type 0) or, as
  ArduPlane does, the minimum ground speed (type 1: the airspeed is raised while the ground
  speed is below it),
  MAV_CMD_DO_CHANGE_ALTITUDE the altitude held (in every mode), MAV_CMD_DO_REPOSITION the
  guided point (in GUIDED, or switching to it with MAV_DO_REPOSITION_FLAGS_CHANGE_MODE);
* the attitude stream stopping in GUIDED (no target for ``guided_timeout_s``, 3 s, like
  ArduPlane), by default (:attr:`StreamLoss.GUIDED_POINT`) as ArduPlane does: the last
  roll is held for the timeout, then the vehicle stays in GUIDED, says nothing, and flies
  its own bank (:func:`guided_point_bank_rad`) to its *guided point* -- where GUIDED was
  entered, or the point of the last DO_REPOSITION -- and circles it at ``WP_LOITER_RAD``
  (60 m, clockwise); before the first target after entering GUIDED it does so at once.
  A new attitude target is followed at once. With :attr:`StreamLoss.MODE_CHANGE` (shoal's
  earlier behaviour, kept for the batch runs' link cuts) it instead flies wings level until
  the first target and, after the timeout, switches to ``fallback_mode`` (LOITER, or wings
  level reported as FBWB), says so in a STATUSTEXT and in the next HEARTBEAT (sent at once,
  ``system_status`` CRITICAL);
* PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET on the flight controller's
  parameters (:data:`CONTROLLER_GAIN_PARAMS` and a few ArduPlane-named ones, the system
  ids under both their ArduPlane 4.7 and older names);
* bad input (garbage, truncated frames, bad CRCs, messages for another system) is
  dropped and counted (:attr:`Vehicle.link_counters`, :attr:`Vehicle.counters`);
* MAVLink 2 signing as ArduPilot does it (:mod:`comms.mavlink_signing`): given a key
  (``signing_key_file``, a file holding the passphrase, MAVProxy's key derivation) the
  vehicle signs everything it sends and accepts only correctly signed frames with fresh
  timestamps (RADIO_STATUS and RADIO excepted, as ArduPilot); the rest is dropped and
  counted. SETUP_SIGNING sets, changes or (all-zero key, timestamp 0) removes the key
  while disarmed, and is refused while armed ("ERROR: Won't setup signing when armed",
  ArduPilot's ``GCS_MAVLINK::handle_setup_signing``); once a key is set it is accepted
  only signed with that key. The vehicle has one link, which it treats like ArduPilot's
  channels other than 0 (no unsigned exception for a "USB" channel); a key set by
  SETUP_SIGNING lives in memory only (ArduPilot keeps it in its storage).

Hardening (issue 14).  Every parameter has a safe range (:mod:`aircraft.param_ranges`,
ArduPlane's where it has an equivalent); a PARAM_SET outside it, non-finite, or breaking a
rule between gains is refused: PARAM_VALUE with the value in force and a STATUSTEXT.
STATUSTEXTs are rate-limited on the simulated clock (a burst of
:data:`STATUSTEXT_BURST`, then :data:`STATUSTEXT_RATE_HZ`; the rest counted in
``statustexts_suppressed``), so a flood of refused commands cannot become a flood of
answers. No input reaches a NaN flight state: the controller refuses non-finite
setpoints, commands and gains (:class:`fdm.flight_controller.ControllerInputError`);
after every step the vehicle checks its aircraft's state and, should it ever be
non-finite, restores the last finite one (a fresh trimmed JSBSim instance there, the
default gains, wings level), says so in a STATUSTEXT and counts it
(``nonfinite_recoveries``); an error in handling or telemetry is counted, never fatal.
The receive path has a per-tick budget (:class:`comms.mavlink_link.RxBudget`,
``VehicleConfig.rx_budget``; one tick = one simulated time step): in :meth:`serve_realtime`
reading, parsing and handling together take at most ``max_time_s`` of wall time (in
lockstep the datagram budgets alone apply, so that a run does not depend on the machine's
load), known peers and unknown
senders have separate datagram budgets, junk costs little, and :meth:`serve_realtime`
stops waiting on the socket once a tick's budget is spent, so floods slow neither the
simulated clock nor the telemetry.

Time.  The vehicle never reads a clock in :meth:`Vehicle.step`: ``step(dt_s)`` handles
every datagram already waiting (non-blocking), checks the guided timeout, advances the
aircraft by ``dt_s`` of simulated time and sends the telemetry that is due, all on
the simulated clock.  A caller can so run vehicle and companion in lockstep, faster
than real time.  :meth:`Vehicle.serve_realtime` is the loop that paces ``step`` to the
wall clock (the only place that sleeps); :class:`RealtimeThread` runs it in a
background thread for tests.  The one other clock read is the default SYSTEM_TIME epoch,
taken once when the vehicle is constructed (``VehicleConfig.epoch_unix_s`` fixes it). (The
receive budget times its own work with ``time.perf_counter``; that only counts in
:meth:`serve_realtime`, never in a lockstep run.)

Run one from the shell::

    python -m aircraft.vehicle --sysid 1 --port 14550
"""

from __future__ import annotations

import argparse
import dataclasses
import enum
import logging
import math
import select
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from aircraft import param_ranges as pr
from comms import ardupilot as ap
from comms.ardupilot import PlaneMode
from comms.errors import CommsError
from comms.frames import (
    course_enu_to_ned,
    course_ned_to_enu,
    enu_to_ned,
    euler_from_quat,
    ned_to_enu,
)
from comms.mavlink_link import LinkCounters, RxBudget, UdpLink, parse_host_port
from comms.mavlink_messages import (
    Attitude,
    AutopilotVersion,
    CommandAck,
    CommandInt,
    CommandLong,
    ExtendedSysState,
    FileTransferProtocol,
    GlobalPositionInt,
    GpsRawInt,
    Heartbeat,
    HomePosition,
    LocalPositionNed,
    MessageInterval,
    MissionAck,
    MissionClearAll,
    MissionCount,
    MissionCurrent,
    MissionItem,
    MissionItemInt,
    MissionRequest,
    MissionRequestInt,
    MissionRequestList,
    ParamRequestList,
    ParamRequestRead,
    ParamError,
    ParamSet,
    ParamValue,
    Received,
    RequestDataStream,
    SetAttitudeTarget,
    SetMode,
    SetupSigning,
    StatusText,
    SysStatus,
    SystemTime,
    VfrHud,
)
from comms.mavlink_signing import (
    NEW_STREAM_LAG,
    SigningConfig,
    SigningState,
    key_from_file,
)
from fdm.flight_controller import ControllerGains, ControllerInputError, FlightMode
from fdm.geo import GeoOrigin, enu_to_geodetic, geodetic_to_enu
from guidance import gvf, wind
from guidance.angles import wrap_2pi, wrap_pi
from guidance.fixedwing import bank_for_turn_rate
from guidance.units import FT_TO_M, G0_M_S2
from guidance.paths import Circle

log = logging.getLogger(__name__)

M = mavlink2

#: messages the vehicle streams, and their default rates (Hz); HEARTBEAT is 1 Hz like ArduPilot
DEFAULT_STREAM_RATES_HZ: tuple[tuple[int, float], ...] = (
    (M.MAVLINK_MSG_ID_HEARTBEAT, 1.0),
    (M.MAVLINK_MSG_ID_SYS_STATUS, 1.0),
    (M.MAVLINK_MSG_ID_SYSTEM_TIME, 1.0),
    (M.MAVLINK_MSG_ID_ATTITUDE, 10.0),
    (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 5.0),
    (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 5.0),
    (M.MAVLINK_MSG_ID_VFR_HUD, 4.0),
    (M.MAVLINK_MSG_ID_GPS_RAW_INT, 2.0),
    (M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1.0),
    (M.MAVLINK_MSG_ID_MISSION_CURRENT, 1.0),
    (M.MAVLINK_MSG_ID_HOME_POSITION, 0.0),  # on request (ArduPilot sends it when asked or home moves)
)
STREAMABLE = frozenset(m for m, _ in DEFAULT_STREAM_RATES_HZ)
MAX_STREAM_RATE_HZ = 100.0
#: STATUSTEXT rate limit, simulated clock: a burst of this many, then this rate
STATUSTEXT_BURST = 10
STATUSTEXT_RATE_HZ = 5.0
#: distinct (client, text) refusal explanations remembered, so that each is told a client once
REFUSALS_TOLD_MAX = 1024

#: flight software version in AUTOPILOT_VERSION (major, minor, patch), FIRMWARE_VERSION_TYPE_DEV
FLIGHT_SW_VERSION = (0, 1, 0)

#: FlightController gain -> parameter name (at most 16 characters; units as the field's name says).
#: Setting one replaces the controller's gains, which writes the changed JSBSim property
#: ``ap/gain/<field>`` of the autopilot system (fdm/flight_controller.py).
CONTROLLER_GAIN_PARAMS: dict[str, str] = {
    "roll_angle_p_1_s": "SH_RLL_ANG_P",
    "roll_rate_max_rad_s": "SH_RLL_RATE_MAX",
    "roll_rate_p_norm_per_rad_s": "SH_RLL_RATE_P",
    "roll_rate_ff_norm_per_rad_s": "SH_RLL_RATE_FF",
    "roll_rate_i_norm_per_rad": "SH_RLL_RATE_I",
    "roll_i_max_norm": "SH_RLL_IMAX",
    "yaw_rate_p_norm_per_rad_s": "SH_YAW_RATE_P",
    "lat_accel_p_norm_per_g": "SH_YAW_ACC_P",
    "lat_accel_i_norm_per_g_s": "SH_YAW_ACC_I",
    "yaw_i_max_norm": "SH_YAW_IMAX",
    "alt_p_1_s": "SH_ALT_P",
    "climb_rate_max_m_s": "SH_CLMB_MAX",
    "climb_p_rad_per_m_s": "SH_CLMB_P",
    "climb_i_rad_per_m": "SH_CLMB_I",
    "pitch_i_max_rad": "SH_CLMB_IMAX",
    "pitch_max_rad": "SH_PTCH_MAX",
    "pitch_min_rad": "SH_PTCH_MIN",
    "pitch_angle_p_1_s": "SH_PTCH_ANG_P",
    "pitch_rate_max_rad_s": "SH_PTCH_RATE_MAX",
    "pitch_rate_p_norm_per_rad_s": "SH_PTCH_RATE_P",
    "pitch_rate_i_norm_per_rad": "SH_PTCH_RATE_I",
    "elevator_i_max_norm": "SH_ELEV_IMAX",
    "speed_p_norm_per_m_s": "SH_SPD_P",
    "speed_i_norm_per_m": "SH_SPD_I",
    "throttle_min_norm": "SH_THR_MIN",
    "throttle_max_norm": "SH_THR_MAX",
    "scaling_speed_m_s": "SH_SCALING_SPD",
    "scaler_min": "SH_SCALER_MIN",
    "scaler_max": "SH_SCALER_MAX",
}


class VehicleError(CommsError):
    """A vehicle cannot be configured or started as asked."""


class StreamLoss(enum.Enum):
    """What the vehicle does in GUIDED when SET_ATTITUDE_TARGET stops for ``guided_timeout_s``.

    GUIDED_POINT: ArduPlane's behaviour (``ModeGuided::update``, ``Plane::calc_nav_roll``;
    :mod:`comms.ardupilot`): the last roll is held for the timeout, then the vehicle stays
    in GUIDED with no STATUSTEXT and no failsafe, and flies its own bank to the guided point
    and around it at the loiter radius; with no target yet since GUIDED was entered it does
    so at once. A new target is followed at once.
    MODE_CHANGE: shoal's earlier behaviour: wings level until the first target; after the
    timeout a switch to ``fallback_mode``, announced by STATUSTEXT and HEARTBEAT, with
    ``system_status`` CRITICAL (the failsafe) until a mode command.
    """

    GUIDED_POINT = "guided_point"
    MODE_CHANGE = "mode_change"


@dataclass(frozen=True)
class GuidedPoint:
    """The point GUIDED flies to and circles when it has no attitude target.

    ``east_m``, ``north_m``: ENU metres about the vehicle's origin. ``radius_m``: the loiter
    radius (positive = clockwise, as ArduPlane's WP_LOITER_RAD) set by MAV_CMD_DO_REPOSITION,
    or None for the vehicle's ``WP_LOITER_RAD``. Its altitude is the altitude the vehicle
    holds (:attr:`Vehicle.hold_altitude_m`).
    """

    east_m: float
    north_m: float
    radius_m: float | None = None


#: MIN_GROUNDSPEED's range, m/s: ArduPlane's parameter (m/s since 4.5) has no bound that means
#: anything for this airframe, so shoal bounds it at 40 m/s, well above AIRSPEED_MAX: the
#: airspeed target it raises is limited to AIRSPEED_MAX anyway
_MIN_GROUNDSPEED_RANGE = pr.ParamRange(0.0, 40.0, "m/s", "ArduPlane MIN_GROUNDSPEED; shoal: 0..40 m/s")
#: ARMING_CHECK's range (ArduPlane: a bitmask of checks, 1 = all)
_ARMING_CHECK_RANGE = pr.ParamRange(0.0, float(2**31 - 1), "bitmask", "ArduPlane ARMING_CHECK", integer=True)
#: RTL_ALTITUDE's range, m above home (-1 = keep the altitude RTL is entered at)
_RTL_ALTITUDE_RANGE = pr.ParamRange(-1.0, 1000.0, "m", "ArduPlane RTL_ALTITUDE (-1 = current)")
#: RTL_RADIUS's range, m (0 = WP_LOITER_RAD; ArduPlane: -32767..32767)
_RTL_RADIUS_RANGE = pr.ParamRange(-32767.0, 32767.0, "m", "ArduPlane RTL_RADIUS", integer=True)

#: GVF gains of the vehicle's own lateral law: the fixed-wing scenarios' ke (1) and kd (1/s)
GUIDED_POINT_KE = 1.0
GUIDED_POINT_KD_1_S = 1.0
#: bank the circle leaves for corrections: it is flown at a radius of at least
#: V^2 / (g tan(bank_limit - this)) (V = airspeed + wind speed)
GUIDED_POINT_BANK_MARGIN_RAD = math.radians(5.0)


def guided_point_bank_rad(pos_enu_m, vel_enu_m_s, airspeed_m_s: float, center_enu_m, radius_m: float,
                          bank_limit_rad: float, wind_enu_m_s=(0.0, 0.0)) -> float:
    """Bank (rad, right wing down positive) that flies to a point and circles it.

    The circle about ``center_enu_m`` of radius ``R = max(|radius_m|, V^2 / (g tan(b)))``,
    ``V = airspeed_m_s + |wind|``, ``b = max(bank_limit_rad - 5 deg, bank_limit_rad / 2)``
    (a circle the aircraft can hold with bank to spare), is the path
    ``phi = |p - c|^2 / R^2 - 1`` of :mod:`guidance.gvf`, flown clockwise for ``radius_m > 0``
    (sigma = sign(radius_m)) with k_e = 1 and k_d = 1/s: from far away the field points at
    the centre, near the circle along it. Its course rate is turned into a heading rate for
    the wind (:func:`guidance.wind.heading_rate`) and into the coordinated-turn bank at
    ``airspeed_m_s``, clipped to +-``bank_limit_rad``
    (:func:`guidance.fixedwing.bank_for_turn_rate`).

    Parameters
    ----------
    pos_enu_m, vel_enu_m_s : the aircraft's horizontal position (m) and ground velocity (m/s), ENU.
    airspeed_m_s : true airspeed.
    center_enu_m : the point, ENU metres.
    radius_m : loiter radius, positive = clockwise, non-zero.
    bank_limit_rad : the roll limit.
    wind_enu_m_s : horizontal wind (east, north).
    """
    wind_xy = np.asarray(wind_enu_m_s, dtype=float)[:2]
    orbit_bank = max(bank_limit_rad - GUIDED_POINT_BANK_MARGIN_RAD, 0.5 * bank_limit_rad)
    v_max = float(airspeed_m_s) + float(np.hypot(*wind_xy))
    r = max(abs(float(radius_m)), v_max * v_max / (G0_M_S2 * math.tan(orbit_bank)))
    vel = np.asarray(vel_enu_m_s, dtype=float)[:2]
    course = math.atan2(vel[1], vel[0])
    course_rate = gvf.omega_ref(Circle(r, center=(float(center_enu_m[0]), float(center_enu_m[1]))),
                                np.asarray(pos_enu_m, dtype=float)[:2], course, float(np.hypot(*vel)),
                                GUIDED_POINT_KE, GUIDED_POINT_KD_1_S, 1.0 if radius_m > 0 else -1.0)
    heading_rate = wind.heading_rate(course_rate, vel, wind_xy) if wind_xy.any() else course_rate
    return float(bank_for_turn_rate(heading_rate, airspeed_m_s, bank_limit_rad))


@dataclass(frozen=True)
class VehicleConfig:
    """One simulated MAVLink vehicle.

    Parameters
    ----------
    sysid : MAVLink system id (1..255); the component id is 1 (autopilot).
    host, port : UDP address the vehicle binds (port 0 = any free port).
    gcs : fixed addresses that always get the telemetry (like SITL's ``--out``); anyone
        who sends the vehicle a valid MAVLink frame gets it too.
    origin_lat_deg, origin_lon_deg, origin_h_m : geodetic origin of the local ENU frame; the
        vehicle's home (:class:`Home`) is the start position at the origin's height, so
        ``relative_alt`` is the height above the origin.
    pos_enu_m : initial position, ENU metres (x east, y north).
    course_rad : initial course, counter-clockwise from east.
    alt_m : altitude held at the start, metres above the origin.
    alt_min_m, alt_max_m : the altitudes (above the origin) DO_CHANGE_ALTITUDE, DO_REPOSITION
        and SH_ALT_MSL_M may ask for; the start altitude is the caller's and not bound by them.
    airspeed_m_s : true-airspeed setpoint; ``airspeed_min_m_s``/``max`` bound DO_CHANGE_SPEED.
    bank_limit_rad : bank limit (the ArduPlane ROLL_LIMIT_DEG parameter).
    loiter_bank_rad : bank flown in LOITER / CIRCLE, positive = clockwise.
    loiter_radius_m : radius of the circle about the guided point (ArduPlane's WP_LOITER_RAD,
        default 60 m), positive = clockwise.
    fdm_rate_hz, controller_rate_hz : JSBSim and autopilot rates.
    guided_timeout_s : attitude-target silence in GUIDED before ``stream_loss`` acts.
    stream_loss : :class:`StreamLoss`: GUIDED_POINT (ArduPlane's, the default) or MODE_CHANGE.
    fallback_mode : the mode of MODE_CHANGE: LOITER or WINGS_LEVEL.
    gcs_sysid : the ground station's system id (MAV_GCS_SYSID / SYSID_MYGCS); stored and
        reported only (the simulated vehicle has no GCS failsafe).
    epoch_unix_s : Unix time (s) of simulated time 0, for SYSTEM_TIME; None = the wall
        clock (``time.time()``) when the vehicle is constructed (less the simulated time a
        shared fleet has already flown), so that vehicles run in real time on one machine
        agree. Give a fixed value where a run must be deterministic.
    start_mode : ArduPlane mode at start (one of :data:`comms.ardupilot.FLOWN_MODES`).
    start_armed : the simulation starts in the air, so armed by default; a disarmed
        vehicle's motor is off (throttle held at zero).
    stream_rates_hz : ``(message id, Hz)`` of the streamed messages (0 = off).
    realtime_step_s : step of :meth:`Vehicle.serve_realtime` (whole FDM steps).
    wind_enu_m_s : constant wind (east, north, up).
    signing_key_file : a file (mode 0600) holding the MAVLink 2 signing passphrase; the key
        is SHA-256 of it (MAVProxy's ``signing setup``). None: no key until a SETUP_SIGNING.
    rx_budget : the receive path's per-step budget (:class:`comms.mavlink_link.RxBudget`).
    """

    sysid: int = 1
    host: str = "127.0.0.1"
    port: int = 14550
    gcs: tuple[tuple[str, int], ...] = ()
    origin_lat_deg: float = 47.0
    origin_lon_deg: float = 8.0
    origin_h_m: float = 0.0
    pos_enu_m: tuple[float, float] = (0.0, 0.0)
    course_rad: float = 0.0
    alt_m: float = 100.0
    alt_min_m: float = 20.0
    alt_max_m: float = 1000.0
    airspeed_m_s: float = 22.0
    airspeed_min_m_s: float = 16.0
    airspeed_max_m_s: float = 28.0
    bank_limit_rad: float = math.radians(45.0)
    loiter_bank_rad: float = math.radians(20.0)
    loiter_radius_m: float = ap.LOITER_RADIUS_DEFAULT_M
    fdm_rate_hz: float = 120.0
    controller_rate_hz: float | None = None
    guided_timeout_s: float = ap.GUIDED_ATTITUDE_TIMEOUT_S
    stream_loss: StreamLoss = StreamLoss.GUIDED_POINT
    fallback_mode: FlightMode = FlightMode.LOITER
    gcs_sysid: int = ap.GCS_SYSID_DEFAULT
    epoch_unix_s: float | None = None
    start_mode: PlaneMode = PlaneMode.FLY_BY_WIRE_B
    start_armed: bool = True
    stream_rates_hz: tuple[tuple[int, float], ...] = DEFAULT_STREAM_RATES_HZ
    realtime_step_s: float = 1.0 / 60.0
    wind_enu_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    signing_key_file: Path | None = None  # MAVLink 2 signing: a file holding the passphrase
    rx_budget: RxBudget = RxBudget()

    def __post_init__(self) -> None:
        def bad(name: str, why: str):
            raise VehicleError(f"VehicleConfig.{name}: {why} (got {getattr(self, name)!r})")

        if not 1 <= int(self.sysid) <= 255:
            bad("sysid", "must be 1..255")
        if not 1 <= int(self.gcs_sysid) <= 255:
            bad("gcs_sysid", "must be 1..255")
        if not 0 <= int(self.port) <= 65535:
            bad("port", "must be 0..65535")
        for name in ("origin_lat_deg", "origin_lon_deg", "origin_h_m", "course_rad", "alt_m", "alt_min_m",
                     "alt_max_m", "airspeed_m_s", "bank_limit_rad", "loiter_bank_rad", "loiter_radius_m",
                     "guided_timeout_s"):
            if not math.isfinite(float(getattr(self, name))):
                bad(name, "must be finite")
        if not self.alt_min_m < self.alt_max_m:
            bad("alt_min_m", "must be below alt_max_m")
        if not abs(self.loiter_radius_m) >= 1.0:
            bad("loiter_radius_m", "must be at least 1 m in size (negative = counter-clockwise)")
        if not isinstance(self.stream_loss, StreamLoss):
            bad("stream_loss", "must be StreamLoss.GUIDED_POINT or StreamLoss.MODE_CHANGE")
        if self.epoch_unix_s is not None and not (math.isfinite(self.epoch_unix_s) and self.epoch_unix_s >= 0.0):
            bad("epoch_unix_s", "must be a finite Unix time >= 0, or None for the wall clock")
        if not 0.0 < self.airspeed_min_m_s <= self.airspeed_m_s <= self.airspeed_max_m_s:
            bad("airspeed_m_s", "need 0 < airspeed_min_m_s <= airspeed_m_s <= airspeed_max_m_s")
        if not math.radians(5.0) <= self.bank_limit_rad <= math.radians(75.0):
            bad("bank_limit_rad", "must be within 5..75 degrees")
        if abs(self.loiter_bank_rad) > self.bank_limit_rad:
            bad("loiter_bank_rad", "must not exceed bank_limit_rad")
        if not self.guided_timeout_s > 0.0:
            bad("guided_timeout_s", "must be positive")
        if not isinstance(self.rx_budget, RxBudget):
            bad("rx_budget", "must be a comms.mavlink_link.RxBudget")
        if self.fallback_mode not in (FlightMode.LOITER, FlightMode.WINGS_LEVEL):
            bad("fallback_mode", "must be FlightMode.LOITER or FlightMode.WINGS_LEVEL")
        if PlaneMode(self.start_mode) not in ap.FLOWN_MODES:
            bad("start_mode", f"must be one of {[m.name for m in ap.FLOWN_MODES]}")
        for msg_id, hz in self.stream_rates_hz:
            if msg_id not in STREAMABLE:
                bad("stream_rates_hz", f"message id {msg_id} is not streamed by the vehicle")
            if not 0.0 <= hz <= MAX_STREAM_RATE_HZ:
                bad("stream_rates_hz", f"rate of message {msg_id} must be 0..{MAX_STREAM_RATE_HZ} Hz")
        n = self.realtime_step_s * self.fdm_rate_hz
        if not (n >= 1.0 - 1e-9 and abs(n - round(n)) < 1e-6):
            bad("realtime_step_s", f"must be a whole number of FDM steps (1/{self.fdm_rate_hz:g} s)")


@dataclass
class VehicleCounters:
    """What the vehicle did with the messages that reached it (the link counts the bytes).

    ``wrong_target``: addressed to another system or component, dropped.
    ``commands_rejected``: answered with a result other than ACCEPTED.
    ``attitude_targets_ignored``: not in GUIDED, or no roll in the type mask (ArduPlane
    ignores those too); ``attitude_targets_malformed``: a zero or non-finite quaternion.
    ``handler_errors``: a message whose handling raised (a bug; the vehicle flies on);
    ``publish_errors``: telemetry that could not be built or sent (likewise).
    ``controller_refused``: a non-finite command the controller refused.
    ``nonfinite_recoveries``: steps after which the aircraft's state was not finite and the
    last finite one was restored. ``statustexts_suppressed``: over the STATUSTEXT rate;
    ``statustexts_repeated``: a refusal already explained to that client, not told again.
    ``missions_refused``: mission uploads (MISSION_COUNT) answered MAV_MISSION_DENIED.
    ``stream_losses``: times the guided timeout acted (GUIDED without an attitude target for
    ``guided_timeout_s``, either :class:`StreamLoss`); ``fallbacks``: the mode changes it made
    (MODE_CHANGE).
    Signing (frames the link refused, copied from its :class:`comms.mavlink_signing.SigningCounters`
    at every :meth:`Vehicle.service`): ``signed_rx`` correctly signed frames accepted,
    ``unsigned_refused``, ``bad_signature``, ``replayed`` (replayed, reordered or stale
    timestamps, and new streams past the 16 kept); ``setup_signing_accepted`` /
    ``setup_signing_refused`` SETUP_SIGNING messages.
    """

    messages_rx: int = 0
    wrong_target: int = 0
    gcs_heartbeats_rx: int = 0
    commands_rx: int = 0
    commands_accepted: int = 0
    commands_rejected: int = 0
    attitude_targets_rx: int = 0
    attitude_targets_applied: int = 0
    attitude_targets_ignored: int = 0
    attitude_targets_malformed: int = 0
    param_values_sent: int = 0
    param_errors_sent: int = 0
    ftp_replies_ignored: int = 0
    param_sets_applied: int = 0
    param_sets_rejected: int = 0
    param_unknown: int = 0
    mode_changes: int = 0
    stream_losses: int = 0
    fallbacks: int = 0
    statustexts_sent: int = 0
    statustexts_suppressed: int = 0
    statustexts_repeated: int = 0
    missions_refused: int = 0
    handler_errors: int = 0
    signed_rx: int = 0
    unsigned_refused: int = 0
    bad_signature: int = 0
    replayed: int = 0
    setup_signing_accepted: int = 0
    setup_signing_refused: int = 0
    publish_errors: int = 0
    controller_refused: int = 0
    nonfinite_recoveries: int = 0

    def snapshot(self) -> "VehicleCounters":
        return dataclasses.replace(self)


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


@dataclass(frozen=True)
class Home:
    """The vehicle's home: where it started, at the origin's height (so GLOBAL_POSITION_INT's
    ``relative_alt`` is the height above it, as ArduPlane's is above home).

    ``lat_deg``, ``lon_deg``, ``alt_msl_m``: geodetic; ``east_m``, ``north_m``, ``up_m``: the same
    point in the vehicle's local ENU frame (about the origin; ``up_m`` is 0).
    """

    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    east_m: float
    north_m: float
    up_m: float = 0.0


@dataclass
class _Param:
    name: str
    get: Callable[[], float]
    set: Callable[[float], str | None] | None  # returns an error text, or None when applied
    param_type: int = M.MAV_PARAM_TYPE_REAL32


def _finite(*xs: float) -> bool:
    return all(math.isfinite(x) for x in xs)


def _as_int(x: float) -> int | None:
    """``x`` as an int if it is a finite whole number, else None."""
    if not math.isfinite(x) or x != math.floor(x):
        return None
    return int(x)


class Vehicle:
    """A simulated ArduPlane-like MAVLink vehicle (see the module docstring).

    Parameters
    ----------
    config : :class:`VehicleConfig`.
    fleet : a :class:`fdm.jsbsim_fleet.JsbsimFleet` to fly aircraft ``index`` of. When
        None (the default) the vehicle makes its own one-aircraft fleet from ``config``
        and :meth:`step` steps it; with a shared fleet the caller steps the fleet and
        calls :meth:`service` before and :meth:`publish` after.
    """

    def __init__(self, config: VehicleConfig, fleet=None, index: int = 0) -> None:
        self.config = config
        self.counters = VehicleCounters()
        self._owns_fleet = fleet is None
        if fleet is None:
            from fdm.jsbsim_fleet import JsbsimFleet  # JSBSim only where it is needed

            fleet = JsbsimFleet(
                config.origin_lat_deg, config.origin_lon_deg, [list(config.pos_enu_m)], config.course_rad,
                config.airspeed_m_s, config.alt_m, bank_limit_rad=config.bank_limit_rad,
                fdm_rate_hz=config.fdm_rate_hz, wind_enu_m_s=config.wind_enu_m_s,
                origin_h_m=config.origin_h_m, controller_rate_hz=config.controller_rate_hz)
        self.fleet = fleet
        self.index = int(index)
        try:
            self._ctrl = fleet.controllers[self.index]
            if self._ctrl is None:
                raise VehicleError(f"aircraft {self.index} of the fleet is parked; launch it first")
            self._ctrl.loiter_bank_rad = float(config.loiter_bank_rad)
            self._user_gains: ControllerGains = self._ctrl.gains
            self._attach_jsbsim(fleet.fdms[self.index])
            #: the signing state, kept across SETUP_SIGNING (its counters add up); the link
            #: signs and checks while ``self.link.signing`` is it, not at all while None
            self._signing: SigningState | None = None
            if config.signing_key_file is not None:
                try:
                    key = key_from_file(config.signing_key_file)
                except CommsError as exc:
                    raise VehicleError(str(exc)) from None
                self._signing = SigningState(SigningConfig(key))
            self.link = UdpLink((config.host, int(config.port)), src_system=int(config.sysid),
                                src_component=ap.AUTOPILOT_COMPONENT, remotes=tuple(config.gcs),
                                signing=self._signing,
                                rx_budget=config.rx_budget)
            self.link.auto_tick = False  # one budget per step (begin_tick in service)
            self.link.enforce_time = False  # wall time counts in serve_realtime only (lockstep stays deterministic)
        except Exception:
            if self._owns_fleet:
                fleet.close()
            raise
        self.sysid = int(config.sysid)
        self.compid = ap.AUTOPILOT_COMPONENT
        self.airspeed_min_m_s = float(config.airspeed_min_m_s)
        self.airspeed_max_m_s = float(config.airspeed_max_m_s)
        self.guided_timeout_s = float(config.guided_timeout_s)
        self.stream_loss = StreamLoss(config.stream_loss)
        self.fallback_mode = FlightMode(config.fallback_mode)
        self.loiter_radius_m = float(config.loiter_radius_m)
        self.gcs_sysid = int(config.gcs_sysid)
        self._airspeed_default = float(config.airspeed_m_s)
        #: the airspeed asked for (AIRSPEED_CRUISE, DO_CHANGE_SPEED type 0); the controller's
        #: setpoint is this, raised by a minimum ground speed (:meth:`_update_speed_target`)
        self.cruise_airspeed_m_s = float(config.airspeed_m_s)
        #: MIN_GROUNDSPEED (m/s, 0 = off), set by DO_CHANGE_SPEED type 1 as ArduPlane does
        self.min_groundspeed_m_s = 0.0
        #: ARMING_CHECK (ArduPlane's bitmask; 1 = all checks, 0 = none)
        self.arming_check = ap.ARMING_CHECK_ALL
        #: RTL_ALTITUDE (m above home, -1 = keep the altitude) and RTL_RADIUS (m, 0 = WP_LOITER_RAD)
        self.rtl_altitude_m = ap.RTL_ALTITUDE_DEFAULT_M
        self.rtl_radius_m = 0.0
        self._origin = GeoOrigin(config.origin_lat_deg, config.origin_lon_deg, config.origin_h_m)
        st0 = fleet.state()
        #: the fleet's state as of the last publish, set by the thread flying the vehicle: what
        #: another thread reads (the command line's status line), never the fleet itself,
        #: whose state is rebuilt lazily by the flying thread
        self.last_state = st0
        e0, n0 = (float(v) for v in st0.pos_m[self.index])
        lat0, lon0, _ = enu_to_geodetic(e0, n0, 0.0, self._origin)
        #: home: where the aircraft was when the vehicle was made, at the origin's height
        self.home = Home(float(lat0), float(lon0), float(config.origin_h_m), e0, n0)
        #: (client address, text) of refusals already explained to that client
        self._refusals_told: set[tuple] = set()

        self._intervals: dict[int, float | None] = {}
        self._next_due: dict[int, float] = {}
        self._default_interval: dict[int, float | None] = {}
        for msg_id, hz in config.stream_rates_hz:
            iv = None if hz <= 0.0 else 1.0 / hz
            self._default_interval[msg_id] = iv
            self._intervals[msg_id] = iv
            self._next_due[msg_id] = 0.0

        self.plane_mode = PlaneMode.INITIALISING
        self.armed = False
        self.failsafe = False
        self._guided_since_s = 0.0
        self._last_target_s: float | None = None
        #: where GUIDED flies without attitude targets (set on entering GUIDED and by DO_REPOSITION)
        self.guided_point = GuidedPoint(*(float(v) for v in config.pos_enu_m))
        #: True while the vehicle flies its own bank: in GUIDED to and around the guided point,
        #: in RTL to and around home
        self.navigating = False
        self._load_frac = 0.0
        self.realtime_overruns = 0
        #: optional hook ``f(bank_rad, now_s)`` called when an attitude target is applied
        #: (the MAVLink-in-the-loop runner measures command latency with it)
        self.on_attitude_target = None
        self._closed = False
        self._st_tokens = float(STATUSTEXT_BURST)
        self._st_time_s = 0.0
        self._tick_started_s: float | None = None
        self._last_good: tuple | None = None  # (x, y, course_rad) of the last finite state
        self._default_gains = self._user_gains
        self._params = self._build_params()
        self._param_index = {p.name: i for i, p in enumerate(self._params)}
        self._set_armed(bool(config.start_armed), announce=False)
        self._enter_mode(PlaneMode(config.start_mode), failsafe=False, announce=False)
        #: Unix time of simulated time 0 (SYSTEM_TIME). The wall clock is read last, as the
        #: simulated clock can start, less the simulated time a shared fleet has flown already
        self.epoch_unix_s = float(time.time() - self.time_s if config.epoch_unix_s is None
                                  else config.epoch_unix_s)

    # ------------------------------------------------------------------ clock
    @property
    def time_s(self) -> float:
        """Simulated time since the vehicle started (its ``time_boot``)."""
        return float(self.fleet.sim_time_s)

    @property
    def address(self) -> tuple[str, int]:
        """The UDP ``(host, port)`` the vehicle listens on."""
        return self.link.address

    @property
    def link_counters(self) -> LinkCounters:
        return self.link.counters

    @property
    def flight_mode(self) -> FlightMode:
        return self._ctrl.mode

    @property
    def bank_command_rad(self) -> float:
        return float(self._ctrl.bank_cmd_rad)

    @property
    def unix_time_s(self) -> float:
        """The vehicle's UTC clock: ``epoch_unix_s`` + the simulated time (SYSTEM_TIME)."""
        return self.epoch_unix_s + self.time_s

    @property
    def hold_altitude_m(self) -> float:
        """The altitude the vehicle holds, metres above the origin (home)."""
        return float(self._ctrl.altitude_sp_m) - self.config.origin_h_m

    def _set_hold_altitude(self, up_m: float) -> None:
        self._ctrl.altitude_sp_m = float(up_m) + self.config.origin_h_m

    def _altitude_error(self, up_m: float) -> str | None:
        lo, hi = self.config.alt_min_m, self.config.alt_max_m
        if not (math.isfinite(up_m) and lo <= up_m <= hi):
            return f"{up_m:g} m outside {lo:g}..{hi:g} m above home"
        return None

    # ------------------------------------------------------------------- step
    def step(self, dt_s: float) -> None:
        """Handle waiting datagrams, check timeouts, fly ``dt_s`` of simulated time, send due telemetry.

        Only for a vehicle that owns its fleet (the default)."""
        if not self._owns_fleet:
            raise VehicleError("this vehicle flies a shared fleet: call service(), step the fleet, then publish()")
        self.service(self.time_s)
        self.fleet.step(dt_s)
        self.publish(self.time_s)

    def service(self, now_s: float) -> None:
        """Handle the datagrams waiting on the socket (non-blocking, within the tick's budget),
        check the guided timeout and, while navigating to the guided point, set the bank for it.

        The first call at a new simulated time starts a new tick of the receive budget."""
        if self._tick_started_s != now_s:
            self._tick_started_s = now_s
            self.link.begin_tick()
        t0 = time.perf_counter()
        for r in self.link.poll():
            self.counters.messages_rx += 1
            try:
                self._handle(r, now_s)
            except ControllerInputError:
                self.counters.controller_refused += 1
            except Exception:  # a bug must not take the aircraft down: count it and fly on
                self.counters.handler_errors += 1
                log.exception("vehicle %d: error handling %r", self.sysid, r.msg)
        self._count_signing()
        self.link.charge(time.perf_counter() - t0)
        try:
            self._update_guided(now_s)
            self._update_speed_target()
        except ControllerInputError:
            self.counters.controller_refused += 1

    def publish(self, now_s: float) -> None:
        """Check the aircraft's state (restoring the last finite one should it not be finite),
        then send every streamed message that is due at ``now_s``."""
        self._check_finite()
        self.last_state = self.fleet.state()
        eps = 1e-9
        for msg_id, iv in self._intervals.items():
            if iv is None:
                continue
            due = self._next_due[msg_id]
            if now_s + eps >= due:
                try:
                    self._send_message(msg_id, now_s)
                except Exception:  # never a dead vehicle over one message
                    self.counters.publish_errors += 1
                    log.exception("vehicle %d: error sending message %d", self.sysid, msg_id)
                due += iv
                self._next_due[msg_id] = due if due > now_s + eps else now_s + iv

    # ------------------------------------------------------------- recovery
    def state_finite(self) -> bool:
        """True while the aircraft's state (position, speeds, attitude) and its controller's
        loops are finite."""
        col = self.fleet.block[:, self.index]
        if not np.isfinite(col).all():
            return False
        return bool(self._ctrl.state_finite() and math.isfinite(self._rd_theta()) and math.isfinite(self._rd_psi()))

    def _check_finite(self) -> None:
        # the aircraft's state only, cheap enough for every step: non-finite loops show in it
        # one step later
        col = self.fleet.block[:, self.index]
        if np.isfinite(col).all() and math.isfinite(self._rd_theta()):
            st = self.fleet.state()
            x, y = (float(v) for v in st.pos_m[self.index])
            self._last_good = (x, y, float(st.course_rad[self.index]))
            return
        self._recover()

    def _recover(self) -> None:
        """The state is not finite: a fresh trimmed aircraft at the last finite position and
        course, at the altitude and airspeed held, wings level, the default gains; said in a
        STATUSTEXT, counted. (The controller's guards should make this unreachable.)"""
        self.counters.nonfinite_recoveries += 1
        ctrl = self._ctrl
        hold_up = self.hold_altitude_m if math.isfinite(ctrl.altitude_sp_m) else float(self.config.alt_m)
        airspeed = ctrl.airspeed_sp_m_s if math.isfinite(ctrl.airspeed_sp_m_s) else self._airspeed_default
        bank_limit = ctrl.bank_limit_rad
        loiter_bank = ctrl.loiter_bank_rad
        x, y, course = self._last_good if self._last_good is not None else (*self.config.pos_enu_m,
                                                                           self.config.course_rad)
        fleet, i = self.fleet, self.index
        fleet.restart(i, (x, y), course, hold_up, airspeed)
        self._ctrl = fleet.controllers[i]
        self._attach_jsbsim(fleet.fdms[i])
        self._user_gains = self._default_gains
        self._ctrl.bank_limit_rad = bank_limit
        self._ctrl.loiter_bank_rad = loiter_bank
        self._ctrl.airspeed_sp_m_s = airspeed
        self._set_hold_altitude(hold_up)
        self._set_armed(self.armed, announce=False)
        self._enter_mode(self.plane_mode, failsafe=self.failsafe, announce=False)
        self._ctrl.set_bank_command(0.0)
        log.warning("vehicle %d: non-finite state: restored at (%.0f, %.0f) m, default gains", self.sysid, x, y)
        self._statustext(M.MAV_SEVERITY_CRITICAL, "Non-finite state: aircraft reset, default gains")

    # -------------------------------------------------------------- realtime
    def serve_realtime(self, stop: threading.Event | None = None, duration_s: float | None = None) -> None:
        """Run :meth:`step` paced to the wall clock until ``stop`` is set or ``duration_s`` has passed.

        Between steps it waits on the socket, so commands are answered without waiting
        for the next step. If the simulation falls more than 1 s behind the wall clock it
        stops catching up and carries on from now (``realtime_overruns`` counts it).
        """
        step_s = self.config.realtime_step_s
        self.link.enforce_time = True
        try:
            self._serve_realtime(step_s, stop, duration_s)
        finally:
            self.link.enforce_time = False

    def _serve_realtime(self, step_s: float, stop: threading.Event | None, duration_s: float | None) -> None:
        t_start = t_wall0 = time.monotonic()
        t_sim0 = self.time_s
        busy = 0.0
        while not (stop is not None and stop.is_set()):
            now_wall = time.monotonic()
            if duration_s is not None and now_wall - t_start >= duration_s:
                break
            behind = (now_wall - t_wall0) - (self.time_s - t_sim0)
            if behind > 1.0:
                self.realtime_overruns += 1
                t_wall0 = now_wall - (self.time_s - t_sim0)
                behind = 0.0
            if behind >= step_s:
                t_busy = time.monotonic()
                self.step(step_s)
                busy += time.monotonic() - t_busy
                elapsed = time.monotonic() - t_start
                self._load_frac = min(1.0, busy / elapsed) if elapsed > 0 else 0.0
                continue
            if self.link.budget_spent:  # this step's receive budget is used up: wait for the next step
                time.sleep(max(0.0, step_s - behind))
                continue
            try:
                ready, _, _ = select.select([self.link], [], [], step_s - behind)
            except (OSError, ValueError):  # socket closed under us
                break
            if ready:
                self.service(self.time_s)

    # --------------------------------------------------------------- lifetime
    def close(self) -> None:
        """Close the socket and (if owned) the fleet."""
        if self._closed:
            return
        self._closed = True
        self.link.close()
        if self._owns_fleet:
            self.fleet.close()

    def __enter__(self) -> "Vehicle":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---------------------------------------------------------- mode / arming
    def _enter_mode(self, mode: PlaneMode, failsafe: bool, announce: bool = True) -> None:
        fm = ap.FLOWN_MODES[mode]
        changed = mode != self.plane_mode
        self.plane_mode = mode
        self.failsafe = failsafe
        if mode is PlaneMode.RTL:
            # ArduPlane's ModeRTL::_enter / Plane::do_RTL: home, at RTL_ALTITUDE (-1: as is),
            # circled at RTL_RADIUS (0: WP_LOITER_RAD)
            self.navigating = True
            up = self.home.up_m + self.rtl_altitude_m
            if self.rtl_altitude_m >= 0.0 and self._altitude_error(up) is None:
                self._set_hold_altitude(up)
        elif mode is PlaneMode.GUIDED and (changed or self._ctrl.mode is not FlightMode.GUIDED):
            # entering GUIDED (ArduPlane: ModeGuided::_enter): the guided point is here, at
            # WP_LOITER_RAD; no attitude target yet
            self._guided_since_s = self.time_s
            self._last_target_s = None
            x, y = (float(v) for v in self.fleet.state().pos_m[self.index])
            self.guided_point = GuidedPoint(x, y)
            # ArduPlane navigates until the first target; MODE_CHANGE flies wings level
            self.navigating = self.stream_loss is StreamLoss.GUIDED_POINT
            self._ctrl.set_bank_command(0.0)
        elif mode is not PlaneMode.GUIDED:
            self.navigating = False
        self.fleet.set_mode(fm, self.index)
        if mode is PlaneMode.RTL:
            self._ctrl.set_bank_command(self._rtl_bank())
        if changed and announce:  # a change after the start: counted, and told at once
            self.counters.mode_changes += 1
            self._send_message(M.MAVLINK_MSG_ID_HEARTBEAT, self.time_s)

    def _set_armed(self, armed: bool, announce: bool = True) -> None:
        self.armed = armed
        g = self._user_gains
        self._ctrl.gains = g if armed else dataclasses.replace(g, throttle_min_norm=0.0, throttle_max_norm=0.0)
        if announce:
            self._statustext(M.MAV_SEVERITY_INFO, "Armed" if armed else "Disarmed: motor off")
            self._send_message(M.MAVLINK_MSG_ID_HEARTBEAT, self.time_s)

    def _update_guided(self, now_s: float) -> None:
        """In GUIDED: act on an attitude stream silent for ``guided_timeout_s`` (see
        :class:`StreamLoss`), and while navigating set the bank for the guided point; in RTL
        set the bank that flies home and circles it."""
        if self.plane_mode is PlaneMode.RTL:
            self._ctrl.set_bank_command(self._rtl_bank())
            return
        if self.plane_mode is not PlaneMode.GUIDED:
            return
        if self.stream_loss is StreamLoss.MODE_CHANGE:
            last = self._guided_since_s if self._last_target_s is None else max(self._last_target_s,
                                                                                self._guided_since_s)
            if now_s - last > self.guided_timeout_s:
                fb = ap.REPORTED_MODE[self.fallback_mode]
                self.counters.stream_losses += 1
                self.counters.fallbacks += 1
                self._statustext(M.MAV_SEVERITY_WARNING,
                                 f"Guided attitude timeout {self.guided_timeout_s:.1f}s: {fb.name}")
                self._enter_mode(fb, failsafe=True)
            return
        if not self.navigating and self._last_target_s is not None \
                and now_s - self._last_target_s > self.guided_timeout_s:
            self.navigating = True  # ArduPlane: no mode change, no STATUSTEXT
            self.counters.stream_losses += 1
            log.info("vehicle %d: no attitude target for %.1f s: back to the guided point", self.sysid,
                     self.guided_timeout_s)
        if self.navigating:
            self._ctrl.set_bank_command(self._guided_point_bank())

    def _guided_point_bank(self) -> float:
        gp = self.guided_point
        radius = self.loiter_radius_m if gp.radius_m is None else gp.radius_m
        return self._bank_about(gp.east_m, gp.north_m, radius)

    @property
    def rtl_loiter_radius_m(self) -> float:
        """The radius RTL circles home at: RTL_RADIUS, or WP_LOITER_RAD when it is 0 (positive = clockwise)."""
        return self.rtl_radius_m if self.rtl_radius_m != 0.0 else self.loiter_radius_m

    def _rtl_bank(self) -> float:
        return self._bank_about(self.home.east_m, self.home.north_m, self.rtl_loiter_radius_m)

    def _bank_about(self, east_m: float, north_m: float, radius_m: float) -> float:
        st = self.fleet.state()
        i = self.index
        return guided_point_bank_rad(st.pos_m[i], st.vel_m_s[i], float(st.airspeed_m_s[i]), (east_m, north_m),
                                     radius_m, float(self._ctrl.bank_limit_rad), self.fleet.wind_enu_m_s)

    def _update_speed_target(self) -> None:
        """The controller's airspeed setpoint: the cruise airspeed, raised by the ground-speed
        undershoot while a minimum ground speed is set and not reached, at most AIRSPEED_MAX
        (ArduPlane's ``calc_gndspeed_undershoot`` / ``calc_airspeed_errors``: target = max(cruise,
        measured airspeed + (MIN_GROUNDSPEED - ground speed)))."""
        target = self.cruise_airspeed_m_s
        if self.min_groundspeed_m_s > 0.0:
            st = self.fleet.state()
            undershoot = self.min_groundspeed_m_s - float(st.ground_speed_m_s[self.index])
            if undershoot > 0.0:
                target = min(max(target, float(st.airspeed_m_s[self.index]) + undershoot), self.airspeed_max_m_s)
        if target != self._ctrl.airspeed_sp_m_s:
            self._ctrl.airspeed_sp_m_s = target

    # ---------------------------------------------------------------- receive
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
            err = _MIN_GROUNDSPEED_RANGE.error(speed) if math.isfinite(speed) else "not finite"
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

    # ---------------------------------------------------------------- missions
    def mission_items(self, mission_type: int = M.MAV_MISSION_TYPE_MISSION) -> tuple[MissionItemInt, ...]:
        """The vehicle's mission as it answers a download: like an ArduPlane with no mission
        loaded, the mission holds home alone (item 0: MAV_CMD_NAV_WAYPOINT at home, frame GLOBAL,
        altitude above sea level; ``AP_Mission`` keeps home as item 0); no fence, no rally points.
        The swarm's path is the companion's, not the autopilot's: it is not a mission here.
        (The items' target ids are filled in per request.)"""
        if mission_type != M.MAV_MISSION_TYPE_MISSION:
            return ()
        h = self.home
        return (MissionItemInt(0, 0, 0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, h.lat_deg, h.lon_deg,
                               h.alt_msl_m, current=0, autocontinue=1),)

    def _handle_mission(self, m, r: Received) -> None:
        """The mission protocol, download side (MISSION_REQUEST_LIST -> MISSION_COUNT;
        MISSION_REQUEST_INT -> MISSION_ITEM_INT; MISSION_REQUEST -> MISSION_ITEM; a sequence
        number out of range -> MISSION_ACK MAV_MISSION_INVALID_SEQUENCE). An upload
        (MISSION_COUNT) is refused with MISSION_ACK MAV_MISSION_DENIED: the vehicle flies no
        AUTO missions; an empty upload or MISSION_CLEAR_ALL leaves it as it is (home only,
        as a cleared ArduPlane mission) and is ACCEPTED."""
        src, comp, addr = r.src_system, r.src_component, r.address
        if isinstance(m, MissionRequestList):
            self.link.send(MissionCount(src, comp, len(self.mission_items(m.mission_type)), m.mission_type), addr)
            return
        if isinstance(m, MissionClearAll) or (isinstance(m, MissionCount) and m.count == 0):
            self.link.send(MissionAck(src, comp, M.MAV_MISSION_ACCEPTED, m.mission_type), addr)
            return
        if isinstance(m, MissionCount):
            self.counters.missions_refused += 1
            self.link.send(MissionAck(src, comp, M.MAV_MISSION_DENIED, m.mission_type), addr)
            self._explain_refusal("Mission upload refused: no AUTO missions here", r)
            return
        items = self.mission_items(m.mission_type)
        if not 0 <= m.seq < len(items):
            self.link.send(MissionAck(src, comp, M.MAV_MISSION_INVALID_SEQUENCE, m.mission_type), addr)
            return
        it = dataclasses.replace(items[m.seq], target_system=src, target_component=comp, seq=m.seq,
                                 mission_type=m.mission_type)
        if isinstance(m, MissionRequest):
            it = MissionItem(src, comp, it.seq, it.frame, it.command, it.lat_deg, it.lon_deg, it.z, it.params,
                             it.current, it.autocontinue, it.mission_type)
        self.link.send(it, addr)

    # ------------------------------------------------------------- parameters
    def _build_params(self) -> list[_Param]:
        # the controller is read through self._ctrl each time: a recovery replaces it
        deg = math.degrees

        def set_roll_limit(v: float):
            err = pr.ROLL_LIMIT_DEG.error(v)
            if err is not None:
                return err
            if abs(self._ctrl.loiter_bank_rad) > math.radians(v):
                return "must not be below SH_LOIT_BANK_DEG"
            self._ctrl.bank_limit_rad = math.radians(v)
            return None

        def set_cruise(v: float):
            if not self.airspeed_min_m_s <= v <= self.airspeed_max_m_s:
                return f"must be {self.airspeed_min_m_s:g}..{self.airspeed_max_m_s:g} m/s"
            self.cruise_airspeed_m_s = v
            self._update_speed_target()
            return None

        def set_min(v: float):
            err = pr.AIRSPEED_ENVELOPE.error(v)
            if err is not None:
                return err
            if not v <= min(self.cruise_airspeed_m_s, self.airspeed_max_m_s):
                return "must be <= AIRSPEED_CRUISE"
            self.airspeed_min_m_s = v
            return None

        def set_max(v: float):
            err = pr.AIRSPEED_ENVELOPE.error(v)
            if err is not None:
                return err
            if not v >= max(self.cruise_airspeed_m_s, self.airspeed_min_m_s):
                return "must be >= AIRSPEED_CRUISE"
            self.airspeed_max_m_s = v
            return None

        def set_timeout(v: float):
            err = pr.GUIDED_TIMEOUT_S.error(v)
            if err is None:
                self.guided_timeout_s = v
            return err

        def set_loiter(v: float):
            if abs(math.radians(v)) > self._ctrl.bank_limit_rad:
                return "must not exceed ROLL_LIMIT_DEG"
            self._ctrl.loiter_bank_rad = math.radians(v)
            return None

        def set_alt(v: float):
            up = v - self.config.origin_h_m
            err = self._altitude_error(up)
            if err is None:
                self._set_hold_altitude(up)
            return err

        def set_gcs_sysid(v: float):
            err = pr.GCS_SYSID.error(v)
            if err is None:
                self.gcs_sysid = int(v)
            return err

        def set_loiter_radius(v: float):
            if pr.WP_LOITER_RAD.error(v) is not None or not 1 <= abs(v):
                return "must be a whole 1..32767 m (negative = counter-clockwise)"
            self.loiter_radius_m = v
            return None

        def set_arming_check(v: float):
            err = _ARMING_CHECK_RANGE.error(v)
            if err is None:
                self.arming_check = int(v)
            return err

        def set_min_groundspeed(v: float):
            err = _MIN_GROUNDSPEED_RANGE.error(v)
            if err is None:
                self.min_groundspeed_m_s = v
                self._update_speed_target()
            return err

        def set_rtl_altitude(v: float):
            err = _RTL_ALTITUDE_RANGE.error(v)
            if err is None and v != -1.0:
                if v < 0.0:
                    return "must be -1 (keep the altitude) or an altitude above home"
                err = self._altitude_error(self.home.up_m + v)
            if err is None:
                self.rtl_altitude_m = v
            return err

        def set_rtl_radius(v: float):
            err = _RTL_RADIUS_RANGE.error(v)
            if err is None:
                self.rtl_radius_m = v
            return err

        def set_fs_mode(v: float):
            mode = ap.plane_mode_of(int(v)) if v == int(v) else None
            fm = ap.SIMULATED_MODES.get(mode) if mode is not None else None
            if fm not in (FlightMode.LOITER, FlightMode.WINGS_LEVEL):
                return "must be 12 (LOITER) or 6 (FBWB)"
            self.fallback_mode = fm
            return None

        # the system ids under their ArduPlane 4.7 names and the older ones: one value, either sets it
        params = [_Param(name, lambda: float(self.sysid), None, M.MAV_PARAM_TYPE_INT16)
                  for name, _ in ap.MAV_SYSID.names]
        params += [_Param(name, lambda: float(self.gcs_sysid), set_gcs_sysid, M.MAV_PARAM_TYPE_INT16)
                   for name, _ in ap.MAV_GCS_SYSID.names]
        params += [
            _Param(ap.ROLL_LIMIT.name, lambda: deg(self._ctrl.bank_limit_rad), set_roll_limit),
            _Param(ap.AIRSPEED_CRUISE.name, lambda: self.cruise_airspeed_m_s, set_cruise),
            _Param(ap.AIRSPEED_MIN.name, lambda: self.airspeed_min_m_s, set_min),
            _Param(ap.AIRSPEED_MAX.name, lambda: self.airspeed_max_m_s, set_max),
            _Param(ap.WP_LOITER_RAD.name, lambda: self.loiter_radius_m, set_loiter_radius, M.MAV_PARAM_TYPE_INT16),
            _Param(ap.ARMING_CHECK.name, lambda: float(self.arming_check), set_arming_check, M.MAV_PARAM_TYPE_INT32),
            _Param(ap.MIN_GROUNDSPEED.name, lambda: self.min_groundspeed_m_s, set_min_groundspeed),
            _Param(ap.RTL_ALTITUDE.name, lambda: self.rtl_altitude_m, set_rtl_altitude),
            _Param(ap.RTL_RADIUS.name, lambda: self.rtl_radius_m, set_rtl_radius, M.MAV_PARAM_TYPE_INT16),
            _Param("SH_GUIDED_TMO", lambda: self.guided_timeout_s, set_timeout),
            _Param("SH_FS_MODE", lambda: float(ap.REPORTED_MODE[self.fallback_mode]), set_fs_mode,
                   M.MAV_PARAM_TYPE_INT8),
            _Param("SH_LOIT_BANK_DEG", lambda: deg(self._ctrl.loiter_bank_rad), set_loiter),
            _Param("SH_ALT_MSL_M", lambda: self._ctrl.altitude_sp_m, set_alt),
        ]
        for fname, pname in CONTROLLER_GAIN_PARAMS.items():
            params.append(_Param(pname, (lambda f=fname: float(getattr(self._user_gains, f))),
                                 (lambda v, f=fname: self._set_gain(f, v))))
        return params

    def _set_gain(self, field_name: str, value: float) -> str | None:
        """Set one controller gain if it is in its range (:data:`aircraft.param_ranges.GAIN_RANGES`)
        and the gains together pass :func:`aircraft.param_ranges.gain_combination_error`."""
        err = pr.GAIN_RANGES[field_name].error(value)
        if err is not None:
            return err
        gains = dataclasses.replace(self._user_gains, **{field_name: value})
        err = pr.gain_combination_error(gains)
        if err is not None:
            return err
        self._user_gains = gains
        self._set_armed(self.armed, announce=False)  # re-applies the gains (with the disarm override)
        return None

    def param_value(self, name: str) -> float:
        """Current value of parameter ``name`` (as PARAM_VALUE would report it)."""
        return float(self._params[self._param_index[name]].get())

    @property
    def param_names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self._params)

    def _send_param(self, i: int, address=None) -> None:
        p = self._params[i]
        self.link.send(ParamValue(p.name, float(p.get()), p.param_type, len(self._params), i), address)
        self.counters.param_values_sent += 1

    def _handle_param_set(self, m: ParamSet, r: Received) -> None:
        """PARAM_SET as ArduPilot answers it: a PARAM_VALUE with the value now in force, to
        everyone -- the new value, or the old one when the set is refused (then also a
        STATUSTEXT saying why, once per client and reason). MAVSDK reads a PARAM_VALUE that
        does not match as a failed set (:mod:`comms.ardupilot`)."""
        i = self._param_index.get(m.param_id)
        if i is None:
            self.counters.param_unknown += 1
            self._param_error(m.param_id, -1, M.MAV_PARAM_ERROR_DOES_NOT_EXIST, r)
            self._explain_refusal(f"Unknown parameter {m.param_id}", r)
            return
        p = self._params[i]
        code = M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
        if p.set is None:
            err, code = "read-only", M.MAV_PARAM_ERROR_READ_ONLY
        elif not math.isfinite(m.value):
            err = "not finite"
        else:
            try:
                err = p.set(float(m.value))
            except ControllerInputError as exc:
                err = str(exc)
        if err is None:
            self.counters.param_sets_applied += 1
        else:
            self.counters.param_sets_rejected += 1
        self._send_param(i)  # the value now in force, to everyone (as ArduPilot does)
        if err is not None:
            self._param_error(p.name, i, code, r)
            self._explain_refusal(f"{p.name} {err}", r)

    def _param_error(self, name: str, index: int, error: int, r: Received) -> None:
        """PARAM_ERROR to the client whose PARAM_SET failed, beside the PARAM_VALUE ArduPilot
        sends: MAVSDK then reports the refusal itself rather than a timeout (clients that do
        not know the message, MAVProxy and QGroundControl among them, ignore it)."""
        self.link.send(ParamError(r.src_system, r.src_component, name, index, error), r.address)
        self.counters.param_errors_sent += 1

    # -------------------------------------------------------------- telemetry
    def _attach_jsbsim(self, fdm) -> None:
        node = fdm.get_property_manager().get_node
        self._rd_theta = node("attitude/theta-rad").get_double_value
        self._rd_psi = node("attitude/psi-rad").get_double_value
        self._rd_p = node("velocities/p-rad_sec").get_double_value
        self._rd_q = node("velocities/q-rad_sec").get_double_value
        self._rd_r = node("velocities/r-rad_sec").get_double_value
        # JSBSim's ground velocity is NED already: it goes on the wire as it is
        self._rd_vel_ned_fps = tuple(node(f"velocities/v-{a}-fps").get_double_value
                                     for a in ("north", "east", "down"))
        self._rd_throttle = node("fcs/throttle-cmd-norm").get_double_value

    def _statustext(self, severity: int, text: str, address=None) -> None:
        """Send a STATUSTEXT to every peer (or to ``address``), within the rate limit (simulated clock)."""
        now = self.time_s
        self._st_tokens = min(float(STATUSTEXT_BURST),
                              self._st_tokens + max(0.0, now - self._st_time_s) * STATUSTEXT_RATE_HZ)
        self._st_time_s = now
        if self._st_tokens < 1.0:
            self.counters.statustexts_suppressed += 1
            return
        self._st_tokens -= 1.0
        self.counters.statustexts_sent += 1
        self.link.send(StatusText(severity, text), address)

    def _send_message(self, msg_id: int, now_s: float, address=None) -> None:
        msg = self._build(msg_id, now_s)
        if msg is not None:
            self.link.send(msg, address)

    def _build(self, msg_id: int, now_s: float):
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            status = (M.MAV_STATE_CRITICAL if self.failsafe else
                      M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY)
            return Heartbeat(ap.MAV_TYPE, ap.MAV_AUTOPILOT, ap.base_mode_for(self.plane_mode, self.armed),
                             int(self.plane_mode), status)
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            major, minor, patch = FLIGHT_SW_VERSION
            return AutopilotVersion(ap.CAPABILITIES, flight_sw_version=(major << 24) | (minor << 16) | (patch << 8)
                                    | M.FIRMWARE_VERSION_TYPE_DEV, uid=self.sysid)
        if msg_id == M.MAVLINK_MSG_ID_HOME_POSITION:
            h = self.home
            return HomePosition(h.lat_deg, h.lon_deg, h.alt_msl_m,
                                tuple(float(v) for v in enu_to_ned((h.east_m, h.north_m, h.up_m))), time_s=now_s)
        if msg_id == M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return ExtendedSysState(ap.VTOL_STATE, ap.LANDED_STATE_FLYING)
        if msg_id == M.MAVLINK_MSG_ID_MISSION_CURRENT:
            return MissionCurrent(0, 0, ap.MISSION_STATE_EMPTY, 0)
        if msg_id == M.MAVLINK_MSG_ID_SYSTEM_TIME:
            return SystemTime(self.epoch_unix_s + now_s, now_s)
        if msg_id == M.MAVLINK_MSG_ID_SYS_STATUS:
            lc = self.link.counters
            dropped = lc.frames_dropped
            total = dropped + lc.frames_rx
            # the simulated sensors are always healthy and the pre-arm checks always pass; no fence
            f = ap.sensor_flags(self.arming_check, self.armed, prearm_ok=True)
            return SysStatus(f.present, f.enabled, f.health, load_frac=self._load_frac,
                             drop_rate_comm_frac=dropped / total if total else 0.0, errors_comm=dropped)
        st = self.fleet.state()
        i = self.index
        x, y = (float(v) for v in st.pos_m[i])
        up = float(st.alt_m[i])
        course = float(st.course_rad[i])
        gs = float(st.ground_speed_m_s[i])
        vel_ned = tuple(r() * FT_TO_M for r in self._rd_vel_ned_fps)
        climb_m_s = float(ned_to_enu(vel_ned)[2])
        psi = float(wrap_2pi(self._rd_psi()))  # JSBSim psi is already the NED heading
        alt_msl = up + self.config.origin_h_m
        if msg_id == M.MAVLINK_MSG_ID_ATTITUDE:
            return Attitude(now_s, float(st.bank_rad[i]), self._rd_theta(), float(wrap_pi(psi)),
                            self._rd_p(), self._rd_q(), self._rd_r())
        if msg_id == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            return GlobalPositionInt(now_s, float(st.lat_deg[i]), float(st.lon_deg[i]), alt_msl, up, vel_ned, psi)
        if msg_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return LocalPositionNed(now_s, tuple(float(v) for v in enu_to_ned((x, y, up))), vel_ned)
        if msg_id == M.MAVLINK_MSG_ID_VFR_HUD:
            return VfrHud(float(st.airspeed_m_s[i]), gs, psi, self._rd_throttle(), alt_msl, climb_m_s)
        if msg_id == M.MAVLINK_MSG_ID_GPS_RAW_INT:
            return GpsRawInt(now_s, M.GPS_FIX_TYPE_3D_FIX, float(st.lat_deg[i]), float(st.lon_deg[i]), alt_msl,
                             hdop=0.8, vdop=1.2, ground_speed_m_s=gs,
                             course_ned_rad=float(course_enu_to_ned(course)), satellites_visible=14)
        return None


class RealtimeThread:
    """Runs :meth:`Vehicle.serve_realtime` in a background thread; a context manager.

    On exit the loop is stopped, the thread joined, and the vehicle closed (unless
    ``close_vehicle`` is False). An exception raised in the loop is re-raised on exit.
    """

    def __init__(self, vehicle: Vehicle, close_vehicle: bool = True) -> None:
        self.vehicle = vehicle
        self._close = close_vehicle
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name=f"vehicle-{vehicle.sysid}", daemon=True)

    def _run(self) -> None:
        try:
            self.vehicle.serve_realtime(stop=self._stop)
        except BaseException as exc:  # handed to the owner on exit
            self._error = exc

    def __enter__(self) -> "RealtimeThread":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=10.0)
        if self._close:
            self.vehicle.close()
        if self._error is not None:
            raise self._error


# -------------------------------------------------------------------------- CLI
#: seconds between two status lines of the command line (``python -m aircraft.vehicle``)
STATUS_PERIOD_S = 1.0


def status_text(v: Vehicle) -> str:
    """One line of the vehicle's state for the command line: simulated time, mode, armed,
    position (lat/lon deg, altitude above home and above sea level), airspeed, bank, the
    peers its telemetry goes to. Read from another thread than the one flying the vehicle
    (each value is one read of an attribute or of :attr:`Vehicle.last_state`, which the
    flying thread replaces whole after each step: the fleet itself is never touched here)."""
    st = v.last_state
    i = v.index
    up = float(st.alt_m[i])
    try:
        peers = len(v.link.peers)
    except RuntimeError:  # the flying thread learnt a peer during the read: say so next time
        peers = -1
    return (f"t={v.time_s:7.1f} s  {v.plane_mode.name} {'armed' if v.armed else 'disarmed'}  "
            f"lat {float(st.lat_deg[i]):.7f} lon {float(st.lon_deg[i]):.7f}  "
            f"alt {up:.1f} m ({up + v.config.origin_h_m:.1f} m MSL)  airspeed {float(st.airspeed_m_s[i]):.1f} m/s  "
            f"bank {math.degrees(float(st.bank_rad[i])):+.1f} deg  peers {peers if peers >= 0 else '?'}")


class StatusLine:
    """Status lines on a stream: on a terminal one line rewritten in place (carriage return,
    erase to the end of the line), elsewhere (a file, a pipe) plain lines."""

    def __init__(self, out) -> None:
        self.out = out
        isatty = getattr(out, "isatty", None)
        self.in_place = bool(isatty()) if callable(isatty) else False
        self._open = False

    def show(self, text: str) -> None:
        if self.in_place:
            self.out.write(f"\r{text}\x1b[K")
            self._open = True
        else:
            self.out.write(text + "\n")
        self.out.flush()

    def end(self) -> None:
        """Finish a line left open on a terminal (before any other output)."""
        if self._open:
            self.out.write("\n")
            self.out.flush()
            self._open = False


def main(config: VehicleConfig, duration_s: float | None = None, stop: threading.Event | None = None,
         status_period_s: float | None = STATUS_PERIOD_S, out=None) -> int:
    """Run one vehicle in real time until ``duration_s`` passes, ``stop`` is set, or SIGINT
    (Ctrl-C) or SIGTERM arrives.

    The vehicle flies in a thread (:meth:`Vehicle.serve_realtime`); this one writes a status
    line (:func:`status_text`) to ``out`` (default standard error) every ``status_period_s``
    (None: none, and with no ``stop`` either the vehicle flies in this thread, as the
    swarm launcher's vehicles do) and takes the signals. Their handlers are installed here (main thread
    only), not left to Python's KeyboardInterrupt: a process started in the background of a
    non-interactive shell inherits SIGINT ignored, and Python then installs no handler."""
    out = sys.stderr if out is None else out
    with Vehicle(config) as v:
        host, port = v.address
        out.write(f"shoal vehicle: sysid {v.sysid} on udp {host}:{port}, mode {v.plane_mode.name}, "
                  f"{'armed' if v.armed else 'disarmed'}, "
                  f"{'MAVLink signing on' if v.signing is not None else 'no MAVLink signing'}\n")
        out.flush()
        halt = threading.Event()
        failed: list[BaseException] = []

        def fly() -> None:
            try:
                v.serve_realtime(stop=halt, duration_s=duration_s)
            except BaseException as exc:  # handed to the main thread
                failed.append(exc)
            finally:
                halt.set()

        flyer = threading.Thread(target=fly, name=f"vehicle-{v.sysid}", daemon=True)
        status = StatusLine(out)
        next_status = time.monotonic() + (status_period_s or 0.0)
        previous = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                previous[sig] = signal.signal(sig, lambda signum, frame: halt.set())
        if status_period_s is None and stop is None:  # nothing to watch: fly in this thread
            flyer.run()
        else:
            flyer.start()
        try:
            while flyer.is_alive() and not halt.wait(0.05):
                if stop is not None and stop.is_set():
                    break
                if status_period_s is not None and time.monotonic() >= next_status:
                    status.show(status_text(v))
                    next_status += status_period_s
        except KeyboardInterrupt:
            pass
        finally:
            halt.set()
            if flyer.is_alive():
                flyer.join()
            status.end()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        if failed:
            raise failed[0]
        lc = v.link_counters
        c = v.counters
        out.write(f"shoal vehicle: stopped at t={v.time_s:.1f} s; frames ok {lc.frames_rx}, "
                  f"dropped {lc.frames_dropped}, wrong target {c.wrong_target}, signing: signed "
                  f"{c.signed_rx}, unsigned refused {c.unsigned_refused}, bad signature "
                  f"{c.bad_signature}, replayed/stale {c.replayed}\n")
        out.flush()
    return 0


def wind_enu_from(speed_m_s: float, from_deg: float) -> tuple[float, float, float]:
    """A horizontal wind of ``speed_m_s`` blowing *from* ``from_deg`` (clockwise from north,
    as weather reports give it) as (east, north, up) m/s: from 270 (west) is (+speed, 0, 0)."""
    if not (math.isfinite(speed_m_s) and speed_m_s >= 0.0):
        raise ValueError(f"--wind-speed: must be a finite speed >= 0 m/s (got {speed_m_s!r})")
    if not math.isfinite(from_deg):
        raise ValueError(f"--wind-from-deg: must be finite (got {from_deg!r})")
    towards = math.radians(from_deg) + math.pi
    return (speed_m_s * math.sin(towards) + 0.0, speed_m_s * math.cos(towards) + 0.0, 0.0)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m aircraft.vehicle",
                                description="One simulated fixed-wing aircraft behind an ArduPlane-like MAVLink "
                                            "endpoint. While it flies it writes a status line each second to "
                                            "standard error (rewritten in place on a terminal, plain lines in a "
                                            "file); --quiet turns that off.")
    d = VehicleConfig()
    p.add_argument("--sysid", type=int, default=d.sysid, help="MAVLink system id (default: %(default)s)")
    p.add_argument("--host", default=d.host, help="address to bind (default: %(default)s)")
    p.add_argument("--port", type=int, default=d.port, help="UDP port to bind, 0 = any free one (default: %(default)s)")
    p.add_argument("--gcs", type=parse_host_port, action="append", default=[], metavar="HOST:PORT",
                   help="always send telemetry here too (repeatable), e.g. a QGroundControl on :14550 "
                        "(default: none; whoever sends a valid frame gets it too)")
    p.add_argument("--lat", type=float, default=d.origin_lat_deg,
                   help="origin (home) latitude, deg (default: %(default)s)")
    p.add_argument("--lon", type=float, default=d.origin_lon_deg,
                   help="origin (home) longitude, deg (default: %(default)s)")
    p.add_argument("--origin-alt", type=float, default=d.origin_h_m, metavar="M",
                   help="origin (home, the ground) altitude above sea level, m; GLOBAL_POSITION_INT's alt is "
                        "this + the height above home (default: %(default)s)")
    p.add_argument("--x", type=float, default=0.0, help="start east of the origin, m (default: %(default)s)")
    p.add_argument("--y", type=float, default=0.0, help="start north of the origin, m (default: %(default)s)")
    p.add_argument("--course-deg", type=float, default=90.0,
                   help="start course, deg clockwise from north (default: %(default)s = east)")
    p.add_argument("--alt", type=float, default=d.alt_m, help="altitude above the origin, m (default: %(default)s)")
    p.add_argument("--airspeed", type=float, default=d.airspeed_m_s,
                   help=f"true airspeed, m/s, {d.airspeed_min_m_s:g}..{d.airspeed_max_m_s:g} (default: %(default)s)")
    p.add_argument("--wind-speed", type=float, default=0.0, metavar="M_S",
                   help="constant horizontal wind speed, m/s, below the airspeed (default: %(default)s)")
    p.add_argument("--wind-from-deg", type=float, default=0.0, metavar="DEG",
                   help="direction the wind blows from, deg clockwise from north, as weather reports give it "
                        "(default: %(default)s = from the north)")
    p.add_argument("--start-mode", default=d.start_mode.name,
                   help="ArduPlane mode at start (GUIDED, LOITER, FBWB ...) (default: %(default)s)")
    p.add_argument("--stream-loss", choices=[m.value for m in StreamLoss], default=d.stream_loss.value,
                   help="what GUIDED does when attitude targets stop for --guided-timeout: guided_point (as "
                        "ArduPlane: stays in GUIDED and circles the point where GUIDED was entered, or the "
                        "last DO_REPOSITION point) or mode_change (switches to --fallback and says so) "
                        "(default: %(default)s)")
    p.add_argument("--fallback", choices=["loiter", "wings_level"], default="loiter",
                   help="the mode of --stream-loss mode_change (default: %(default)s)")
    p.add_argument("--guided-timeout", type=float, default=d.guided_timeout_s,
                   help="seconds without attitude targets in GUIDED before --stream-loss acts (default: %(default)s)")
    p.add_argument("--loiter-radius", type=float, default=d.loiter_radius_m,
                   help="radius of the circle about the guided point, m, negative = counter-clockwise "
                        "(WP_LOITER_RAD) (default: %(default)s)")
    p.add_argument("--disarmed", action="store_true", help="start disarmed, motor off (default: armed)")
    p.add_argument("--signing-key", type=Path, default=None, metavar="FILE",
                   help="MAVLink 2 signing: a file holding the passphrase (mode 0600; the key is its SHA-256, "
                        "as MAVProxy's `signing setup`); then only correctly signed frames are accepted "
                        "(default: no signing)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after this many seconds (default: run until Ctrl-C)")
    p.add_argument("--quiet", action="store_true", help="no status line while flying (default: one each second)")
    return p


def config_from_args(a: argparse.Namespace) -> VehicleConfig:
    wind_enu = wind_enu_from(a.wind_speed, a.wind_from_deg)
    if a.wind_speed > 0.0 and not a.wind_speed < a.airspeed:
        raise ValueError(f"--wind-speed: {a.wind_speed:g} m/s must be below the airspeed ({a.airspeed:g} m/s)")
    return VehicleConfig(
        sysid=a.sysid, host=a.host, port=a.port, gcs=tuple(a.gcs), origin_lat_deg=a.lat, origin_lon_deg=a.lon,
        origin_h_m=a.origin_alt,
        pos_enu_m=(a.x, a.y), course_rad=float(course_ned_to_enu(math.radians(a.course_deg))), alt_m=a.alt,
        airspeed_m_s=a.airspeed, start_mode=PlaneMode.parse(a.start_mode),
        stream_loss=StreamLoss(a.stream_loss),
        fallback_mode=FlightMode.LOITER if a.fallback == "loiter" else FlightMode.WINGS_LEVEL,
        guided_timeout_s=a.guided_timeout, loiter_radius_m=a.loiter_radius, start_armed=not a.disarmed,
        signing_key_file=a.signing_key, wind_enu_m_s=wind_enu)


def cli(argv: list[str] | None = None) -> int:
    parser = build_parser()
    a = parser.parse_args(argv)
    try:
        config = config_from_args(a)
    except (ValueError, CommsError) as exc:
        parser.error(str(exc))
    try:
        return main(config, duration_s=a.duration, status_period_s=None if a.quiet else STATUS_PERIOD_S)
    except (CommsError, ValueError) as exc:  # e.g. a port in use; JSBSim cannot trim in that wind
        sys.stderr.write(f"shoal vehicle: {exc}\n")
        return 2


if __name__ == "__main__":
    sys.exit(cli())
