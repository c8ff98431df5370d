"""aircraft.vehicle as a ground station sees it (issue 15), against a plain pymavlink client in
lockstep (simulated clock, real UDP on 127.0.0.1): home, landed state, SYS_STATUS health bits,
AUTOPILOT_VERSION, ARMING_CHECK, DO_CHANGE_SPEED ground speed, RTL, the mission protocol,
refusals told once, a refused PARAM_SET, MAVLink FTP refused at once.

Every value is held against the vehicle's own truth (its configuration, its JSBSim state).
The ArduPlane behaviour each test expects is the one :mod:`comms.ardupilot` documents with
its source; MAVSDK's health rules are written out below from MAVSDK's ``telemetry_impl.cpp``.
Times are simulated seconds, exact to one step (1/60 s).
"""

import math

import numpy as np
import pytest
from pymavlink import mavutil

from aircraft.vehicle import FLIGHT_SW_VERSION
from comms import ardupilot as ap
from comms.ardupilot import PlaneMode
from fdm.geo import GeoOrigin, enu_to_geodetic
from mavlink_support import lockstep_vehicle, plain_client

ML = mavutil.mavlink
DT = 1.0 / 60.0
SYSID = 4


def command(ls, cmd, *params, max_s=1.0, conn=None):
    conn = ls.conn if conn is None else conn
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(SYSID, 1, cmd, 0, *p)
    hit = ls.run_until(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, max_s)
    return None if hit is None else hit[1]


def mavsdk_health_all_ok(sys_status, home_received: bool) -> bool:
    """MAVSDK's ``health_all_ok`` from one SYS_STATUS (``TelemetryImpl::process_sys_status``):
    gyro, accel and mag calibration = present and healthy; global and local position = GPS
    present and healthy; armable = PREARM_CHECK healthy; and a HOME_POSITION received."""
    present, health = sys_status.onboard_control_sensors_present, sys_status.onboard_control_sensors_health

    def ok(bit):
        return bool(present & bit) and bool(health & bit)

    return (ok(ML.MAV_SYS_STATUS_SENSOR_3D_GYRO) and ok(ML.MAV_SYS_STATUS_SENSOR_3D_ACCEL)
            and ok(ML.MAV_SYS_STATUS_SENSOR_3D_MAG) and ok(ML.MAV_SYS_STATUS_SENSOR_GPS)
            and bool(health & ML.MAV_SYS_STATUS_PREARM_CHECK) and home_received)


# --------------------------------------------------------------------------------- home
def test_home_is_where_the_vehicle_started_answered_to_request_message_and_get_home_position():
    origin = GeoOrigin(46.5, 7.25, 412.0)
    with lockstep_vehicle(SYSID, DT, origin_lat_deg=origin.lat_deg, origin_lon_deg=origin.lon_deg,
                          origin_h_m=origin.h_m, pos_enu_m=(150.0, -80.0)) as ls:
        ls.step(int(5.0 / DT))  # fly away from it first
        v = ls.vehicle
        lat, lon, _ = enu_to_geodetic(150.0, -80.0, 0.0, origin)
        for cmd, params in ((ML.MAV_CMD_REQUEST_MESSAGE, (ML.MAVLINK_MSG_ID_HOME_POSITION,)),
                            (ML.MAV_CMD_GET_HOME_POSITION, ())):
            ls.received.clear()
            ack = command(ls, cmd, *params)
            assert ack is not None and ack.result == ML.MAV_RESULT_ACCEPTED, cmd
            ls.step()
            (_, hp), = ls.of_type("HOME_POSITION")
            assert hp.latitude == round(lat * 1e7) and hp.longitude == round(lon * 1e7)
            assert hp.altitude == 412000  # mm above sea level: the origin's height
            # home in the local NED frame of LOCAL_POSITION_NED: north -80 m, east 150 m, down 0
            assert (hp.x, hp.y, hp.z) == pytest.approx((-80.0, 150.0, 0.0), abs=1e-4)
            assert list(hp.q) == [1.0, 0.0, 0.0, 0.0] and (hp.approach_x, hp.approach_y, hp.approach_z) == (0, 0, 0)
            assert hp.time_usec == pytest.approx(v.time_s * 1e6, abs=3 * DT * 1e6)  # sent two steps ago
        # GLOBAL_POSITION_INT's relative_alt is the height above that home
        hit = ls.run_until(lambda m: m.get_type() == "GLOBAL_POSITION_INT", 1.0)
        gpi = hit[1]
        assert (gpi.alt - gpi.relative_alt) == pytest.approx(412000, abs=1)
        assert ls.vehicle.counters.statustexts_sent == 0


