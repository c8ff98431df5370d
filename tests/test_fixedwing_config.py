"""The fixed-wing path up to the runner: [aircraft] validation, SwarmSpec limits, the
JsbsimAdapter's omega -> bank conversion, parked/launched JSBSim aircraft."""

import math
from pathlib import Path

import numpy as np
import pytest

from fdm.base import FleetState
from fdm.jsbsim_fleet import JsbsimFleet
from guidance.fixedwing import bank_for_turn_rate
from guidance.units import G0_M_S2
from shoal import scenario
from shoal.errors import ScenarioError, ShoalError
from shoal.fleets import JsbsimAdapter
from shoal.swarm import spec_from_scenario

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"

GOOD = """
[scenario]
name = "fw"
backend = "jsbsim"
duration_s = 4.0
dt_s = 0.1
[aircraft]
altitude_m = 120.0
bank_limit_deg = 40.0
r_margin_m = 5.0
[path]
kind = "circle"
radius = 300.0
[guidance]
ke = 1.0
kd = 1.0
[[group]]
name = "a"
count = 2
r = 12.0
d = 0.6
gamma = 7e-5
speeds = [16.0, 24.0]
init = { kind = "explicit", positions = [[300.0, 0.0], [-300.0, 0.0]], headings_rad = [-1.5708, 1.5708] }
"""


