"""Real-time factor of the batch runner on JSBSim aircraft, beside bare JSBSim stepping.

For N = 10, 50 and 100 shoal_uav aircraft the same run measures

* **runner**: ``shoal.batch.run`` on a fixed-wing scenario (the fw-mother-ship
  parameters, every aircraft flying from t = 0: random start in a band around the
  ellipse, every pair in its safe set), writing trajectory.parquet and
  constraints.parquet as ``shoal run`` does. Its real-time factor is simulated time
  over the wall time of the stepping loop (fleet set-up and trim, and the metrics
  computed afterwards, are not timed; writing the log is).
  The same runner with the constraint log off (trajectory.parquet only) is reported too.
* **bare JSBSim**: the same N aircraft trimmed at the same initial states, stepped with
  ``FGFDMExec.run()`` alone at the same FDM rate for the same simulated time, in the
  same chunks (one guidance step of FDM steps per aircraft in turn): no autopilot, no
  property reads, no guidance, no log. This is the floor any runner built on JSBSim's
  Python binding pays.

The figure is the ratio runner RTF / bare RTF (target >= 0.8), and whether 100
aircraft run faster than real time. The runner's time is also split into the part
inside ``JsbsimFleet.step`` (JSBSim + autopilot) and the rest (guidance, state
reads, commands, log). Runs alternate (bare, runner) ``--repeats`` times and the best
of each is kept, so that a busy second core disturbs the ratio as little as possible.

Run on demand (not a test): ``.venv/bin/python benchmarks/bench_jsbsim.py [--quick]
[--sizes 10 50 100] [--duration 60] [--json out.json]``. One core is used.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from fdm.jsbsim_fleet import make_trimmed_fdm
from fdm.geo import GeoOrigin, enu_to_geodetic
from shoal import batch, scenario
from shoal.swarm import GuidanceCore, SwarmSpec, initial_states


def bench_scenario(n: int, duration_s: float) -> scenario.Scenario:
    """The fw-mother-ship parameters with N aircraft flying from the start."""
    doc = {
        "scenario": {"name": f"bench-jsbsim-{n}", "backend": "jsbsim", "duration_s": duration_s,
                     "dt_s": 0.1, "settle_s": duration_s},
        "aircraft": {"altitude_m": 100.0, "bank_limit_deg": 45.0, "bank_cmd_margin_deg": 2.0,
                     "fdm_rate_hz": 120.0, "controller_rate_hz": 40.0, "r_margin_m": 6.0},
        "path": {"kind": "ellipse", "a": 450.0, "b": 280.0, "rotation_rad": -np.pi / 4},
        "guidance": {"ke": 1.0, "kd": 1.0, "sensing_range": 200.0, "verlet_skin": 50.0,
                     "lg_guard": 5.0},
        "speeds": {"linspace": [14.0, 26.0], "shuffle_seed": 2024},
        "group": [{"name": "swarm", "count": n, "r": 12.0, "d": 0.6, "gamma": 7e-5,
                   "init": {"kind": "band", "level_min": -0.3, "level_max": 1.5, "seed": 3,
                            "clearance_r": 2.0}}],
    }
    return scenario.parse(doc, f"<bench jsbsim-{n}>")


def bare_rtf(sc: scenario.Scenario) -> float:
    """Real-time factor of bare ``run()`` stepping of the scenario's aircraft."""
    spec = SwarmSpec.from_scenario(sc)
    core = GuidanceCore.from_scenario(sc, spec)
    pos, heading, _, _ = initial_states(sc, spec, core.path)
    ac = sc.aircraft
    origin = GeoOrigin(ac.origin_lat_deg, ac.origin_lon_deg, ac.origin_h_m)
    lat, lon, h = enu_to_geodetic(pos[:, 0], pos[:, 1], np.full(spec.n, ac.altitude_m), origin)
    fdms = [make_trimmed_fdm(float(lat[i]), float(lon[i]), float(h[i]), float(heading[i]),
                             float(spec.speed[i]), fdm_rate_hz=ac.fdm_rate_hz, terrain_m=ac.origin_h_m)
            for i in range(spec.n)]
    runs = [f.run for f in fdms]
    n_sub = int(round(sc.dt_s * ac.fdm_rate_hz))
    n_ticks = int(round(sc.duration_s / sc.dt_s))
    sub = range(n_sub)
    t0 = time.perf_counter()
    for _ in range(n_ticks):
        for run in runs:
            for _ in sub:
                run()
    wall = time.perf_counter() - t0
    del runs, fdms
    return n_ticks * sc.dt_s / wall


