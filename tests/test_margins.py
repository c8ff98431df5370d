"""The computed C3BF radius margin (guidance.margins, shoal.guarantee) against hand derivations,
and the airframe's roll response it is built on (fdm.roll_response) against its documented table."""

import math
from pathlib import Path

import pytest

from fdm.roll_response import measure_step
import numpy as np

from guidance.margins import (closing_speed, gust_sigma_h, radius_margin, relative_gust_bound, stale_age_bound,
                             step_margin)
from fw_support import fw_scenario
from shoal.cli import main
from shoal.guarantee import assess
from shoal.scenario import load, parse

ROOT = Path(__file__).resolve().parents[1]


def _raw(path: Path) -> dict:
    import tomllib

    return tomllib.loads(path.read_text())


def test_margin_by_hand():
    """18 m/s closing, T_d 0.33 s, 10 Hz guidance, 0.3 s lead, 3.5 m/s gusts:
    lag = 0.33 + 0.05 - 0.3 = 0.08 s, closing 18 x 0.08 = 1.44 m, gusts 3.5 x 0.38 = 1.33 m."""
    m = radius_margin(18.0, 0.33, 0.1, 0.3, 0.0, 3.5)
    assert m.lag_s == pytest.approx(0.08)
    assert m.closing_m == pytest.approx(1.44)
    assert m.gust_m == pytest.approx(1.33)
    assert m.total_m == pytest.approx(2.77)
    # without the stale measures a 250 ms delay adds 18 x 0.25 = 4.5 m
    assert radius_margin(18.0, 0.33, 0.1, 0.3, 0.25, 3.5).total_m == pytest.approx(2.77 + 4.5)
    # a lead longer than the lag leaves nothing to close, never a negative margin
    assert radius_margin(18.0, 0.1, 0.1, 0.5).total_m == 0.0


def test_crosswind_closing_speed_by_hand():
    """14 and 28 m/s on one track with 6 m/s across: each crabs, ground speeds sqrt(28^2 - 36)
    = 27.3496 and sqrt(14^2 - 36) = 12.6491, closing at 14.7005 m/s (14 in still air)."""
    assert closing_speed(14.0, 28.0) == 14.0
    assert closing_speed(14.0, 28.0, 6.0) == pytest.approx(27.349589 - 12.649111, rel=1e-6)
    with pytest.raises(ValueError, match="wind"):
        closing_speed(14.0, 28.0, 14.0)


@pytest.mark.parametrize("bad", [float("nan"), -1.0, float("inf")])
def test_margin_refuses_bad_figures(bad):
    with pytest.raises(ValueError, match="roll_delay_s"):
        radius_margin(18.0, bad, 0.1, 0.3)


def test_gust_intensity_by_hand():
    """MIL-F-8785C low altitude at 100 m (328.08 ft), W20 = 6 m/s: sigma_w = 0.6 m/s,
    sigma_u = 0.6 / (0.177 + 0.000823 x 328.08)^0.4 = 0.6 / 0.44701^0.4 = 0.6 / 0.72466."""
    assert gust_sigma_h(6.0, 100.0) == pytest.approx(0.6 / 0.72466, rel=1e-4)
    assert relative_gust_bound(6.0, 100.0) == pytest.approx(3 * math.sqrt(2) * 0.6 / 0.72466, rel=1e-4)
    assert gust_sigma_h(0.0, 100.0) == 0.0


def test_stale_age_bound_by_hand():
    """A 24 m cap at 43 deg: sqrt(24 / (9.80665 tan 43 deg)) = sqrt(24 / 9.14485) = 1.6200 s."""
    assert stale_age_bound(24.0, math.radians(43.0)) == pytest.approx(1.62001, rel=1e-5)


