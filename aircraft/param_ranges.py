"""The safe range of every parameter the simulated vehicle exposes, and where it comes from.

A PARAM_SET outside its parameter's range (or non-finite, or breaking one of the
combination rules of :func:`gain_combination_error`) is refused by
:mod:`aircraft.vehicle`: the answer is a PARAM_VALUE with the value still in force and a
(rate-limited) STATUSTEXT saying why, as ArduPlane answers a refused set.

Where a parameter has an ArduPlane equivalent, the ArduPlane range is quoted from
ArduPilot's parameter metadata (the ``@Range`` lines the parameter documentation is
generated from), converted to shoal's SI units:

* ``libraries/APM_Control/AP_RollController.cpp``: RLL2SRV_TCONST 0.4..1.0 s,
  RLL2SRV_RMAX 0..180 deg/s (0 = no limit), RLL_RATE_P 0.08..0.35, RLL_RATE_I 0.01..0.6,
  RLL_RATE_IMAX 0..1, RLL_RATE_FF 0..3.0 (AC_PID run in radians, output 1 = full throw:
  the same units as shoal's ``norm per rad/s``);
* ``libraries/APM_Control/AP_PitchController.cpp``: PTCH2SRV_TCONST 0.4..1.0 s,
  PTCH2SRV_RMAX_UP/DN 0..100 deg/s, PTCH_RATE_P 0.08..0.35, PTCH_RATE_I 0.01..0.6,
  PTCH_RATE_IMAX 0..1;
* ``libraries/APM_Control/AP_YawController.cpp``: YAW2SRV_DAMP 0..2, YAW2SRV_SLIP 0..4,
  YAW2SRV_INT 0..2, YAW2SRV_IMAX 0..4500 cdeg of 4500 (0..1 of full throw);
* ``libraries/AP_TECS/AP_TECS.cpp``: TECS_CLMB_MAX 0.1..20 m/s;
* ``ArduPlane/Parameters.cpp``: ROLL_LIMIT_DEG 0..90, PTCH_LIM_MAX_DEG 0..90,
  PTCH_LIM_MIN_DEG -90..0, AIRSPEED_MIN / AIRSPEED_MAX 5..100 m/s, THR_MIN / THR_MAX
  0..100 %, SCALING_SPEED 0..50 m/s, WP_LOITER_RAD -32767..32767 m, SYSID_MYGCS
  (MAV_GCS_SYSID) 1..255.

ArduPlane's ranges are for any airframe; shoal's are for one (the shoal_uav model,
tuned between 16 and 28 m/s at 120 Hz) and its controller, whose loops differ from
ArduPlane's in places (its roll and pitch angle loops are proportional gains, not time
constants; its integrators are per radian of integrated rate error). So each range below
is the intersection of the ArduPlane one (where there is one) with the values measured
flyable on shoal_uav by ``benchmarks/sweep_params.py`` (each parameter swept over its
range in short JSBSim flights with turns and a climb: no ground impact, no stall, no bank
above 75 deg, nothing non-finite), and where shoal's tuned default lies outside the
ArduPlane range the range is the measured one and says so (``source``). The sweep's
figures are in ``docs/vehicle_params.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from fdm.flight_controller import ControllerGains


@dataclass(frozen=True)
class ParamRange:
    """The values a parameter may be set to: ``lo <= v <= hi`` (in the parameter's own
    unit, ``unit``), whole numbers only when ``integer``; ``source`` says where the range
    comes from."""

    lo: float
    hi: float
    unit: str
    source: str
    integer: bool = False

    def error(self, v: float) -> str | None:
        """Why ``v`` is refused, or None. The ends are taken with a relative tolerance of
        1e-6, the resolution of the float32 a PARAM_SET carries."""
        if not math.isfinite(v):
            return "not finite"
        if self.integer and v != math.floor(v):
            return f"must be a whole number {self.lo:g}..{self.hi:g}"
        tol = 1e-6 * max(abs(self.lo), abs(self.hi), 1e-3)
        if not self.lo - tol <= v <= self.hi + tol:
            return f"must be {self.lo:g}..{self.hi:g}{(' ' + self.unit) if self.unit else ''}"
        return None


def _ap(name: str, lo: float, hi: float, note: str = "") -> str:
    return f"ArduPlane {name} {lo:g}..{hi:g}" + (f"; {note}" if note else "")


#: the safe range of each controller gain (field of ControllerGains, in its unit)
GAIN_RANGES: dict[str, ParamRange] = {
    "roll_angle_p_1_s": ParamRange(2.0, 8.0, "1/s", "measured; ArduPlane RLL2SRV_TCONST 0.4..1.0 s is 1..2.5 1/s, "
                                   "shoal's roll loop is tuned faster (default 5 = 0.2 s)"),
    "roll_rate_max_rad_s": ParamRange(0.5, math.pi, "rad/s", _ap("RLL2SRV_RMAX", 0, 180, "deg/s; 0 there = no limit, "
                                                               "here no roll at all: measured lower bound")),
    "roll_rate_p_norm_per_rad_s": ParamRange(0.08, 0.35, "norm/(rad/s)", _ap("RLL_RATE_P", 0.08, 0.35)),
    "roll_rate_ff_norm_per_rad_s": ParamRange(0.0, 3.0, "norm/(rad/s)", _ap("RLL_RATE_FF", 0, 3.0)),
    "roll_rate_i_norm_per_rad": ParamRange(0.01, 4.0, "norm/rad", "ArduPlane RLL_RATE_I 0.01..0.6; the top "
                                           "measured, shoal's default is 2"),
    "roll_i_max_norm": ParamRange(0.0, 1.0, "norm", _ap("RLL_RATE_IMAX", 0, 1)),
    "yaw_rate_p_norm_per_rad_s": ParamRange(0.0, 2.0, "norm/(rad/s)", _ap("YAW2SRV_DAMP", 0, 2)),
    "lat_accel_p_norm_per_g": ParamRange(0.0, 4.0, "norm/g", _ap("YAW2SRV_SLIP", 0, 4)),
    "lat_accel_i_norm_per_g_s": ParamRange(0.0, 6.0, "norm/(g s)", "measured; ArduPlane YAW2SRV_INT 0..2, "
                                           "shoal's default is 3"),
    "yaw_i_max_norm": ParamRange(0.0, 1.0, "norm", _ap("YAW2SRV_IMAX", 0, 4500, "cdeg of 4500 = 0..1")),
    "alt_p_1_s": ParamRange(0.2, 2.0, "1/s", "measured (ArduPlane's TECS has no such gain)"),
    "climb_rate_max_m_s": ParamRange(1.5, 20.0, "m/s", _ap("TECS_CLMB_MAX", 0.1, 20, "m/s; below 1.5 with the "
                                                           "height loop's other gains low it hardly climbs (measured)")),
    "climb_p_rad_per_m_s": ParamRange(0.02, 0.2, "rad/(m/s)", "measured (no ArduPlane equivalent)"),
    "climb_i_rad_per_m": ParamRange(0.0075, 0.1, "rad/m", "measured (no ArduPlane equivalent)"),
    "pitch_i_max_rad": ParamRange(0.06, 0.5, "rad", "measured (no ArduPlane equivalent)"),
    "pitch_max_rad": ParamRange(math.radians(9.0), math.radians(30.0), "rad",
                                _ap("PTCH_LIM_MAX_DEG", 0, 90, "deg; below 9 deg it hardly climbs with the height loop's other "
                                    "gains low (measured); above 30 deg "
                                    "argued: more than shoal_uav's thrust holds at 22 m/s")),
    "pitch_min_rad": ParamRange(math.radians(-30.0), math.radians(-5.0), "rad",
                                _ap("PTCH_LIM_MIN_DEG", -90, 0, "deg; 0 cannot descend (measured); below -30 "
                                    "deg argued: a dive past AIRSPEED_MAX")),
    "pitch_angle_p_1_s": ParamRange(1.0, 8.0, "1/s", "measured; ArduPlane PTCH2SRV_TCONST 0.4..1.0 s is "
                                    "1..2.5 1/s, shoal's default is 4"),
    "pitch_rate_max_rad_s": ParamRange(0.3, math.radians(100.0), "rad/s",
                                       _ap("PTCH2SRV_RMAX_UP", 0, 100, "deg/s; 0 there = no limit")),
    "pitch_rate_p_norm_per_rad_s": ParamRange(0.08, 0.35, "norm/(rad/s)", _ap("PTCH_RATE_P", 0.08, 0.35)),
    "pitch_rate_i_norm_per_rad": ParamRange(0.2, 2.0, "norm/rad", "measured (ArduPlane PTCH_RATE_I 0.01..0.6): "
                                            "below 0.2, with the pitch loop's other gains low, it dives; "
                                            "shoal's default is 0.8"),
    "elevator_i_max_norm": ParamRange(0.1, 1.0, "norm", _ap("PTCH_RATE_IMAX", 0, 1, "the integrator holds the "
                                                            "trim elevator: at least 0.1 (argued, see the corners)")),
    "speed_p_norm_per_m_s": ParamRange(0.01, 0.3, "norm/(m/s)", "measured (ArduPlane's TECS has no such gain)"),
    "speed_i_norm_per_m": ParamRange(0.0, 0.2, "norm/m", "measured (no ArduPlane equivalent)"),
    "throttle_min_norm": ParamRange(0.0, 0.45, "norm", _ap("THR_MIN", 0, 100, "%; at 0.9 it overspeeds "
                                                           "(measured), 0.45 flies")),
    "throttle_max_norm": ParamRange(0.5, 1.0, "norm", _ap("THR_MAX", 0, 100, "%; at 0.1 it stalls in the "
                                                          "climb (measured), 0.5 flies")),
    "scaling_speed_m_s": ParamRange(12.0, 35.0, "m/s", _ap("SCALING_SPEED", 0, 50, "m/s; about the flight "
                                                           "envelope (measured)")),
    "scaler_min": ParamRange(0.2, 1.0, "1", "measured (ArduPlane clips its speed scaler to 0.5..2)"),
    "scaler_max": ParamRange(1.0, 3.0, "1", "measured (ArduPlane clips its speed scaler to 0.5..2)"),
}

#: the vehicle's other parameters (the ones with their own setter in aircraft.vehicle)
ROLL_LIMIT_DEG = ParamRange(5.0, 75.0, "deg", _ap("ROLL_LIMIT_DEG", 0, 90, "above 75 deg the aircraft banks past "
                                                  "the issue's 75 deg limit"))
#: the shoal_uav's airspeed envelope (its tuning range 16..28 m/s, with a margin measured flyable)
AIRSPEED_ENVELOPE = ParamRange(14.0, 32.0, "m/s", _ap("AIRSPEED_MIN/MAX", 5, 100, "m/s; shoal_uav flies "
                                                      "14..32 (measured)"))
WP_LOITER_RAD = ParamRange(-32767.0, 32767.0, "m", _ap("WP_LOITER_RAD", -32767, 32767, "|r| >= 1"), integer=True)
GCS_SYSID = ParamRange(1.0, 255.0, "", _ap("MAV_GCS_SYSID (SYSID_MYGCS)", 1, 255), integer=True)
GUIDED_TIMEOUT_S = ParamRange(0.1, 60.0, "s", "argued: ArduPlane's is a fixed 3 s; under 0.1 s a 10 Hz stream "
                              "times out between targets, over 60 s an aircraft flies a dead stream for a minute")
#: MIN_GROUNDSPEED's range, m/s: ArduPlane's parameter (m/s since 4.5) has no bound that means
#: anything for this airframe, so shoal bounds it at 40 m/s, well above AIRSPEED_MAX: the
#: airspeed target it raises is limited to AIRSPEED_MAX anyway
MIN_GROUNDSPEED_M_S = ParamRange(0.0, 40.0, "m/s", "ArduPlane MIN_GROUNDSPEED; shoal: 0..40 m/s")
#: ARMING_CHECK's range (ArduPlane: a bitmask of checks, 1 = all)
ARMING_CHECK = ParamRange(0.0, float(2**31 - 1), "bitmask", "ArduPlane ARMING_CHECK", integer=True)
#: RTL_ALTITUDE's range, m above home (-1 = keep the altitude RTL is entered at)
RTL_ALTITUDE_M = ParamRange(-1.0, 1000.0, "m", "ArduPlane RTL_ALTITUDE (-1 = current)")
#: RTL_RADIUS's range, m (0 = WP_LOITER_RAD; ArduPlane: -32767..32767)
RTL_RADIUS_M = ParamRange(-32767.0, 32767.0, "m", "ArduPlane RTL_RADIUS", integer=True)


def gain_combination_error(g: ControllerGains) -> str | None:
    """Rules between gains that each lie in their range: why ``g`` is refused, or None.

    THR_MIN at least 0.3 below THR_MAX (argued: the speed loop needs the trim throttle,
    about 0.3 to 0.5 on shoal_uav, inside the band with room either side to speed up and
    slow down across the 16..28 m/s envelope; a band of 0 is a fixed throttle, the
    THR_MIN > THR_MAX of the issue's sweep clamps to nonsense); SH_RLL_RATE_P + SH_RLL_RATE_FF
    at least 0.3 norm per rad/s (measured: with the roll loop's other gains at their low ends,
    P + FF = 0.18 lags the bank command by 37 deg, 0.28 flies). The other orderings
    (pitch_min < 0 < pitch_max, scaler_min <= 1 <= scaler_max) hold by the ranges, and the
    loop-at-a-time corners of ``benchmarks/sweep_params.py --mode corners`` (every gain of a
    loop at its low end, then all at the high end) fly.
    """
    if not g.throttle_min_norm <= g.throttle_max_norm - 0.3 + 1e-6:
        return "THR_MIN must be at least 0.3 below THR_MAX"
    if g.roll_rate_p_norm_per_rad_s + g.roll_rate_ff_norm_per_rad_s < 0.3 - 1e-6:
        return "SH_RLL_RATE_P + SH_RLL_RATE_FF must be >= 0.3"
    return None
