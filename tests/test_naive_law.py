"""benchmarks/naive_law.py, the all-pairs numpy baseline of bench_batch, computes the law
the runner flies: the same turn rates (to 1e-9 rad/s) and the same active constraints
as GuidanceCore.decide, at a random dense state and at logged states of two shipped
scenarios, and the same unicycle step as fdm.unicycle, bit for bit."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from benchmarks import naive_law
from benchmarks.bench_batch import dense_scenario
from fdm.unicycle import arc_step
from guidance.kernels import Flag
from shoal import batch, scenario
from shoal.swarm import core_from_scenario

ROOT = Path(__file__).resolve().parent.parent


def _compare(core, pos, course, speed, omega_last):
    """Both laws at one state; returns the runner's number of active constraints and its decision."""
    vel = speed[:, None] * np.stack((np.cos(course), np.sin(course)), axis=1)
    n = len(pos)
    dec = core.decide(pos, vel, course, speed, np.ones(n, dtype=bool), omega_last)
    ref = naive_law.decide(pos, course, speed, omega_last, naive_law.NaiveParams.from_core(core))
    np.testing.assert_allclose(ref.omega_ref, dec.omega_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(ref.u_safe, dec.u_safe, rtol=1e-12, atol=1e-9)  # some u_safe^ij are 1e11
    np.testing.assert_allclose(ref.omega, dec.omega, rtol=0, atol=1e-9)
    act = dec.step.blocks[1][Flag.ACTIVE]
    runner = set(zip(dec.pair_i[act].tolist(), dec.pair_j[act].tolist()))
    naive = set(zip(*(x.tolist() for x in np.nonzero(ref.active))))
    assert runner == naive
    np.testing.assert_array_equal(ref.active.sum(axis=1), dec.n_active)
    return len(runner), dec


def test_random_dense_state():
    sc = dense_scenario(400, 3.0, 10)
    core = core_from_scenario(sc)
    rng = np.random.default_rng(18)
    # on and around the ellipse, headings roughly along it and not, rates within the limit
    t = rng.uniform(0, 2 * np.pi, 400)
    pos = core.path.point_at(t, rng.uniform(-0.1, 0.1, 400)) + rng.normal(0, 0.3, (400, 2))
    course = rng.uniform(-np.pi, np.pi, 400)
    speed = rng.uniform(6.0, 11.0, 400)
    omega_last = rng.uniform(-3.0, 3.0, 400)
    assert core.fused  # the runner's compiled path is the one compared
    assert _compare(core, pos, course, speed, omega_last)[0] > 20


@pytest.mark.parametrize("name, min_active", [("pair_overtaking", 1), ("mother_ship", 20)])
def test_logged_states(tmp_path, name, min_active):
    """At the logged tick with the most constraints (every robot active), the runner's
    own decision reproduces the log and the naive law agrees with it."""
    sc = scenario.load(ROOT / "scenarios" / f"{name}.toml")
    sc = dataclasses.replace(sc, constraint_log=scenario.ConstraintLog.NONE)
    batch.run(sc, tmp_path, metrics=False)
    log = pq.read_table(tmp_path / "trajectory.parquet").to_pandas()
    per_tick = log.groupby("tick").agg(active=("active", "all"), n=("n_constraints", "sum"))
    k = int(per_tick[per_tick.active].n.idxmax())
    now = log[log.tick == k].sort_values("id")
    before = log[log.tick == k - 1].sort_values("id")
    pos = now[["x", "y"]].to_numpy()
    course, speed = now.course.to_numpy(), now.speed.to_numpy()
    core = core_from_scenario(sc)
    active, dec = _compare(core, pos, course, speed, before.omega.to_numpy())
    assert active >= min_active
    np.testing.assert_allclose(dec.omega, now.omega.to_numpy(), rtol=0, atol=1e-12)  # the log's own decision


def test_step_matches_unicycle():
    rng = np.random.default_rng(7)
    pos = rng.normal(0, 50, (300, 2))
    heading = rng.uniform(-np.pi, np.pi, 300)
    speed = rng.uniform(6, 11, 300)
    omega = np.concatenate((rng.uniform(-6, 6, 290), np.zeros(10)))
    p1, h1 = naive_law.step(pos, heading, speed, omega, 1 / 60)
    p2, h2 = arc_step(pos, heading, speed, omega, 1 / 60)
    # the naive step is numpy's arithmetic, the runner's is compiled: the same bits
    np.testing.assert_array_equal(p1, p2)
    np.testing.assert_array_equal(h1, h2)
