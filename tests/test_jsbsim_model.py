"""The shoal_uav JSBSim model, its flight controller and JsbsimFleet, on real JSBSim.

The bounds below are the ones stated in aircraft/models/README.md ("Measured
behaviour"): measured values with a margin.
"""

import dataclasses
import math

import numpy as np
import pytest

from fdm.base import CommandKind, Fleet
from fdm.flight_controller import GAIN_FIELDS, ControllerGains, FlightController, FlightMode, gain_property
from fdm.jsbsim_fleet import JsbsimFleet, Turbulence, make_trimmed_fdm
from tools.jsbsim_bench import bare_step_throughput

G = 9.80665
RATE_HZ = 120.0
DT = 1.0 / RATE_HZ

# bounds (README, "Measured behaviour")
RISE_10_90_MAX_S = 0.6
OVERSHOOT_MAX_DEG = 1.5
STEADY_ERR_MAX_DEG = 0.2  # |bank - 30| from 5 s after the step on
TURN_RATE_REL_ERR_MAX = 0.05
ALT_DEV_MAX_M = 5.0
SPEED_DEV_MAX_M_S = 1.0


def _fleet(airspeed=22.0, **kw):
    return JsbsimFleet(47.0, 8.0, [[0.0, 0.0]], 0.0, airspeed, 100.0, fdm_rate_hz=RATE_HZ, **kw)


def fly_bank_step(airspeed_m_s, bank_deg=30.0, level_s=2.0, turn_s=20.0, back_s=12.0):
    """Level, then a bank step held ``turn_s``, then back to level; every FDM step logged."""
    rows = []
    with _fleet(airspeed_m_s) as fleet:
        for duration, bank in ((level_s, 0.0), (turn_s, bank_deg), (back_s, 0.0)):
            fleet.command([math.radians(bank)])
            for _ in range(int(round(duration * RATE_HZ))):
                fleet.step(DT)
                s = fleet.state()
                rows.append(
                    (
                        fleet.sim_time_s,
                        math.degrees(s.bank_rad[0]),
                        s.alt_m[0],
                        s.airspeed_m_s[0],
                        s.turn_rate_rad_s[0],
                        s.ground_speed_m_s[0],
                        s.course_rad[0],
                    )
                )
    a = np.array(rows)
    t, bank, alt, vt, turn_rate, gs, course = a.T
    in_turn = (t > level_s) & (t <= level_s + turn_s + 1e-9)
    tt = t[in_turn] - level_s
    bb = bank[in_turn]
    t10 = tt[np.argmax(bb >= 0.1 * bank_deg)]
    t90 = tt[np.argmax(bb >= 0.9 * bank_deg)]
    steady = in_turn & (t > level_s + 5.0)
    late = in_turn & (t > level_s + turn_s - 10.0)
    outside_1deg = np.abs(bb - bank_deg) > 1.0
    settle = tt[np.nonzero(outside_1deg)[0][-1]] if outside_1deg.any() else 0.0
    return {
        "rise_10_90_s": t90 - t10,
        "overshoot_deg": bb.max() - bank_deg,
        "settle_1deg_s": settle,
        "steady_err_deg": np.abs(bank[steady] - bank_deg).max(),
        "turn_rate_meas": turn_rate[late].mean(),
        "turn_rate_pred_meas_bank": (-G * np.tan(np.radians(bank[late])) / gs[late]).mean(),
        "turn_rate_pred_cmd_bank": (-G * math.tan(math.radians(bank_deg)) / gs[late]).mean(),
        "alt_dev_m": np.abs(alt - 100.0).max(),
        "speed_dev_m_s": np.abs(vt - airspeed_m_s).max(),
        "final_bank_deg": bank[-1],
        "course_change_rad": np.unwrap(course)[-1] - course[0],
    }


# ------------------------------------------------------------------ the model


