"""aircraft.vehicle in lockstep with a plain pymavlink client (simulated clock, real UDP on
127.0.0.1): identity, streams and their rates, SYSTEM_TIME, commands and their ACKs, GUIDED
attitude targets, what the vehicle does when they stop (ArduPlane's guided point, and the
mode-change fallback), DO_REPOSITION and DO_CHANGE_ALTITUDE, parameters, bad addressing.

Each test steps the vehicle by 1/60 s and drains the client after every step, so times
below are simulated seconds, exact to one step (1/60 s) unless stated otherwise.
"""

import dataclasses
import math

import numpy as np
import pytest
from pymavlink import mavutil

from aircraft.vehicle import (
    CONTROLLER_GAIN_PARAMS,
    StreamLoss,
    Vehicle,
    VehicleConfig,
    VehicleError,
    guided_point_bank_rad,
)
from comms.ardupilot import PlaneMode
from comms.frames import course_enu_to_ned
from fdm.flight_controller import ControllerGains, FlightMode
from fdm.geo import GeoOrigin, enu_to_geodetic
from mavlink_support import BANK_30_RAD, Lockstep, lockstep_vehicle, plain_client, send_bank

ML = mavutil.mavlink
DT = 1.0 / 60.0
ORIGIN = GeoOrigin(47.0, 8.0, 0.0)  # VehicleConfig's default origin


def lockstep(**config):
    return lockstep_vehicle(3, DT, **config)


@pytest.fixture
def ls():
    with lockstep() as pair:
        yield pair


@pytest.fixture
def ls_mode_change():
    """The earlier stream-loss behaviour: a mode change to LOITER, announced."""
    with lockstep(stream_loss=StreamLoss.MODE_CHANGE) as pair:
        yield pair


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


def test_malformed_attitude_target_is_counted_and_not_flown(ls):
    set_guided(ls)
    send_bank(ls.conn, 3, BANK_30_RAD)
    ls.step()
    ls.conn.mav.set_attitude_target_send(0, 3, 1, 0b11000110, [0.0, 0.0, 0.0, 0.0], 0, 0, 0, 0)
    ls.conn.mav.set_attitude_target_send(0, 3, 1, 0b11000110, [math.nan, 0.0, 0.0, 0.0], 0, 0, 0, 0)
    ls.step(2)
    assert ls.vehicle.counters.attitude_targets_malformed == 2
    assert ls.vehicle.counters.attitude_targets_applied == 1
    assert ls.vehicle.bank_command_rad == pytest.approx(BANK_30_RAD, abs=1e-6)  # the last good one


def test_mode_change_option_falls_back_to_loiter_after_the_guided_timeout(ls_mode_change):
    ls = ls_mode_change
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
    assert ls.vehicle.counters.stream_losses == 1
    # a GCS taking over again clears the failsafe
    set_guided(ls)
    hit = ls.run_until(lambda m: m.get_type() == "HEARTBEAT", 1.5)
    assert hit[1].custom_mode == 15 and hit[1].system_status == ML.MAV_STATE_ACTIVE


def test_mode_change_option_falls_back_without_any_target_and_to_wings_level():
    cfg = VehicleConfig(port=0, sysid=3, stream_loss=StreamLoss.MODE_CHANGE, fallback_mode=FlightMode.WINGS_LEVEL,
                        guided_timeout_s=1.0, start_mode=PlaneMode.LOITER)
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


# ------------------------------------------------ stream loss like ArduPlane (the default)
LOITER_RADIUS_M = 60.0  # VehicleConfig default, ArduPlane's WP_LOITER_RAD
LAST_ROLL_RAD = math.radians(15.0)


def _angle_about(points, center):
    """Unwrapped angle (rad, counter-clockwise) of ENU points (K, 2) about ``center``."""
    d = np.asarray(points) - np.asarray(center)
    return np.unwrap(np.arctan2(d[:, 1], d[:, 0]))


def _local_positions(ls, after_s):
    """(t, east, north, up) of every LOCAL_POSITION_NED received after vehicle time ``after_s``."""
    return np.array([(t, m.y, m.x, -m.z) for t, m in ls.of_type("LOCAL_POSITION_NED") if t > after_s])


