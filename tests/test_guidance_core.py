"""GuidanceCore's compiled tick (kernels.decide_all) against its general path."""

import numpy as np
import pytest

from shoal import scenario
from shoal.swarm import core_from_scenario, initial_states, spec_from_scenario


def _scenario(lead_s: float) -> scenario.Scenario:
    doc = {
        "scenario": {"name": "fused-vs-general", "duration_s": 60.0, "dt_s": 0.1},
        "path": {"kind": "ellipse", "a": 450.0, "b": 280.0, "rotation_rad": -0.7},
        "guidance": {"ke": 1.0, "kd": 1.0, "sensing_range": 120.0, "verlet_skin": 20.0, "lg_guard": 5.0,
                     "lead_s": lead_s},
        "speeds": {"linspace": [14.0, 26.0], "shuffle_seed": 7},
        "group": [{"name": "cw", "count": 18, "r": 12.0, "d": 0.6, "gamma": 7e-5, "omega_max_rad_s": 0.45,
                   "init": {"kind": "band", "level_min": -0.3, "level_max": 0.4, "seed": 3, "clearance_r": 2.0}},
                  {"name": "ccw", "count": 12, "r": 12.0, "d": 0.6, "gamma": 7e-5, "omega_max_rad_s": 0.45,
                   "direction": "counter_clockwise",
                   "init": {"kind": "band", "level_min": 0.9, "level_max": 1.6, "seed": 4, "clearance_r": 2.0}}],
    }
    return scenario.parse(doc, "<test fused>")


def _fly(sc, spec, core, ticks):
    """The swarm flown as unicycles along exact arcs with ``core.decide``'s turn rates:
    yields (pos, vel, heading, omega_last, decision) every tick."""
    pos, heading, active, _ = initial_states(sc, spec, core.path)
    speed = spec.airspeed_m_s
    omega_last = np.zeros(spec.n)
    for _ in range(ticks):
        vel = speed[:, None] * np.column_stack((np.cos(heading), np.sin(heading)))
        dec = core.decide(pos, vel, heading, speed, active, omega_last)
        yield pos, vel, heading, omega_last, dec
        w = np.where(np.abs(dec.omega) < 1e-12, 1e-12, dec.omega)
        nh = heading + dec.omega * sc.dt_s
        pos = pos + (speed / w)[:, None] * np.column_stack((np.sin(nh) - np.sin(heading),
                                                           np.cos(heading) - np.cos(nh)))
        heading, omega_last = nh, dec.omega


