"""The simulated fixed-wing flight controller of the shoal_uav, and its Python face.

The autopilot itself runs inside JSBSim: it is the ``<system>``
``aircraft/models/aircraft/shoal_uav/Systems/shoal_autopilot.xml``, part of the
``shoal_uav`` model, executed in C++ by every ``FGFDMExec.run()``.  It plays the part
of an autopilot such as ArduPlane's attitude and speed/height controllers:

* **roll**: bank-angle error -> roll-rate demand (limited) -> aileron through
  a rate P + feed-forward term and an integrator on the roll-rate error;
  the bank demand is limited to ``bank_limit_rad``;
* **pitch / altitude**: altitude error -> climb-rate demand (limited) ->
  pitch-angle demand (PI on the climb-rate error) -> pitch-rate demand, plus
  the pitch rate a level banked turn needs -> elevator (P on pitch rate and an
  integrator);
* **airspeed**: throttle from a PI on true-airspeed error around the trimmed
  throttle (the integrator frozen against a throttle stop);
* **turn coordination**: a yaw damper on ``r`` minus the body yaw rate of a
  coordinated turn, plus a PI driving the body-y specific force (the "ball",
  ``accelerations/Ny``) to zero, both on the rudder, as ArduPlane's yaw
  controller does with its lateral accelerometer;
* **modes**: GUIDED flies the bank command, LOITER a constant bank, WINGS_LEVEL
  zero bank; height and speed are held in every mode.

The rate loops are scaled with ``scaling_speed_m_s / airspeed`` (clipped), the
way ArduPlane scales its rate controllers, so the gains hold across the speed
range.  The loops run on every ``every``-th FDM frame (the autopilot's own rate,
``JsbsimFleet``'s ``controller_rate_hz``), holding the servo commands in between;
a two-component clock in the same system picks the frames.  Sensors are perfect:
the loops read JSBSim's true states (attitude, body rates, true airspeed, lateral
specific force, altitude, vertical speed) as they were at the end of the previous
frame, i.e. what a loop called before ``run()`` would read: the system latches
attitude, rates, height and vertical speed at the end of the frame before the loops
run (airspeed and ``Ny`` come from FGAuxiliary, which runs after the FCS, so they
are that old anyway), and sets the throttle position together with the command.
The arithmetic is the former Python loop's, operation for operation, so trajectories
are bit-identical to it (``tests/test_jsbsim_model.py``).

:class:`FlightController` is what Python sees of it: modes, setpoints, limits and
gains are attributes whose setters write the system's ``ap/...`` properties (through
node handles looked up once, in ``__init__``) only when the value changes, and whose
getters read them back.  Nothing runs in Python per FDM step.  Every field of
:class:`ControllerGains` is the property ``ap/gain/<field>`` (same name, same unit),
so the gains stay settable at run time (``aircraft/vehicle/`` exposes them as
MAVLink parameters).

Guards.  No non-finite number reaches the autopilot through this class: every setpoint,
limit and command setter and the gains setter raise :class:`ControllerInputError` (a
``ValueError``) for NaN or infinity and leave the property as it was; :meth:`state_finite`
tells whether the loops' own state (integrators, servo commands, latched sensors) is
still finite, and :meth:`reset_loops` restarts them from the current attitude after an
owner found it was not. (The raw :attr:`FlightController.bank_setter` used by fleets
writing N commands a tick is not guarded; its callers are.)

Sign conventions (JSBSim's): bank and roll rate right-wing-down positive;
positive aileron rolls right, positive elevator is trailing-edge down
(nose down), positive rudder is trailing-edge left (nose left).
"""

from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass


class ControllerInputError(ValueError):
    """A setpoint, limit, command or gain the controller refuses (non-finite)."""


class FlightMode(enum.Enum):
    """What the controller flies.

    A MAVLink layer maps these onto ArduPlane modes: GUIDED <-> GUIDED (the
    bank command comes from outside), WINGS_LEVEL <-> the failsafe behaviour
    (level, hold height and speed), LOITER <-> LOITER (a constant-bank circle
    at ``loiter_bank_rad``; its sign chooses the direction, positive =
    clockwise).
    """

    GUIDED = "guided"
    WINGS_LEVEL = "wings_level"
    LOITER = "loiter"


#: the value of the system's ``ap/mode`` property for each mode
MODE_CODE = {FlightMode.GUIDED: 0.0, FlightMode.WINGS_LEVEL: 1.0, FlightMode.LOITER: 2.0}