@pytest.mark.parametrize("airspeed", [16.0, 22.0, 28.0])
def test_model_trims_across_its_speed_range(airspeed):
    fdm = make_trimmed_fdm(47.0, 8.0, 100.0, 0.0, airspeed, fdm_rate_hz=RATE_HZ)
    vt = fdm["velocities/vt-fps"] * 0.3048
    assert vt == pytest.approx(airspeed, abs=0.05)
    assert abs(fdm["attitude/phi-deg"]) < 0.5
    assert abs(fdm["aero/beta-deg"]) < 0.5
    assert -3.0 < fdm["aero/alpha-deg"] < 6.0
    assert 0.02 < fdm["fcs/throttle-cmd-norm"] < 0.6
    assert abs(fdm["fcs/pitch-trim-cmd-norm"]) < 0.3
    assert 2000.0 < fdm["propulsion/engine/propeller-rpm"] < 9000.0
    # trimmed means unaccelerated: a second of free flight keeps speed, height and wings level
    for _ in range(int(RATE_HZ)):
        fdm.run()
    assert fdm["velocities/vt-fps"] * 0.3048 == pytest.approx(airspeed, abs=0.1)
    assert fdm["position/h-sl-ft"] * 0.3048 == pytest.approx(100.0, abs=0.5)
    assert abs(fdm["attitude/phi-deg"]) < 1.0


def test_trim_below_stall_fails_loudly():
    with pytest.raises(RuntimeError, match="trim failed"):
        make_trimmed_fdm(47.0, 8.0, 100.0, 0.0, 6.0, fdm_rate_hz=RATE_HZ)


# ---------------------------------------------------------- the flight controller


@pytest.fixture(scope="module")
def bank_step_22():
    return fly_bank_step(22.0)


def test_bank_step_is_tracked(bank_step_22):
    m = bank_step_22
    assert m["rise_10_90_s"] < RISE_10_90_MAX_S
    assert m["overshoot_deg"] < OVERSHOOT_MAX_DEG
    assert m["steady_err_deg"] < STEADY_ERR_MAX_DEG
    assert abs(m["final_bank_deg"]) < 1.0


def test_steady_30_deg_turn_rate_matches_coordinated_turn(bank_step_22):
    m = bank_step_22
    assert m["turn_rate_meas"] < 0.0  # right wing down turns clockwise
    assert m["turn_rate_meas"] == pytest.approx(m["turn_rate_pred_meas_bank"], rel=TURN_RATE_REL_ERR_MAX)
    assert m["turn_rate_meas"] == pytest.approx(m["turn_rate_pred_cmd_bank"], rel=TURN_RATE_REL_ERR_MAX)
    assert m["course_change_rad"] < -3.0  # most of a clockwise circle in 20 s


def test_altitude_and_airspeed_held_through_turn_and_back(bank_step_22):
    m = bank_step_22
    assert m["alt_dev_m"] < ALT_DEV_MAX_M
    assert m["speed_dev_m_s"] < SPEED_DEV_MAX_M_S


@pytest.mark.parametrize("airspeed", [16.0, 28.0])
def test_bank_step_at_the_ends_of_the_speed_range(airspeed):
    m = fly_bank_step(airspeed, turn_s=12.0, back_s=6.0)
    assert m["rise_10_90_s"] < RISE_10_90_MAX_S
    assert m["overshoot_deg"] < OVERSHOOT_MAX_DEG
    assert m["steady_err_deg"] < STEADY_ERR_MAX_DEG
    assert m["turn_rate_meas"] == pytest.approx(m["turn_rate_pred_cmd_bank"], rel=TURN_RATE_REL_ERR_MAX)
    assert m["alt_dev_m"] < ALT_DEV_MAX_M
    assert m["speed_dev_m_s"] < SPEED_DEV_MAX_M_S


def test_left_bank_turns_counter_clockwise():
    with _fleet() as fleet:
        fleet.command([math.radians(-30.0)])
        for _ in range(40):
            fleet.step(0.1)
        s = fleet.state()
    assert s.bank_rad[0] == pytest.approx(math.radians(-30.0), abs=math.radians(1.0))
    assert s.turn_rate_rad_s[0] == pytest.approx(G * math.tan(math.radians(30.0)) / s.ground_speed_m_s[0], rel=0.05)


def test_bank_limit_and_modes():
    with _fleet(bank_limit_rad=math.radians(25.0)) as fleet:
        fleet.command([math.radians(60.0)])
        for _ in range(40):
            fleet.step(0.1)
        assert math.degrees(fleet.state().bank_rad[0]) == pytest.approx(25.0, abs=1.0)
        fleet.set_mode(FlightMode.WINGS_LEVEL)
        for _ in range(40):
            fleet.step(0.1)
        assert abs(math.degrees(fleet.state().bank_rad[0])) < 1.0
        fleet.controllers[0].loiter_bank_rad = math.radians(-15.0)
        fleet.set_mode(FlightMode.LOITER)
        for _ in range(40):
            fleet.step(0.1)
        s = fleet.state()
        assert math.degrees(s.bank_rad[0]) == pytest.approx(-15.0, abs=1.0)
        assert s.turn_rate_rad_s[0] > 0.0