def test_home_position_streams_when_asked(ls_gcs):
    ls = ls_gcs
    assert command(ls, ML.MAV_CMD_SET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_HOME_POSITION, 500000).result == 0
    t0 = ls.vehicle.time_s
    ls.step(int(4.0 / DT))
    n = sum(1 for t, m in ls.of_type("HOME_POSITION") if t > t0)
    assert abs(n - 8) <= 1, n


@pytest.fixture
def ls_gcs():
    with lockstep_vehicle(SYSID, DT) as pair:
        yield pair


# ------------------------------------------------------------------------ state, health
def test_extended_sys_state_says_in_air_at_1hz(ls_gcs):
    ls = ls_gcs
    ls.step(int(5.0 / DT))
    states = [m for _, m in ls.of_type("EXTENDED_SYS_STATE")]
    assert len(states) in (5, 6)
    assert all(m.landed_state == ML.MAV_LANDED_STATE_IN_AIR and m.vtol_state == ML.MAV_VTOL_STATE_UNDEFINED
               for m in states)
    # the aircraft is indeed flying: 100 m up at its airspeed
    st = ls.vehicle.fleet.state()
    assert st.alt_m[0] > 90.0 and st.airspeed_m_s[0] > 20.0


def test_sys_status_has_the_prearm_and_geofence_bits_as_arduplane_and_mavsdk_health_is_all_ok(ls_gcs):
    ls = ls_gcs
    command(ls, ML.MAV_CMD_GET_HOME_POSITION)
    ls.step(int(2.0 / DT))
    ss = ls.of_type("SYS_STATUS")[-1][1]
    prearm, fence = ML.MAV_SYS_STATUS_PREARM_CHECK, ML.MAV_SYS_STATUS_GEOFENCE
    assert ss.onboard_control_sensors_present & prearm and ss.onboard_control_sensors_enabled & prearm
    assert ss.onboard_control_sensors_health & prearm
    # no fence: not present, not enabled, but healthy (so MAVProxy sees no breach)
    assert not ss.onboard_control_sensors_present & fence and not ss.onboard_control_sensors_enabled & fence
    assert ss.onboard_control_sensors_health & fence
    assert ss.onboard_control_sensors_health & ML.MAV_SYS_STATUS_AHRS
    assert mavsdk_health_all_ok(ss, home_received=bool(ls.of_type("HOME_POSITION")))

    # ARMING_CHECK 0: the pre-arm bit stays present, no longer enabled nor healthy (GCS_Common)
    ls.conn.mav.param_set_send(SYSID, 1, b"ARMING_CHECK", 0.0, ML.MAV_PARAM_TYPE_INT32)
    ls.step(int(1.5 / DT))
    ss = ls.of_type("SYS_STATUS")[-1][1]
    assert ss.onboard_control_sensors_present & prearm
    assert not ss.onboard_control_sensors_enabled & prearm and not ss.onboard_control_sensors_health & prearm
    assert ls.vehicle.arming_check == 0


def test_arming_check_is_arduplane_s_default_all():
    with lockstep_vehicle(SYSID, DT, start_armed=False) as ls:
        ls.conn.mav.param_request_read_send(SYSID, 1, b"ARMING_CHECK", -1)
        hit = ls.run_until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "ARMING_CHECK", 1.0)
        assert hit is not None and hit[1].param_value == 1.0 and hit[1].param_type == ML.MAV_PARAM_TYPE_INT32
        # disarmed, the checks pass: pre-arm healthy, so MAVSDK's is_armable is true
        ls.step(int(1.5 / DT))
        ss = ls.of_type("SYS_STATUS")[-1][1]
        assert ss.onboard_control_sensors_health & ML.MAV_SYS_STATUS_PREARM_CHECK