def test_roll_response_matches_the_documented_table():
    """docs/fixed_wing.md item 1: T_d of a 0 -> 10 deg step 0.33 s at 14 m/s and 0.19 s at 32 m/s,
    a full -43 -> +43 deg reversal 0.99 s and 0.63 s; slower aircraft respond later."""
    slow = measure_step(14.0, 0.0, math.radians(10.0))
    fast = measure_step(32.0, 0.0, math.radians(10.0))
    assert slow.delay_s == pytest.approx(0.33, abs=0.03)
    assert fast.delay_s == pytest.approx(0.19, abs=0.03)
    assert slow.delay_s > fast.delay_s
    rev = measure_step(14.0, math.radians(-43.0), math.radians(43.0))
    assert rev.delay_s == pytest.approx(0.99, abs=0.06)
    assert rev.overshoot_rad < math.radians(1.0)


def _scenario(tmp_path, extra_aircraft="", extra=""):
    text = (ROOT / "scenarios" / "fw_mother_ship.toml").read_text()
    text = text.replace('r_margin_m = 6.0 ', f'r_margin_m = 6.0\n{extra_aircraft}\n# ')
    f = tmp_path / "s.toml"
    f.write_text(text + extra)
    return load(f)


def test_assessment_of_the_shipped_mother_ship(tmp_path):
    sc = load(ROOT / "scenarios" / "fw_mother_ship.toml")
    a = assess(sc)
    speeds = sc.groups[0].speeds
    assert a.v_min_m_s == min(speeds) and a.design.v_close_m_s == pytest.approx(max(speeds) - min(speeds))
    t_d = measure_step(min(speeds), 0.0, 0.5 * sc.aircraft.bank_cmd_limit_rad).delay_s
    assert a.design.total_m == pytest.approx(a.design.v_close_m_s * (t_d + 0.05 - 0.3))
    assert a.reversal.total_m > a.design.total_m
    # 6 m covers the design margin; the only warning is that the measured envelope was flown
    # with the vertical layer on, which the shipped file leaves off (tests/test_envelope.py)
    assert [w for w in a.warnings if not w.startswith("measured envelope")] == []
    assert len(a.warnings) == 1 and "vertical layer on" in a.warnings[0]


def test_assessment_warns_where_an_assumption_fails(tmp_path):
    windy = _scenario(tmp_path, 'wind_enu_m_s = [6.0, 0.0, 0.0]\nturbulence = { windspeed_20ft_m_s = 6.0, severity = 3 }')
    a = assess(windy)
    assert a.gust_rel_m_s == pytest.approx(relative_gust_bound(6.0, 100.0))
    assert a.design.v_close_m_s == pytest.approx(closing_speed(a.v_min_m_s, a.v_max_m_s, 6.0))
    assert a.design.gust_m > 0.0
    slow_delay = _scenario(tmp_path, extra="\n[faults.delay]\ndelay_s = 2.0\n[stale]\nenabled = true\n")
    assert any("exceeds the 1.62 s" in w for w in assess(slow_delay).warnings)
    naive = _scenario(tmp_path, extra="\n[faults.delay]\ndelay_s = 0.25\n[stale]\nenabled = false\n")
    a = assess(naive)
    assert a.design.comm_delay_s == 0.25 and any("stale measures off" in w for w in a.warnings)
    thin = _scenario(tmp_path, 'group_r_margin_m = { swarm = 1.0 }')
    assert any("r_margin_m = 1 m is below the computed design margin" in w for w in assess(thin).warnings)


def test_check_prints_the_assumptions(capsys):
    assert main(["check", str(ROOT / "scenarios" / "fw_mother_ship.toml")]) == 0
    out = capsys.readouterr().out
    assert "design margin" in out and "full reversal" in out and "infeasible_robot_ticks" in out
    assert main(["check", str(ROOT / "scenarios" / "mother_ship.toml")]) == 0
    assert "design margin" not in capsys.readouterr().out  # kinematic: the seed's theorem as published