def test_autopilot_system_defaults_are_the_controller_gains():
    """The autopilot <system>'s XML defaults (used by anyone loading the model without
    shoal's Python) are ControllerGains' defaults, one property per field."""
    fdm = make_trimmed_fdm(47.0, 8.0, 100.0, 0.0, 22.0, fdm_rate_hz=RATE_HZ)
    defaults = ControllerGains()
    for f in GAIN_FIELDS:
        assert fdm[gain_property(f)] == pytest.approx(getattr(defaults, f), abs=1e-12), f


def test_autopilot_is_off_through_the_trim_and_engaged_by_the_controller():
    fdm = make_trimmed_fdm(47.0, 8.0, 100.0, 0.0, 22.0, fdm_rate_hz=RATE_HZ)
    assert fdm["ap/engaged"] == 0.0
    fdm["ap/bank-cmd-rad"] = math.radians(30.0)  # ignored while disengaged
    ail = fdm["fcs/aileron-cmd-norm"]
    for _ in range(60):
        fdm.run()
    assert fdm["fcs/aileron-cmd-norm"] == ail and abs(fdm["attitude/phi-deg"]) < 1.0
    ctrl = FlightController(fdm, 22.0, fdm["position/h-sl-ft"] * 0.3048, every=3)
    assert ctrl.engaged and fdm["ap/every"] == 3 and fdm["ap/dt-s"] == pytest.approx(3 * DT)
    assert ctrl.bank_cmd_rad == 0.0  # the controller starts wings level
    ctrl.set_bank_command(math.radians(30.0))
    for _ in range(int(3 * RATE_HZ)):
        fdm.run()
    assert fdm["attitude/phi-deg"] == pytest.approx(30.0, abs=1.0)
    ctrl.disengage()
    ail = fdm["fcs/aileron-cmd-norm"]
    fdm.run()
    assert fdm["fcs/aileron-cmd-norm"] == ail  # servo commands held