@pytest.fixture(scope="module")
def stream_loss_run():
    """GUIDED entered at the start; 14 s of a wings-level target, 1 s of 15 deg, then silence
    for 110 s. Per step: (vehicle time, bank command, navigating); and what the client got."""
    with lockstep() as ls:
        v = ls.vehicle
        set_guided(ls)
        entered_at = tuple(float(c) for c in v.fleet.state().pos_m[0])
        point = v.guided_point
        for k in range(int(15.0 / DT)):
            send_bank(ls.conn, 3, 0.0 if k < int(14.0 / DT) else LAST_ROLL_RAD)
            ls.step()
        t_last = ls.vehicle.time_s - DT  # the step that read the last target
        steps = []
        for _ in range(int(110.0 / DT)):
            ls.step()
            steps.append((v.time_s, v.bank_command_rad, v.navigating))
        yield dict(ls=ls, v=v, entered_at=entered_at, point=point, t_last=t_last, steps=np.array(steps),
                   counters=v.counters.snapshot())


def test_the_guided_point_is_where_guided_was_entered(stream_loss_run):
    r = stream_loss_run
    assert r["point"] == r["v"].guided_point  # unchanged by the flight
    # entered in the step the command was read, before that step's 1/60 s of flight at 22 m/s
    assert math.dist((r["point"].east_m, r["point"].north_m), r["entered_at"]) < 22.5 * DT
    assert r["point"].radius_m is None  # WP_LOITER_RAD


def test_after_a_stream_loss_the_last_roll_is_held_for_the_timeout_then_the_vehicle_navigates(stream_loss_run):
    r = stream_loss_run
    t, bank, nav = r["steps"].T
    held = t - r["t_last"] <= 3.0
    assert held.any() and np.all(bank[held] == pytest.approx(LAST_ROLL_RAD, abs=1e-6)) and not nav[held].any()
    t_nav = t[np.flatnonzero(nav)[0]]
    print(f"\n[measured] lockstep: navigating {t_nav - r['t_last']:.3f} s simulated after the last target")
    assert 3.0 < t_nav - r["t_last"] <= 3.0 + 2 * DT
    assert nav[t >= t_nav].all()  # and it stays so: no target comes
    assert r["counters"].stream_losses == 1


def test_after_a_stream_loss_the_vehicle_stays_in_guided_and_says_nothing(stream_loss_run):
    r = stream_loss_run
    ls = r["ls"]
    hbs = [m for t, m in ls.of_type("HEARTBEAT") if t > r["t_last"]]
    assert len(hbs) >= 100
    assert all(m.custom_mode == PlaneMode.GUIDED and m.system_status == ML.MAV_STATE_ACTIVE for m in hbs)
    assert ls.of_type("STATUSTEXT") == []
    c = r["counters"]
    assert c.mode_changes == 1 and c.fallbacks == 0  # the one mode change is the test's GUIDED
    assert r["v"].plane_mode is PlaneMode.GUIDED and not r["v"].failsafe


def test_after_a_stream_loss_it_flies_back_and_circles_the_guided_point_clockwise(stream_loss_run):
    """From the LOCAL_POSITION_NED the client logged: over the last 40 s every position is
    within 3 m of the 60 m circle about the guided point, going round it clockwise at
    about V / R (22 / 60 rad/s), at the height it held."""
    r = stream_loss_run
    center = (r["point"].east_m, r["point"].north_m)
    pos = _local_positions(r["ls"], r["t_last"])
    dist = np.hypot(pos[:, 1] - center[0], pos[:, 2] - center[1])
    assert dist.max() > 300.0  # it was far away when the stream stopped
    last = pos[:, 0] > pos[-1, 0] - 40.0
    print(f"\n[measured] last 40 s: {dist[last].min():.2f}..{dist[last].max():.2f} m from the guided point")
    assert np.all(np.abs(dist[last] - LOITER_RADIUS_M) < 3.0)
    turned = _angle_about(pos[last, 1:3], center)
    rate = (turned[-1] - turned[0]) / (pos[last, 0][-1] - pos[last, 0][0])
    assert np.all(np.diff(turned) < 0.0)  # clockwise all the way
    assert rate == pytest.approx(-22.0 / LOITER_RADIUS_M, rel=0.05)
    assert np.all(np.abs(pos[:, 3] - 100.0) < 2.0)


