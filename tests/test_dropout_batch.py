"""Comms faults in batch runs, judged from what is written to disk.

* the modelled exchange without faults flies exactly the perfect-comms run;
* loss and delay reach the guidance as configured (the receivers' held samples, and
  the logged age of the oldest neighbour state);
* on the fixed-wing mother ship with 500 ms delay the stale-information measures are
  what keeps the aircraft apart: separation recomputed from trajectory.parquet.
"""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path

import numpy as np
import pytest

from comms import faults as fm
from shoal import batch, scenario
from shoal.analysis import load_grid, pair_separation
from shoal.errors import ScenarioError
from shoal.exchange import Exchange

ROOT = Path(__file__).resolve().parents[1]


def raw(name: str) -> dict:
    return tomllib.loads((ROOT / "scenarios" / name).read_text())


def build(name: str, duration: float | None = None, **sections) -> scenario.Scenario:
    d = copy.deepcopy(raw(name))
    d.update(sections)
    if duration is not None:
        d["scenario"]["duration_s"] = duration
        d["scenario"]["settle_s"] = min(d["scenario"].get("settle_s", duration), duration)
    return scenario.parse(d, f"{name} (test)")


def separation(out: Path, r: float) -> tuple[float, int]:
    g = load_grid(out / "trajectory.parquet")
    n = g["x"].shape[1]
    d, viol = pair_separation(g["x"], g["y"], g["active"], np.full((n, n), r))
    return float(d.min()), viol


def test_exchange_without_faults_is_the_perfect_comms_run(tmp_path):
    a = batch.run(build("mother_ship.toml", 12.0), tmp_path / "a")
    b = batch.run(build("mother_ship.toml", 12.0, stale={}), tmp_path / "b")
    ga, gb = load_grid(tmp_path / "a" / "trajectory.parquet"), load_grid(tmp_path / "b" / "trajectory.parquet")
    for col in ("x", "y", "course", "heading", "omega", "u_safe", "active"):
        assert np.array_equal(ga[col], gb[col], equal_nan=col in ("x", "y")), col  # parked: null (NaN)
    assert b.summary["exchange"]["loss_rate"] == 0.0
    assert np.all(gb["nbr_age_max"] == 0.0)


@pytest.mark.parametrize("p", [0.1, 0.4])
def test_loss_reaches_the_receivers_at_the_configured_rate(p):
    """With independent loss p, a receiver holds a sample of age m ticks with
    probability (1 - p) p^m: measured on what the receivers hold."""
    n, ticks, dt = 30, 400, 0.05
    ex = Exchange(fm.FaultSpec(seed=5, rules=(fm.Loss(p),)), None, n, np.arange(n), dt)
    ages = []
    for k in range(ticks):
        states = np.zeros((n, 7))
        states[:, 0] = np.arange(n) * 100.0
        ex.publish(k, k * dt, states, np.ones(n, bool))
        ex.deliver(k * dt)
        if k > 50:
            a = np.round((k * dt - ex.held_t) / dt)
            ages.append(a[~np.eye(n, dtype=bool)])
    ages = np.concatenate(ages)
    fresh = np.mean(ages == 0)
    assert abs(fresh - (1 - p)) < 0.01
    assert abs(np.mean(ages == 1) - (1 - p) * p) < 0.01
    assert abs(ages.mean() - p / (1 - p)) < 0.05


def test_delay_shows_in_the_log_as_the_neighbour_state_age(tmp_path):
    sc = build("mother_ship.toml", 6.0, faults={"delay": {"delay_s": 0.05}})
    res = batch.run(sc, tmp_path / "d")
    g = load_grid(tmp_path / "d" / "trajectory.parquet")
    age = g["nbr_age_max"]
    heard = age > 0
    assert heard.sum() > 100
    assert np.allclose(age[heard], 0.05, atol=1e-9)  # 3 ticks of 1/60 s
    assert res.summary["exchange"]["delivered"] > 0


def test_partition_and_silence_make_neighbours_lost(tmp_path):
    sc = build("mother_ship.toml", 8.0,
               faults={"silent": {"aircraft": [0], "from_s": 2.0}},
               stale={"lost_after_s": 0.5, "forget_after_s": 3.0})
    batch.run(sc, tmp_path / "s")
    g = load_grid(tmp_path / "s" / "trajectory.parquet")
    t = g.t
    lost = g["nbr_lost"]
    # nobody holds robot 0 as lost before it falls silent (+ 0.5 s), some do after; forgotten after 3 s
    assert lost[t < 2.5].sum() == 0
    assert lost[(t > 2.6) & (t < 4.9)].sum() > 0
    assert np.all(g["nbr_age_max"][t > 5.1][:, 1:] < 0.5)  # forgotten: no longer the oldest held


def test_fault_sections_are_validated():
    with pytest.raises(ScenarioError, match=r"\[faults.loss.p\].*\[0, 1\]"):
        build("mother_ship.toml", faults={"loss": {"p": 1.5}})
    with pytest.raises(ScenarioError, match=r"\[faults.delay.distribution\]"):
        build("mother_ship.toml", faults={"delay": {"delay_s": 0.1, "distribution": "pareto"}})
    with pytest.raises(ScenarioError, match=r"\[faults.partition.groups\].*no group named 'blue'"):
        build("mother_ship.toml", faults={"partition": {"groups": ["swarm", "blue"]}})
    with pytest.raises(ScenarioError, match=r"\[faults.loss.until_s\] must be after from_s"):
        build("mother_ship.toml", faults={"loss": {"p": 0.1, "from_s": 5.0, "until_s": 2.0}})
    with pytest.raises(ScenarioError, match=r"\[stale.predict\]"):
        build("mother_ship.toml", stale={"predict": "kalman"})
    with pytest.raises(ScenarioError, match=r"\[faults.bogus\] unknown key"):
        build("mother_ship.toml", faults={"bogus": {}})
    with pytest.raises(Exception, match=r"mavlink_cut.*--mavlink"):
        batch.run(build("fw_mother_ship.toml", 1.0, faults={"mavlink_cut": {"aircraft": [3], "at_s": 0.5}}), None)


@pytest.fixture(scope="module")
def fw_delay(tmp_path_factory):
    out = tmp_path_factory.mktemp("fw_delay")
    runs = {}
    # "off": the naive law, neither the stale measures nor the C3BF's lead (guidance.lead_s)
    for name, stale, lead in (("on", {}, None), ("off", {"enabled": False}, 0.0)):
        guidance = dict(raw("fw_mother_ship.toml")["guidance"])
        if lead is not None:
            guidance["lead_s"] = lead
        sc = build("fw_mother_ship.toml", 120.0, faults={"seed": 1, "delay": {"delay_s": 0.5}}, stale=stale,
                   guidance=guidance)
        batch.run(sc, out / name)
        runs[name] = separation(out / name, 12.0)
    return runs


def test_fixed_wing_with_500ms_delay_is_kept_safe_by_the_measures(fw_delay):
    min_on, viol_on = fw_delay["on"]
    assert viol_on == 0 and min_on > 12.0


def test_fixed_wing_with_500ms_delay_collides_without_the_measures(fw_delay):
    """The same run flying the seed's law on the raw delayed states (no stale measures, no
    lead): it collides, so the measures are what makes it safe."""
    min_off, viol_off = fw_delay["off"]
    assert viol_off > 0 and min_off < 12.0