class _ReferenceLaw:
    """The autopilot's law in plain Python, run between ``run()`` calls on a model whose
    own autopilot system stays disengaged: what the XML system must reproduce exactly
    (same operations in the same order, sensors read before the frame)."""

    def __init__(self, fdm, airspeed, bank_limit, gains=ControllerGains()):
        self.f, self.k, self.v_sp, self.lim = fdm, gains, airspeed, bank_limit
        self.alt_sp = fdm["position/h-sl-ft"] * 0.3048
        self.i_roll, self.i_yaw = fdm["fcs/aileron-cmd-norm"], fdm["fcs/rudder-cmd-norm"]
        self.i_ele, self.thr_trim = fdm["fcs/elevator-cmd-norm"], fdm["fcs/throttle-cmd-norm"]
        self.theta_trim, self.i_climb, self.i_speed = fdm["attitude/theta-rad"], 0.0, 0.0
        self.bank = 0.0

    def update(self, dt):
        f, k = self.f, self.k
        clip = lambda x, lo, hi: lo if x < lo else hi if x > hi else x  # noqa: E731
        phi, theta = f["attitude/phi-rad"], f["attitude/theta-rad"]
        p, q, r, ny = f["velocities/p-rad_sec"], f["velocities/q-rad_sec"], f["velocities/r-rad_sec"], f["accelerations/Ny"]
        v = f["velocities/vt-fps"] * 0.3048
        v_safe = max(v, 3.0)
        scaler = clip(k.scaling_speed_m_s / v_safe, k.scaler_min, k.scaler_max)
        psi_dot = G * math.sin(phi) / (max(math.cos(phi), 0.2) * v_safe)
        p_c = clip(k.roll_angle_p_1_s * (clip(self.bank, -self.lim, self.lim) - phi),
                   -k.roll_rate_max_rad_s, k.roll_rate_max_rad_s) - psi_dot * math.sin(theta)
        self.i_roll = clip(self.i_roll + k.roll_rate_i_norm_per_rad * (p_c - p) * dt * scaler,
                           -k.roll_i_max_norm, k.roll_i_max_norm)
        f["fcs/aileron-cmd-norm"] = clip(scaler * (k.roll_rate_ff_norm_per_rad_s * p_c
                                                   + k.roll_rate_p_norm_per_rad_s * (p_c - p)) + self.i_roll, -1, 1)
        self.i_yaw = clip(self.i_yaw + k.lat_accel_i_norm_per_g_s * ny * dt, -k.yaw_i_max_norm, k.yaw_i_max_norm)
        r_turn = psi_dot * math.cos(phi) * math.cos(theta)
        f["fcs/rudder-cmd-norm"] = clip(scaler * (k.yaw_rate_p_norm_per_rad_s * (r - r_turn)
                                                  + k.lat_accel_p_norm_per_g * ny) + self.i_yaw, -1, 1)
        e_hdot = clip(k.alt_p_1_s * (self.alt_sp - f["position/h-sl-ft"] * 0.3048),
                      -k.climb_rate_max_m_s, k.climb_rate_max_m_s) + f["velocities/v-down-fps"] * 0.3048
        self.i_climb = clip(self.i_climb + k.climb_i_rad_per_m * e_hdot * dt, -k.pitch_i_max_rad, k.pitch_i_max_rad)
        theta_c = clip(self.theta_trim + k.climb_p_rad_per_m_s * e_hdot + self.i_climb, k.pitch_min_rad, k.pitch_max_rad)
        e_q = (clip(k.pitch_angle_p_1_s * (theta_c - theta), -k.pitch_rate_max_rad_s, k.pitch_rate_max_rad_s)
               + psi_dot * math.sin(phi) * math.cos(theta) - q)
        self.i_ele = clip(self.i_ele - k.pitch_rate_i_norm_per_rad * e_q * dt * scaler,
                          -k.elevator_i_max_norm, k.elevator_i_max_norm)
        f["fcs/elevator-cmd-norm"] = clip(self.i_ele - scaler * k.pitch_rate_p_norm_per_rad_s * e_q, -1, 1)
        e_v = self.v_sp - v
        thr = self.thr_trim + k.speed_p_norm_per_m_s * e_v + self.i_speed
        if not ((thr >= k.throttle_max_norm and e_v > 0) or (thr <= k.throttle_min_norm and e_v < 0)):
            self.i_speed += k.speed_i_norm_per_m * e_v * dt
        f["fcs/throttle-cmd-norm"] = clip(thr, k.throttle_min_norm, k.throttle_max_norm)


@pytest.mark.parametrize("every", [3, 1])
def test_autopilot_system_flies_exactly_the_reference_law(every):
    lim = math.radians(45.0)
    xml = make_trimmed_fdm(47.0, 8.0, 100.0, 0.4, 20.0, fdm_rate_hz=RATE_HZ)
    ctrl = FlightController(xml, 20.0, xml["position/h-sl-ft"] * 0.3048, bank_limit_rad=lim, every=every)
    ref_fdm = make_trimmed_fdm(47.0, 8.0, 100.0, 0.4, 20.0, fdm_rate_hz=RATE_HZ)
    ref = _ReferenceLaw(ref_fdm, 20.0, lim)
    k = 0
    for bank_deg in (25.0, -60.0, 5.0):  # -60 is beyond the limit
        ctrl.bank_cmd_rad = ref.bank = math.radians(bank_deg)
        for _ in range(240):
            if k % every == 0:
                ref.update(every * DT)
            ref_fdm.run()
            xml.run()
            k += 1
        for prop in ("attitude/phi-rad", "attitude/theta-rad", "position/lat-geod-deg", "position/h-sl-ft",
                     "velocities/vt-fps", "fcs/aileron-cmd-norm", "fcs/throttle-cmd-norm"):
            assert xml[prop] == ref_fdm[prop], prop  # bit for bit
    assert abs(xml["attitude/phi-deg"] - 5.0) < 1.0