def test_the_vehicle_banks_within_its_roll_limit_while_navigating(stream_loss_run):
    r = stream_loss_run
    t, bank, nav = r["steps"].T
    assert np.abs(bank[nav.astype(bool)]).max() <= math.radians(45.0) + 1e-9
    rolls = [m.roll for t_m, m in r["ls"].of_type("ATTITUDE") if t_m > r["t_last"]]
    assert max(abs(x) for x in rolls) < math.radians(45.0 + 1.5)  # the roll loop overshoots < 1.5 deg


def test_a_new_attitude_target_is_followed_at_once_after_a_stream_loss(ls):
    set_guided(ls)
    for _ in range(int(1.0 / DT)):
        send_bank(ls.conn, 3, 0.0)
        ls.step()
    ls.step(int(4.0 / DT))
    v = ls.vehicle
    assert v.navigating and v.counters.stream_losses == 1
    send_bank(ls.conn, 3, math.radians(-20.0))
    ls.step()
    assert not v.navigating and v.bank_command_rad == pytest.approx(math.radians(-20.0), abs=1e-6)
    for _ in range(int(2.0 / DT)):
        send_bank(ls.conn, 3, math.radians(-20.0))
        ls.step()
        assert v.bank_command_rad == pytest.approx(math.radians(-20.0), abs=1e-6)
    assert v.fleet.state().bank_rad[0] == pytest.approx(math.radians(-20.0), abs=math.radians(1.0))


def test_wp_loiter_rad_sets_the_radius_and_a_negative_one_circles_counter_clockwise(ls):
    v = ls.vehicle
    ls.conn.mav.param_set_send(3, 1, b"WP_LOITER_RAD", -100.0, ML.MAV_PARAM_TYPE_INT16)
    ls.conn.mav.param_set_send(3, 1, b"WP_LOITER_RAD", 0.5, ML.MAV_PARAM_TYPE_INT16)  # refused
    ls.step(2)
    assert v.loiter_radius_m == -100.0 and v.counters.param_sets_rejected == 1
    set_guided(ls)  # no target: it circles where GUIDED was entered at once
    center = (v.guided_point.east_m, v.guided_point.north_m)
    ls.step(int(70.0 / DT))
    pos = _local_positions(ls, v.time_s - 20.0)
    dist = np.hypot(pos[:, 1] - center[0], pos[:, 2] - center[1])
    assert np.all(np.abs(dist - 100.0) < 3.0)
    assert np.all(np.diff(_angle_about(pos[:, 1:3], center)) > 0.0)  # counter-clockwise


def test_guided_point_bank_points_at_the_centre_from_far_and_flies_the_circle_on_it():
    """The lateral law against geometry: on the circle, on course, the bank is the
    coordinated turn of radius R (atan(V^2 / (g R))); far east of the centre heading north
    it turns left, towards it, at the limit; mirrored for counter-clockwise."""
    v, r = 22.0, 60.0
    on = guided_point_bank_rad((r, 0.0), (0.0, -v), v, (0.0, 0.0), r, math.radians(45.0))  # clockwise tangent
    assert on == pytest.approx(math.atan(v * v / (9.80665 * r)), abs=1e-9)
    ccw = guided_point_bank_rad((r, 0.0), (0.0, v), v, (0.0, 0.0), -r, math.radians(45.0))
    assert ccw == pytest.approx(-on, abs=1e-9)
    far = guided_point_bank_rad((2000.0, 0.0), (0.0, v), v, (0.0, 0.0), r, math.radians(45.0))
    assert far == pytest.approx(-math.radians(45.0))
    # a circle too tight for the limit is widened to one it can fly with 5 deg to spare
    r_wide = v * v / (9.80665 * math.tan(math.radians(25.0)))
    tight = guided_point_bank_rad((r_wide, 0.0), (0.0, -v), v, (0.0, 0.0), r, math.radians(30.0))
    assert tight == pytest.approx(math.radians(25.0), abs=1e-9)


# ------------------------------------------------------- DO_REPOSITION, DO_CHANGE_ALTITUDE
def _latlon(east_m, north_m):
    lat, lon, _ = enu_to_geodetic(east_m, north_m, 0.0, ORIGIN)
    return float(lat), float(lon)


