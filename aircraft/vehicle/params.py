"""The vehicle's parameters: the table PARAM_REQUEST_LIST / _READ / PARAM_SET work on, each
with its range and setter (:class:`ParamsMixin`, a part of :class:`aircraft.vehicle.Vehicle`).

Part of :mod:`aircraft.vehicle`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from aircraft import param_ranges as pr
from comms import ardupilot as ap
from comms.mavlink_messages import ParamError, ParamSet, ParamValue, Received
from fdm.flight_controller import ControllerInputError, FlightMode

M = mavlink2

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



@dataclass
class _Param:
    name: str
    get: Callable[[], float]
    set: Callable[[float], str | None] | None  # returns an error text, or None when applied
    param_type: int = M.MAV_PARAM_TYPE_REAL32



class ParamsMixin:
    """The parameter side of :class:`aircraft.vehicle.Vehicle` (its state is the vehicle's)."""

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
            err = pr.ARMING_CHECK.error(v)
            if err is None:
                self.arming_check = int(v)
            return err

        def set_min_groundspeed(v: float):
            err = pr.MIN_GROUNDSPEED_M_S.error(v)
            if err is None:
                self.min_groundspeed_m_s = v
                self._update_speed_target()
            return err

        def set_rtl_altitude(v: float):
            err = pr.RTL_ALTITUDE_M.error(v)
            if err is None and v != -1.0:
                if v < 0.0:
                    return "must be -1 (keep the altitude) or an altitude above home"
                err = self._altitude_error(self.home.up_m + v)
            if err is None:
                self.rtl_altitude_m = v
            return err

        def set_rtl_radius(v: float):
            err = pr.RTL_RADIUS_M.error(v)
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