def test_gains_are_jsbsim_properties_settable_at_run_time():
    with _fleet() as fleet:
        ctrl, fdm = fleet.controllers[0], fleet.fdms[0]
        slow = dataclasses.replace(ctrl.gains, roll_rate_max_rad_s=0.2)
        ctrl.gains = slow
        assert fdm[gain_property("roll_rate_max_rad_s")] == 0.2
        assert ctrl.gains_in_jsbsim() == slow
        fleet.command([math.radians(30.0)])
        fleet.step(1.0)
        # the roll-rate demand is limited to 0.2 rad/s (11.5 deg/s): about 11 deg after 1 s
        assert 6.0 < math.degrees(fleet.state().bank_rad[0]) < 14.0
        ctrl.gains = ControllerGains()
        fleet.step(1.0)
        assert math.degrees(fleet.state().bank_rad[0]) == pytest.approx(30.0, abs=1.0)
        # setpoints and limits are properties too, read back from JSBSim
        ctrl.airspeed_sp_m_s = 20.0
        ctrl.altitude_sp_m = 110.0
        ctrl.bank_limit_rad = math.radians(35.0)
        assert fdm["ap/airspeed-sp-mps"] == 20.0 and fdm["ap/altitude-sp-m"] == 110.0
        assert ctrl.bank_limit_rad == pytest.approx(math.radians(35.0))


# ------------------------------------------------------------------ the fleet


def test_fleet_protocol_frames_and_initial_state():
    pos = np.array([[0.0, 0.0], [300.0, -200.0], [-150.0, 400.0]])
    course = np.array([0.0, math.pi / 2, -2.5])
    with JsbsimFleet(47.0, 8.0, pos, course, [18.0, 22.0, 26.0], 120.0, origin_h_m=400.0) as fleet:
        assert isinstance(fleet, Fleet)
        assert fleet.command_kind is CommandKind.BANK_ANGLE
        assert fleet.n == 3
        s = fleet.state()
        np.testing.assert_allclose(s.pos_m, pos, atol=0.01)
        np.testing.assert_allclose(s.course_rad, course, atol=1e-3)
        np.testing.assert_allclose(s.ground_speed_m_s, [18.0, 22.0, 26.0], atol=0.01)
        np.testing.assert_allclose(s.airspeed_m_s, [18.0, 22.0, 26.0], atol=0.01)
        np.testing.assert_allclose(s.alt_m, 120.0, atol=0.01)
        np.testing.assert_allclose(s.turn_rate_rad_s, 0.0, atol=2e-3)
        fleet.command(np.zeros(3))
        fleet.step(2.0)
        s2 = fleet.state()
        assert fleet.sim_time_s == pytest.approx(2.0)
        # straight and level: displacement along the course at the ground speed
        d = s2.pos_m - s.pos_m
        np.testing.assert_allclose(np.arctan2(d[:, 1], d[:, 0]), course, atol=5e-3)
        np.testing.assert_allclose(np.hypot(d[:, 0], d[:, 1]), 2.0 * np.array([18.0, 22.0, 26.0]), rtol=5e-3)
        np.testing.assert_allclose(s2.vel_m_s, d / 2.0, rtol=5e-3, atol=0.05)
        with pytest.raises(ValueError):
            fleet.command(np.zeros(2))


