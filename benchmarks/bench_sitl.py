"""Lockstep SITL cost for 10, 25 and 50 aircraft: real-time factor, CPU and memory per
aircraft (all host processes), in the same run as direct batch flight of the same swarm.

Scenario: the fw-mother-ship parameters with every aircraft flying from t = 0 (the
swarm of ``benchmarks/bench_jsbsim.py``), written to a temporary TOML so that the host
processes can load it.
Run on demand: ``.venv/bin/python benchmarks/bench_sitl.py [--duration 20] [--hosts 2]``.
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

from shoal import batch  # noqa: E402
from shoal.sitl import run_sitl  # noqa: E402


def _toml(sc_doc_n: int, duration: float, path: Path) -> None:
    import numpy as np

    path.write_text(f"""
[scenario]
name = "bench-sitl-{sc_doc_n}"
backend = "jsbsim"
duration_s = {duration}
dt_s = 0.1
settle_s = {duration}
[aircraft]
altitude_m = 100.0
bank_limit_deg = 45.0
bank_cmd_margin_deg = 2.0
fdm_rate_hz = 120.0
controller_rate_hz = 40.0
r_margin_m = 6.0
[path]
kind = "ellipse"
a = 450.0
b = 280.0
rotation_rad = {-np.pi / 4}
[guidance]
ke = 1.0
kd = 1.0
sensing_range = 200.0
verlet_skin = 50.0
lg_guard = 5.0
[speeds]
linspace = [14.0, 26.0]
shuffle_seed = 2024
[[group]]
name = "swarm"
count = {sc_doc_n}
r = 12.0
d = 0.6
gamma = 7e-5
init = {{ kind = "band", level_min = -0.3, level_max = 1.5, seed = 3, clearance_r = 2.0 }}
""")


def main() -> None:
    from shoal import scenario

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 25, 50])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--hosts", type=int, default=2)
    args = ap.parse_args()
    print(f"{'N':>4} {'batch x RT':>10} {'SITL x RT':>10} {'CPU s per aircraft per sim s':>29} "
          f"{'max host RSS MB':>16}")
    for n in args.sizes:
        with tempfile.TemporaryDirectory() as tmp:
            p = Path(tmp) / "s.toml"
            _toml(n, args.duration, p)
            sc = scenario.load(p)
            t0 = time.perf_counter()
            batch.run(sc, Path(tmp) / "batch")
            rt_batch = args.duration / (time.perf_counter() - t0)
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            run_sitl(sc, Path(tmp) / "sitl", hosts=args.hosts)
            wall = time.perf_counter() - t0
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
            print(f"{n:4d} {rt_batch:10.1f} {args.duration / wall:10.2f} {cpu / n / args.duration:29.4f} "
                  f"{after.ru_maxrss / 1024:16.0f}", flush=True)


if __name__ == "__main__":
    main()
