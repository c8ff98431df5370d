"""Throughput of `shoal sweep` against one run flown alone, in the same invocation.

The default sweep is the comms-dropout study of the 50-robot kinematic mother ship
(sweeps/dropout_mother_ship.toml: 4 loss rates x 4 delays x 5 seeds = 80 runs); any
sweep file can be given instead. Run on demand:

    .venv/bin/python benchmarks/bench_sweep.py [SWEEP.toml] [--jobs N] [--duration S] [--seeds N]
    .venv/bin/python benchmarks/bench_sweep.py sweeps/mother_ship_gains.toml --seeds 1

It first flies the sweep's first run alone in this process (the single-run baseline),
then the whole sweep on --jobs worker processes, and prints the total wall time, runs
per minute, the mean wall time of a run inside a worker, and the speed-up: runs x
baseline / total wall time (what the parallel sweep gains over flying the runs one
after another).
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

from shoal.errors import ShoalError  # noqa: E402
from shoal.sweep import load_sweep, read_results, run_one, run_sweep  # noqa: E402

DEFAULT = ROOT / "sweeps" / "dropout_mother_ship.toml"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sweep", nargs="?", type=Path, default=DEFAULT)
    ap.add_argument("--jobs", type=int, default=os.cpu_count())
    ap.add_argument("--duration", type=float, default=None, help="cut every run to this (s)")
    ap.add_argument("--seeds", type=int, default=None, help="override the number of seeds")
    ap.add_argument("--out", type=Path, default=None, help="keep the sweep's output here (default: temp dir)")
    ap.add_argument("--quiet", action="store_true", help="no per-run progress lines")
    args = ap.parse_args()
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
        out = args.out or Path(tmp) / "sweep"
        if (out / "results.csv").exists():
            print(f"bench_sweep: {out}/results.csv exists; a resumed sweep measures nothing", file=sys.stderr)
            return 2
        res = run_sweep(sw, out, jobs=args.jobs, progress=None if args.quiet else
                        (lambda line: print(line, file=sys.stderr, flush=True)))
        _, rows = read_results(out / "results.csv")
    walls = [float(r["wall_time_s"]) for r in rows if r["status"] == "ok"]
    total = res.wall_time_s
    print(f"sweep {sw.name}: {n} runs ({res.ok} ok, {res.errors} failed) of {sw.scenario_file}"
          + (f", {sw.duration_s:g} s each" if sw.duration_s else "") + f", {args.jobs} jobs on "
          f"{os.cpu_count()} cores")
    print("| measure | value |")
    print("|---|---|")
    print(f"| single run alone (baseline) | {baseline:.2f} s |")
    print(f"| sweep total wall time | {total:.1f} s |")
    print(f"| runs per minute | {60.0 * n / total:.1f} |")
    if walls:
        print(f"| mean wall time of a run in a worker | {statistics.mean(walls):.2f} s "
              f"({statistics.mean(walls) / baseline:.2f} x baseline) |")
    print(f"| wall time per run (total / runs) | {total / n:.2f} s |")
    print(f"| speed-up (runs x baseline / total) | {n * baseline / total:.2f} |")
    return 0 if res.errors == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
