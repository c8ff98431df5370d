"""Throughput of `shoal sweep` on the local process pool and on Dask, against one run flown alone.

The default sweep is the comms-dropout study of the 50-robot kinematic mother ship
(sweeps/dropout_mother_ship.toml: 4 loss rates x 4 delays x 5 seeds = 80 runs); any
sweep file can be given instead. Run on demand:

    .venv/bin/python benchmarks/bench_sweep.py [SWEEP.toml] [--jobs N] [--duration S] [--seeds N]
    .venv/bin/python benchmarks/bench_sweep.py sweeps/mother_ship_gains.toml --seeds 1 --doc docs/bench_sweep.md

It first flies the sweep's first run alone in this process (the single-run baseline),
then the whole sweep on --jobs local worker processes, then (unless --engines local) the
same sweep on a Dask LocalCluster of --jobs worker processes (1 thread each; needs
`pip install shoal[dask]`), each into its own empty directory, and checks that both
results.csv hold the same figures. Per engine it prints the total wall time, runs per
second, the mean wall time of a run inside a worker, the speed-up (runs x baseline /
total), the start-up (Dask: starting the cluster and checking its workers, before the
first task) and the per-run overhead: worker-seconds per run beyond the run itself,
(total - start-up) x workers / runs - the mean in-worker run time (task shipping, result
return, idle workers at the tail).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _doc import load, write_doc  # noqa: E402
from shoal.errors import ShoalError  # noqa: E402
from shoal.sweep import load_sweep, read_results, run_one, run_sweep  # noqa: E402

DEFAULT = ROOT / "sweeps" / "dropout_mother_ship.toml"


WALL_COLUMNS = {"wall_time_s", "sim_wall_time_s", "real_time_factor", "finished_at"}


def _figures(out: Path) -> dict[str, dict]:
    """results.csv without its wall-clock columns, by run id."""
    _, rows = read_results(out / "results.csv")
    return {r["run_id"]: {k: v for k, v in r.items() if k not in WALL_COLUMNS} for r in rows}


def _measure(engine_name: str, sw, out: Path, jobs: int, progress) -> dict:
    if (out / "results.csv").exists():
        raise SystemExit(f"bench_sweep: {out}/results.csv exists; a resumed sweep measures nothing")
    t0 = time.perf_counter()
    if engine_name == "local":
        res = run_sweep(sw, out, jobs=jobs, progress=progress)
        startup = None
        total = time.perf_counter() - t0
    else:
        from shoal.sweep_dask import DaskEngine

        with DaskEngine("local", workers=jobs, dashboard_address=":0") as engine:
            out.mkdir(parents=True, exist_ok=True)
            engine.prepare(out)  # the cluster's start-up, timed on its own
            startup = time.perf_counter() - t0
            res = run_sweep(sw, out, engine=engine, progress=progress)
            total = time.perf_counter() - t0
    _, rows = read_results(out / "results.csv")
    walls = [float(r["wall_time_s"]) for r in rows if r["status"] == "ok"]
    n = len(sw.runs)
    mean = statistics.mean(walls) if walls else float("nan")
    busy = total - (startup or 0.0)
    return {"engine": engine_name, "total": total, "startup": startup, "ok": res.ok, "errors": res.errors,
            "mean_run": mean, "runs_per_s": n / total, "overhead": busy * jobs / n - mean,
            "figures": _figures(out)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sweep", nargs="?", type=Path, default=DEFAULT)
    ap.add_argument("--jobs", type=int, default=os.cpu_count(), help="worker processes of each engine")
    ap.add_argument("--duration", type=float, default=None, help="cut every run to this (s)")
    ap.add_argument("--seeds", type=int, default=None, help="override the number of seeds")
    ap.add_argument("--engines", default="local,dask", help="comma-separated: local, dask (default both)")
    ap.add_argument("--out", type=Path, default=None,
                    help="keep the sweeps' output here, one directory per engine (default: temp dir)")
    ap.add_argument("--doc", type=Path, default=None, help="also write the table here (docs/bench_sweep.md)")
    ap.add_argument("--quiet", action="store_true", help="no per-run progress lines")
    args = ap.parse_args()
    load0 = load()
    load_start = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    engines = [e.strip() for e in args.engines.split(",") if e.strip()]
    if not engines or set(engines) - {"local", "dask"}:
        print(f"bench_sweep: --engines: expected local and/or dask, got {args.engines!r}", file=sys.stderr)
        return 2
    if not args.sweep.exists():
        print(f"bench_sweep: {args.sweep} not found (the dropout sweep needs the [faults] scenario "
              f"section); try sweeps/mother_ship_gains.toml", file=sys.stderr)
        return 2
    try:
        sw = load_sweep(args.sweep, seeds=args.seeds, duration_s=args.duration)
    except ShoalError as exc:
        print(f"bench_sweep: {exc}", file=sys.stderr)
        return 2
    n = len(sw.runs)
    progress = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    with tempfile.TemporaryDirectory() as tmp:
        first = sw.runs[0]
        from shoal import batch  # noqa: F401  (import cost out of the baseline)

        t0 = time.perf_counter()
        base = run_one({"run_id": first.run_id, "data": first.data, "label": sw.label(),
                        "duration_s": sw.duration_s, "run_dir": str(Path(tmp) / "baseline")})
        baseline = time.perf_counter() - t0
        if base["status"] != "ok":
            print(f"bench_sweep: the baseline run failed: {base['error']}", file=sys.stderr)
            return 1
        root = args.out or Path(tmp)
        results = [_measure(e, sw, root / f"sweep_{e}", args.jobs, progress) for e in engines]
    same = None
    if len(results) == 2:
        same = results[0]["figures"] == results[1]["figures"]
    head = (f"sweep {sw.name}: {n} runs of {sw.scenario_file}" + (f", {sw.duration_s:g} s each" if sw.duration_s else "")
            + f", {args.jobs} worker processes per engine on {os.cpu_count()} cores")
    table = ["| measure | " + " | ".join(_label(r["engine"]) for r in results) + " |",
             "|---|" + "---|" * len(results)]

    def line(name, fmt):
        table.append(f"| {name} | " + " | ".join(fmt(r) for r in results) + " |")

    line("runs ok / failed", lambda r: f"{r['ok']} / {r['errors']}")
    line("single run alone in this process (baseline)", lambda r: f"{baseline:.2f} s")
    line("sweep total wall time", lambda r: f"{r['total']:.1f} s")
    line("throughput", lambda r: f"{r['runs_per_s']:.3f} runs/s ({60 * r['runs_per_s']:.1f} runs/min)")
    line("start-up before the first task", lambda r: "(in the pool's first runs)" if r["startup"] is None
         else f"{r['startup']:.1f} s")
    line("mean wall time of a run in a worker", lambda r: f"{r['mean_run']:.2f} s ({r['mean_run'] / baseline:.2f} x baseline)")
    line("per-run overhead (worker-s per run beyond the run)", lambda r: f"{r['overhead']:.2f} s")
    line("speed-up (runs x baseline / total)", lambda r: f"{n * baseline / r['total']:.2f}")
    print(head)
    print("\n".join(table))
    if same is not None:
        print(f"results.csv figures (every column but the wall-clock ones) identical across engines: {same}")
    if args.doc is not None:
        body = [head + ".", "", *table, ""]
        if same is not None:
            body.append(f"* Every results.csv column but the wall-clock ones ({', '.join(sorted(WALL_COLUMNS))}) "
                        f"identical across the engines: {'yes' if same else 'NO'}.")
        body += ["* Start-up: for Dask, starting the LocalCluster (scheduler, worker processes) and checking the "
                 "workers' versions, before the first task; the local pool starts its processes inside the sweep.",
                 "* Per-run overhead: (total - start-up) x workers / runs - the mean in-worker run time: what a "
                 "run costs beyond flying it (shipping the task and its row, idle workers at the tail).",
                 "* Both engines' runs pay the same imports and numba compilation in each worker's first run "
                 "(inside the mean run time)."]
        busy = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
        if load_start >= 3.0 or busy >= 3.0:
            body.append(f"* Measured on a shared machine (1-min load average {load_start:.1f} at the start, "
                        f"{busy:.1f} at the end, on {os.cpu_count()} cores): the times are inflated, the start-up "
                        "most; rerun on an idle machine for clean figures.")
        write_doc(args.doc, "Benchmark: shoal sweep on the local pool and on Dask", body, load0)
    return 0 if all(r["errors"] == 0 for r in results) and same is not False else 1


def _label(engine: str) -> str:
    return {"local": "local pool", "dask": "Dask LocalCluster"}[engine]


if __name__ == "__main__":
    sys.exit(main())