def test_do_reposition_in_guided_moves_the_guided_point_and_its_altitude(ls):
    set_guided(ls)  # no attitude target at all: it navigates (about where GUIDED was entered) at once
    v = ls.vehicle
    assert v.navigating
    lat, lon = _latlon(-100.0, 500.0)
    ack = command(ls, ML.MAV_CMD_DO_REPOSITION, -1, 0, 0, 0, lat, lon, 130.0)
    assert ack.result == ML.MAV_RESULT_ACCEPTED
    gp = v.guided_point
    assert math.dist((gp.east_m, gp.north_m), (-100.0, 500.0)) < 1.0  # COMMAND_LONG: float32 degrees
    assert v.hold_altitude_m == pytest.approx(130.0) and v.plane_mode is PlaneMode.GUIDED
    ls.step(int(80.0 / DT))
    pos = _local_positions(ls, v.time_s - 20.0)
    dist = np.hypot(pos[:, 1] - gp.east_m, pos[:, 2] - gp.north_m)
    assert np.all(np.abs(dist - LOITER_RADIUS_M) < 3.0)
    assert np.all(np.abs(pos[:, 3] - 130.0) < 1.0)
    # NaN and 0 keep the altitude held; a radius (param3) and param4 != 0: counter-clockwise
    assert command(ls, ML.MAV_CMD_DO_REPOSITION, -1, 0, 150.0, 1, lat, lon, math.nan).result == 0
    assert v.hold_altitude_m == pytest.approx(130.0) and v.guided_point.radius_m == -150.0
    assert command(ls, ML.MAV_CMD_DO_REPOSITION, -1, 0, 0, 0, lat, lon, 0.0).result == 0
    assert v.hold_altitude_m == pytest.approx(130.0) and v.guided_point.radius_m == -150.0


def test_do_reposition_outside_guided_fails_unless_it_may_change_the_mode(ls):
    v = ls.vehicle
    lat, lon = _latlon(300.0, 0.0)
    before = v.guided_point
    ack = command(ls, ML.MAV_CMD_DO_REPOSITION, -1, 0, 0, 0, lat, lon, 120.0)
    assert ack.result == ML.MAV_RESULT_FAILED  # ArduPlane: FAILED, not DENIED
    assert v.plane_mode is PlaneMode.FLY_BY_WIRE_B and v.guided_point == before and v.hold_altitude_m == 100.0
    ack = command(ls, ML.MAV_CMD_DO_REPOSITION, -1, ML.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, 0, lat, lon, 120.0)
    assert ack.result == ML.MAV_RESULT_ACCEPTED
    hb = [m for _, m in ls.of_type("HEARTBEAT")][-1]  # sent at once, with the mode change
    assert hb.custom_mode == PlaneMode.GUIDED and v.plane_mode is PlaneMode.GUIDED
    assert math.dist((v.guided_point.east_m, v.guided_point.north_m), (300.0, 0.0)) < 1.0
    assert v.hold_altitude_m == pytest.approx(120.0) and v.navigating


def test_do_reposition_as_command_int_takes_dege7_and_the_frame(ls):
    set_guided(ls)
    v = ls.vehicle
    lat, lon = _latlon(250.0, -400.0)
    x, y = round(lat * 1e7), round(lon * 1e7)

    def reposition(frame, x, y, z):
        ls.conn.mav.command_int_send(3, 1, frame, ML.MAV_CMD_DO_REPOSITION, 0, 0, -1, 0, 0, 0, x, y, z)
        return ls.run_until(lambda m: m.get_type() == "COMMAND_ACK", 1.0)[1].result

    assert reposition(ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, x, y, 110.0) == ML.MAV_RESULT_ACCEPTED
    assert math.dist((v.guided_point.east_m, v.guided_point.north_m), (250.0, -400.0)) < 0.02  # 1e-7 deg
    assert v.hold_altitude_m == pytest.approx(110.0)
    assert reposition(ML.MAV_FRAME_GLOBAL_INT, x, y, 140.0) == ML.MAV_RESULT_ACCEPTED  # above sea level
    assert v.hold_altitude_m == pytest.approx(140.0 - v.config.origin_h_m)
    # a terrain frame, a latitude out of range, INT32_MAX ("current position"), an altitude too high
    assert reposition(ML.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, x, y, 110.0) == ML.MAV_RESULT_DENIED
    assert reposition(ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 95 * 10**7, y, 110.0) == ML.MAV_RESULT_DENIED
    assert reposition(ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 2**31 - 1, 2**31 - 1, 110.0) == ML.MAV_RESULT_DENIED
    assert reposition(ML.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, x, y, 5000.0) == ML.MAV_RESULT_DENIED
    assert v.hold_altitude_m == pytest.approx(140.0)  # refusals change nothing