def test_fleet_state_is_the_properties_read_and_converted():
    """The compiled per-tick read (fdm.kernels) gives what the JSBSim properties say,
    converted by fdm.geo and numpy: bit for bit, for flying and parked aircraft, and the
    turn rate is the wrapped course change over the step."""
    from fdm.geo import geodetic_to_enu

    pos = np.array([[0.0, 0.0], [300.0, -200.0], [-150.0, 400.0]])
    with JsbsimFleet(47.0, 8.0, pos, [0.0, 3.1, -2.5], [18.0, 22.0, 26.0], 120.0, origin_h_m=400.0,
                     parked=[False, False, True]) as fleet:
        fleet.park([2], [-150.0, 400.0], 2.0)
        fleet.command(np.radians([-40.0, -35.0, 0.0]))  # aircraft 1 turns across the +-pi course wrap
        wrapped = False
        for _ in range(12):
            before = fleet.state()
            fleet.step(0.5)
            s = fleet.state()
            assert s is fleet.state()  # one state per step, handed out uncopied
            for f, i in ((fleet.fdms[0], 0), (fleet.fdms[1], 1)):
                lat, lon = f["position/lat-geod-deg"], f["position/long-gc-deg"]
                h = f["position/h-sl-ft"] * 0.3048
                vn, ve = f["velocities/v-north-fps"] * 0.3048, f["velocities/v-east-fps"] * 0.3048
                e, n, u = geodetic_to_enu(np.array([lat]), np.array([lon]), np.array([h]), fleet.origin)
                assert (s.pos_m[i, 0], s.pos_m[i, 1], s.alt_m[i]) == (e[0], n[0], u[0])
                assert (s.lat_deg[i], s.lon_deg[i]) == (lat, lon)
                assert (s.vel_m_s[i, 0], s.vel_m_s[i, 1]) == (ve, vn)
                assert s.ground_speed_m_s[i] == np.hypot(vn, ve)
                assert s.airspeed_m_s[i] == f["velocities/vt-fps"] * 0.3048
                assert s.bank_rad[i] == f["attitude/phi-rad"]
            course = np.arctan2(s.vel_m_s[:2, 1], s.vel_m_s[:2, 0])
            np.testing.assert_array_equal(s.course_rad[:2], course)
            dc = np.mod(course - before.course_rad[:2] + np.pi, 2 * np.pi) - np.pi
            np.testing.assert_array_equal(s.turn_rate_rad_s[:2], dc / 0.5)
            wrapped |= bool(before.course_rad[1] > 2.5 and s.course_rad[1] < -2.5)
            # the parked one rides where it was put
            np.testing.assert_allclose(s.pos_m[2], [-150.0, 400.0], atol=1e-6)
            assert s.course_rad[2] == 2.0 and s.turn_rate_rad_s[2] == 0.0 and s.bank_rad[2] == 0.0
            np.testing.assert_allclose(s.vel_m_s[2], 26.0 * np.array([np.cos(2.0), np.sin(2.0)]))
            for a in (s.pos_m, s.vel_m_s, s.course_rad, s.turn_rate_rad_s):
                assert not a.flags.writeable
        assert wrapped and np.all(fleet.state().turn_rate_rad_s[:2] > 0.2)


def test_step_rounds_to_whole_fdm_steps():
    with _fleet() as fleet:
        fleet.step(0.1)
        assert fleet.sim_time_s == pytest.approx(12 * DT)
        fleet.step(0.02)  # 2.4 FDM steps -> 2
        assert fleet.sim_time_s == pytest.approx(14 * DT)
        with pytest.raises(ValueError):
            fleet.step(0.001)


def test_constant_wind_crab_and_ground_speed():
    wind = (5.0, -3.0, 0.0)
    with _fleet(wind_enu_m_s=wind) as fleet:
        s = fleet.state()
        # trimmed with the heading crabbed: course over ground as asked, air speed as asked
        assert s.course_rad[0] == pytest.approx(0.0, abs=1e-3)
        assert s.airspeed_m_s[0] == pytest.approx(22.0, abs=0.01)
        fleet.command([0.0])
        fleet.step(5.0)
        s = fleet.state()
        assert s.course_rad[0] == pytest.approx(0.0, abs=0.02)
        assert s.airspeed_m_s[0] == pytest.approx(22.0, abs=0.3)
        # air speed 22 along a heading crabbed 3/22 rad into the wind, plus the wind
        assert s.ground_speed_m_s[0] == pytest.approx(math.sqrt(22.0**2 - 3.0**2) + 5.0, abs=0.3)


def test_turbulence_is_seeded_and_flyable():
    def run(seed):
        with _fleet(turbulence=Turbulence(windspeed_20ft_m_s=6.0, severity=3, seed=seed)) as fleet:
            fleet.command([math.radians(20.0)])
            alts, speeds = [], []
            for _ in range(100):
                fleet.step(0.1)
                s = fleet.state()
                alts.append(s.alt_m[0])
                speeds.append(s.airspeed_m_s[0])
            return np.array(alts), np.array(speeds), s.pos_m.copy()

    a1, v1, p1 = run(5)
    a2, v2, p2 = run(5)
    a3, v3, p3 = run(6)
    np.testing.assert_array_equal(p1, p2)
    assert not np.array_equal(p1, p3)
    assert np.std(v1) > 0.05  # the air is actually moving
    assert np.abs(a1 - 100.0).max() < 10.0
    assert np.abs(v1 - 22.0).max() < 4.0


def test_stepping_cost_is_visible():
    with _fleet() as fleet:
        fleet.step(1.0)
        assert fleet.aircraft_fdm_steps == 120
        assert fleet.throughput_aircraft_steps_per_s > 1000.0
    assert bare_step_throughput(n_aircraft=1, seconds=1.0) > 1000.0
