"""aircraft.vehicle in lockstep with a plain pymavlink client (simulated clock, real UDP on
127.0.0.1): identity, streams and their rates, commands and their ACKs, GUIDED attitude
targets, the guided timeout fallback, parameters, bad addressing.

Each test steps the vehicle by 1/60 s and drains the client after every step, so times
below are simulated seconds, exact to one step (1/60 s) unless stated otherwise.
"""

import dataclasses
import math

import pytest
from pymavlink import mavutil

from aircraft.flight_controller import ControllerGains, FlightMode
from aircraft.vehicle import CONTROLLER_GAIN_PARAMS, Vehicle, VehicleConfig, VehicleError
from comms.ardupilot import PlaneMode
from comms.frames import course_enu_to_ned
from mavlink_support import BANK_30_RAD, Lockstep, plain_client, send_bank

ML = mavutil.mavlink
DT = 1.0 / 60.0


@pytest.fixture
def ls():
    with Vehicle(VehicleConfig(port=0, sysid=3)) as v:
        conn = plain_client(v.address)
        try:
            yield Lockstep(v, conn, DT)
        finally:
            conn.close()


def command(ls, cmd, *params, target=3, max_s=1.0):
    p = list(params) + [0.0] * (7 - len(params))
    ls.conn.mav.command_long_send(target, 1, cmd, 0, *p)
    hit = ls.run_until(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, max_s)
    return None if hit is None else hit[1]


def set_guided(ls):
    ack = command(ls, ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 15)
    assert ack is not None and ack.result == ML.MAV_RESULT_ACCEPTED


def rate_hz(ls, mtype, window_s):
    t0 = ls.vehicle.time_s
    ls.step(int(round(window_s / DT)))
    n = sum(1 for t, m in ls.received if t > t0 and m.get_type() == mtype)
    return n / window_s


# ----------------------------------------------------------------------------- identity
def test_heartbeat_is_a_fixed_wing_arduplane_at_1hz(ls):
    ls.step(int(5.0 / DT))
    hbs = [m for _, m in ls.of_type("HEARTBEAT")]
    assert len(hbs) in (5, 6)
    hb = hbs[-1]
    assert hb.get_srcSystem() == 3 and hb.get_srcComponent() == 1
    assert hb.type == ML.MAV_TYPE_FIXED_WING and hb.autopilot == ML.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.custom_mode == PlaneMode.FLY_BY_WIRE_B
    assert hb.base_mode & ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and hb.base_mode & ML.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == ML.MAV_STATE_ACTIVE
    # pymavlink's own ArduPlane mode table names it
    assert mavutil.mode_string_v10(hb) == "FBWB"


def test_default_stream_rates(ls):
    ls.step(int(6.0 / DT))
    for mtype, hz in (("ATTITUDE", 10), ("GLOBAL_POSITION_INT", 5), ("LOCAL_POSITION_NED", 5), ("VFR_HUD", 4),
                      ("GPS_RAW_INT", 2), ("SYS_STATUS", 1)):
        n = len(ls.of_type(mtype))
        assert abs(n - 6 * hz) <= 1, (mtype, n)


def test_set_message_interval_and_get(ls):
    ack = command(ls, ML.MAV_CMD_SET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_ATTITUDE, 40000)  # 25 Hz
    assert ack.result == ML.MAV_RESULT_ACCEPTED
    ack = command(ls, ML.MAV_CMD_SET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_GPS_RAW_INT, -1)  # off
    assert ack.result == ML.MAV_RESULT_ACCEPTED
    assert rate_hz(ls, "ATTITUDE", 4.0) == pytest.approx(25.0, abs=0.5)
    assert rate_hz(ls, "GPS_RAW_INT", 2.0) == 0.0
    ls.received.clear()
    assert command(ls, ML.MAV_CMD_GET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_ATTITUDE).result == ML.MAV_RESULT_ACCEPTED
    (_, mi), = ls.of_type("MESSAGE_INTERVAL")
    assert mi.message_id == ML.MAVLINK_MSG_ID_ATTITUDE and mi.interval_us == 40000
    # back to the default
    assert command(ls, ML.MAV_CMD_SET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_ATTITUDE, 0).result == 0
    assert rate_hz(ls, "ATTITUDE", 3.0) == pytest.approx(10.0, abs=0.5)


