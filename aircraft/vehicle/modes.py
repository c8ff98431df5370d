"""The vehicle's flight modes and arming: entering a mode, the guided timeout (:class:`StreamLoss`),
the bank it flies itself in GUIDED and RTL, the airspeed target (:class:`ModesMixin`, a part of
:class:`aircraft.vehicle.Vehicle`).

Part of :mod:`aircraft.vehicle`.
"""

from __future__ import annotations

import dataclasses
import logging

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from aircraft.vehicle.config import GuidedPoint, StreamLoss
from aircraft.vehicle.guided_point import guided_point_bank_rad
from comms import ardupilot as ap
from comms.ardupilot import PlaneMode
from fdm.flight_controller import FlightMode

log = logging.getLogger("aircraft.vehicle")  # one logger name for the whole vehicle, as before the split

M = mavlink2


class ModesMixin:
    """The mode side of :class:`aircraft.vehicle.Vehicle` (its state is the vehicle's)."""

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

