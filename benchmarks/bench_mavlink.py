"""Cost of MAVLink in the loop: real-time factor of MAVLink-in-the-loop batch flight
against direct batch flight of the same fixed-wing swarm, in the same run.

For N = 10 and 50 shoal_uav aircraft (the fw-mother-ship parameters, every aircraft
flying from t = 0 in a band around the ellipse: `bench_jsbsim.bench_scenario`), each
repetition runs the scenario directly and then with MAVLink in the loop (one simulated
autopilot endpoint and one companion per aircraft, UDP on loopback, guidance from
telemetry). Reported: both real-time factors (simulated time / wall time of the whole
run), their ratio (MAVLink / direct), and the command latency (guidance decision to
autopilot receipt, wall clock) median and p99. Best of ``--repeats``.

Run on demand: ``.venv/bin/python benchmarks/bench_mavlink.py [--duration 60]``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_jsbsim import bench_scenario  # noqa: E402

from shoal import batch  # noqa: E402
from shoal.mavlink_loop import MavlinkOptions  # noqa: E402


def once(sc, mavlink) -> tuple[float, dict]:
    with tempfile.TemporaryDirectory() as out:
        t0 = time.perf_counter()
        s = batch.run(sc, out, mavlink=mavlink).summary
        wall = time.perf_counter() - t0
    return sc.duration_s / wall, s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 50])
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    print(f"{'N':>4} {'direct RTF':>11} {'MAVLink RTF':>12} {'ratio':>6} {'latency median':>15} {'p99':>9}")
    for n in args.sizes:
        sc = bench_scenario(n, args.duration)
        best_d = best_m = 0.0
        lat = {}
        for _ in range(args.repeats):
            rd, _ = once(sc, None)
            rm, s = once(sc, MavlinkOptions())
            best_d, best_m = max(best_d, rd), max(best_m, rm)
            lat = s["mavlink"]
        print(f"{n:4d} {best_d:11.1f} {best_m:12.1f} {best_m / best_d:6.2f} "
              f"{1e3 * lat['cmd_latency_median_s']:12.2f} ms {1e3 * lat['cmd_latency_p99_s']:6.2f} ms",
              flush=True)


if __name__ == "__main__":
    main()