def test_do_change_altitude_climbs_to_the_new_altitude_and_holds_it_in_any_mode(ls):
    v = ls.vehicle  # FBWB: wings level
    ack = command(ls, ML.MAV_CMD_DO_CHANGE_ALTITUDE, 130.0, ML.MAV_FRAME_GLOBAL_RELATIVE_ALT)
    assert ack.result == ML.MAV_RESULT_ACCEPTED and v.hold_altitude_m == pytest.approx(130.0)
    t0 = v.time_s
    hit = ls.run_until(lambda m: m.get_type() == "GLOBAL_POSITION_INT" and abs(m.relative_alt / 1000 - 130.0) < 2.0,
                       30.0)
    assert hit is not None
    print(f"\n[measured] lockstep: 100 -> 130 m within 2 m after {hit[0] - t0:.1f} s simulated")
    assert hit[0] - t0 < 30.0 / 3.0 + 5.0  # climb limited to 3 m/s, then the last metres
    ls.received.clear()
    ls.step(int(10.0 / DT))
    overshoot = max(m.relative_alt / 1000 for _, m in ls.of_type("GLOBAL_POSITION_INT")) - 130.0
    print(f"[measured] overshoot {overshoot:.2f} m")
    assert overshoot < 1.5
    ls.received.clear()
    ls.step(int(5.0 / DT))
    alts = [m.relative_alt / 1000 for _, m in ls.of_type("GLOBAL_POSITION_INT")]
    assert max(abs(a - 130.0) for a in alts) < 0.5  # and holds it
    assert v.param_value("SH_ALT_MSL_M") == pytest.approx(130.0 + v.config.origin_h_m)
    ls.conn.mav.param_set_send(3, 1, b"SH_ALT_MSL_M", 5000.0, ML.MAV_PARAM_TYPE_REAL32)  # the same limits
    ls.step(2)
    assert v.hold_altitude_m == pytest.approx(130.0) and v.counters.param_sets_rejected == 1
    # above sea level (frame 0), and refusals: too high, too low, a terrain frame, NaN
    assert command(ls, ML.MAV_CMD_DO_CHANGE_ALTITUDE, 120.0, ML.MAV_FRAME_GLOBAL).result == 0
    assert v.hold_altitude_m == pytest.approx(120.0 - v.config.origin_h_m)
    for alt, frame in ((5000.0, 3), (5.0, 3), (120.0, ML.MAV_FRAME_GLOBAL_TERRAIN_ALT), (math.nan, 3)):
        assert command(ls, ML.MAV_CMD_DO_CHANGE_ALTITUDE, alt, frame).result == ML.MAV_RESULT_DENIED
    assert v.hold_altitude_m == pytest.approx(120.0)


# ---------------------------------------------------------------------------- SYSTEM_TIME
def test_system_time_is_the_epoch_plus_the_simulated_time_at_1hz():
    epoch = 1767225600.0
    with lockstep(epoch_unix_s=epoch) as ls:
        ls.step(int(4.5 / DT))
        got = [(t, m) for t, m in ls.of_type("SYSTEM_TIME")]
        assert len(got) == 5  # at 0, 1, 2, 3, 4 s
        for t, m in got:
            assert m.get_srcSystem() == 3
            assert abs(m.time_boot_ms / 1000 - t) <= DT + 1e-9  # sent at the end of the step it describes
            # one instant: the unix time (us) and the boot time (ms) differ by the epoch, to the ms
            assert abs(m.time_unix_usec / 1e6 - epoch - m.time_boot_ms / 1000) <= 0.0005 + 1e-6
        assert ls.vehicle.unix_time_s == pytest.approx(epoch + ls.vehicle.time_s)
        assert command(ls, ML.MAV_CMD_SET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_SYSTEM_TIME, 200000).result == 0
        assert rate_hz(ls, "SYSTEM_TIME", 3.0) == pytest.approx(5.0, abs=0.34)