@dataclass(frozen=True)
class ControllerGains:
    """Autopilot gains; units in the names.

    ``norm`` is a servo command in [-1, 1] (full throw); ``_1_s`` is 1/s.  An
    integral gain ``x_i_norm_per_y`` multiplies the time integral of the
    signal, so its unit is norm per (signal unit x second): ``roll_rate_i``
    integrates a rate (rad/s) into rad, ``climb_i`` a climb rate into metres.
    Rate-loop terms are multiplied by the airspeed scaler
    ``scaling_speed_m_s / V`` (clipped to ``[scaler_min, scaler_max]``).
    Tuned on shoal_uav between 16 and 28 m/s at 120 Hz.  Each field is the JSBSim
    property ``ap/gain/<field>`` of the autopilot system, whose XML defaults are
    these.
    """

    # roll
    roll_angle_p_1_s: float = 5.0  # bank error (rad) -> roll-rate demand (rad/s)
    roll_rate_max_rad_s: float = 1.6
    roll_rate_p_norm_per_rad_s: float = 0.12
    roll_rate_ff_norm_per_rad_s: float = 0.40
    roll_rate_i_norm_per_rad: float = 2.0  # integral of roll-rate error (rad) -> aileron
    roll_i_max_norm: float = 0.2
    # yaw / coordination
    yaw_rate_p_norm_per_rad_s: float = 0.4
    lat_accel_p_norm_per_g: float = 1.0  # body-y specific force (g) -> rudder
    lat_accel_i_norm_per_g_s: float = 3.0  # its integral (g s) -> rudder
    yaw_i_max_norm: float = 0.2
    # height
    alt_p_1_s: float = 0.6  # altitude error (m) -> climb-rate demand (m/s)
    climb_rate_max_m_s: float = 3.0
    climb_p_rad_per_m_s: float = 0.05  # climb-rate error -> pitch demand
    climb_i_rad_per_m: float = 0.03  # integral of climb-rate error (m) -> pitch demand
    pitch_i_max_rad: float = 0.25
    pitch_max_rad: float = 0.35
    pitch_min_rad: float = -0.30
    # pitch attitude
    pitch_angle_p_1_s: float = 4.0  # pitch error (rad) -> pitch-rate demand (rad/s)
    pitch_rate_max_rad_s: float = 1.0
    pitch_rate_p_norm_per_rad_s: float = 0.30
    pitch_rate_i_norm_per_rad: float = 0.8  # integral of pitch-rate error (rad) -> elevator
    elevator_i_max_norm: float = 0.5
    # airspeed
    speed_p_norm_per_m_s: float = 0.08
    speed_i_norm_per_m: float = 0.04
    throttle_min_norm: float = 0.0
    throttle_max_norm: float = 1.0
    # rate-loop airspeed scaling
    scaling_speed_m_s: float = 22.0
    scaler_min: float = 0.5
    scaler_max: float = 2.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            try:
                ok = math.isfinite(float(v))
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise ControllerInputError(f"ControllerGains.{f.name}: {v!r} is not a finite number")


GAIN_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(ControllerGains))


def gain_property(field_name: str) -> str:
    """The JSBSim property holding gain ``field_name`` of :class:`ControllerGains`."""
    return f"ap/gain/{field_name}"


#: the autopilot system's interface properties (other than the gains)
AP_ENGAGED = "ap/engaged"
AP_EVERY = "ap/every"
AP_PHASE = "ap/phase"
AP_RUN = "ap/run"
AP_DT = "ap/dt-s"
AP_MODE = "ap/mode"
AP_BANK_CMD = "ap/bank-cmd-rad"
AP_LOITER_BANK = "ap/loiter-bank-rad"
AP_BANK_LIMIT = "ap/bank-limit-rad"
AP_AIRSPEED_SP = "ap/airspeed-sp-mps"
AP_ALTITUDE_SP = "ap/altitude-sp-m"
AP_THETA_TRIM = "ap/theta-trim-rad"
AP_THROTTLE_TRIM = "ap/throttle-trim-norm"
AP_INTEGRATORS = ("ap/roll/i", "ap/yaw/i", "ap/alt/i", "ap/pitch/i", "ap/speed/i")
AP_BANK_DEMAND = "ap/roll/bank-demand-rad"
#: (latched copy the loops read, JSBSim source) of each sampled sensor
AP_SENSORS = (("ap/sensor/phi-rad", "attitude/phi-rad"), ("ap/sensor/theta-rad", "attitude/theta-rad"),
              ("ap/sensor/p-rad_sec", "velocities/p-rad_sec"), ("ap/sensor/q-rad_sec", "velocities/q-rad_sec"),
              ("ap/sensor/r-rad_sec", "velocities/r-rad_sec"), ("ap/sensor/h-sl-ft", "position/h-sl-ft"),
              ("ap/sensor/v-down-fps", "velocities/v-down-fps"))


