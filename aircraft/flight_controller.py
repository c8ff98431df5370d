"""A simulated fixed-wing flight controller running on a JSBSim instance.

One :class:`FlightController` sits on one ``jsbsim.FGFDMExec`` and is called
once per controller period, before ``FGFDMExec.run()``: every FDM step, or every
k-th one when the autopilot runs slower than the physics (``JsbsimFleet``'s
``controller_rate_hz``; ``update(dt_s)`` then gets the whole period).  It plays the part of an
autopilot such as ArduPlane's attitude and speed/height controllers:

* **roll**: bank-angle error -> roll-rate demand (limited) -> aileron through
  a rate P + feed-forward term and an integrator on the roll-rate error;
  the bank command is limited to ``bank_limit_rad``;
* **pitch / altitude**: altitude error -> climb-rate demand (limited) ->
  pitch-angle demand (PI on the climb-rate error) -> pitch-rate demand, plus
  the pitch rate a level banked turn needs -> elevator (P on pitch rate and an
  integrator);
* **airspeed**: throttle from a PI on true-airspeed error around the trimmed
  throttle;
* **turn coordination**: a yaw damper on ``r`` minus the body yaw rate of a
  coordinated turn, plus a PI driving the body-y specific force (the "ball",
  ``accelerations/Ny``) to zero, both on the rudder, as ArduPlane's yaw
  controller does with its lateral accelerometer.

The rate loops are scaled with ``scaling_speed_m_s / airspeed`` (clipped), the
way ArduPlane scales its rate controllers, so the gains hold across the speed
range.

Sensors are perfect: the controller reads JSBSim's true states (attitude,
body rates, true airspeed, lateral specific force, altitude, vertical speed).

Property access.  The JSBSim Python API does offer node handles:
``FGFDMExec.get_property_manager().get_node(path)`` returns an
``FGPropertyNode`` whose ``get_double_value`` / ``set_double_value`` skip the
name lookup.  Every node is looked up once, in ``__init__``, and the bound
methods are kept; nothing is looked up by name in :meth:`update`.

Sign conventions (JSBSim's): bank and roll rate right-wing-down positive;
positive aileron rolls right, positive elevator is trailing-edge down
(nose down), positive rudder is trailing-edge left (nose left).

Time is an argument (``dt_s``); the controller never reads a clock.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

FT_TO_M = 0.3048
G_M_S2 = 9.80665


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


@dataclass(frozen=True)
class ControllerGains:
    """Autopilot gains; units in the names.

    ``norm`` is a servo command in [-1, 1] (full throw); ``_1_s`` is 1/s.  An
    integral gain ``x_i_norm_per_y`` multiplies the time integral of the
    signal, so its unit is norm per (signal unit x second): ``roll_rate_i``
    integrates a rate (rad/s) into rad, ``climb_i`` a climb rate into metres.
    Rate-loop terms are multiplied by the airspeed scaler
    ``scaling_speed_m_s / V`` (clipped to ``[scaler_min, scaler_max]``).
    Tuned on shoal_uav between 16 and 28 m/s at 120 Hz.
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


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


