"""The vehicle's configuration, its errors, its counters and the small values it holds
(:class:`VehicleConfig`, :class:`StreamLoss`, :class:`GuidedPoint`, :class:`Home`, :class:`VehicleCounters`).

Part of :mod:`aircraft.vehicle` (its package docstring describes the vehicle as a whole).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from comms import ardupilot as ap
from comms.ardupilot import PlaneMode
from comms.errors import CommsError
from comms.mavlink_link import RxBudget
from fdm.flight_controller import FlightMode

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

