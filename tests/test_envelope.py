"""`shoal check` places a fixed-wing scenario on the measured envelope (shoal/envelope.json)."""

import json
import math

import pytest

from shoal import scenario
from shoal.errors import ShoalError
from shoal.guarantee import ENVELOPE_FILE, assess, envelope_warnings, load_envelope

import tomllib
from pathlib import Path

from shoal.sweep import load_sweep, set_dotted

ROOT = Path(__file__).resolve().parents[1]

AXES = ("wind_m_s", "turbulence_w20_m_s", "delay_s", "loss_p")


def _pt(wind=0.0, turb=0.0, delay=0.0, loss=0.0, bad=0, n=20):
    return {"wind_m_s": wind, "turbulence_w20_m_s": turb, "delay_s": delay, "loss_p": loss,
            "swarms": n, "with_violation": bad, "pair_ticks": 3 * bad, "min_separation_m": 5.0 if bad else 15.0}


ENV = {"r_m": 12.0, "scenario": "test", "date": "today", "axes": list(AXES),
       "settings": {"n_aircraft": 50, "vertical_layer_m": 13.0}, "points": [
    _pt(), _pt(wind=6.0), _pt(wind=6.0, turb=6.0, bad=2, n=100), _pt(delay=0.1), _pt(delay=0.25, bad=1),
    _pt(loss=0.3, bad=2)]}


def _d(wind=0.0, turb=0.0, delay=0.0, loss=0.0):
    return {"wind_m_s": wind, "turbulence_w20_m_s": turb, "delay_s": delay, "loss_p": loss}


def test_a_condition_covered_by_a_clean_point_gets_no_warning():
    assert envelope_warnings(_d(), ENV) == []
    assert envelope_warnings(_d(wind=4.0), ENV) == []
    assert envelope_warnings(_d(delay=0.05), ENV) == []


def test_a_condition_at_or_beyond_a_failing_point_is_warned_about_with_its_figures():
    (w,) = envelope_warnings(_d(wind=6.0, turb=6.0), ENV)
    assert "2 of 100" in w and "mean wind 6 m/s, turbulence W20 6 m/s" in w and "r = 12 m" in w
    (w,) = envelope_warnings(_d(wind=8.0, turb=7.0, delay=0.3), ENV)  # dominates two failing points
    assert "1 of 20" in w and "delay 0.25 s" in w  # the worse rate of the two is cited
    (w,) = envelope_warnings(_d(loss=0.5), ENV)
    assert "loss 30 %" in w


def test_a_condition_no_measured_point_covers_is_said_to_be_unmeasured():
    (w,) = envelope_warnings(_d(wind=8.0), ENV)  # beyond the clean 6 m/s, no failing point below it
    assert "not measured" in w
    (w,) = envelope_warnings(_d(wind=2.0, delay=0.05), ENV)  # two axes at once: never flown together
    assert "not measured" in w


def test_a_clean_point_on_few_swarms_covers_nothing():
    thin = {**ENV, "points": [_pt(), _pt(wind=8.0, n=8)]}
    (w,) = envelope_warnings(_d(wind=8.0), thin)
    assert "not measured" in w
    assert envelope_warnings(_d(wind=8.0), {**thin, "points": [_pt(), _pt(wind=8.0, n=20)]}) == []


def test_a_scenario_set_up_unlike_the_envelope_is_not_covered_by_it():
    ws = envelope_warnings(_d(), ENV, {"n_aircraft": 50, "vertical_layer_m": None})
    assert len(ws) == 1 and "vertical layer on" in ws[0]
    ws = envelope_warnings(_d(), ENV, {"n_aircraft": 200, "vertical_layer_m": 13.0})
    assert len(ws) == 1 and "flown with 50 aircraft" in ws[0] and "200" in ws[0]
    assert envelope_warnings(_d(), ENV, {"n_aircraft": 20, "vertical_layer_m": 13.0}) == []
    # a failing point is cited whatever the setup
    ws = envelope_warnings(_d(loss=0.3), ENV, {"n_aircraft": 50, "vertical_layer_m": None})
    assert any("collisions are to be expected" in w for w in ws)