def runner_rtf(sc: scenario.Scenario) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench_jsbsim_") as tmp:
        res = batch.run(sc, Path(tmp), write_summary=False)
    s = res.summary
    return {"rtf": s["real_time_factor"], "wall_s": s["wall_time_s"],
            "fdm_step_wall_s": s.get("fdm_step_wall_s", float("nan")),
            "min_separation_m": s["min_separation"], "violations": s["separation_violations"]}


def measure(n: int, duration_s: float, repeats: int) -> dict:
    sc = bench_scenario(n, duration_s)
    lean = replace(sc, constraint_log=scenario.ConstraintLog.NONE)
    bare, runs, leans = [], [], []
    for _ in range(repeats):
        bare.append(bare_rtf(sc))
        runs.append(runner_rtf(sc))
        leans.append(runner_rtf(lean))
    best = max(runs, key=lambda r: r["rtf"])
    best_lean = max(leans, key=lambda r: r["rtf"])
    b = max(bare)
    return {"n": n, "duration_s": duration_s, "bare_rtf": b, "runner_rtf": best["rtf"],
            "ratio": best["rtf"] / b, "runner_wall_s": best["wall_s"],
            "runner_traj_log_only_rtf": best_lean["rtf"], "ratio_traj_log_only": best_lean["rtf"] / b,
            "fdm_share": best["fdm_step_wall_s"] / best["wall_s"],
            "bare_us_per_aircraft_step": 1e6 / (b * n * sc.aircraft.fdm_rate_hz),
            "runner_us_per_aircraft_step": 1e6 / (best["rtf"] * n * sc.aircraft.fdm_rate_hz),
            "all_bare_rtf": bare, "all_runner_rtf": [r["rtf"] for r in runs],
            "all_runner_traj_log_only_rtf": [r["rtf"] for r in leans],
            "min_separation_m": best["min_separation_m"], "violations": best["violations"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 50, 100])
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="20 s runs, one repeat")
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = ap.parse_args()
    duration, repeats = (20.0, 1) if args.quick else (args.duration, args.repeats)
    rows = []
    print(f"# bench_jsbsim: {duration:g} s simulated per run, best of {repeats}; FDM 120 Hz, "
          f"autopilot 40 Hz, guidance 10 Hz; {platform.processor() or platform.machine()}")
    print("| aircraft | bare JSBSim RTF | runner RTF | ratio | runner RTF, trajectory log only | ratio "
          "| us/aircraft-step bare / runner | runner time in JSBSim+autopilot |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for n in args.sizes:
        r = measure(n, duration, repeats)
        rows.append(r)
        print(f"| {n} | {r['bare_rtf']:.1f} | {r['runner_rtf']:.1f} | {r['ratio']:.2f} | "
              f"{r['runner_traj_log_only_rtf']:.1f} | {r['ratio_traj_log_only']:.2f} | "
              f"{r['bare_us_per_aircraft_step']:.2f} / {r['runner_us_per_aircraft_step']:.2f} | "
              f"{100 * r['fdm_share']:.0f} % |", flush=True)
    big = [r for r in rows if r["n"] >= 100]
    verdict = {
        "ratio_target_0_8_met": all(r["ratio"] >= 0.8 for r in rows),
        "faster_than_real_time_at_100": bool(big and all(r["runner_rtf"] > 1.0 for r in big)),
    }
    print(json.dumps(verdict))
    if args.json is not None:
        args.json.write_text(json.dumps({"rows": rows, **verdict}, indent=2))


if __name__ == "__main__":
    main()
