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

The package, one module per concern (each a part of :class:`Vehicle`; import from here):

* :mod:`aircraft.vehicle.config`: :class:`VehicleConfig`, :class:`StreamLoss`, :class:`GuidedPoint`,
  :class:`Home`, :class:`VehicleCounters`, the streamed messages and their default rates;
* :mod:`aircraft.vehicle.core`: :class:`Vehicle` (its state, step / service / publish on the
  simulated clock, the real-time loop, recovery) and :class:`RealtimeThread`;
* :mod:`aircraft.vehicle.modes`: modes and arming, the guided timeout, the bank it flies itself;
* :mod:`aircraft.vehicle.guided_point`: that bank's law, :func:`guided_point_bank_rad`;
* :mod:`aircraft.vehicle.handlers`: what it does with each message it receives (commands,
  SETUP_SIGNING, attitude targets, message intervals, FTP);
* :mod:`aircraft.vehicle.params`: its parameters (:data:`CONTROLLER_GAIN_PARAMS` and the rest);
* :mod:`aircraft.vehicle.mission`: the mission protocol (home alone, uploads refused);
* :mod:`aircraft.vehicle.telemetry`: what it sends (the streamed messages, STATUSTEXT's rate limit);
* :mod:`aircraft.vehicle.cli`: the command line (``python -m aircraft.vehicle``, :func:`main`).
"""

from aircraft.vehicle.cli import (
    STATUS_PERIOD_S,
    build_parser,
    cli,
    config_from_args,
    main,
    status_text,
    wind_enu_from,
)
from aircraft.vehicle.config import (
    DEFAULT_STREAM_RATES_HZ,
    MAX_STREAM_RATE_HZ,
    STREAMABLE,
    GuidedPoint,
    Home,
    StreamLoss,
    VehicleConfig,
    VehicleCounters,
    VehicleError,
)
from aircraft.vehicle.core import RealtimeThread, Vehicle
from aircraft.vehicle.guided_point import (
    GUIDED_POINT_BANK_MARGIN_RAD,
    GUIDED_POINT_KD_1_S,
    GUIDED_POINT_KE,
    guided_point_bank_rad,
)
from aircraft.vehicle.params import CONTROLLER_GAIN_PARAMS
from aircraft.vehicle.telemetry import FLIGHT_SW_VERSION, STATUSTEXT_BURST, STATUSTEXT_RATE_HZ

__all__ = [
    "CONTROLLER_GAIN_PARAMS", "DEFAULT_STREAM_RATES_HZ", "FLIGHT_SW_VERSION", "GUIDED_POINT_BANK_MARGIN_RAD",
    "GUIDED_POINT_KD_1_S", "GUIDED_POINT_KE", "MAX_STREAM_RATE_HZ", "STATUSTEXT_BURST", "STATUSTEXT_RATE_HZ",
    "STATUS_PERIOD_S", "STREAMABLE", "GuidedPoint", "Home", "RealtimeThread", "StreamLoss", "Vehicle",
    "VehicleConfig", "VehicleCounters", "VehicleError", "build_parser", "cli", "config_from_args",
    "guided_point_bank_rad", "main", "status_text", "wind_enu_from",
]
