"""Throughput of the batch kinematic runner (agent-steps per second), against a naive
all-pairs numpy implementation of the same law measured in the same run.

Dense ellipse: N unicycles evenly spaced along an ellipse whose perimeter grows with N
(1.0 L of path per robot, i.e. 1.67 r with the mother-ship r = 0.6), speeds
linspace(6, 11) shuffled, the mother-ship gains, a sensing range of 3.0 L (5 r), dt 1/60.
No logging: this measures guidance + neighbour search + integration, i.e. the fused
kinematic path (guidance.kernels.decide_cells: cell-sorted arrays, the cell search fused
with the pair terms, each unordered pair's terms once; fdm.unicycle.ArcStepper in place).

Reported in the same run, so the ratios do not depend on the machine's speed:
* agent-steps/s for N = 50, 500, 5000, 50,000 with the sensing range;
* cost per agent-step relative to N = 50, and N = 50,000's against N = 500's (linear
  scaling: ~1; the target is <= 1.25);
* the same runner with an all-pairs search (infinite range: the general path, Verlet-free
  pairs_all) at N = 50 and 500, as the baseline the neighbour search is measured against;
* the naive law (benchmarks/naive_law.py: every ordered pair as N x N numpy arrays, the
  same law to 1e-9 rad/s, tests/test_naive_law.py) at N = 50, 500, 1000, and the runner's
  agent-steps/s at N = 5000 over the naive law's at N = 500 (the target is >= 200);
* the operation count: floating-point operations of one agent-step, counted by hand from
  the kernels' source (guidance/kernels.py, fdm/unicycle.py), one per +, -, *, /, sqrt,
  pow, sin, cos, floor, min/max or comparison, and the cost per operation that gives:
  OPS_PAIR per unordered pair within range (the C3BF terms once, 53, of which 1 pow,
  3 sqrt and 4 divisions; the overtaking rule, Psi, u_safe^ij and the running max, 17,
  each way), OPS_CANDIDATE per pair the cell search looks at (the range check), and
  OPS_AGENT per agent (GVF field and turn rate on the ellipse 73, of which sin, cos, a
  sqrt and two divisions; the QP's closed form 5; the ground velocity 4, with sin and cos;
  the exact arc 25, both branches as numpy evaluates them, with three sin and three cos;
  the cell binning 8). The pairs within range and the candidates are counted at the
  start state.

Run: ``.venv/bin/python benchmarks/bench_batch.py [--quick]``; one core is used; the full
run takes under half a minute on this 2-core machine.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _doc import load, write_doc  # noqa: E402

import naive_law  # noqa: E402

from shoal import batch, scenario  # noqa: E402
from shoal.swarm import core_from_scenario, initial_states  # noqa: E402

OPS_PAIR = 53 + 2 * 17  # one unordered pair within range: the terms once, the rule both ways
OPS_CANDIDATE = 6  # the range check of a pair the cell search looks at
OPS_AGENT = 73 + 5 + 4 + 25 + 8  # GVF, the QP's closed form, the ground velocity, the arc, the cell binning


def dense_scenario(n: int, sensing_range: float, steps: int) -> scenario.Scenario:
    spacing = 1.0
    perim = n * spacing
    # ellipse with b = 0.6 a: perimeter ~ pi (a + b)(1 + 3h/(10 + sqrt(4 - 3h)))
    a = perim / (np.pi * 1.6 * 1.0127)
    doc = {
        "scenario": {"name": f"dense-{n}", "duration_s": steps / 60.0, "dt_s": 1 / 60.0,
                     "constraint_log": "none"},
        "path": {"kind": "ellipse", "a": a, "b": 0.6 * a},
        "guidance": {"ke": 0.3, "kd": 2.0, "sensing_range": sensing_range},
        "speeds": {"linspace": [6.0, 11.0], "shuffle_seed": 2024},
        "group": [{"name": "swarm", "count": n, "r": 0.6, "d": 0.6, "gamma": 1.0,
                   "omega_max_rad_s": 6.0, "init": {"kind": "level_set", "level": 0.0}}],
    }
    return scenario.parse(doc, f"<bench dense-{n}>")


def measure(n: int, sensing_range: float, steps: int, repeats: int) -> dict:
    best = None
    for _ in range(repeats):
        sc = dense_scenario(n, sensing_range, steps)
        t0 = time.process_time()  # CPU time: the machine may be shared (one thread: numba runs serial)
        res = batch.run(sc, None)
        cpu = time.process_time() - t0
        best = cpu if best is None else min(best, cpu)
    return {"n": n, "sensing_range": sensing_range, "steps": steps, "cpu_s": best,
            "agent_steps_per_s": n * steps / best, "us_per_agent_step": 1e6 * best / (n * steps),
            "neighbour_list_builds": res.summary["neighbour_list_builds"]}


def measure_naive(n: int, steps: int, repeats: int) -> dict:
    """The naive all-pairs law (benchmarks/naive_law.py) from the dense scenario's start."""
    sc = dense_scenario(n, 3.0, steps)
    core = core_from_scenario(sc)
    params = naive_law.NaiveParams.from_core(core)
    best = None
    for _ in range(repeats):
        pos, course, _, _ = initial_states(sc, core.spec, core.path)
        speed = np.asarray(core.spec.airspeed_m_s, dtype=float)
        omega = np.zeros(n)
        t0 = time.process_time()
        for _ in range(steps):
            pos, course, omega = naive_law.tick(pos, course, speed, omega, params, sc.dt_s)
        cpu = time.process_time() - t0
        best = cpu if best is None else min(best, cpu)
    return {"n": n, "steps": steps, "cpu_s": best, "agent_steps_per_s": n * steps / best,
            "us_per_agent_step": 1e6 * best / (n * steps)}