def test_a_broken_envelope_file_is_a_clear_error(tmp_path):
    assert load_envelope(tmp_path / "absent.json") is None
    bad = tmp_path / "e.json"
    bad.write_text("{not json")
    with pytest.raises(ShoalError, match="cannot be read"):
        load_envelope(bad)
    bad.write_text(json.dumps({"points": 3}))
    with pytest.raises(ShoalError, match="no 'points' list"):
        load_envelope(bad)
    for broken, what in [({**ENV, "axes": ["wind_m_s"]}, "axes"),
                         ({k: v for k, v in ENV.items() if k != "r_m"}, "'r_m'"),
                         ({**ENV, "points": [{"wind_m_s": 1.0}]}, "incomplete"),
                         ({**ENV, "points": [_pt(n=0)]}, "invalid value"),
                         ({**ENV, "points": [_pt(bad=3, n=2)]}, "invalid value"),
                         ({**ENV, "points": [{**_pt(), "delay_s": -1.0}]}, "invalid value")]:
        bad.write_text(json.dumps(broken))
        with pytest.raises(ShoalError, match=what):
            load_envelope(bad)
    bad.write_text(json.dumps(ENV))
    assert load_envelope(bad) == ENV


def test_the_shipped_envelope_is_well_formed_and_has_the_judged_conditions():
    env = load_envelope(ENVELOPE_FILE)
    assert env is not None and env["r_m"] > 0
    for p in env["points"]:
        assert all(math.isfinite(p[a]) and p[a] >= 0 for a in AXES)
        assert 0 <= p["with_violation"] <= p["swarms"] and p["pair_ticks"] >= p["with_violation"]
    conditions = {tuple(p[a] for a in AXES): p for p in env["points"]}
    for judged in [(0, 0, 0, 0), (6, 6, 0, 0), (0, 0, 0.25, 0), (0, 0, 0, 0.3)]:
        assert judged in conditions and conditions[judged]["swarms"] >= 50
    # still air and the wind with turbulence were flown on all of the judged file's shuffles
    judged_seeds = len(load_sweep(ROOT / "sweeps" / "fw_envelope_holdout.toml").seeds)
    assert conditions[(0, 0, 0, 0)]["swarms"] == conditions[(6, 6, 0, 0)]["swarms"] == judged_seeds == 100


def _mother_ship(**overrides):
    data = tomllib.loads((ROOT / "scenarios" / "fw_mother_ship.toml").read_text())
    for k, v in overrides.items():
        set_dotted(data, k, v)
    return scenario.parse(data, "fw_mother_ship.toml + overrides")


def test_shoal_check_warns_about_the_judged_conditions_the_envelope_failed():
    env = load_envelope(ENVELOPE_FILE)
    windy = assess(_mother_ship(**{"aircraft.wind_enu_m_s": [6.0, 0.0, 0.0],
                                   "aircraft.turbulence.windspeed_20ft_m_s": 6.0,
                                   "aircraft.turbulence.severity": 3}))
    assert windy.disturbance == pytest.approx(_d(wind=6.0, turb=6.0))
    lossy = assess(_mother_ship(**{"faults.loss.p": 0.3, "stale.enabled": True}))
    assert lossy.disturbance == pytest.approx(_d(loss=0.3))
    for a in (windy, lossy):
        expected = envelope_warnings(a.disturbance, env)
        assert all(w in a.warnings for w in expected)
        failing = [p for p in env["points"] if p["with_violation"] and all(a.disturbance[k] >= p[k] for k in AXES)]
        assert bool(failing) == any("collisions are to be expected" in w for w in a.warnings)
    # still air with the layer the envelope was flown with: covered, no envelope warning
    still = assess(_mother_ship(**{"aircraft.vertical.layer_m": 13.0}))
    assert not any("measured envelope" in w for w in still.warnings)
    # the shipped file has the layer off: said so
    assert any("vertical layer on" in w for w in assess(_mother_ship()).warnings)