def test_request_data_stream_groups(ls):
    ls.conn.mav.request_data_stream_send(3, 1, ML.MAV_DATA_STREAM_EXTRA1, 2, 1)  # ATTITUDE
    ls.conn.mav.request_data_stream_send(3, 1, ML.MAV_DATA_STREAM_POSITION, 0, 0)  # stop
    ls.step(2)
    assert rate_hz(ls, "ATTITUDE", 5.0) == pytest.approx(2.0, abs=0.25)
    assert rate_hz(ls, "GLOBAL_POSITION_INT", 2.0) == 0.0
    assert rate_hz(ls, "LOCAL_POSITION_NED", 2.0) == 0.0
    assert rate_hz(ls, "VFR_HUD", 4.0) == pytest.approx(4.0, abs=0.3)  # other groups untouched


def test_telemetry_matches_the_simulation(ls):
    """After 10 s of a 30-degree turn (so course, velocity and heading are all non-trivial)
    every position/velocity message agrees with the JSBSim state to its wire resolution."""
    set_guided(ls)
    for _ in range(int(10.0 / DT)):
        send_bank(ls.conn, 3, BANK_30_RAD)
        ls.step()
    v = ls.vehicle
    fresh = {}
    # all messages sampled on the same step: ask for each once, now
    for mid in (ML.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, ML.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                ML.MAVLINK_MSG_ID_ATTITUDE, ML.MAVLINK_MSG_ID_VFR_HUD, ML.MAVLINK_MSG_ID_GPS_RAW_INT):
        ls.conn.mav.command_long_send(3, 1, ML.MAV_CMD_REQUEST_MESSAGE, 0, mid, 0, 0, 0, 0, 0, 0)
    v.service(v.time_s)  # answered at once, before the aircraft moves again
    st = v.fleet.state()
    while (m := ls.conn.recv_match(blocking=False)) is not None:
        fresh.setdefault(m.get_type(), m)
    x, y = st.pos_m[0]
    up = st.alt_m[0]
    course = st.course_rad[0]
    gs = st.ground_speed_m_s[0]
    vn, ve = gs * math.sin(course), gs * math.cos(course)
    g = fresh["GLOBAL_POSITION_INT"]
    assert g.lat * 1e-7 == pytest.approx(st.lat_deg[0], abs=1e-7)
    assert g.lon * 1e-7 == pytest.approx(st.lon_deg[0], abs=1e-7)
    assert g.relative_alt / 1000 == pytest.approx(up, abs=1e-3)
    assert (g.vx / 100, g.vy / 100) == pytest.approx((vn, ve), abs=0.006)
    lp = fresh["LOCAL_POSITION_NED"]
    assert (lp.x, lp.y, lp.z) == pytest.approx((y, x, -up), abs=1e-3)
    assert (lp.vx, lp.vy) == pytest.approx((vn, ve), abs=1e-4)
    a = fresh["ATTITUDE"]
    assert a.roll == pytest.approx(st.bank_rad[0], abs=1e-6)
    assert abs(a.roll - BANK_30_RAD) < math.radians(1.0)
    hud = fresh["VFR_HUD"]
    assert hud.airspeed == pytest.approx(st.airspeed_m_s[0], abs=1e-4)
    assert hud.groundspeed == pytest.approx(gs, abs=1e-4)
    gps = fresh["GPS_RAW_INT"]
    assert math.radians(gps.cog / 100) == pytest.approx(course_enu_to_ned(course), abs=math.radians(0.01))
    # heading (yaw) and course agree within the sideslip of a coordinated turn, no wind
    assert abs(((g.hdg - gps.cog) / 100 + 180) % 360 - 180) < 2.0