def _write(tmp_path, text, name="fw.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _edit(text, old, new):
    assert old in text
    return text.replace(old, new, 1)


def test_aircraft_section_is_read_in_si_units(tmp_path):
    sc = scenario.load(_write(tmp_path, GOOD))
    ac = sc.aircraft
    assert ac.altitude_m == 120.0
    assert ac.bank_limit_rad == pytest.approx(math.radians(40.0))
    assert ac.bank_cmd_limit_rad == pytest.approx(math.radians(38.0))  # default 2 deg margin
    assert ac.fdm_rate_hz == 120.0 and ac.controller_rate_hz == 40.0
    assert ac.wind_enu_m_s == (0.0, 0.0, 0.0) and ac.turbulence is None
    assert ac.r_margin_m == 5.0
    # the unicycle scenarios carry no aircraft section
    assert scenario.load(SCENARIOS / "mother_ship.toml").aircraft is None


def test_defaults_when_the_section_is_absent(tmp_path):
    text = GOOD.split("[aircraft]")[0] + "[path]" + GOOD.split("[path]")[1]
    ac = scenario.load(_write(tmp_path, text)).aircraft
    assert ac.bank_limit_rad == pytest.approx(math.radians(45.0)) and ac.r_margin_m == 0.0


def test_turbulence_and_wind(tmp_path):
    text = _edit(GOOD, "r_margin_m = 5.0", "r_margin_m = 5.0\nwind_enu_m_s = [3.0, -2.0, 0.0]\n"
                 "[aircraft.turbulence]\nwindspeed_20ft_m_s = 6.0\nseverity = 3\nseed = 9")
    ac = scenario.load(_write(tmp_path, text)).aircraft
    assert ac.wind_enu_m_s == (3.0, -2.0, 0.0)
    assert (ac.turbulence.windspeed_20ft_m_s, ac.turbulence.severity, ac.turbulence.seed) == (6.0, 3, 9)


@pytest.mark.parametrize("edit, key, expect", [
    (("altitude_m = 120.0", "altitude_m = 120.0\nflaps = 1"), "aircraft.flaps", "unknown key"),
    (("altitude_m = 120.0", "altitude_m = -5.0"), "aircraft.altitude_m", "expected a number in (0"),
    (("bank_limit_deg = 40.0", "bank_limit_deg = 85.0"), "aircraft.bank_limit_deg", "(0, 70] (deg)"),
    (("bank_limit_deg = 40.0", 'bank_limit_deg = "steep"'), "aircraft.bank_limit_deg", "expected a number"),
    (("bank_limit_deg = 40.0", "bank_limit_deg = 40.0\nbank_limit_rad = 0.7"), "aircraft.bank_limit_rad",
     "not both"),
    (("r_margin_m = 5.0", "r_margin_m = 5.0\ncontroller_rate_hz = 50.0"), "aircraft.controller_rate_hz",
     "whole multiple"),
    (("r_margin_m = 5.0", "r_margin_m = 5.0\nfdm_rate_hz = 25.0\ncontroller_rate_hz = 25.0"),
     "aircraft.fdm_rate_hz", "whole number of FDM"),
    (("r_margin_m = 5.0", "r_margin_m = 5.0\nwind_enu_m_s = [1.0, 2.0]"), "aircraft.wind_enu_m_s", "3 numbers"),
    (("r_margin_m = 5.0", "r_margin_m = 5.0\nwind_enu_m_s = [20.0, 0.0, 0.0]"), "aircraft.wind_enu_m_s",
     "slowest airspeed"),
    (("bank_limit_deg = 40.0", "bank_limit_deg = 20.0\nbank_cmd_margin_deg = 16.0"),
     "aircraft.bank_cmd_margin_deg", "at least 5 deg"),
    (("speeds = [16.0, 24.0]", "speeds = [9.0, 24.0]"), "group[0].speeds", "stall"),
    (("speeds = [16.0, 24.0]", "speeds = [16.0, 45.0]"), "group[0].speeds", "outside what shoal_uav"),
    (("r_margin_m = 5.0", "r_margin_m = 5.0\n[aircraft.turbulence]\nseverity = 9"),
     "aircraft.turbulence.severity", "[0, 7]"),
    (("r_margin_m = 5.0", "r_margin_m = 5.0\ngroup_r_margin_m = { b = 3.0 }"),
     "aircraft.group_r_margin_m.b", "no group named"),
    (("r_margin_m = 5.0", "r_margin_m = 5.0\ngroup_r_margin_m = { a = -3.0 }"),
     "aircraft.group_r_margin_m.a", "expected a number >= 0"),
])
def test_bad_aircraft_keys_name_file_and_key(tmp_path, edit, key, expect):
    p = _write(tmp_path, _edit(GOOD, *edit))
    with pytest.raises(ScenarioError) as exc:
        scenario.load(p)
    msg = str(exc.value)
    assert str(p) in msg and f"[{key}]" in msg and expect in msg, msg


def test_aircraft_section_needs_the_jsbsim_backend(tmp_path):
    p = _write(tmp_path, _edit(GOOD, 'backend = "jsbsim"', 'backend = "unicycle"'))
    with pytest.raises(ScenarioError, match=r"\[aircraft\] applies only to backend = 'jsbsim'"):
        scenario.load(p)


def test_swarm_spec_limits_come_from_the_bank_limit(tmp_path):
    sc = scenario.load(_write(tmp_path, GOOD))
    spec = spec_from_scenario(sc)
    # omega_max = g tan(bank command limit) / V, per aircraft
    np.testing.assert_allclose(spec.omega_max_rad_s, G0_M_S2 * math.tan(math.radians(38.0)) / np.array([16.0, 24.0]))
    np.testing.assert_allclose(spec.r_safety_m, 12.0)  # safety is judged against r ...
    np.testing.assert_allclose(spec.r_c3bf_m, 17.0)  # ... the C3BF works with r + margin
    per_group = _edit(GOOD, "r_margin_m = 5.0", "r_margin_m = 5.0\ngroup_r_margin_m = { a = 9.0 }")
    np.testing.assert_allclose(spec_from_scenario(scenario.load(_write(tmp_path, per_group, "g.toml"))).r_c3bf_m,
                               21.0)
    uni = spec_from_scenario(scenario.load(SCENARIOS / "mother_ship.toml"))
    # kinematic: no airframe margin, only the one-step margin (guidance.margins.step_margin)
    np.testing.assert_allclose(uni.r_c3bf_m - uni.r_safety_m, uni.airspeed_m_s.max() * 6.0 / 3600.0)


def _state(vel, speed_air=None):
    vel = np.asarray(vel, dtype=float)
    gs = np.hypot(vel[:, 0], vel[:, 1])
    return FleetState(pos_m=np.zeros_like(vel), course_rad=np.arctan2(vel[:, 1], vel[:, 0]),
                      ground_speed_m_s=gs, turn_rate_rad_s=np.zeros(len(vel)))


class _Recorder:
    def command(self, values):
        self.values = np.asarray(values)


def test_adapter_converts_turn_rate_to_bank_in_still_air():
    rec = _Recorder()
    va = np.array([15.0, 22.0, 30.0])
    ad = JsbsimAdapter(rec, va, math.radians(43.0))
    omega = np.array([0.3, -0.2, 2.0])
    bank = ad.command_turn_rate(omega, _state(va[:, None] * [[1.0, 0.0]]))
    np.testing.assert_array_equal(bank, rec.values)
    np.testing.assert_allclose(bank, bank_for_turn_rate(omega, va, math.radians(43.0)))
    assert bank[0] < 0 < bank[1]  # counter-clockwise turn: left wing down
    assert bank[2] == pytest.approx(-math.radians(43.0))  # clipped to the command limit


def test_adapter_in_place_bank_is_bank_for_turn_rate_bit_for_bit():
    """The still-air tick path (one buffer, in place) is bank_for_turn_rate exactly, and
    leaves the turn rates it is given alone."""
    rng = np.random.default_rng(5)
    va = rng.uniform(12.0, 28.0, 200)
    ad = JsbsimAdapter(_Recorder(), va, math.radians(38.0))
    omega = rng.uniform(-1.5, 1.5, 200)
    keep = omega.copy()
    bank = ad.bank_for(omega, _state(va[:, None] * [[1.0, 0.0]]))
    np.testing.assert_array_equal(bank, bank_for_turn_rate(omega, va, math.radians(38.0)))
    np.testing.assert_array_equal(omega, keep)
    assert np.abs(bank).max() == math.radians(38.0)  # some were clipped


def test_adapter_flies_the_heading_rate_it_is_given_in_wind():
    """In wind the guidance decides heading rates (guidance.wind): the adapter banks for
    exactly that rate, with no second conversion."""
    wind = (6.0, -3.0, 0.0)
    va = np.array([20.0, 20.0])
    ad = JsbsimAdapter(_Recorder(), va, math.radians(60.0), wind)
    psi_dot = np.array([0.12, -0.2])
    v_ground = va[:, None] * np.array([[1.0, 0.0], [0.0, 1.0]]) + np.array(wind[:2])
    np.testing.assert_array_equal(ad.bank_for(psi_dot, _state(v_ground)),
                                  bank_for_turn_rate(psi_dot, va, math.radians(60.0)))


def test_parked_aircraft_are_not_simulated_until_launched():
    pos = np.array([[0.0, 0.0], [500.0, 0.0]])
    with JsbsimFleet(47.0, 8.0, pos, [0.0, math.pi / 2], [18.0, 24.0], 100.0,
                     controller_rate_hz=40.0, parked=[False, True]) as fleet:
        assert fleet.fdms[1] is None and fleet.flying.tolist() == [True, False]
        fleet.park([1], [-100.0, 50.0], math.pi)  # riding the ship
        fleet.command([0.0, math.radians(20.0)])
        fleet.step(1.0)
        s = fleet.state()
        np.testing.assert_allclose(s.pos_m[1], [-100.0, 50.0], atol=1e-6)
        assert s.course_rad[1] == pytest.approx(math.pi) and s.bank_rad[1] == 0.0
        assert s.alt_m[1] == pytest.approx(100.0) and s.airspeed_m_s[1] == 24.0
        assert fleet.aircraft_fdm_steps == 120  # only the flying one was stepped
        fleet.launch([1])
        s = fleet.state()
        np.testing.assert_allclose(s.pos_m[1], [-100.0, 50.0], atol=0.01)
        assert s.course_rad[1] == pytest.approx(math.pi, abs=1e-3)
        assert s.ground_speed_m_s[1] == pytest.approx(24.0, abs=0.01)
        fleet.step(4.0)  # it flies its last bank command: a clockwise turn
        s = fleet.state()
        assert s.bank_rad[1] == pytest.approx(math.radians(20.0), abs=math.radians(1.0))
        assert s.turn_rate_rad_s[1] < 0


def test_controller_rate_must_divide_the_fdm_rate():
    with pytest.raises(ValueError, match="whole multiple"):
        JsbsimFleet(47.0, 8.0, [[0.0, 0.0]], 0.0, 20.0, 100.0, controller_rate_hz=50.0)


def test_autopilot_at_40_hz_tracks_a_bank_step_like_at_120_hz():
    def rise(rate):
        with JsbsimFleet(47.0, 8.0, [[0.0, 0.0]], 0.0, 22.0, 100.0, controller_rate_hz=rate) as f:
            f.command([math.radians(30.0)])
            bank = []
            for _ in range(240):
                f.step(1 / 120)
                bank.append(math.degrees(f.state().bank_rad[0]))
        b = np.array(bank)
        t = np.arange(1, 241) / 120
        return t[np.argmax(b >= 27.0)] - t[np.argmax(b >= 3.0)], b.max() - 30.0
    r120, o120 = rise(120.0)
    r40, o40 = rise(40.0)
    assert r40 < 0.6 and o40 < 1.5  # the README's bounds
    assert r40 == pytest.approx(r120, abs=0.03) and o40 == pytest.approx(o120, abs=0.3)


def test_launched_aircraft_join_the_fleets_autopilot_schedule():
    """The autopilot runs inside each JSBSim instance on its own clock; an aircraft
    launched in the middle of an autopilot period starts on the fleet's phase."""
    pos = np.array([[0.0, 0.0], [500.0, 0.0]])
    with JsbsimFleet(47.0, 8.0, pos, 0.0, 22.0, 100.0, controller_rate_hz=40.0,
                     parked=[False, True]) as fleet:
        fleet.step(1 / 120)  # one FDM step into the 3-step period
        fleet.launch([1])
        phases = []
        for _ in range(4):
            fleet.step(1 / 120)
            phases.append([f["ap/phase"] for f in fleet.fdms])
        assert phases == [[2.0, 2.0], [0.0, 0.0], [1.0, 1.0], [2.0, 2.0]]


def test_unflyable_launch_is_a_shoal_error():
    class Broken:
        def launch(self, ids):
            raise RuntimeError("JSBSim trim failed at 6 m/s")
    with pytest.raises(ShoalError, match="could not launch aircraft"):
        JsbsimAdapter(Broken(), np.array([6.0]), 0.7, source="x.toml").launch(np.array([0]))


@pytest.mark.parametrize("name", ["fw_mother_ship.toml", "fw_counter_rotating.toml"])
def test_shipped_fixed_wing_scenarios_validate(name):
    sc = scenario.load(SCENARIOS / name)
    assert sc.backend is scenario.Backend.JSBSIM and sc.n == 50
    speeds = np.concatenate([g.speeds for g in sc.groups])
    assert speeds.min() >= 14.0 and speeds.max() <= 32.0
    assert sc.aircraft.bank_limit_rad == pytest.approx(math.radians(45.0))


def test_shoal_run_in_wind_and_turbulence(tmp_path):
    """A small JSBSim scenario through ``shoal run`` with a constant wind and MIL-spec
    turbulence: the contract columns are written, the ground speed differs from the
    airspeed by the wind, and the aircraft still follow the path."""
    from shoal import cli

    text = _edit(GOOD, "r_margin_m = 5.0", "r_margin_m = 5.0\nwind_enu_m_s = [5.0, 0.0, 0.0]\n"
                 "[aircraft.turbulence]\nwindspeed_20ft_m_s = 6.0\nseverity = 3\nseed = 2")
    text = _edit(text, "duration_s = 4.0", "duration_s = 20.0")
    text = _edit(text, 'positions = [[300.0, 0.0], [-300.0, 0.0]]', 'positions = [[310.0, 0.0], [-310.0, 0.0]]')
    out = tmp_path / "run"
    assert cli.main(["run", str(_write(tmp_path, text)), "--out", str(out), "--quiet"]) == 0
    import pyarrow.parquet as pq
    t = pq.read_table(out / "trajectory.parquet").to_pydict()
    for k in ("z", "airspeed", "bank", "bank_cmd", "lat_deg", "lon_deg"):
        assert k in t
    gs, va, hd = (np.array(t[k]) for k in ("speed", "airspeed", "course"))
    # ground speed ~ airspeed + the wind's component along the track (a few m/s either way)
    assert np.abs(gs - va).max() > 3.0
    assert np.abs(gs - (va + 5.0 * np.cos(hd))).max() < 2.5
    assert np.abs(np.array(t["path_error"])[-2:]).max() < 0.1
    assert np.abs(np.array(t["bank"])).max() <= math.radians(40.0)
