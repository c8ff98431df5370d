"""Real-time factor of the batch runner on JSBSim aircraft, beside bare JSBSim stepping.

For N = 10, 50 and 100 shoal_uav aircraft the same run measures

* **runner**: ``shoal.batch.run`` on a fixed-wing scenario (the fw-mother-ship
  parameters, every aircraft flying from t = 0: random start in a band around the
  ellipse, every pair in its safe set), writing trajectory.parquet and
  constraints.parquet as ``shoal run`` does. Its real-time factor is simulated time
  over the time from the end of the first tick to the closed log files: fleet set-up
  and trim, the first tick (where the compiled guidance kernels are loaded from their
  cache) and the metrics are not timed; every later tick and writing the whole log are.
  The same runner with the constraint log off (trajectory.parquet only) is reported too,
  and the runner on its general path throughout (``fast_tick=False``: the tick that
  wind, aircraft on a ship, MAVLink in the loop or the modelled exchange take).
* **bare JSBSim**: the same N aircraft of the very same model files (``shoal_uav`` with
  its autopilot ``<system>``, which runs inside ``FGFDMExec.run()``), trimmed at the same
  initial states, the autopilot engaged at the same rate (every 3rd FDM step) with its
  setpoints fixed (wings level, the start altitude, each aircraft's own airspeed), then
  stepped with ``FGFDMExec.run()`` alone at the same FDM rate for the same simulated
  time, in the same chunks (one guidance step of FDM steps per aircraft in turn): no
  property reads or writes, no guidance, no log. This is the floor any runner built on
  this model and JSBSim's Python binding pays.
* **bare JSBSim without the autopilot**: the same, on a copy of the model files with the
  ``<system file="shoal_autopilot"/>`` line removed (the airframe alone), so that the
  autopilot's own cost is visible and nobody mistakes the first baseline for the bare
  airframe.

The figure is the ratio runner RTF / bare RTF (target >= 0.8), and whether 100
aircraft run faster than real time. The runner's time is also split into the part
inside ``JsbsimFleet.step`` (JSBSim with its autopilot) and the rest (guidance, state
reads, commands, log). Each of ``--repeats`` rounds runs bare JSBSim and the runner back
to back (then the runner with the trajectory log only, the general path, and bare
JSBSim without the autopilot); the ratio reported is the median over the rounds of the runner's RTF over
the bare RTF of the same round, with their range. On a shared machine whose speed drifts
by 10 % from one second to the next, a ratio of neighbouring runs is steadier than the
best runner over the best bare run (printed beside it). The RTF columns are the best of
each kind.

Real-time factors are simulated time over the process's CPU time (``time.process_time``,
all threads): on a shared machine that is what one idle core would give, where wall-clock
figures swing with the other users' load. The wall-clock ratio is printed beside it.

**Workers** (a second table): the runner on ``--workers-sizes`` aircraft (default 100)
with its JSBSim fleet in 1 and in 2 worker processes (``batch.run(workers=...)``, as
``shoal run --workers`` does; guidance and logs in the parent), back to back in each
round. Here the clock is the wall clock, from the end of the first tick to the closed log
files: the parent's CPU time would leave out the workers' (the point of them). The figure
is the median over the rounds of the paired 2-worker RTF over the 1-worker RTF (target >=
1.7 on two idle cores); the machine's load average is recorded beside it, since on a
shared machine the second core may not be idle. Beside it, in the same rounds, the
ceiling any split can reach on the machine at that moment: bare JSBSim stepping of the
same aircraft in one process, and split over two independent processes (aircraft i in
process i % 2, no exchange at all, started together once trimmed; RTF over the slower).
Per core, the runner on two workers, fast tick on and off (its general path), over that
split: how much of bare JSBSim on the same two cores the runner keeps (target >= 0.9).

Run on demand (not a test): ``.venv/bin/python benchmarks/bench_jsbsim.py [--quick]
[--sizes 10 50 100] [--duration 60] [--repeats 5] [--workers-sizes 100] [--workers-only]
[--json out.json]``. One core is used, but for the workers table (two).
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(Path(__file__).resolve().parent.parent))  # the repository root: tools/ is not installed
from _doc import load, write_doc  # noqa: E402
from fdm.jsbsim_fleet import MODEL_NAME, MODEL_ROOT_DIR, make_trimmed_fdm
from fdm.geo import GeoOrigin, enu_to_geodetic
from shoal import analysis, batch, scenario
from shoal.swarm import core_from_scenario, initial_states, spec_from_scenario
from tools.jsbsim_bench import engage_fixed_autopilot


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


AUTOPILOT_SYSTEM_LINE = '<system file="shoal_autopilot"/>'


def model_without_autopilot(tmp: Path) -> str:
    """A copy of the model files under ``tmp`` with the autopilot system left out; its root dir."""
    root = tmp / "models"
    shutil.copytree(MODEL_ROOT_DIR, root)
    xml = root / "aircraft" / MODEL_NAME / f"{MODEL_NAME}.xml"
    text = xml.read_text()
    if text.count(AUTOPILOT_SYSTEM_LINE) != 1:
        raise RuntimeError(f"{xml}: expected one {AUTOPILOT_SYSTEM_LINE!r}")
    xml.write_text(text.replace(AUTOPILOT_SYSTEM_LINE, ""))
    return str(root)


def bare_rtf(sc: scenario.Scenario, root_dir: str | None = None, share: tuple[int, int] = (0, 1),
             ready=None) -> dict:
    """Real-time factors (``cpu``: over this process's CPU time, ``wall``: over wall-clock
    time) of bare ``run()`` stepping of the scenario's aircraft.

    ``root_dir`` None: the shipped model, its autopilot engaged at the scenario's rate with
    fixed setpoints; otherwise a model directory without the autopilot system.
    ``share`` (k, m): only aircraft i with i % m == k (a worker's share); ``ready``: called
    once they are trimmed, before the clock starts (returns when stepping may begin)."""
    spec = spec_from_scenario(sc)
    core = core_from_scenario(sc, spec)
    pos, heading, _, _ = initial_states(sc, spec, core.path)
    ac = sc.aircraft
    origin = GeoOrigin(ac.origin_lat_deg, ac.origin_lon_deg, ac.origin_h_m)
    lat, lon, h = enu_to_geodetic(pos[:, 0], pos[:, 1], np.full(spec.n, ac.altitude_m), origin)
    every = int(round(ac.fdm_rate_hz / ac.controller_rate_hz))
    fdms = []
    for i in range(share[0], spec.n, share[1]):
        f = make_trimmed_fdm(float(lat[i]), float(lon[i]), float(h[i]), float(heading[i]),
                             float(spec.airspeed_m_s[i]), fdm_rate_hz=ac.fdm_rate_hz, terrain_m=ac.origin_h_m,
                             root_dir=MODEL_ROOT_DIR if root_dir is None else root_dir)
        if root_dir is None:
            engage_fixed_autopilot(f, float(spec.airspeed_m_s[i]), bank_rad=0.0, every=every)
        fdms.append(f)
    runs = [f.run for f in fdms]
    n_sub = int(round(sc.dt_s * ac.fdm_rate_hz))
    n_ticks = int(round(sc.duration_s / sc.dt_s))
    sub = range(n_sub)
    if ready is not None:
        ready()
    c0, t0 = time.process_time(), time.perf_counter()
    for _ in range(n_ticks):
        for run in runs:
            for _ in sub:
                run()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    del runs, fdms
    return {"cpu": n_ticks * sc.dt_s / cpu, "wall": n_ticks * sc.dt_s / wall}


def runner_rtf(sc: scenario.Scenario, fast_tick: bool = True, workers: int = 1) -> dict:
    """``shoal.batch.run`` with both logs (or as ``sc`` says); real-time factors over the
    process's CPU time and over wall-clock time of the stepping loop (``wall``: of the whole
    run, set-up included; ``wall_stepping``: from the end of the first tick to the closed
    logs, as the CPU figure). ``fast_tick`` False: the general path on every tick (what
    wind, ships, MAVLink or the exchange get). ``workers``: JSBSim worker processes."""
    marks = []  # (simulated s, process CPU s, wall s) after the first tick

    def progress(t_sim, _duration, _wall):
        if not marks:  # only the first: reading the process CPU clock is a system call
            marks.append((t_sim, time.process_time(), time.perf_counter()))

    with tempfile.TemporaryDirectory(prefix="bench_jsbsim_") as tmp:
        res = batch.run(sc, Path(tmp), write_summary=False, progress=progress, progress_every_s=0.0,
                        metrics=False, fast_tick=fast_tick, workers=workers)
        c_end, w_end = time.process_time(), time.perf_counter()  # the log files are closed
        s = res.summary
        s.update(analysis.summarize(Path(tmp), sc))
    # the CPU clock runs from the end of the first tick to the closed log files
    t_a, c_a, w_a = marks[0]
    return {"cpu": (sc.duration_s - t_a) / (c_end - c_a), "wall": s["real_time_factor"], "wall_s": s["wall_time_s"],
            "wall_stepping": (sc.duration_s - t_a) / (w_end - w_a),
            "fdm_step_wall_s": s.get("fdm_step_wall_s", float("nan")),
            "min_separation_m": s["min_separation"], "violations": s["separation_violations"]}


def measure(n: int, duration_s: float, repeats: int, no_ap_root: str) -> dict:
    sc = bench_scenario(n, duration_s)
    lean = replace(sc, constraint_log=scenario.ConstraintLog.NONE)
    bare, bare_no_ap, runs, leans, generals = [], [], [], [], []
    for _ in range(repeats):
        # the bare run and the runner back to back: their ratio is one paired sample
        bare.append(bare_rtf(sc))
        runs.append(runner_rtf(sc))
        leans.append(runner_rtf(lean))
        generals.append(runner_rtf(sc, fast_tick=False))
        bare_no_ap.append(bare_rtf(sc, no_ap_root))
    rate = sc.aircraft.fdm_rate_hz

    def best(rows, key):
        return max(r[key] for r in rows)

    b, b0 = best(bare, "cpu"), best(bare_no_ap, "cpu")
    r, rl = best(runs, "cpu"), best(leans, "cpu")
    top = max(runs, key=lambda x: x["wall"])
    paired = sorted(x["cpu"] / y["cpu"] for x, y in zip(runs, bare))
    paired_general = sorted(x["cpu"] / y["cpu"] for x, y in zip(generals, bare))
    return {"n": n, "duration_s": duration_s, "clock": "process CPU time",
            "bare_rtf": b, "runner_rtf": r, "ratio": float(np.median(paired)),
            "ratio_paired_min": paired[0], "ratio_paired_max": paired[-1], "ratio_best_over_best": r / b,
            "runner_traj_log_only_rtf": rl, "ratio_traj_log_only": rl / b,
            "general_path_rtf": best(generals, "cpu"), "ratio_general_path": float(np.median(paired_general)),
            "bare_without_autopilot_rtf": b0,
            "bare_us_per_aircraft_step": 1e6 / (b * n * rate),
            "runner_us_per_aircraft_step": 1e6 / (r * n * rate),
            "bare_without_autopilot_us_per_aircraft_step": 1e6 / (b0 * n * rate),
            "wall_bare_rtf": best(bare, "wall"), "wall_runner_rtf": top["wall"],
            "wall_ratio": top["wall"] / best(bare, "wall"),
            "wall_bare_without_autopilot_rtf": best(bare_no_ap, "wall"),
            "fdm_share": top["fdm_step_wall_s"] / top["wall_s"],
            "all_bare": bare, "all_bare_without_autopilot": bare_no_ap,
            "all_runner": [{k: x[k] for k in ("cpu", "wall")} for x in runs],
            "all_runner_traj_log_only": [{k: x[k] for k in ("cpu", "wall")} for x in leans],
            "all_runner_general_path": [{k: x[k] for k in ("cpu", "wall")} for x in generals],
            "min_separation_m": top["min_separation_m"], "violations": top["violations"]}


def bare_split_rtf(n: int, duration_s: float, parts: int) -> float:
    """Wall-clock RTF of bare JSBSim stepping of ``n`` aircraft split over ``parts``
    independent processes (aircraft i in process i % parts, no exchange between them),
    started together once all are trimmed: duration over the slowest one's wall time. The
    most any split of the fleet can gain on this machine at this moment."""
    procs = [subprocess.Popen([sys.executable, __file__, "--bare-share", str(n), str(duration_s), str(k), str(parts)],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True) for k in range(parts)]
    for p in procs:
        if p.stdout.readline().strip() != "ready":
            raise RuntimeError("bench_jsbsim: a bare-share process did not start")
    for p in procs:
        p.stdin.write("go\n")
        p.stdin.flush()
    walls = [float(p.communicate()[0].strip()) for p in procs]
    if any(p.returncode for p in procs):
        raise RuntimeError("bench_jsbsim: a bare-share process failed")
    return duration_s / max(walls)


def _bare_share_child(n: int, duration_s: float, k: int, parts: int) -> None:
    def ready():
        print("ready", flush=True)
        sys.stdin.readline()

    r = bare_rtf(bench_scenario(n, duration_s), share=(k, parts), ready=ready)
    print(f"{duration_s / r['wall']!r}", flush=True)  # this process's wall seconds


def measure_workers(n: int, duration_s: float, repeats: int, counts=(1, 2)) -> dict:
    """The runner on ``n`` aircraft with its fleet in each of ``counts`` worker processes,
    back to back in each round; wall-clock RTFs of the stepping loop."""
    sc = bench_scenario(n, duration_s)
    load_start = load()
    rounds, bare_1, bare_2, general = [], [], [], []
    top = max(counts)
    for _ in range(repeats):
        rounds.append({w: runner_rtf(sc, workers=w) for w in counts})
        bare_1.append(bare_rtf(sc)["wall"])
        bare_2.append(bare_split_rtf(n, duration_s, top))
        general.append(runner_rtf(sc, fast_tick=False, workers=top)["wall_stepping"])
    base = counts[0]
    out = {"n": n, "duration_s": duration_s, "clock": "wall clock", "workers": list(counts),
           "load_start": load_start, "load_end": load()}
    for w in counts:
        out[f"wall_rtf_{w}"] = max(r[w]["wall_stepping"] for r in rounds)
        if w != base:
            paired = sorted(r[w]["wall_stepping"] / r[base]["wall_stepping"] for r in rounds)
            out[f"speedup_{w}"] = float(np.median(paired))
            out[f"speedup_{w}_range"] = [paired[0], paired[-1]]
    bare_paired = sorted(b2 / b1 for b1, b2 in zip(bare_1, bare_2))
    out["bare_wall_rtf_1"], out["bare_wall_rtf_2"] = max(bare_1), max(bare_2)
    out["bare_split_speedup"] = float(np.median(bare_paired))
    out["bare_split_speedup_range"] = [bare_paired[0], bare_paired[-1]]
    # per core: the runner on `top` workers against bare JSBSim split over as many
    # independent processes in the same round (the same cores, no guidance, no log)
    per_core = sorted(r[top]["wall_stepping"] / b for r, b in zip(rounds, bare_2))
    per_core_general = sorted(g / b for g, b in zip(general, bare_2))
    out["per_core"] = float(np.median(per_core))
    out["per_core_range"] = [per_core[0], per_core[-1]]
    out["general_wall_rtf"] = max(general)
    out["per_core_general"] = float(np.median(per_core_general))
    out["per_core_general_range"] = [per_core_general[0], per_core_general[-1]]
    out["all_general_wall"] = general
    out["all"] = [{str(w): {k: r[w][k] for k in ("wall_stepping", "cpu", "min_separation_m")} for w in counts}
                  for r in rounds]
    out["all_bare_wall_1"], out["all_bare_wall_split_2"] = bare_1, bare_2
    return out


def main() -> None:
    if sys.argv[1:2] == ["--bare-share"]:  # one process of bare_split_rtf
        n, duration_s, k, parts = sys.argv[2:6]
        _bare_share_child(int(n), float(duration_s), int(k), int(parts))
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 50, 100])
    ap.add_argument("--duration", type=float, default=60.0, help="simulated seconds per run")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="20 s runs, one repeat")
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    ap.add_argument("--doc", type=Path, default=None, help="also write the table here (markdown: docs/bench_jsbsim.md)")
    ap.add_argument("--workers-sizes", type=int, nargs="*", default=[100],
                    help="fleet sizes flown on 1 and on 2 worker processes (none: skip that table)")
    ap.add_argument("--workers-only", action="store_true", help="only the workers table")
    args = ap.parse_args()
    load0 = load()
    duration, repeats = (20.0, 1) if args.quick else (args.duration, args.repeats)
    rows = []
    print(f"# bench_jsbsim: {duration:g} s simulated per run, {repeats} rounds; FDM 120 Hz, "
          f"autopilot 40 Hz, guidance 10 Hz; {platform.processor() or platform.machine()}")
    print("# bare JSBSim = FGFDMExec.run() alone on the same shoal_uav model files, INCLUDING its "
          "autopilot <system> (run inside JSBSim at 40 Hz, setpoints fixed: wings level, start "
          "altitude, own airspeed); no property reads/writes, guidance or log. 'bare, no autopilot' = "
          "the same with the autopilot system removed from a copy of the model (airframe only).")
    print("# RTF = simulated time / this process's CPU time (what one idle core gives; the machine "
          "may be shared); the last column repeats the ratio over wall-clock time.")
    table = ["| aircraft | bare JSBSim RTF (model incl. autopilot) | runner RTF | ratio: median of paired runs "
             "(their range; best over best) "
             "| runner RTF, trajectory log only | ratio | general path (fast tick off): ratio | bare RTF, no autopilot "
             "| us/aircraft-step bare / runner / bare no autopilot | runner wall time in JSBSim "
             "| wall-clock: bare / runner RTF, ratio |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    print("\n".join(table))
    with tempfile.TemporaryDirectory(prefix="bench_jsbsim_model_") as tmp:
        no_ap_root = model_without_autopilot(Path(tmp))
        for n in ([] if args.workers_only else args.sizes):
            r = measure(n, duration, repeats, no_ap_root)
            rows.append(r)
            table.append(f"| {n} | {r['bare_rtf']:.1f} | {r['runner_rtf']:.1f} | **{r['ratio']:.2f}** "
                         f"({r['ratio_paired_min']:.2f}-{r['ratio_paired_max']:.2f}; best/best {r['ratio_best_over_best']:.2f}) | "
                         f"{r['runner_traj_log_only_rtf']:.1f} | {r['ratio_traj_log_only']:.2f} | "
                         f"{r['ratio_general_path']:.2f} | "
                         f"{r['bare_without_autopilot_rtf']:.1f} | "
                         f"{r['bare_us_per_aircraft_step']:.2f} / {r['runner_us_per_aircraft_step']:.2f} / "
                         f"{r['bare_without_autopilot_us_per_aircraft_step']:.2f} | "
                         f"{100 * r['fdm_share']:.0f} % | "
                         f"{r['wall_bare_rtf']:.1f} / {r['wall_runner_rtf']:.1f}, {r['wall_ratio']:.2f} |")
            print(table[-1], flush=True)
    wtable = ["| aircraft | 1 worker: wall RTF | 2 workers: wall RTF | 2 workers / 1 worker: median of paired runs "
              "(their range) | bare JSBSim, 1 process / split over 2 independent processes: wall RTF, ratio "
              "(the machine's ceiling) | 2 workers / bare split over 2: runner; general path (fast tick off), "
              "its wall RTF | load average at the start; at the end |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    wrows = []
    if args.workers_sizes:
        print("# workers: the runner with its JSBSim fleet in 1 and in 2 worker processes (guidance and logs in "
              "this one), back to back; RTF = simulated time / WALL-CLOCK time from the end of the first tick "
              "to the closed logs (the workers' CPU is not this process's); target 2/1 >= 1.7 on two idle cores")
        print("\n".join(wtable))
        for n in args.workers_sizes:
            r = measure_workers(n, duration, repeats)
            wrows.append(r)
            lo, hi = r["speedup_2_range"]
            blo, bhi = r["bare_split_speedup_range"]
            wtable.append(f"| {n} | {r['wall_rtf_1']:.2f} | {r['wall_rtf_2']:.2f} | **{r['speedup_2']:.2f}** "
                          f"({lo:.2f}-{hi:.2f}) | {r['bare_wall_rtf_1']:.2f} / {r['bare_wall_rtf_2']:.2f}, "
                          f"{r['bare_split_speedup']:.2f} ({blo:.2f}-{bhi:.2f}) | "
                          f"**{r['per_core']:.2f}** ({r['per_core_range'][0]:.2f}-{r['per_core_range'][1]:.2f}); "
                          f"**{r['per_core_general']:.2f}** ({r['per_core_general_range'][0]:.2f}-"
                          f"{r['per_core_general_range'][1]:.2f}), {r['general_wall_rtf']:.2f} | "
                          f"{r['load_start']}; {r['load_end']} |")
            print(wtable[-1], flush=True)
    big = [r for r in rows if r["n"] >= 100]
    verdict = {
        "ratio_target_0_8_met": all(r["ratio"] >= 0.8 for r in rows),
        "ratio_target_0_8_met_wall_clock": all(r["wall_ratio"] >= 0.8 for r in rows),
        "faster_than_real_time_at_100": bool(big and all(r["wall_runner_rtf"] > 1.0 for r in big)),
    }
    if wrows:
        verdict["workers_2_over_1_target_1_7_met"] = all(r["speedup_2"] >= 1.7 for r in wrows)
        verdict["workers_general_path_per_core_target_0_9_met"] = all(r["per_core_general"] >= 0.9 for r in wrows)
    if rows:
        verdict["general_path_target_0_9_met"] = all(r["ratio_general_path"] >= 0.9 for r in rows)
    print(json.dumps(verdict))
    if args.json is not None:
        args.json.write_text(json.dumps({"rows": rows, "workers": wrows, **verdict}, indent=2))
    if args.doc is not None:
        body = [f"The batch runner on N JSBSim aircraft beside bare JSBSim stepping of the same model files "
                f"(the module docstring of benchmarks/bench_jsbsim.py says what each column runs): {duration:g} s "
                f"simulated per run, {repeats} rounds, FDM 120 Hz, autopilot 40 Hz, guidance 10 Hz. RTF = "
                "simulated time over this process's CPU time; the ratio is the median over the rounds of the "
                "runner's RTF over the bare RTF of the same round (target >= 0.8).", "", *table, ""]
        if wrows:
            body += ["The runner with its JSBSim fleet in 1 and in 2 worker processes (`shoal run --workers`; "
                     "guidance and logs in the parent, in lockstep), back to back in each round. RTF = simulated "
                     "time over WALL-CLOCK time from the end of the first tick to the closed logs (the parent's "
                     "CPU time would leave out the workers'); the ratio is the median over the rounds of the "
                     "paired 2-worker RTF over the 1-worker RTF (target >= 1.7 on two idle cores). Per core: "
                     "the 2-worker runner's RTF, and the same on its general path (fast tick off), over bare "
                     "JSBSim split over two independent processes in the same round (target >= 0.9).", "",
                     *wtable, ""]
        body.append(f"Verdict: {json.dumps(verdict)}")
        write_doc(args.doc, "Benchmark: fixed-wing batch runner against bare JSBSim", body, load0)


if __name__ == "__main__":
    main()