# ------------------------------------------------------------------------ GUIDED and bank
def test_guided_attitude_target_flies_the_bank(ls):
    set_guided(ls)
    t0 = ls.vehicle.time_s
    hit = ls.run_until(lambda m: m.get_type() == "ATTITUDE" and abs(m.roll - BANK_30_RAD) < math.radians(2.0),
                       3.0, every_step=lambda t: send_bank(ls.conn, 3, BANK_30_RAD))
    assert hit is not None
    t_reach = hit[0] - t0
    print(f"\n[measured] lockstep: 30 deg within 2 deg after {t_reach:.3f} s simulated")
    assert t_reach < 1.0  # simulated seconds, 10 Hz ATTITUDE included
    assert ls.vehicle.counters.attitude_targets_applied > 0


def test_attitude_target_outside_guided_is_ignored(ls):
    for _ in range(60):
        send_bank(ls.conn, 3, BANK_30_RAD)
        ls.step()
    assert ls.vehicle.counters.attitude_targets_ignored == 60
    assert abs(ls.vehicle.fleet.state().bank_rad[0]) < math.radians(1.0)


def test_malformed_attitude_target_is_counted(ls):
    set_guided(ls)
    ls.conn.mav.set_attitude_target_send(0, 3, 1, 0b11000110, [0.0, 0.0, 0.0, 0.0], 0, 0, 0, 0)
    ls.conn.mav.set_attitude_target_send(0, 3, 1, 0b11000110, [math.nan, 0.0, 0.0, 0.0], 0, 0, 0, 0)
    ls.step(2)
    assert ls.vehicle.counters.attitude_targets_malformed == 2
    assert ls.vehicle.bank_command_rad == 0.0


def test_fallback_after_the_guided_timeout(ls):
    set_guided(ls)
    t_last = None
    for _ in range(int(2.0 / DT)):
        send_bank(ls.conn, 3, BANK_30_RAD)
        t_last = ls.vehicle.time_s
        ls.step()
    hit = ls.run_until(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode != 15, 5.0)
    assert hit is not None
    t_fb, hb = hit
    # the vehicle read the last target in the step after t_last; it falls back on the first
    # step more than 3 s after that
    print(f"\n[measured] lockstep: fallback {t_fb - t_last:.3f} s simulated after the last target")
    assert 3.0 < t_fb - t_last <= 3.0 + 3 * DT
    assert hb.custom_mode == PlaneMode.LOITER and hb.system_status == ML.MAV_STATE_CRITICAL
    texts = [m.text for _, m in ls.of_type("STATUSTEXT")]
    assert any("Guided attitude timeout" in t and "LOITER" in t for t in texts)
    assert ls.vehicle.flight_mode is FlightMode.LOITER and ls.vehicle.counters.fallbacks == 1
    # a GCS taking over again clears the failsafe
    set_guided(ls)
    hit = ls.run_until(lambda m: m.get_type() == "HEARTBEAT", 1.5)
    assert hit[1].custom_mode == 15 and hit[1].system_status == ML.MAV_STATE_ACTIVE


def test_fallback_without_any_target_and_wings_level_option():
    cfg = VehicleConfig(port=0, sysid=3, fallback_mode=FlightMode.WINGS_LEVEL, guided_timeout_s=1.0,
                        start_mode=PlaneMode.LOITER)
    with Vehicle(cfg) as v:
        conn = plain_client(v.address)
        ls = Lockstep(v, conn, DT)
        ls.step(int(3.0 / DT))  # loitering: banked
        assert abs(v.fleet.state().bank_rad[0]) > math.radians(15)
        set_guided(ls)
        t0 = v.time_s
        hit = ls.run_until(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode != 15, 3.0)
        assert hit is not None and 1.0 < hit[0] - t0 <= 1.0 + 2 * DT
        assert hit[1].custom_mode == PlaneMode.FLY_BY_WIRE_B
        ls.step(int(3.0 / DT))
        assert abs(v.fleet.state().bank_rad[0]) < math.radians(1.0)  # wings level
        conn.close()


def test_do_change_speed(ls):
    ack = command(ls, ML.MAV_CMD_DO_CHANGE_SPEED, ML.SPEED_TYPE_AIRSPEED, 25.0, -1)
    assert ack.result == ML.MAV_RESULT_ACCEPTED
    ls.step(int(20.0 / DT))
    assert ls.vehicle.fleet.state().airspeed_m_s[0] == pytest.approx(25.0, abs=0.5)
    assert command(ls, ML.MAV_CMD_DO_CHANGE_SPEED, 0, 99.0, -1).result == ML.MAV_RESULT_DENIED
    assert command(ls, ML.MAV_CMD_DO_CHANGE_SPEED, 1, 20.0, -1).result == ML.MAV_RESULT_DENIED
    assert ls.vehicle.param_value("AIRSPEED_CRUISE") == 25.0