def pair_counts(n: int) -> dict:
    """Directed pairs within range and pairs the cell search looks at, per robot, at the
    dense scenario's start (from the kernel's own count and a count of the cells' pairs)."""
    sc = dense_scenario(n, 3.0, 1)
    core = core_from_scenario(sc)
    pos, course, active, _ = initial_states(sc, core.spec, core.path)
    speed = np.asarray(core.spec.airspeed_m_s, dtype=float)
    vel = speed[:, None] * np.stack((np.cos(course), np.sin(course)), axis=-1)
    core.decide(pos, vel, course, speed, active, np.zeros(n), pair_blocks=False)
    cw = core._cells
    # the cell search's candidates: each unordered pair in a cell and its four forward neighbours
    cell = np.floor(pos / (cw.radius * (1.0 + 1e-9))).astype(np.int64)
    uniq, counts = np.unique(cell, axis=0, return_counts=True)
    occupied = dict(zip(map(tuple, uniq), counts))
    cand = 0
    for (cx, cy), m in occupied.items():
        cand += m * (m - 1) // 2
        for ox, oy in ((0, 1), (1, -1), (1, 0), (1, 1)):
            cand += m * occupied.get((cx + ox, cy + oy), 0)
    pairs = cw.pairs / n
    ops = OPS_AGENT + pairs / 2 * OPS_PAIR + cand / n * OPS_CANDIDATE
    return {"n": n, "directed_pairs_per_robot": pairs, "candidates_per_robot": cand / n, "ops_per_agent_step": ops}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps (smoke run)")
    ap.add_argument("--json", help="also write the results to this file")
    ap.add_argument("--doc", type=Path, default=None, help="also write the table here (markdown: docs/bench_batch.md)")
    args = ap.parse_args()
    load0 = load()
    steps = ({50: 600, 500: 300, 5000: 120, 50000: 40} if not args.quick else {50: 60, 500: 30, 5000: 12, 50000: 4})
    for rng in (3.0, float("inf")):  # compiled code loaded (or compiled, after an edit) before anything is timed
        measure(50, rng, 5, 1)
    rows = [measure(n, 3.0, steps[n], 3) for n in (50, 500, 5000, 50000)]
    base = [measure(n, float("inf"), steps[n] // (1 if n == 50 else 3), 1) for n in (50, 500)]
    naive_steps = {50: 200, 500: 20, 1000: 6} if not args.quick else {50: 20, 500: 2, 1000: 1}
    naive = [measure_naive(n, naive_steps[n], 3) for n in (50, 500, 1000)]
    ops = pair_counts(5000)
    ref = rows[0]["us_per_agent_step"]
    by_n = {r["n"]: r for r in rows}
    speedup = by_n[5000]["agent_steps_per_s"] / next(r for r in naive if r["n"] == 500)["agent_steps_per_s"]
    scaling = by_n[50000]["us_per_agent_step"] / by_n[500]["us_per_agent_step"]
    ns_per_op = 1e3 * by_n[5000]["us_per_agent_step"] / ops["ops_per_agent_step"]
    print(f"batch kinematic runner, {platform.python_implementation()} {platform.python_version()}, "
          f"numpy {np.__version__}")
    # list builds: the Verlet list's (0 on the paths that keep none: the cell search, the all-pairs search)
    print(f"{'N':>6} {'range':>6} {'agent-steps/s':>15} {'us/agent-step':>14} {'vs N=50':>8} {'list builds':>12}")
    for r in rows + base:
        print(f"{r['n']:6d} {r['sensing_range']:6.1f} {r['agent_steps_per_s']:15,.0f} "
              f"{r['us_per_agent_step']:14.2f} {r['us_per_agent_step'] / ref:8.2f} "
              f"{r['neighbour_list_builds']:12d}")
    for r in naive:
        print(f"{r['n']:6d} {'naive':>6} {r['agent_steps_per_s']:15,.0f} {r['us_per_agent_step']:14.2f} "
              f"{r['us_per_agent_step'] / ref:8.2f} {'-':>12}")
    for b in base:
        same = next(r for r in rows if r["n"] == b["n"])
        print(f"N={b['n']}: the cell search is {same['agent_steps_per_s'] / b['agent_steps_per_s']:.1f}x "
              f"the all-pairs search")
    print(f"runner at N=5000 / naive law at N=500: {speedup:.0f}x (target >= 200)")
    print(f"us per agent-step, N=50000 / N=500: {scaling:.2f} (target <= 1.25)")
    print(f"N=5000: {ops['directed_pairs_per_robot']:.1f} directed pairs and {ops['candidates_per_robot']:.1f} "
          f"candidates per robot: {ops['ops_per_agent_step']:.0f} operations per agent-step, "
          f"{ns_per_op:.2f} ns per operation")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "all_pairs": base, "naive": naive, "ops": ops,
                       "speedup_5000_vs_naive_500": speedup,
                       "scaling_50000_vs_500": scaling, "ns_per_op": ns_per_op}, f, indent=2)
    if args.doc is not None:
        body = [f"Batch kinematic runner on a dense ellipse (1.0 L of path per robot, sensing range 3.0 L, "
                f"dt 1/60, no logging; {platform.python_implementation()} {platform.python_version()}, numpy "
                f"{np.__version__}; {'quick' if args.quick else 'full'} run; steps per repeat: "
                f"{', '.join(f'{s} at N = {n}' for n, s in steps.items())}). Time is this process's CPU time "
                "(best of 3; one repeat for the all-pairs baseline), so the ratios do not depend on the "
                "machine's speed or on other jobs, beyond shared caches. The naive law is "
                "benchmarks/naive_law.py: the same law over all N x N ordered pairs in plain numpy, one tick "
                "of array arithmetic (tests/test_naive_law.py holds it to the runner's turn rates within "
                "1e-9 rad/s); it steps from the same start state (best of 3).", "",
                "| N | sensing range | agent-steps/s | us per agent-step | cost per agent-step vs N = 50 |",
                "|---|---|---|---|---|"]
        for r in rows + base:
            rng = "all pairs" if not np.isfinite(r["sensing_range"]) else f"{r['sensing_range']:g}"
            body.append(f"| {r['n']} | {rng} | {r['agent_steps_per_s']:,.0f} | {r['us_per_agent_step']:.2f} | "
                        f"{r['us_per_agent_step'] / ref:.2f} |")
        for r in naive:
            body.append(f"| {r['n']} | naive law, all pairs | {r['agent_steps_per_s']:,.0f} | "
                        f"{r['us_per_agent_step']:.2f} | {r['us_per_agent_step'] / ref:.2f} |")
        body.append("")
        body.append(f"* The runner at N = 5000 does {speedup:.0f}x the naive law's agent-steps/s at N = 500 "
                    f"(target >= 200).")
        body.append(f"* Scaling: us per agent-step at N = 50,000 is {scaling:.2f}x N = 500's (target <= 1.25).")
        body.append(f"* Operation count at N = 5000 (start state): {ops['directed_pairs_per_robot']:.1f} directed "
                    f"pairs within range and {ops['candidates_per_robot']:.1f} cell-search candidates per robot, "
                    f"so {OPS_AGENT} + {ops['directed_pairs_per_robot'] / 2:.1f} x {OPS_PAIR} + "
                    f"{ops['candidates_per_robot']:.1f} x {OPS_CANDIDATE} = {ops['ops_per_agent_step']:.0f} "
                    f"floating-point operations per agent-step (counted by hand from the kernels' source, one per "
                    f"+, -, *, /, sqrt, pow, sin, cos, floor, min/max or comparison: per agent the GVF 73, the "
                    f"QP's closed form 5, the ground velocity 4, the arc 25 (both branches, as numpy evaluates "
                    f"them), the cell binning 8; per unordered pair the C3BF terms 53, "
                    f"evaluated once for both directions, with 1 pow, 3 sqrt and 4 divisions, and the rule "
                    f"17 each way; per candidate the range check 6): {ns_per_op:.2f} ns per operation.")
        for b in base:
            same = next(r for r in rows if r["n"] == b["n"])
            body.append(f"* N = {b['n']}: the cell search does "
                        f"{same['agent_steps_per_s'] / b['agent_steps_per_s']:.1f}x the all-pairs search's agent-steps/s.")
        write_doc(args.doc, "Benchmark: the batch kinematic runner", body, load0)


if __name__ == "__main__":
    main()
