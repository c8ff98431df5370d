"""The :class:`Vehicle`: its state, its step (receive, fly, send) on the simulated clock, the
real-time loop, recovery from a non-finite state; and :class:`RealtimeThread`.

Part of :mod:`aircraft.vehicle`. The vehicle's other sides are mixins, one module each:
what it receives (:mod:`.handlers`), its modes (:mod:`.modes`), its parameters (:mod:`.params`),
the mission protocol (:mod:`.mission`) and what it sends (:mod:`.telemetry`).
"""

from __future__ import annotations

import logging
import math
import select
import threading
import time

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from aircraft.vehicle.config import GuidedPoint, Home, StreamLoss, VehicleConfig, VehicleCounters, VehicleError
from aircraft.vehicle.handlers import HandlersMixin
from aircraft.vehicle.mission import MissionMixin
from aircraft.vehicle.modes import ModesMixin
from aircraft.vehicle.params import ParamsMixin
from aircraft.vehicle.telemetry import STATUSTEXT_BURST, TelemetryMixin
from comms import ardupilot as ap
from comms.ardupilot import PlaneMode
from comms.errors import CommsError
from comms.mavlink_link import LinkCounters, UdpLink
from comms.mavlink_signing import SigningConfig, SigningState, key_from_file
from fdm.flight_controller import ControllerGains, ControllerInputError, FlightMode
from fdm.geo import GeoOrigin, enu_to_geodetic

log = logging.getLogger("aircraft.vehicle")  # one logger name for the whole vehicle, as before the split

M = mavlink2


class Vehicle(HandlersMixin, ModesMixin, ParamsMixin, MissionMixin, TelemetryMixin):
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

