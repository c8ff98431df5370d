"""The kinematic fused path without pairs (guidance.kernels.decide_cells, reached through
GuidanceCore.decide(pair_blocks=False)) gives decide_all's per-robot results bit for bit,
tick after tick (the kept cell order, its insertion sort and its fall-back to a full
sort), with mixed C3BF radii and exponents, a lead and the U-turn guard; and a batch run
that logs no constraints (so takes it) logs the same trajectory as one that does."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from benchmarks.bench_batch import dense_scenario
from guidance.core import GuidanceCore
from shoal import batch, scenario
from shoal.swarm import core_from_scenario

ROOT = Path(__file__).resolve().parent.parent


def _bits(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(x).view(np.uint64) if x.dtype == np.float64 else x


def _same(a, b) -> None:
    for name in ("omega", "omega_ref", "u_safe", "n_active"):
        np.testing.assert_array_equal(_bits(getattr(a, name)), _bits(getattr(b, name)), err_msg=name)


def _cores(n: int, rng, mixed: bool = False, **kw):
    """Two cores alike (one per path: each keeps its own neighbour state)."""
    base = core_from_scenario(dense_scenario(n, 3.0, 1))
    spec = base.spec
    if mixed:
        spec = dataclasses.replace(spec, r_c3bf_m=rng.choice([0.6, 0.75], n), d=rng.choice([0.6, 0.8], n))
    make = lambda: GuidanceCore(spec, base.path, base.ke, base.kd, base.law, base.neighbours.radius,  # noqa: E731
                                base.lg_guard, base.neighbour_rate, base.neighbours.skin, **kw)
    return make(), make()


@pytest.mark.parametrize("n, mixed, kw", [(2, False, {}), (40, False, {}), (700, False, {}), (700, True, {}),
                                          (700, False, {"lead_s": 0.2}), (700, False, {"max_outward_deg": 60.0})])
def test_same_as_decide_all_over_ticks(n, mixed, kw):
    rng = np.random.default_rng(n + 7 * mixed + len(kw))
    blocks, cells = _cores(n, rng, mixed, **kw)
    assert blocks.fused
    pos = blocks.path.point_at(rng.uniform(0, 2 * np.pi, n), rng.uniform(-0.05, 0.05, n))
    course = rng.uniform(-np.pi, np.pi, n)
    speed = rng.uniform(6.0, 11.0, n)
    omega = np.zeros(n)
    every = np.ones(n, dtype=bool)
    active = 0
    for tick in range(12):
        vel = speed[:, None] * np.stack((np.cos(course), np.sin(course)), axis=-1)
        a = blocks.decide(pos, vel, course, speed, every, omega)
        b = cells.decide(pos, vel, course, speed, every, omega, pair_blocks=False)
        _same(a, b)
        assert b.step is None and b.pair_i.size == 0
        assert cells._cells.pairs == a.pair_i.size  # the same pairs within range
        active += int(a.n_active.sum())
        omega = a.omega.copy()
        # small moves mostly; now and then a shuffle that defeats the insertion sort's budget
        jump = 20.0 if tick % 5 == 4 else 0.15
        pos = pos + rng.normal(0.0, jump, pos.shape)
        course = course + 0.1 * omega
    if n > 2:
        assert active > 0  # constraints were active, so u_safe was compared, not only zeros


@pytest.mark.parametrize("name", ["mother_ship", "dense"])
def test_batch_trajectory_without_constraint_log(tmp_path, name):
    """mother_ship (launches first, then the fused path) and a 400-robot dense ellipse:
    trajectory.parquet is the same with the constraint log off (decide_cells) and on
    (decide_all)."""
    if name == "dense":
        sc = dense_scenario(400, 3.0, 240)
    else:
        sc = scenario.load(ROOT / "scenarios" / "mother_ship.toml")
        sc = dataclasses.replace(sc, duration_s=20.0)
    with_log = batch.run(dataclasses.replace(sc, constraint_log=scenario.ConstraintLog.ALL_NEGATIVE),
                         tmp_path / "on", metrics=False)
    without = batch.run(dataclasses.replace(sc, constraint_log=scenario.ConstraintLog.NONE), tmp_path / "off",
                        metrics=False)
    assert (tmp_path / "on" / "constraints.parquet").exists()
    assert not (tmp_path / "off" / "constraints.parquet").exists()
    a = pq.read_table(tmp_path / "on" / "trajectory.parquet")
    b = pq.read_table(tmp_path / "off" / "trajectory.parquet")
    assert a.equals(b)
    assert int(np.sum(a.column("n_constraints").to_numpy())) > 0
    assert with_log.ticks == without.ticks


def test_range_tiny_against_the_spread():
    """Cells of a 1 um range over 100 km would overflow the cell keys: the kernel widens
    them (still exact: the range check decides) and finds the one close pair."""
    rng = np.random.default_rng(5)
    base = core_from_scenario(dense_scenario(150, 3.0, 1))
    cores = [GuidanceCore(base.spec, base.path, base.ke, base.kd, base.law, 1e-6, base.lg_guard, base.neighbour_rate,
                          0.0) for _ in range(2)]
    pos = rng.uniform(-5e4, 5e4, (150, 2))
    pos[1] = pos[0] + (3e-7, 0.0)
    course = rng.uniform(-np.pi, np.pi, 150)
    speed = rng.uniform(6.0, 11.0, 150)
    vel = speed[:, None] * np.stack((np.cos(course), np.sin(course)), axis=-1)
    every = np.ones(150, dtype=bool)
    a = cores[0].decide(pos, vel, course, speed, every, np.zeros(150))
    b = cores[1].decide(pos, vel, course, speed, every, np.zeros(150), pair_blocks=False)
    _same(a, b)
    assert a.pair_i.size == cores[1]._cells.pairs == 2