# ----------------------------------------------------------------------------- commands
@pytest.mark.parametrize("cmd, params, result", [
    (31999, (), ML.MAV_RESULT_UNSUPPORTED),                                    # unknown command
    (ML.MAV_CMD_NAV_TAKEOFF, (), ML.MAV_RESULT_UNSUPPORTED),                   # known to MAVLink, not here
    (ML.MAV_CMD_DO_SET_MODE, (1, 99), ML.MAV_RESULT_DENIED),                   # no such mode
    (ML.MAV_CMD_DO_SET_MODE, (0, 15), ML.MAV_RESULT_DENIED),                   # custom-mode flag missing
    (ML.MAV_CMD_DO_SET_MODE, (1, math.nan), ML.MAV_RESULT_DENIED),             # malformed
    (ML.MAV_CMD_DO_SET_MODE, (1, 0), ML.MAV_RESULT_FAILED),                    # MANUAL: no pilot here
    (ML.MAV_CMD_COMPONENT_ARM_DISARM, (0.5,), ML.MAV_RESULT_DENIED),           # malformed
    (ML.MAV_CMD_COMPONENT_ARM_DISARM, (math.inf,), ML.MAV_RESULT_DENIED),      # malformed
    (ML.MAV_CMD_COMPONENT_ARM_DISARM, (0,), ML.MAV_RESULT_FAILED),             # disarm in flight refused
    (ML.MAV_CMD_COMPONENT_ARM_DISARM, (1,), ML.MAV_RESULT_ACCEPTED),           # already armed
    (ML.MAV_CMD_SET_MESSAGE_INTERVAL, (9999, 1000), ML.MAV_RESULT_DENIED),     # not streamed
    (ML.MAV_CMD_SET_MESSAGE_INTERVAL, (30, math.nan), ML.MAV_RESULT_DENIED),   # malformed
    (ML.MAV_CMD_REQUEST_MESSAGE, (9999,), ML.MAV_RESULT_DENIED),
    (ML.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, (1,), ML.MAV_RESULT_ACCEPTED),
])
def test_every_command_gets_one_ack(ls, cmd, params, result):
    ack = command(ls, cmd, *params)
    assert ack is not None, "silence"
    assert ack.result == result
    assert ack.target_system == 255 and ack.target_component == 250
    ls.step(30)
    assert len([m for _, m in ls.of_type("COMMAND_ACK")]) == 1
    assert ls.vehicle.link_counters.frames_dropped == 0 and ls.vehicle.counters.handler_errors == 0


def test_refusals_are_explained_in_a_statustext(ls):
    command(ls, 31999)
    ls.step(2)
    assert any("31999" in m.text for _, m in ls.of_type("STATUSTEXT"))


def test_command_int_and_set_mode_message(ls):
    ls.conn.mav.command_int_send(3, 1, 0, ML.MAV_CMD_DO_SET_MODE, 0, 0, 1, 12, 0, 0, 0, 0, 0)
    hit = ls.run_until(lambda m: m.get_type() == "COMMAND_ACK", 1.0)
    assert hit[1].command == ML.MAV_CMD_DO_SET_MODE and hit[1].result == 0
    assert ls.vehicle.plane_mode is PlaneMode.LOITER
    # the SET_MODE message: ArduPilot answers with a COMMAND_ACK for "command" 11
    ls.conn.mav.set_mode_send(3, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 15)
    hit = ls.run_until(lambda m: m.get_type() == "COMMAND_ACK", 1.0)
    assert hit[1].command == 11 and hit[1].result == 0
    assert ls.vehicle.plane_mode is PlaneMode.GUIDED
    ls.conn.mav.set_mode_send(3, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 77)
    hit = ls.run_until(lambda m: m.get_type() == "COMMAND_ACK", 1.0)
    assert hit[1].command == 11 and hit[1].result == ML.MAV_RESULT_DENIED


