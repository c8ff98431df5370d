"""What the vehicle sends: the streamed messages built from the aircraft's state, and
STATUSTEXT within its rate limit (:class:`TelemetryMixin`, a part of :class:`aircraft.vehicle.Vehicle`).

Part of :mod:`aircraft.vehicle`.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from comms import ardupilot as ap
from comms.frames import course_enu_to_ned, enu_to_ned
from guidance.angles import wrap_2pi, wrap_pi
from guidance.units import FT_TO_M
from comms.mavlink_messages import (
    Attitude,
    AutopilotVersion,
    ExtendedSysState,
    GlobalPositionInt,
    GpsRawInt,
    Heartbeat,
    HomePosition,
    LocalPositionNed,
    MissionCurrent,
    StatusText,
    SysStatus,
    SystemTime,
    VfrHud,
)

M = mavlink2

#: STATUSTEXT rate limit, simulated clock: a burst of this many, then this rate
STATUSTEXT_BURST = 10
STATUSTEXT_RATE_HZ = 5.0

#: flight software version in AUTOPILOT_VERSION (major, minor, patch), FIRMWARE_VERSION_TYPE_DEV
FLIGHT_SW_VERSION = (0, 1, 0)


class TelemetryMixin:
    """The telemetry side of :class:`aircraft.vehicle.Vehicle` (its state is the vehicle's)."""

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

    def _vel_ned(self) -> tuple[float, float, float]:
        """The ground velocity, NED, m/s."""
        return tuple(r() * FT_TO_M for r in self._rd_vel_ned_fps)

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
        # each message reads only what it carries (the same doubles as reading everything)
        st = self.fleet.state()
        i = self.index
        psi = wrap_2pi(self._rd_psi())  # JSBSim psi is already the NED heading
        if msg_id == M.MAVLINK_MSG_ID_ATTITUDE:
            return Attitude(now_s, float(st.bank_rad[i]), self._rd_theta(), wrap_pi(psi),
                            self._rd_p(), self._rd_q(), self._rd_r())
        up = float(st.alt_m[i])
        alt_msl = up + self.config.origin_h_m
        if msg_id == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            return GlobalPositionInt(now_s, float(st.lat_deg[i]), float(st.lon_deg[i]), alt_msl, up,
                                     self._vel_ned(), psi)
        if msg_id == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            x, y = (float(v) for v in st.pos_m[i])
            return LocalPositionNed(now_s, tuple(float(v) for v in enu_to_ned((x, y, up))), self._vel_ned())
        gs = float(st.ground_speed_m_s[i])
        if msg_id == M.MAVLINK_MSG_ID_VFR_HUD:
            climb_m_s = -self._vel_ned()[2]  # ENU up = -NED down, exactly
            return VfrHud(float(st.airspeed_m_s[i]), gs, psi, self._rd_throttle(), alt_msl, climb_m_s)
        if msg_id == M.MAVLINK_MSG_ID_GPS_RAW_INT:
            return GpsRawInt(now_s, M.GPS_FIX_TYPE_3D_FIX, float(st.lat_deg[i]), float(st.lon_deg[i]), alt_msl,
                             hdop=0.8, vdop=1.2, ground_speed_m_s=gs,
                             course_ned_rad=float(course_enu_to_ned(float(st.course_rad[i]))), satellites_visible=14)
        return None