class FlightController:
    """Bank / altitude / airspeed autopilot on one JSBSim instance.

    Parameters
    ----------
    fdm : jsbsim.FGFDMExec, already loaded (and normally trimmed).
    airspeed_m_s : true-airspeed setpoint.
    altitude_m : altitude setpoint, height above mean sea level (JSBSim's
        ``position/h-sl-ft``).
    bank_limit_rad : the bank command is clipped to +-this.
    gains : :class:`ControllerGains`.
    loiter_bank_rad : bank flown in :attr:`FlightMode.LOITER`.

    Call :meth:`capture_trim` after a JSBSim trim (the constructor does it
    once), so that the integrators start from the trimmed surface and
    throttle positions.
    """

    def __init__(
        self,
        fdm,
        airspeed_m_s: float,
        altitude_m: float,
        bank_limit_rad: float = math.radians(45.0),
        gains: ControllerGains | None = None,
        loiter_bank_rad: float = math.radians(20.0),
    ) -> None:
        if not 0.0 < bank_limit_rad < math.radians(80.0):
            raise ValueError(f"bank limit {bank_limit_rad} rad outside (0, 80 deg)")
        self.gains = gains if gains is not None else ControllerGains()
        self.airspeed_sp_m_s = float(airspeed_m_s)
        self.altitude_sp_m = float(altitude_m)
        self.bank_limit_rad = float(bank_limit_rad)
        self.loiter_bank_rad = float(loiter_bank_rad)
        self.mode = FlightMode.GUIDED
        self.bank_cmd_rad = 0.0

        node = fdm.get_property_manager().get_node

        def getter(path):
            n = node(path)
            if n is None:
                raise KeyError(f"JSBSim property {path!r} not found")
            return n.get_double_value

        def setter(path):
            n = node(path, True)
            return n.set_double_value

        # sensors
        self._phi = getter("attitude/phi-rad")
        self._theta = getter("attitude/theta-rad")
        self._p = getter("velocities/p-rad_sec")
        self._q = getter("velocities/q-rad_sec")
        self._r = getter("velocities/r-rad_sec")
        self._ny = getter("accelerations/Ny")
        self._vt_fps = getter("velocities/vt-fps")
        self._h_ft = getter("position/h-sl-ft")
        self._vdown_fps = getter("velocities/v-down-fps")
        # actuators (and read-back of the values the trim left there)
        self._get_ail = getter("fcs/aileron-cmd-norm")
        self._get_ele = getter("fcs/elevator-cmd-norm")
        self._get_rud = getter("fcs/rudder-cmd-norm")
        self._get_thr = getter("fcs/throttle-cmd-norm")
        self._set_ail = setter("fcs/aileron-cmd-norm")
        self._set_ele = setter("fcs/elevator-cmd-norm")
        self._set_rud = setter("fcs/rudder-cmd-norm")
        self._set_thr = setter("fcs/throttle-cmd-norm")

        self.capture_trim()

    # ------------------------------------------------------------------ setup
    def capture_trim(self) -> None:
        """Start the integrators from the current (trimmed) commands and attitude."""
        self._i_roll = self._get_ail()
        self._i_yaw = self._get_rud()
        self._i_ele = self._get_ele()
        self._thr_trim = self._get_thr()
        self._i_speed = 0.0
        self._theta_base = self._theta()
        self._i_climb = 0.0

    def set_mode(self, mode: FlightMode) -> None:
        self.mode = FlightMode(mode)

    def set_bank_command(self, bank_rad: float) -> None:
        """Bank command used in GUIDED, right wing down positive (clipped to the limit)."""
        self.bank_cmd_rad = float(bank_rad)

    def bank_demand_rad(self) -> float:
        """The bank the roll loop is tracking now (after mode logic and limit)."""
        mode = self.mode
        if mode is FlightMode.GUIDED:
            b = self.bank_cmd_rad
        elif mode is FlightMode.LOITER:
            b = self.loiter_bank_rad
        else:
            b = 0.0
        lim = self.bank_limit_rad
        return lim if b > lim else -lim if b < -lim else b

    # ------------------------------------------------------------------- step
    @property
    def gains(self) -> ControllerGains:
        return self._gains

    @gains.setter
    def gains(self, gains: ControllerGains) -> None:
        self._gains = gains
        # the hot loop reads its gains from one tuple, unpacked into locals
        self._k = tuple(getattr(gains, f) for f in _GAIN_ORDER)

    def update(self, dt_s: float, _sin=math.sin, _cos=math.cos) -> None:
        """Read the sensors, run every loop once, write the four servo commands.

        ``dt_s`` is the time since the previous call (the controller's own period,
        which may be a whole multiple of the FDM step).
        """
        (k_roll_p, pmax, k_roll_rate_p, k_roll_ff, k_roll_i, roll_i_max,
         k_yaw_p, k_lat_p, k_lat_i, yaw_i_max,
         k_alt_p, cmax, k_climb_p, k_climb_i, pitch_i_max, pitch_max, pitch_min,
         k_pitch_p, qmax, k_pitch_rate_p, k_pitch_rate_i, ele_i_max,
         k_speed_p, k_speed_i, thr_min, thr_max,
         scaling_speed, scaler_min, scaler_max) = self._k
        phi = self._phi()
        theta = self._theta()
        p = self._p()
        q = self._q()
        r = self._r()
        ny = self._ny()
        v = self._vt_fps() * FT_TO_M
        h = self._h_ft() * FT_TO_M
        hdot = -self._vdown_fps() * FT_TO_M

        v_safe = v if v > 3.0 else 3.0
        scaler = scaling_speed / v_safe
        if scaler < scaler_min:
            scaler = scaler_min
        elif scaler > scaler_max:
            scaler = scaler_max

        sin_phi = _sin(phi)
        cos_phi = _cos(phi)
        cos_phi_safe = cos_phi if cos_phi > 0.2 else 0.2
        sin_theta = _sin(theta)
        cos_theta = _cos(theta)
        # heading rate of a coordinated level turn at this bank, clockwise positive
        psi_dot = G_M_S2 * sin_phi / (cos_phi_safe * v_safe)

        # ---- roll: bank angle -> roll rate (+ the body roll rate of a steady turn) -> aileron
        phi_c = self.bank_demand_rad()
        p_c = k_roll_p * (phi_c - phi)
        if p_c > pmax:
            p_c = pmax
        elif p_c < -pmax:
            p_c = -pmax
        p_c -= psi_dot * sin_theta
        e_p = p_c - p
        # integrating the rate error (not the bank error) keeps the roll-in from winding it up
        i_roll = self._i_roll + k_roll_i * e_p * dt_s * scaler
        if i_roll > roll_i_max:
            i_roll = roll_i_max
        elif i_roll < -roll_i_max:
            i_roll = -roll_i_max
        self._i_roll = i_roll
        ail = scaler * (k_roll_ff * p_c + k_roll_rate_p * e_p) + i_roll
        self._set_ail(1.0 if ail > 1.0 else -1.0 if ail < -1.0 else ail)

        # ---- turn coordination: yaw damper about the coordinated-turn yaw rate + lateral-acceleration PI
        r_turn = psi_dot * cos_phi * cos_theta
        # a positive rudder yaws the nose left, which in the steady state pushes
        # the side force (and Ny) negative: drive Ny to zero
        i_yaw = self._i_yaw + k_lat_i * ny * dt_s
        if i_yaw > yaw_i_max:
            i_yaw = yaw_i_max
        elif i_yaw < -yaw_i_max:
            i_yaw = -yaw_i_max
        self._i_yaw = i_yaw
        rud = scaler * (k_yaw_p * (r - r_turn) + k_lat_p * ny) + i_yaw
        self._set_rud(1.0 if rud > 1.0 else -1.0 if rud < -1.0 else rud)

        # ---- height: altitude -> climb rate -> pitch angle
        hdot_c = k_alt_p * (self.altitude_sp_m - h)
        if hdot_c > cmax:
            hdot_c = cmax
        elif hdot_c < -cmax:
            hdot_c = -cmax
        e_hdot = hdot_c - hdot
        i_climb = self._i_climb + k_climb_i * e_hdot * dt_s
        if i_climb > pitch_i_max:
            i_climb = pitch_i_max
        elif i_climb < -pitch_i_max:
            i_climb = -pitch_i_max
        self._i_climb = i_climb
        theta_c = self._theta_base + k_climb_p * e_hdot + i_climb
        if theta_c > pitch_max:
            theta_c = pitch_max
        elif theta_c < pitch_min:
            theta_c = pitch_min

        # ---- pitch: angle -> rate (+ the pitch rate of a level banked turn) -> elevator
        q_turn = psi_dot * sin_phi * cos_theta
        q_c = k_pitch_p * (theta_c - theta)
        if q_c > qmax:
            q_c = qmax
        elif q_c < -qmax:
            q_c = -qmax
        e_q = q_c + q_turn - q
        # elevator is trailing-edge-down positive: a nose-up demand needs a negative command
        i_ele = self._i_ele - k_pitch_rate_i * e_q * dt_s * scaler
        if i_ele > ele_i_max:
            i_ele = ele_i_max
        elif i_ele < -ele_i_max:
            i_ele = -ele_i_max
        self._i_ele = i_ele
        ele = i_ele - scaler * k_pitch_rate_p * e_q
        self._set_ele(1.0 if ele > 1.0 else -1.0 if ele < -1.0 else ele)

        # ---- airspeed: throttle PI about the trimmed throttle
        e_v = self.airspeed_sp_m_s - v
        thr_unsat = self._thr_trim + k_speed_p * e_v + self._i_speed
        # conditional integration: do not wind up against the throttle stops
        if not ((thr_unsat >= thr_max and e_v > 0.0) or (thr_unsat <= thr_min and e_v < 0.0)):
            self._i_speed += k_speed_i * e_v * dt_s
        self._set_thr(thr_min if thr_unsat < thr_min else thr_max if thr_unsat > thr_max else thr_unsat)


# the order in which FlightController.update unpacks its gains
_GAIN_ORDER = (
    "roll_angle_p_1_s", "roll_rate_max_rad_s", "roll_rate_p_norm_per_rad_s",
    "roll_rate_ff_norm_per_rad_s", "roll_rate_i_norm_per_rad", "roll_i_max_norm",
    "yaw_rate_p_norm_per_rad_s", "lat_accel_p_norm_per_g", "lat_accel_i_norm_per_g_s", "yaw_i_max_norm",
    "alt_p_1_s", "climb_rate_max_m_s", "climb_p_rad_per_m_s", "climb_i_rad_per_m", "pitch_i_max_rad",
    "pitch_max_rad", "pitch_min_rad",
    "pitch_angle_p_1_s", "pitch_rate_max_rad_s", "pitch_rate_p_norm_per_rad_s",
    "pitch_rate_i_norm_per_rad", "elevator_i_max_norm",
    "speed_p_norm_per_m_s", "speed_i_norm_per_m", "throttle_min_norm", "throttle_max_norm",
    "scaling_speed_m_s", "scaler_min", "scaler_max",
)