def test_autopilot_version_has_arduplane_s_capabilities_that_are_implemented(ls_gcs):
    ls = ls_gcs
    assert command(ls, ML.MAV_CMD_REQUEST_MESSAGE, ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == 0
    (_, av), = ls.of_type("AUTOPILOT_VERSION")
    caps = av.capabilities
    for bit in (ML.MAV_PROTOCOL_CAPABILITY_MAVLINK2, ML.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT,
                ML.MAV_PROTOCOL_CAPABILITY_MISSION_INT, ML.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                ML.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET, ML.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST):
        assert caps & bit, bit
    for bit in (ML.MAV_PROTOCOL_CAPABILITY_FTP, ML.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,
                ML.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, ML.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT):
        assert not caps & bit, bit
    assert caps == ap.CAPABILITIES
    major, minor, patch = FLIGHT_SW_VERSION
    assert av.flight_sw_version == (major << 24) | (minor << 16) | (patch << 8) | ML.FIRMWARE_VERSION_TYPE_DEV
    assert av.flight_sw_version != 0
    assert av.uid == SYSID


# ---------------------------------------------------------------------------- commands
def test_ground_speed_change_sets_the_minimum_ground_speed_as_arduplane(ls_gcs):
    """DO_CHANGE_SPEED type 1 = MIN_GROUNDSPEED: above the cruise ground speed it raises the
    airspeed until the ground speed is reached; below it, nothing changes."""
    ls = ls_gcs
    v = ls.vehicle
    ack = command(ls, ML.MAV_CMD_DO_CHANGE_SPEED, ML.SPEED_TYPE_GROUNDSPEED, 25.0, -1)
    assert ack.result == ML.MAV_RESULT_ACCEPTED
    assert any(m.text == "Set groundspeed 25" for _, m in ls.of_type("STATUSTEXT"))
    assert v.param_value("MIN_GROUNDSPEED") == 25.0 and v.param_value("AIRSPEED_CRUISE") == 22.0
    ls.step(int(25.0 / DT))
    st = v.fleet.state()
    assert st.ground_speed_m_s[0] == pytest.approx(25.0, abs=0.5)  # still air: airspeed raised to it
    vfr = ls.of_type("VFR_HUD")[-1][1]
    assert vfr.groundspeed == pytest.approx(25.0, abs=0.5)
    # a minimum below the cruise speed: back to the cruise airspeed
    assert command(ls, ML.MAV_CMD_DO_CHANGE_SPEED, ML.SPEED_TYPE_GROUNDSPEED, 15.0, -1).result == 0
    ls.step(int(25.0 / DT))
    assert v.fleet.state().airspeed_m_s[0] == pytest.approx(22.0, abs=0.5)
    assert command(ls, ML.MAV_CMD_DO_CHANGE_SPEED, ML.SPEED_TYPE_GROUNDSPEED, -5.0, -1).result == ML.MAV_RESULT_DENIED


def test_ground_speed_in_a_headwind_is_held_by_flying_faster():
    with lockstep_vehicle(SYSID, DT, course_rad=0.0, wind_enu_m_s=(-5.0, 0.0, 0.0)) as ls:  # east, 5 m/s head
        v = ls.vehicle
        assert command(ls, ML.MAV_CMD_DO_CHANGE_SPEED, ML.SPEED_TYPE_GROUNDSPEED, 20.0, -1).result == 0
        ls.step(int(30.0 / DT))
        st = v.fleet.state()
        print(f"\n[measured] headwind 5 m/s, MIN_GROUNDSPEED 20: ground speed {st.ground_speed_m_s[0]:.2f} m/s, "
              f"airspeed {st.airspeed_m_s[0]:.2f} m/s")
        assert st.ground_speed_m_s[0] == pytest.approx(20.0, abs=0.7)
        assert st.airspeed_m_s[0] > 24.0  # 22 m/s cruise would give 17 m/s over ground


def _rtl_run(mode_command):
    """Start 150 m up heading east, fly 20 s, RTL: returns (lockstep, the times and ENU
    positions and altitudes sampled each step after the RTL command)."""
    ls_cm = lockstep_vehicle(SYSID, DT, course_rad=0.0, alt_m=150.0)
    ls = ls_cm.__enter__()
    ls.step(int(20.0 / DT))
    ack = mode_command(ls)
    assert ack is not None and ack.result == ML.MAV_RESULT_ACCEPTED
    t, pos, alt = [], [], []
    for _ in range(int(110.0 / DT)):
        ls.step()
        st = ls.vehicle.fleet.state()
        t.append(ls.vehicle.time_s)
        pos.append(tuple(st.pos_m[0]))
        alt.append(float(st.alt_m[0]))
    return ls_cm, ls, np.array(t), np.array(pos), np.array(alt)


def test_rtl_flies_home_then_circles_it_at_the_loiter_radius_and_rtl_altitude():
    ls_cm, ls, t, pos, alt = _rtl_run(
        lambda ls: command(ls, ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PlaneMode.RTL))
    try:
        v = ls.vehicle
        assert v.plane_mode is PlaneMode.RTL
        hb = ls.of_type("HEARTBEAT")[-1][1]
        assert hb.custom_mode == PlaneMode.RTL and mavutil.mode_string_v10(hb) == "RTL"
        home = np.array([v.home.east_m, v.home.north_m])
        d = np.hypot(*(pos - home).T)
        assert d[0] > 400.0  # it was far away
        radius = v.rtl_loiter_radius_m
        assert radius == 60.0  # RTL_RADIUS 0: WP_LOITER_RAD
        late = t > t[0] + 60.0  # the last 50 s: circling
        print(f"\n[measured] RTL from {d[0]:.0f} m: distance to home over the last 50 s "
              f"{d[late].min():.1f}..{d[late].max():.1f} m (radius {radius:g} m), altitude "
              f"{alt[late].min():.1f}..{alt[late].max():.1f} m (RTL_ALTITUDE 100 m)")
        assert np.all(np.abs(d[late] - radius) < 2.0)
        assert np.all(np.abs(alt[late] - 100.0) < 1.0)  # came down from 150 m to RTL_ALTITUDE
        # clockwise (positive radius): the angle about home decreases (ENU, counter-clockwise positive)
        ang = np.unwrap(np.arctan2(*(pos[late] - home).T[::-1]))
        assert ang[-1] - ang[0] < -2.0 * math.pi
        # and GUIDED attitude targets are ignored in RTL
        assert v.counters.attitude_targets_applied == 0
    finally:
        ls_cm.__exit__(None, None, None)


def test_return_to_launch_command_switches_to_rtl(ls_gcs):
    ls = ls_gcs
    ack = command(ls, ML.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    assert ack.result == ML.MAV_RESULT_ACCEPTED and ls.vehicle.plane_mode is PlaneMode.RTL
    ls.step(int(1.5 / DT))
    assert ls.of_type("HEARTBEAT")[-1][1].custom_mode == PlaneMode.RTL


# ----------------------------------------------------------------------------- missions
def test_mission_download_is_home_as_item_0_and_uploads_are_refused(ls_gcs):
    ls = ls_gcs
    v = ls.vehicle
    ls.conn.mav.mission_request_list_send(SYSID, 1, ML.MAV_MISSION_TYPE_MISSION)
    (_, mc) = ls.run_until(lambda m: m.get_type() == "MISSION_COUNT", 1.0)
    assert mc.count == 1 and mc.mission_type == ML.MAV_MISSION_TYPE_MISSION and mc.target_system == 255
    ls.conn.mav.mission_request_int_send(SYSID, 1, 0, ML.MAV_MISSION_TYPE_MISSION)
    (_, it) = ls.run_until(lambda m: m.get_type() == "MISSION_ITEM_INT", 1.0)
    assert it.seq == 0 and it.command == ML.MAV_CMD_NAV_WAYPOINT and it.frame == ML.MAV_FRAME_GLOBAL
    assert it.x == round(v.home.lat_deg * 1e7) and it.y == round(v.home.lon_deg * 1e7)
    assert it.z == pytest.approx(v.home.alt_msl_m)
    ls.conn.mav.mission_request_send(SYSID, 1, 0, ML.MAV_MISSION_TYPE_MISSION)  # the float variant
    (_, itf) = ls.run_until(lambda m: m.get_type() == "MISSION_ITEM", 1.0)
    assert itf.x == pytest.approx(v.home.lat_deg, abs=1e-5) and itf.y == pytest.approx(v.home.lon_deg, abs=1e-5)
    ls.conn.mav.mission_request_int_send(SYSID, 1, 1, ML.MAV_MISSION_TYPE_MISSION)  # past the end
    (_, ack) = ls.run_until(lambda m: m.get_type() == "MISSION_ACK", 1.0)
    assert ack.type == ML.MAV_MISSION_INVALID_SEQUENCE
    ls.conn.mav.mission_ack_send(SYSID, 1, ML.MAV_MISSION_ACCEPTED, ML.MAV_MISSION_TYPE_MISSION)
    # no fence, no rally points
    for mt in (ML.MAV_MISSION_TYPE_FENCE, ML.MAV_MISSION_TYPE_RALLY):
        ls.conn.mav.mission_request_list_send(SYSID, 1, mt)
        (_, mc) = ls.run_until(lambda m: m.get_type() == "MISSION_COUNT", 1.0)
        assert mc.count == 0 and mc.mission_type == mt
    # an upload: refused with a clear MISSION_ACK, no item requested
    ls.received.clear()
    ls.conn.mav.mission_count_send(SYSID, 1, 3, ML.MAV_MISSION_TYPE_MISSION)
    (_, ack) = ls.run_until(lambda m: m.get_type() == "MISSION_ACK", 1.0)
    assert ack.type == ML.MAV_MISSION_DENIED and not ls.of_type("MISSION_REQUEST_INT")
    assert v.counters.missions_refused == 1 and v.counters.handler_errors == 0
    # clearing (MISSION_CLEAR_ALL, or an upload of nothing) is accepted and leaves home
    ls.conn.mav.mission_clear_all_send(SYSID, 1, ML.MAV_MISSION_TYPE_MISSION)
    (_, ack) = ls.run_until(lambda m: m.get_type() == "MISSION_ACK", 1.0)
    assert ack.type == ML.MAV_MISSION_ACCEPTED
    ls.conn.mav.mission_count_send(SYSID, 1, 0, ML.MAV_MISSION_TYPE_MISSION)
    (_, ack) = ls.run_until(lambda m: m.get_type() == "MISSION_ACK", 1.0)
    assert ack.type == ML.MAV_MISSION_ACCEPTED and len(v.mission_items()) == 1
    # MISSION_CURRENT streamed, as ArduPlane's EXTENDED_STATUS group: nothing to fly
    ls.step(int(1.5 / DT))
    cur = ls.of_type("MISSION_CURRENT")[-1][1]
    assert cur.seq == 0 and cur.mission_state == ML.MISSION_STATE_NO_MISSION


# ------------------------------------------------------------------------------ refusals
def test_repeated_unsupported_requests_get_an_ack_each_and_one_statustext_per_client(ls_gcs):
    """MAVSDK asks again every few seconds for what it misses: 20 of each of three refused
    requests over 10 s give 60 COMMAND_ACKs and 3 STATUSTEXTs, only to the asking client; a
    second client gets its own 3."""
    ls = ls_gcs
    other = plain_client(ls.vehicle.address, source_system=254)
    try:
        requests = ((ML.MAV_CMD_REQUEST_MESSAGE, 9999, ML.MAV_RESULT_DENIED),
                    (ML.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, ML.MAV_RESULT_DENIED),
                    (31999, 0, ML.MAV_RESULT_UNSUPPORTED))
        acks, other_texts = [], []

        def drain_other():  # keep its socket buffer from filling up
            while (m := other.recv_match(blocking=False)) is not None:
                if m.get_type() == "STATUSTEXT":
                    other_texts.append(m.text)

        for _ in range(20):
            for cmd, p1, _result in requests:
                ls.conn.mav.command_long_send(SYSID, 1, cmd, 0, p1, 1000, 0, 0, 0, 0, 0)
            acks += [m for _, m in ls.step(int(0.5 / DT)) if m.get_type() == "COMMAND_ACK"]
            drain_other()
        assert len(acks) == 60
        for cmd, _p1, result in requests:
            assert [a.result for a in acks if a.command == cmd] == [result] * 20
        texts = [m.text for _, m in ls.of_type("STATUSTEXT")]
        assert len(texts) == 3, texts
        assert ls.vehicle.counters.statustexts_repeated == 57
        # the other client asks once: its own text, which the first client does not get
        other.mav.command_long_send(SYSID, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
        assert other_texts == []  # the first client's refusals were told to it alone
        ls.step(int(0.5 / DT))
        drain_other()
        assert other_texts == ["Unsupported command 31999"]
        assert len(ls.of_type("STATUSTEXT")) == 3
    finally:
        other.close()


def test_a_refused_param_set_is_answered_with_the_old_value_every_time_and_explained_once(ls_gcs):
    """As ArduPilot: PARAM_VALUE with the value in force. MAVSDK re-sends a set whose answer
    does not match (its retries); each try is answered at once, the reason told once."""
    ls = ls_gcs
    v = ls.vehicle
    answers = []
    for _ in range(4):
        ls.conn.mav.param_set_send(SYSID, 1, b"WP_LOITER_RAD", 0.5, ML.MAV_PARAM_TYPE_REAL32)
        hit = ls.run_until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "WP_LOITER_RAD", 0.2)
        assert hit is not None
        answers.append(hit[1].param_value)
    assert answers == [60.0] * 4 and v.loiter_radius_m == 60.0
    assert v.counters.param_sets_rejected == 4
    texts = [m.text for _, m in ls.of_type("STATUSTEXT")]
    assert len(texts) == 1 and texts[0].startswith("WP_LOITER_RAD ")
    # and PARAM_ERROR (MAVSDK's refusal) to the asking client, each try, naming the error
    ls.run_until(lambda m: False, 0.1)
    errors = [m for _, m in ls.of_type("PARAM_ERROR")]
    assert len(errors) == 4 and v.counters.param_errors_sent == 4
    assert {(m.param_id, m.error, m.target_system) for m in errors} == {
        ("WP_LOITER_RAD", ML.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE, ls.conn.mav.srcSystem)}


def test_mavlink_ftp_is_refused_at_once_with_a_nak():
    """MAVProxy fetches parameters by FTP first: a NAK (unknown command) lets it fall back to
    PARAM_REQUEST_LIST at once instead of after its FTP timeout."""
    with lockstep_vehicle(SYSID, DT) as ls:
        header = (7).to_bytes(2, "little") + bytes([3, 4, 16, 0, 0, 0]) + (0).to_bytes(4, "little")  # OpenFileRO
        payload = header + b"@PARAM/param.pck" + bytes(251 - 12 - 16)
        ls.conn.mav.file_transfer_protocol_send(0, SYSID, 1, list(payload))
        (_, m) = ls.run_until(lambda m: m.get_type() == "FILE_TRANSFER_PROTOCOL", 1.0)
        raw = bytes(m.payload)
        seq, session, opcode, size, req_opcode = int.from_bytes(raw[0:2], "little"), raw[2], raw[3], raw[4], raw[5]
        assert (seq, session, opcode, size, req_opcode, raw[12]) == (8, 3, 129, 1, 4, 7)
        assert m.target_system == 255 and m.target_component == 250


def test_an_ftp_reply_is_never_answered():
    """ACK and NAK are replies: answering them would let one spoofed frame start an endless
    NAK exchange between two vehicles."""
    with lockstep_vehicle(SYSID, DT) as ls:
        for opcode in (128, 129):
            header = (7).to_bytes(2, "little") + bytes([3, opcode, 1, 4, 0, 0]) + (0).to_bytes(4, "little")
            ls.conn.mav.file_transfer_protocol_send(0, SYSID, 1, list(header + bytes([7]) + bytes(251 - 13)))
        assert ls.run_until(lambda m: m.get_type() == "FILE_TRANSFER_PROTOCOL", 1.0) is None
        assert ls.vehicle.counters.ftp_replies_ignored == 2


def test_hostile_mission_ftp_and_speed_messages_are_answered_without_errors(ls_gcs):
    """Extreme field values in the new handlers: each answered or refused, none raising."""
    ls = ls_gcs
    v = ls.vehicle
    rng = np.random.default_rng(15)
    for _ in range(200):
        seq, mt = int(rng.integers(0, 65536)), int(rng.integers(0, 256))
        ls.conn.mav.mission_request_list_send(SYSID, 1, mt)
        ls.conn.mav.mission_request_int_send(SYSID, 1, seq, mt)
        ls.conn.mav.mission_request_send(SYSID, 1, seq, mt)
        ls.conn.mav.mission_count_send(SYSID, 1, seq, mt)
        ls.conn.mav.file_transfer_protocol_send(0, SYSID, 1, [int(b) for b in rng.integers(0, 256, 251)])
        x = float(rng.choice([math.nan, math.inf, -math.inf, -1e30, 1e30, -2.0, -1.0, 0.0, 1e6]))
        ls.conn.mav.command_long_send(SYSID, 1, ML.MAV_CMD_DO_CHANGE_SPEED, 0, float(rng.integers(0, 4)), x, x,
                                      0, 0, 0, 0)
        for name in (b"RTL_ALTITUDE", b"RTL_RADIUS", b"MIN_GROUNDSPEED", b"ARMING_CHECK"):
            ls.conn.mav.param_set_send(SYSID, 1, name, x, ML.MAV_PARAM_TYPE_REAL32)
        ls.step()
    ls.step(int(2.0 / DT))
    assert v.counters.handler_errors == 0 and v.counters.publish_errors == 0 and v.state_finite()
    assert v.min_groundspeed_m_s <= 40.0 and -1.0 <= v.rtl_altitude_m <= 1000.0
    assert ls.vehicle.fleet.state().airspeed_m_s[0] <= v.airspeed_max_m_s + 1.0