def test_a_run_counts_neighbour_states_older_than_the_bound(tmp_path):
    """2 s of delay on every link is beyond the 1.62 s the stale widening covers: every aircraft
    holding a neighbour state counts its ticks; 0.1 s of delay counts none (from the log)."""
    import json

    from shoal import batch

    counts = {}
    for delay in (0.1, 2.0):
        f = tmp_path / f"d{delay}.toml"
        f.write_text(fw_scenario(name="aged", duration_s=4.0, speeds=[16.0, 24.0],
                                 positions=[[300.0, 0.0], [0.0, 300.0]], headings_rad=[-1.5708, 3.1416],
                                 guidance="ke = 1.0", tail=f"[faults.delay]\ndelay_s = {delay}\n[stale]\nenabled = true"))
        batch.run(load(f), tmp_path / f"o{delay}")
        s = json.loads((tmp_path / f"o{delay}" / "summary.json").read_text())
        assert s["stale_age_bound_s"] == pytest.approx(stale_age_bound(24.0, math.radians(43.0)))
        counts[delay] = s["stale_beyond_bound_robot_ticks"]
    assert counts[0.1] == 0
    assert counts[2.0] >= 2 * 15  # both aircraft, from about t = 2.1 s (age 2 s and up) to 4 s


def test_the_step_margin_is_the_hand_derivation_for_the_mother_ship():
    # mother ship, published shuffle: the fastest robot is a boosted one, 6 + 5 x 32/49 + 10 =
    # 19.265 m/s; omega_max 6 rad/s, dt 1/60 s: 19.265 x 6 / 3600 = 0.0321 (the pair's two arcs,
    # each at most v omega dt^2 / 2 off its tangent)
    sc = load(ROOT / "scenarios" / "mother_ship.toml")
    assert step_margin(21.0, 6.0, 1 / 60) == pytest.approx(0.035, rel=1e-12)
    from shoal.swarm import spec_from_scenario

    spec = spec_from_scenario(sc)
    assert spec.airspeed_m_s.max() == pytest.approx(6 + 5 * 32 / 49 + 10)
    assert np.allclose(spec.r_c3bf_m, spec.r_safety_m + (6 + 5 * 32 / 49 + 10) * 6 / 3600)
    off = parse({**_raw(ROOT / "scenarios" / "mother_ship.toml"), "guidance": {"ke": 0.3, "kd": 2.0,
                                                                            "step_margin": False}})
    assert np.array_equal(spec_from_scenario(off).r_c3bf_m, spec.r_safety_m)  # the seed's law
    with pytest.raises(ValueError, match="dt"):
        step_margin(1.0, 1.0, -0.1)
    # no turn-rate limit: the bound of two chords, 4 v_max dt (a scenario may leave omega_max out)
    assert step_margin(2.0, float("inf"), 0.1) == pytest.approx(0.8)
    no_limit = _raw(ROOT / "scenarios" / "mother_ship.toml")
    del no_limit["group"][0]["omega_max_rad_s"]
    assert np.allclose(spec_from_scenario(parse(no_limit)).r_c3bf_m - spec.r_safety_m, spec.airspeed_m_s.max() * 4 / 60)


def test_two_held_arcs_leave_straight_line_motion_by_at_most_the_step_margin():
    rng = np.random.default_rng(12)
    for _ in range(2000):
        v = rng.uniform(0.5, 25.0, 2)
        om = rng.uniform(-6.0, 6.0, 2)
        psi = rng.uniform(-np.pi, np.pi, 2)
        dt = rng.uniform(0.005, 0.1)
        for tau in np.linspace(0.0, dt, 7):
            # exact arcs from the origin vs. the straight lines along the initial headings
            arc = np.stack([(np.sin(psi + om * tau) - np.sin(psi)) * v / om,
                            (np.cos(psi) - np.cos(psi + om * tau)) * v / om], -1)
            line = np.stack([v * tau * np.cos(psi), v * tau * np.sin(psi)], -1)
            rel_dev = np.hypot(*((arc[1] - arc[0]) - (line[1] - line[0])))
            assert rel_dev <= step_margin(v.max(), np.abs(om).max(), dt) + 1e-12
            # and the per-robot bound it rests on is tight to second order: not off by 2
            # (1e-9: the closed-form arc loses digits to cancellation when omega is near 0)
            assert np.all(np.hypot(*(arc - line).T) <= 0.5 * v * np.abs(om) * tau ** 2 + 1e-9)