def test_force_disarm_and_arm(ls):
    ack = command(ls, ML.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
    assert ack.result == ML.MAV_RESULT_ACCEPTED
    hit = ls.run_until(lambda m: m.get_type() == "HEARTBEAT", 1.5)
    assert not hit[1].base_mode & ML.MAV_MODE_FLAG_SAFETY_ARMED and hit[1].system_status == ML.MAV_STATE_STANDBY
    ls.step(int(2.0 / DT))
    throttle = ls.vehicle.fleet.fdms[0].get_property_manager().get_node("fcs/throttle-cmd-norm").get_double_value
    assert throttle() == 0.0  # motor off
    assert command(ls, ML.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == ML.MAV_RESULT_ACCEPTED
    ls.step(int(1.0 / DT))
    assert ls.vehicle.armed and throttle() > 0.0


def test_autopilot_version(ls):
    command(ls, ML.MAV_CMD_REQUEST_MESSAGE, ML.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    (_, av), = ls.of_type("AUTOPILOT_VERSION")
    assert av.capabilities & ML.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert av.capabilities & ML.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET


def test_messages_for_another_system_are_dropped_and_counted(ls):
    ls.conn.mav.command_long_send(42, 1, ML.MAV_CMD_DO_SET_MODE, 0, 1, 15, 0, 0, 0, 0, 0)
    ls.conn.mav.command_long_send(3, 77, ML.MAV_CMD_DO_SET_MODE, 0, 1, 15, 0, 0, 0, 0, 0)
    ls.conn.mav.set_mode_send(42, 1, 15)
    send_bank(ls.conn, 42, BANK_30_RAD)
    ls.conn.mav.param_request_list_send(42, 1)
    ls.step(30)
    assert ls.vehicle.counters.wrong_target == 5
    assert ls.of_type("COMMAND_ACK") == [] and ls.of_type("PARAM_VALUE") == []
    assert ls.vehicle.plane_mode is PlaneMode.FLY_BY_WIRE_B
    # broadcast (target 0) is for everyone
    assert command(ls, ML.MAV_CMD_DO_SET_MODE, 1, 12, target=0).result == 0


# --------------------------------------------------------------------------- parameters
def test_param_list_read_and_set(ls):
    v = ls.vehicle
    ls.conn.mav.param_request_list_send(3, 1)
    ls.step(3)
    values = [m for _, m in ls.of_type("PARAM_VALUE")]
    n = len(v.param_names)
    assert len(values) == n and {m.param_index for m in values} == set(range(n))
    assert all(m.param_count == n for m in values)
    by_name = {m.param_id: m.param_value for m in values}
    assert by_name["SYSID_THISMAV"] == 3 and by_name["ROLL_LIMIT_DEG"] == pytest.approx(45.0)
    assert by_name["SH_RLL_ANG_P"] == pytest.approx(ControllerGains().roll_angle_p_1_s)
    assert all(len(name) <= 16 for name in by_name)

    ls.received.clear()
    ls.conn.mav.param_request_read_send(3, 1, b"AIRSPEED_CRUISE", -1)
    ls.conn.mav.param_request_read_send(3, 1, b"", 1)
    ls.step(2)
    got = [(m.param_id, m.param_index) for _, m in ls.of_type("PARAM_VALUE")]
    assert got == [("AIRSPEED_CRUISE", v.param_names.index("AIRSPEED_CRUISE")), ("ROLL_LIMIT_DEG", 1)]

    ls.received.clear()
    ls.conn.mav.param_set_send(3, 1, b"ROLL_LIMIT_DEG", 20.0, ML.MAV_PARAM_TYPE_REAL32)
    ls.conn.mav.param_set_send(3, 1, b"ROLL_LIMIT_DEG", 90.0, ML.MAV_PARAM_TYPE_REAL32)  # out of range
    ls.conn.mav.param_set_send(3, 1, b"SYSID_THISMAV", 9.0, ML.MAV_PARAM_TYPE_INT16)    # read-only
    ls.conn.mav.param_set_send(3, 1, b"SH_RLL_ANG_P", 4.0, ML.MAV_PARAM_TYPE_REAL32)
    ls.conn.mav.param_set_send(3, 1, b"NO_SUCH_PARAM", 1.0, ML.MAV_PARAM_TYPE_REAL32)
    ls.step(2)
    echoed = [(m.param_id, m.param_value) for _, m in ls.of_type("PARAM_VALUE")]
    assert echoed == [("ROLL_LIMIT_DEG", 20.0), ("ROLL_LIMIT_DEG", 20.0), ("SYSID_THISMAV", 3.0),
                      ("SH_RLL_ANG_P", 4.0)]
    assert v.counters.param_sets_applied == 2 and v.counters.param_sets_rejected == 2
    assert v.counters.param_unknown == 1
    assert v.fleet.controllers[0].gains.roll_angle_p_1_s == 4.0
    texts = " ".join(m.text for _, m in ls.of_type("STATUSTEXT"))
    assert "ROLL_LIMIT_DEG" in texts and "NO_SUCH_PARAM" in texts
    # the new limit holds: a 30-degree target flies 20 degrees
    set_guided(ls)
    for _ in range(int(3.0 / DT)):
        send_bank(ls.conn, 3, BANK_30_RAD)
        ls.step()
    assert v.fleet.state().bank_rad[0] == pytest.approx(math.radians(20.0), abs=math.radians(0.5))


def test_every_controller_gain_is_a_parameter():
    assert set(CONTROLLER_GAIN_PARAMS) == {f.name for f in dataclasses.fields(ControllerGains)}
    names = list(CONTROLLER_GAIN_PARAMS.values())
    assert len(set(names)) == len(names) and all(len(n) <= 16 for n in names)


# ------------------------------------------------------------------------------- config
@pytest.mark.parametrize("kw, match", [
    (dict(sysid=0), "sysid"),
    (dict(realtime_step_s=0.01), "realtime_step_s"),
    (dict(start_mode=PlaneMode.MANUAL), "start_mode"),
    (dict(airspeed_m_s=40.0), "airspeed_m_s"),
    (dict(stream_rates_hz=((9999, 1.0),)), "stream_rates_hz"),
    (dict(fallback_mode=FlightMode.GUIDED), "fallback_mode"),
])
def test_config_is_validated(kw, match):
    with pytest.raises(VehicleError, match=match):
        VehicleConfig(**kw)


def test_shared_fleet_two_vehicles():
    """Part-3 shape: one fleet, two endpoints; the caller steps the fleet between
    service() and publish()."""
    from fdm.jsbsim_fleet import JsbsimFleet

    with JsbsimFleet(47.0, 8.0, [[0, 0], [0, 300]], 0.0, 22.0, 100.0) as fleet:
        v1 = Vehicle(VehicleConfig(port=0, sysid=1), fleet=fleet, index=0)
        v2 = Vehicle(VehicleConfig(port=0, sysid=2), fleet=fleet, index=1)
        c1, c2 = plain_client(v1.address), plain_client(v2.address)
        try:
            c1.mav.command_long_send(1, 1, ML.MAV_CMD_DO_SET_MODE, 0, 1, 15, 0, 0, 0, 0, 0)
            seen = {1: set(), 2: set()}
            for _ in range(int(3.0 / DT)):
                send_bank(c1, 1, BANK_30_RAD)
                for v in (v1, v2):
                    v.service(fleet.sim_time_s)
                fleet.step(DT)
                for v in (v1, v2):
                    v.publish(fleet.sim_time_s)
                for sysid, c in ((1, c1), (2, c2)):
                    while (m := c.recv_match(blocking=False)) is not None:
                        seen[sysid].add(m.get_srcSystem())
            assert seen == {1: {1}, 2: {2}}
            bank = fleet.state().bank_rad
            assert abs(bank[0] - BANK_30_RAD) < math.radians(1.0) and abs(bank[1]) < math.radians(1.0)
            with pytest.raises(VehicleError, match="shared fleet"):
                v1.step(DT)
        finally:
            c1.close(), c2.close(), v1.close(), v2.close()
        assert fleet.controllers[0] is not None  # a shared fleet stays open