class _Prop:
    """A float attribute stored in one JSBSim property of the controller's FDM."""

    def __init__(self, path: str, doc: str, cached: bool = True) -> None:
        self.path = path
        self.cached = cached  # False: always written (a fleet may write it directly too)
        self.__doc__ = doc

    def __set_name__(self, owner, name) -> None:
        self.name = name

    def __get__(self, obj, objtype=None):
        if obj is None:
            return self
        return obj._get[self.path]()

    def __set__(self, obj, value) -> None:
        value = float(value)
        if not math.isfinite(value):
            raise ControllerInputError(f"{self.name}: {value!r} is not finite")
        if self.cached:
            obj._write(self.path, float(value))
        else:
            obj._set[self.path](float(value))


class FlightController:
    """The autopilot of one JSBSim instance: setpoints, mode, limits and gains.

    Parameters
    ----------
    fdm : jsbsim.FGFDMExec with the ``shoal_uav`` model loaded (and normally trimmed).
    airspeed_m_s : true-airspeed setpoint.
    altitude_m : altitude setpoint, height above mean sea level (JSBSim's
        ``position/h-sl-ft``).
    bank_limit_rad : the bank demand is clipped to +-this.
    gains : :class:`ControllerGains`.
    loiter_bank_rad : bank flown in :attr:`FlightMode.LOITER`.
    every : the loops run on every ``every``-th FDM step (FDM rate / autopilot rate);
        their period is ``every`` FDM steps.
    phase : FDM steps since the loops last ran (0: they run in the next step), so that
        aircraft started at different times can share one schedule.

    The constructor captures the trim (:meth:`capture_trim`) and engages the
    autopilot: from the next ``FGFDMExec.run()`` on it flies the aircraft.
    """

    bank_cmd_rad = _Prop(AP_BANK_CMD, "bank command used in GUIDED, right wing down positive (rad)",
                         cached=False)
    loiter_bank_rad = _Prop(AP_LOITER_BANK, "bank flown in LOITER, positive = clockwise (rad)")
    bank_limit_rad = _Prop(AP_BANK_LIMIT, "the bank demand is limited to +-this (rad)")
    airspeed_sp_m_s = _Prop(AP_AIRSPEED_SP, "true-airspeed setpoint (m/s)")
    altitude_sp_m = _Prop(AP_ALTITUDE_SP, "altitude setpoint above mean sea level (m)")

    def __init__(
        self,
        fdm,
        airspeed_m_s: float,
        altitude_m: float,
        bank_limit_rad: float = math.radians(45.0),
        gains: ControllerGains | None = None,
        loiter_bank_rad: float = math.radians(20.0),
        every: int = 1,
        phase: int = 0,
    ) -> None:
        if not 0.0 < bank_limit_rad < math.radians(80.0):
            raise ValueError(f"bank limit {bank_limit_rad} rad outside (0, 80 deg)")
        every = int(every)
        if every < 1 or not 0 <= int(phase) < every:
            raise ValueError(f"need every >= 1 and 0 <= phase < every, got {every}, {phase}")
        node = fdm.get_property_manager().get_node
        if node(AP_ENGAGED) is None:
            raise RuntimeError("this JSBSim model has no shoal_autopilot system (property ap/engaged)")
        paths = (AP_ENGAGED, AP_EVERY, AP_PHASE, AP_RUN, AP_DT, AP_MODE, AP_BANK_CMD, AP_LOITER_BANK,
                 AP_BANK_LIMIT, AP_AIRSPEED_SP, AP_ALTITUDE_SP, AP_THETA_TRIM, AP_THROTTLE_TRIM,
                 AP_BANK_DEMAND, *AP_INTEGRATORS, *(gain_property(f) for f in GAIN_FIELDS),
                 *(p for pair in AP_SENSORS for p in pair), "fcs/aileron-cmd-norm", "fcs/rudder-cmd-norm",
                 "fcs/elevator-cmd-norm", "fcs/throttle-cmd-norm")
        self._get, self._set = {}, {}
        for path in paths:
            n = node(path)
            if n is None:
                raise KeyError(f"JSBSim property {path!r} not found")
            self._get[path] = n.get_double_value
            self._set[path] = n.set_double_value
        self._cache: dict[str, float] = {}  # last value written per property
        self.every = every
        self._write(AP_EVERY, float(every))
        self._write(AP_DT, every * float(fdm.get_delta_t()))
        self._mode = FlightMode.GUIDED
        self._write(AP_MODE, MODE_CODE[self._mode])
        self._gains = None
        self.gains = gains if gains is not None else ControllerGains()
        self.airspeed_sp_m_s = airspeed_m_s
        self.altitude_sp_m = altitude_m
        self.bank_limit_rad = bank_limit_rad
        self.loiter_bank_rad = loiter_bank_rad
        self.bank_cmd_rad = 0.0
        self.capture_trim()
        self.engage(phase)

    # ------------------------------------------------------------------ setup
    def _write(self, path: str, value: float) -> None:
        if self._cache.get(path) != value:
            self._set[path](value)
            self._cache[path] = value

    def capture_trim(self) -> None:
        """Start the integrators from the current (trimmed) commands and attitude."""
        g = self._get
        for path, value in (("ap/roll/i", g["fcs/aileron-cmd-norm"]()), ("ap/yaw/i", g["fcs/rudder-cmd-norm"]()),
                            ("ap/pitch/i", g["fcs/elevator-cmd-norm"]()), ("ap/alt/i", 0.0),
                            ("ap/speed/i", 0.0), (AP_THROTTLE_TRIM, g["fcs/throttle-cmd-norm"]()),
                            (AP_THETA_TRIM, g["attitude/theta-rad"]())):
            self._set[path](value)  # integrator states are owned by the loops: always written
            self._cache.pop(path, None)

    def engage(self, phase: int = 0) -> None:
        """Let the loops fly the aircraft from the next FDM step on (``phase``: see the class).

        The sensors are latched now (the system latches them itself at the end of every
        frame that precedes a run of the loops)."""
        for latched, source in AP_SENSORS:
            self._set[latched](self._get[source]())
        self._set[AP_PHASE](float(phase))
        self._set[AP_RUN](1.0 if phase == 0 else 0.0)
        self._set[AP_ENGAGED](1.0)
        self._cache[AP_ENGAGED] = 1.0

    def disengage(self) -> None:
        """Stop the loops; the servo commands keep their last values."""
        self._set[AP_ENGAGED](0.0)
        self._set[AP_RUN](0.0)
        self._cache[AP_ENGAGED] = 0.0

    @property
    def engaged(self) -> bool:
        return self._get[AP_ENGAGED]() != 0.0

    # ------------------------------------------------------------ setpoints
    @property
    def mode(self) -> FlightMode:
        return self._mode

    @mode.setter
    def mode(self, mode: FlightMode) -> None:
        self._mode = FlightMode(mode)
        self._write(AP_MODE, MODE_CODE[self._mode])

    def set_mode(self, mode: FlightMode) -> None:
        self.mode = mode

    def set_bank_command(self, bank_rad: float) -> None:
        """Bank command used in GUIDED, right wing down positive (limited by the autopilot);
        raises :class:`ControllerInputError` for a non-finite one (the last one stays)."""
        self.bank_cmd_rad = bank_rad

    def state_finite(self) -> bool:
        """True while the loops' state (integrators, bank demand, servo commands, latched
        sensors) is finite."""
        g = self._get
        paths = (*AP_INTEGRATORS, AP_BANK_DEMAND, "fcs/aileron-cmd-norm", "fcs/rudder-cmd-norm",
                 "fcs/elevator-cmd-norm", "fcs/throttle-cmd-norm", *(lat for lat, _ in AP_SENSORS))
        return all(math.isfinite(g[p]()) for p in paths)

    def reset_loops(self, phase: int = 0) -> None:
        """Restart the loops from the current commands and attitude (:meth:`capture_trim`),
        non-finite servo commands replaced by neutral ones first; ``phase`` as in the class."""
        for path, neutral in (("fcs/aileron-cmd-norm", 0.0), ("fcs/rudder-cmd-norm", 0.0),
                              ("fcs/elevator-cmd-norm", 0.0), ("fcs/throttle-cmd-norm", 0.5)):
            if not math.isfinite(self._get[path]()):
                self._set[path](neutral)
        self.capture_trim()
        self.engage(phase)

    @property
    def bank_setter(self):
        """The raw setter of the GUIDED bank command (for a fleet writing N of them a tick)."""
        return self._set[AP_BANK_CMD]

    def bank_demand_rad(self) -> float:
        """The bank the roll loop is tracking now (after mode logic and limit)."""
        mode = self._mode
        if mode is FlightMode.GUIDED:
            b = self.bank_cmd_rad
        elif mode is FlightMode.LOITER:
            b = self.loiter_bank_rad
        else:
            b = 0.0
        lim = self.bank_limit_rad
        return lim if b > lim else -lim if b < -lim else b

    @property
    def gains(self) -> ControllerGains:
        return self._gains

    @gains.setter
    def gains(self, gains: ControllerGains) -> None:
        if not isinstance(gains, ControllerGains):
            raise TypeError(f"expected ControllerGains, got {type(gains).__name__}")
        for f in GAIN_FIELDS:  # a ControllerGains checks itself; dataclasses.replace too, but be sure
            if not math.isfinite(float(getattr(gains, f))):
                raise ControllerInputError(f"gain {f}: {getattr(gains, f)!r} is not finite")
        for f in GAIN_FIELDS:
            self._write(gain_property(f), float(getattr(gains, f)))
        self._gains = gains

    def gains_in_jsbsim(self) -> ControllerGains:
        """The gains as the JSBSim properties hold them now."""
        return ControllerGains(**{f: self._get[gain_property(f)]() for f in GAIN_FIELDS})
