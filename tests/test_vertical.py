"""Last-resort vertical separation (guidance.vertical): the trigger, the layer rules, the schema,
and a JSBSim encounter the planar law cannot resolve, judged on the logged 3D distance."""

import json
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings, strategies as st

from guidance.c3bf import pair_terms
from guidance.gvf import unit
from guidance.vertical import VerticalLayers, VerticalSpec, closest_approach
from shoal import batch, scenario
from shoal.errors import ScenarioError
from fw_support import fw_scenario


def test_closest_approach_by_hand():
    # j 100 m east and 5 m north of i, closing head-on at 40 m/s: t* = 2.5 s, d* = 5 m
    t, d = closest_approach(np.array([[100.0, 5.0]]), np.array([[-40.0, 0.0]]))
    assert t[0] == pytest.approx(2.5) and d[0] == pytest.approx(5.0)
    # opening: the closest approach is now
    t, d = closest_approach(np.array([[30.0, 40.0]]), np.array([[1.0, 1.0]]))
    assert t[0] == 0.0 and d[0] == pytest.approx(50.0)


def _layers(n=3, **kw):
    return VerticalLayers(n, VerticalSpec(layer_m=13.0, lookahead_s=6.0, hold_s=10.0, **kw), 18.0)


def test_a_collision_course_parts_the_pair_faster_up_slower_down_then_they_return():
    v = _layers(2)
    pos = np.array([[0.0, 0.0], [200.0, 2.0]])
    vel = np.array([[28.0, 0.0], [-14.0, 0.0]])  # 42 m/s closing: t* = 4.8 s, d* = 2 m
    pi, pj = np.array([0, 1]), np.array([1, 0])
    active = np.ones(2, bool)
    off = v.update(0.0, pos, vel, active, pi, pj)
    assert off.tolist() == [13.0, -13.0] and v.resolutions == 2
    # held while they pass and for hold_s after the last trigger, then back to the common altitude
    apart = np.array([[0.0, 0.0], [-500.0, 2.0]])
    assert v.update(5.0, apart, vel, active, pi, pj).tolist() == [13.0, -13.0]
    assert v.update(10.1, apart, vel, active, pi, pj).tolist() == [0.0, 0.0]


def test_no_return_onto_a_layer_where_it_would_trigger_again():
    v = _layers(2)
    v.layer[:] = [1, 0]
    v.hold_until[:] = -1.0  # the hold is over
    pos = np.array([[0.0, 0.0], [100.0, 0.0]])
    vel = np.array([[20.0, 0.0], [0.0, 0.0]])  # 0 would run into 1 within 5 s on the common layer
    none = np.empty(0, dtype=np.int64)  # no pair listed: only the return check can keep 0 up
    assert v.update(0.0, pos, vel, np.ones(2, bool), none, none).tolist() == [13.0, 0.0]
    clear = np.array([[0.0, 0.0], [-300.0, 0.0]])  # 1 behind and opening: 0 returns
    assert v.update(0.1, clear, vel, np.ones(2, bool), none, none).tolist() == [0.0, 0.0]


def test_a_pair_listed_one_way_only_is_seen():
    """The law may list (j, i) but not (i, j) (an ignoring group, a lost neighbour)."""
    v = _layers(2)
    pos = np.array([[0.0, 0.0], [200.0, 2.0]])
    vel = np.array([[28.0, 0.0], [-14.0, 0.0]])
    assert v.update(0.0, pos, vel, np.ones(2, bool), np.array([1]), np.array([0])).tolist() == [13.0, -13.0]


def test_both_high_the_slower_returns():
    v = _layers(2)
    v.layer[:] = [1, 1]
    pos = np.array([[0.0, 0.0], [60.0, 0.0]])
    vel = np.array([[14.0, 0.0], [-20.0, 0.0]])
    off = v.update(0.0, pos, vel, np.ones(2, bool), np.array([0]), np.array([1]))
    assert off.tolist() == [0.0, 13.0]  # aircraft 1 (20 m/s) is the faster: it keeps the layer


@settings(max_examples=300, deadline=None)
@given(st.floats(1.05, 15.0), st.floats(-np.pi, np.pi), st.floats(-np.pi, np.pi), st.floats(12.0, 32.0),
       st.floats(-np.pi, np.pi), st.floats(12.0, 32.0), st.floats(0.0, 1.0))
def test_a_pair_the_c3bf_holds_never_triggers(dist_over_r, bearing, th_i, s_i, th_j, s_j, d):
    """h >= 0 at radius r_c puts the relative velocity outside the cone of rho >= r_c, so the
    straight-line miss distance is at least r_c: nominal flight never leaves the layer."""
    rc = 18.0
    p_i = np.zeros(2)
    p_j = dist_over_r * rc * unit(bearing)
    v_i, v_j = s_i * unit(th_i), s_j * unit(th_j)
    assume(pair_terms(p_i, v_i, p_j, v_j, rc, d).h >= 0.0)
    t, dd = closest_approach((p_j - p_i)[None], (v_j - v_i)[None])
    assert dd[0] >= rc * (1 - 1e-9)


def test_the_schema_refuses_layers_that_are_not_safe(tmp_path):
    base = _scenario_text("")
    for bad, msg in (("vertical = { layer_m = 10.0 }", "must exceed the largest safety radius"),
                     ("vertical = { layer_m = 90.0 }", "keep at least 20 m"),
                     ("vertical = { layer_m = 13.0, hold_s = -1.0 }", "aircraft.vertical.hold_s")):
        f = tmp_path / "v.toml"
        f.write_text(base.replace("#VERTICAL", bad))
        with pytest.raises(ScenarioError, match=msg):
            scenario.load(f)


def _scenario_text(vertical: str) -> str:
    # two aircraft 130 m apart nose to nose at 22 m/s each (44 m/s closing), 2 m abeam: the
    # planar C3BF sees the other from the first tick but cannot turn either out of the way in
    # time at an 8 deg bank limit (6 deg commanded)
    return fw_scenario(name="head-on", duration_s=12.0, speeds=[22.0, 22.0],
                       positions=[[-65.0, 1.0], [65.0, -1.0]], headings_rad=[0.0, 3.141592653589793],
                       aircraft=f"bank_limit_deg = 8.0\n#VERTICAL\n{vertical}",
                       guidance="ke = 0.01\nlg_guard = 5.0", path='kind = "circle"\nradius = 2000.0')


def test_a_head_on_encounter_is_resolved_in_the_vertical(tmp_path):
    runs = {}
    for name, vert in (("planar", ""), ("vertical", "vertical = { layer_m = 13.0 }")):
        f = tmp_path / f"{name}.toml"
        f.write_text(_scenario_text("").replace("#VERTICAL", vert))
        out = tmp_path / name
        batch.run(scenario.load(f), out)
        runs[name] = json.loads((out / "summary.json").read_text())
    planar, vert = runs["planar"], runs["vertical"]
    assert planar["min_separation"] < 12.0  # the planar law alone collides here
    assert vert["separation_3d"] and vert["vertical_resolutions"] == 2
    assert vert["min_separation"] >= 12.0 and vert["separation_violations"] == 0  # 3D, from the log
    assert vert["min_horizontal_separation"] < 12.0  # they did cross in the plane