@pytest.mark.parametrize("lead_s", [0.0, 0.3])
def test_fused_tick_is_the_general_decide_bit_for_bit(lead_s):
    """Over 300 ticks of a counter-rotating swarm flown with the decided turn rates (so the
    neighbour list is rebuilt many times), the one-call tick returns exactly what the
    general path (Verlet pairs, GVF, swarm law, as separate calls) returns."""
    sc = _scenario(lead_s)
    spec = spec_from_scenario(sc)
    fused, general = core_from_scenario(sc, spec), core_from_scenario(sc, spec)
    assert fused.fused
    general.fused = False
    active = np.ones(spec.n, bool)
    active_pairs = 0
    for pos, vel, heading, omega_last, a in _fly(sc, spec, fused, 300):
        b = general.decide(pos, vel, heading, spec.airspeed_m_s, active, omega_last)
        for name in ("omega", "omega_ref", "u_safe", "n_active", "pair_i", "pair_j"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        ca, cb = a.step.constraints, b.step.constraints
        for name in ("psi", "u_ij", "in_ni", "active", "guarded"):
            np.testing.assert_array_equal(getattr(ca, name), getattr(cb, name), err_msg=name)
        for name in ("rho", "q", "h", "lf", "lg_i", "lg_j", "dist", "inside"):
            np.testing.assert_array_equal(getattr(ca.terms, name), getattr(cb.terms, name), err_msg=name)
        active_pairs += int(a.n_active.sum())
    assert fused.neighbours.builds == general.neighbours.builds > 5
    assert active_pairs > 0  # the C3BF acted: the comparison covered active constraints


def test_fused_tick_is_not_used_for_a_partly_active_fleet():
    """Inactive robots (on a ship) take the general path, which gives them omega = 0."""
    sc = _scenario(0.0)
    spec = spec_from_scenario(sc)
    core = core_from_scenario(sc, spec)
    pos, heading, active, _ = initial_states(sc, spec, core.path)
    active[:4] = False
    vel = spec.airspeed_m_s[:, None] * np.column_stack((np.cos(heading), np.sin(heading)))
    d = core.decide(pos, vel, heading, spec.airspeed_m_s, active, np.zeros(spec.n))
    assert np.all(d.omega[:4] == 0.0) and np.all(d.omega_ref[:4] == 0.0)
    assert not np.isin(d.pair_i, np.arange(4)).any() and not np.isin(d.pair_j, np.arange(4)).any()


def test_fused_tick_takes_lists_and_integer_arrays():
    """Inputs that are not float64 arrays are converted, as on the general path."""
    sc = _scenario(0.0)
    spec = spec_from_scenario(sc)
    core = core_from_scenario(sc, spec)
    pos, heading, active, _ = initial_states(sc, spec, core.path)
    vel = spec.airspeed_m_s[:, None] * np.column_stack((np.cos(heading), np.sin(heading)))
    want = core.decide(pos, vel, heading, spec.airspeed_m_s, active, np.zeros(spec.n))
    got = core_from_scenario(sc, spec).decide(pos.tolist(), vel.tolist(), heading.tolist(),
                                                      spec.airspeed_m_s.tolist(), active, np.zeros(spec.n, dtype=int))
    np.testing.assert_array_equal(got.omega, want.omega)


def test_exchange_path_with_perfect_pairs_is_decide_with_lead_and_outward_guard():
    """decide_pairs given every neighbour's true state decides what decide does, also with
    the lead and the U-turn guard on: the guard judges each robot's current course against
    the field where the robot is now (not where the lead predicts it)."""
    from dataclasses import replace

    from shoal.exchange import PairSet

    base = _scenario(0.3)
    sc = replace(base, guidance=replace(base.guidance, max_outward_deg=25.0))
    spec = spec_from_scenario(sc)
    core = core_from_scenario(sc, spec)
    unguarded = core_from_scenario(replace(base, guidance=replace(base.guidance, max_outward_deg=180.0)), spec)
    active = np.ones(spec.n, bool)
    guard_acted = 0
    for pos, vel, heading, omega_last, a in _fly(sc, spec, core, 200):
        i, j = a.pair_i, a.pair_j
        pairs = PairSet(i=i, j=j, pos=pos[j], vel=vel[j], omega=omega_last[j], known=np.ones(len(i), bool),
                        r_c3bf_m=spec.r_c3bf_m[i], age=np.zeros(len(i)), lost=np.zeros(len(i), bool))
        b = core.decide_pairs(pos, vel, heading, spec.airspeed_m_s, active, pairs, omega_own_rad_s=omega_last)
        np.testing.assert_allclose(b.u_safe, a.u_safe, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(b.omega, a.omega, rtol=1e-9, atol=1e-12)
        free = unguarded.decide(pos, vel, heading, spec.airspeed_m_s, active, omega_last)
        guard_acted += int(np.any(free.u_safe != a.u_safe))
    assert guard_acted > 0


def test_relations_are_held_as_relation_codes():
    """SwarmSpec.relation holds each group pair's Relation as its RelationCode, one enum for the
    scenario's words and the per-tick arrays."""
    from guidance.types import Relation, RelationCode

    assert [Relation[c.name].code for c in RelationCode] == list(RelationCode)
    sc = scenario.load("scenarios/counter_rotating.toml")
    spec = spec_from_scenario(sc)
    for a, g in enumerate(sc.groups):
        for b, other in enumerate(spec.group_names):
            assert spec.relation[a, b] == g.avoid[other].code
    assert RelationCode.STATIC in set(spec.relation.ravel().tolist())  # the shipped counter-rotating case