def test_do_change_speed(ls):
    ack = command(ls, ML.MAV_CMD_DO_CHANGE_SPEED, ML.SPEED_TYPE_AIRSPEED, 25.0, -1)
    assert ack.result == ML.MAV_RESULT_ACCEPTED
    ls.step(int(20.0 / DT))
    assert ls.vehicle.fleet.state().airspeed_m_s[0] == pytest.approx(25.0, abs=0.5)
    assert command(ls, ML.MAV_CMD_DO_CHANGE_SPEED, 0, 99.0, -1).result == ML.MAV_RESULT_DENIED
    assert command(ls, ML.MAV_CMD_DO_CHANGE_SPEED, ML.SPEED_TYPE_CLIMB_SPEED, 2.0, -1).result == ML.MAV_RESULT_DENIED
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
    i_roll = v.param_names.index("ROLL_LIMIT_DEG")
    ls.conn.mav.param_request_read_send(3, 1, b"AIRSPEED_CRUISE", -1)
    ls.conn.mav.param_request_read_send(3, 1, b"", i_roll)
    ls.step(2)
    got = [(m.param_id, m.param_index) for _, m in ls.of_type("PARAM_VALUE")]
    assert got == [("AIRSPEED_CRUISE", v.param_names.index("AIRSPEED_CRUISE")), ("ROLL_LIMIT_DEG", i_roll)]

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


def _read_params(ls, *names):
    ls.received.clear()
    for name in names:
        ls.conn.mav.param_request_read_send(3, 1, name.encode(), -1)
    ls.step(2)
    return [(m.param_id, m.param_value) for _, m in ls.of_type("PARAM_VALUE")]


def test_system_ids_answer_under_their_arduplane_4_7_and_older_names(ls):
    """MAV_SYSID / SYSID_THISMAV and MAV_GCS_SYSID / SYSID_MYGCS are one value each;
    setting the GCS id under either name changes both, the vehicle's own id is read-only."""
    assert _read_params(ls, "MAV_SYSID", "SYSID_THISMAV", "MAV_GCS_SYSID", "SYSID_MYGCS") == [
        ("MAV_SYSID", 3.0), ("SYSID_THISMAV", 3.0), ("MAV_GCS_SYSID", 255.0), ("SYSID_MYGCS", 255.0)]
    ls.conn.mav.param_set_send(3, 1, b"MAV_GCS_SYSID", 200.0, ML.MAV_PARAM_TYPE_INT16)
    ls.step(2)
    assert _read_params(ls, "SYSID_MYGCS", "MAV_GCS_SYSID") == [("SYSID_MYGCS", 200.0), ("MAV_GCS_SYSID", 200.0)]
    ls.conn.mav.param_set_send(3, 1, b"SYSID_MYGCS", 254.0, ML.MAV_PARAM_TYPE_INT16)
    ls.conn.mav.param_set_send(3, 1, b"MAV_GCS_SYSID", 256.0, ML.MAV_PARAM_TYPE_INT16)  # refused
    ls.step(2)
    assert _read_params(ls, "MAV_GCS_SYSID", "SYSID_MYGCS") == [("MAV_GCS_SYSID", 254.0), ("SYSID_MYGCS", 254.0)]
    ls.conn.mav.param_set_send(3, 1, b"MAV_SYSID", 9.0, ML.MAV_PARAM_TYPE_INT16)  # read-only, like SYSID_THISMAV
    ls.step(2)
    assert _read_params(ls, "MAV_SYSID", "SYSID_THISMAV") == [("MAV_SYSID", 3.0), ("SYSID_THISMAV", 3.0)]
    assert ls.vehicle.gcs_sysid == 254 and ls.vehicle.counters.param_sets_rejected == 2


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
    (dict(stream_loss="guided_point"), "stream_loss"),  # the enum, not its value
    (dict(loiter_radius_m=0.0), "loiter_radius_m"),
    (dict(alt_min_m=500.0, alt_max_m=400.0), "alt_min_m"),
    (dict(gcs_sysid=0), "gcs_sysid"),
    (dict(epoch_unix_s=math.nan), "epoch_unix_s"),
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
