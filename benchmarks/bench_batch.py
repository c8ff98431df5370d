"""Throughput of the batch kinematic runner (agent-steps per second).

Dense ellipse: N unicycles evenly spaced along an ellipse whose perimeter grows with N
(1.0 L of path per robot, i.e. 1.67 r with the mother-ship r = 0.6), speeds
linspace(6, 11) shuffled, the mother-ship gains, a sensing range of 3.0 L (5 r), dt 1/60.
No logging: this measures guidance + neighbour search + integration.

Reported in the same run, so the ratios do not depend on the machine's speed:
* agent-steps/s for N = 50, 500, 5000 with the sensing range (cell list + Verlet reuse);
* cost per agent-step relative to N = 50 (linear scaling means ratio ~1);
* the same runner with an all-pairs search (infinite range) at N = 50 and 500, as the
  baseline the neighbour search is measured against.

Run: ``.venv/bin/python benchmarks/bench_batch.py [--quick]``; one core is used.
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

from shoal import batch, scenario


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer steps (smoke run)")
    ap.add_argument("--json", help="also write the results to this file")
    ap.add_argument("--doc", type=Path, default=None, help="also write the table here (markdown: docs/bench_batch.md)")
    args = ap.parse_args()
    load0 = load()
    steps = {50: 600, 500: 300, 5000: 120} if not args.quick else {50: 60, 500: 30, 5000: 12}
    rows = [measure(n, 3.0, steps[n], 3) for n in (50, 500, 5000)]
    base = [measure(n, float("inf"), steps[n] // (1 if n == 50 else 3), 1) for n in (50, 500)]
    ref = rows[0]["us_per_agent_step"]
    print(f"batch kinematic runner, {platform.python_implementation()} {platform.python_version()}, "
          f"numpy {np.__version__}")
    print(f"{'N':>6} {'range':>6} {'agent-steps/s':>15} {'us/agent-step':>14} {'vs N=50':>8} {'list builds':>12}")
    for r in rows + base:
        print(f"{r['n']:6d} {r['sensing_range']:6.1f} {r['agent_steps_per_s']:15,.0f} "
              f"{r['us_per_agent_step']:14.2f} {r['us_per_agent_step'] / ref:8.2f} "
              f"{r['neighbour_list_builds']:12d}")
    for b in base:
        same = next(r for r in rows if r["n"] == b["n"])
        print(f"N={b['n']}: cell list + Verlet is {same['agent_steps_per_s'] / b['agent_steps_per_s']:.1f}x "
              f"the all-pairs search")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"rows": rows, "all_pairs": base}, f, indent=2)
    if args.doc is not None:
        body = [f"Batch kinematic runner on a dense ellipse (1.0 L of path per robot, sensing range 3.0 L, "
                f"dt 1/60, no logging; {platform.python_implementation()} {platform.python_version()}, numpy "
                f"{np.__version__}; {'quick' if args.quick else 'full'} run). Time is this process's CPU time "
                "(best of 3; one repeat for the all-pairs baseline), so the ratios do not depend on the "
                "machine's speed or on other jobs, beyond shared caches.", "",
                "| N | sensing range | agent-steps/s | us per agent-step | cost per agent-step vs N = 50 |",
                "|---|---|---|---|---|"]
        for r in rows + base:
            rng = "all pairs" if not np.isfinite(r["sensing_range"]) else f"{r['sensing_range']:g}"
            body.append(f"| {r['n']} | {rng} | {r['agent_steps_per_s']:,.0f} | {r['us_per_agent_step']:.2f} | "
                        f"{r['us_per_agent_step'] / ref:.2f} |")
        body.append("")
        for b in base:
            same = next(r for r in rows if r["n"] == b["n"])
            body.append(f"* N = {b['n']}: the cell list + Verlet reuse does "
                        f"{same['agent_steps_per_s'] / b['agent_steps_per_s']:.1f}x the all-pairs search's agent-steps/s.")
        write_doc(args.doc, "Benchmark: the batch kinematic runner", body, load0)


if __name__ == "__main__":
    main()
