"""A batch run from Python: load a shipped scenario, fly it for a few seconds, print the summary.

This is what `shoal run scenarios/pair_overtaking.toml --out DIR --duration 8` does, without
the command line. The run writes trajectory.parquet and summary.json into a temporary
directory; the summary's figures are computed from that log.

Run:  python examples/batch_run.py
"""

import tempfile
from pathlib import Path

import pyarrow.compute as pc
import pyarrow.parquet as pq

from shoal import batch, scenario

ROOT = Path(__file__).resolve().parent.parent
DURATION_S = 8.0  # simulated seconds (the shipped scenario flies 40)

# 1. Read and validate the scenario file (a bad key or value raises, naming it).
sc = scenario.load(ROOT / "scenarios" / "pair_overtaking.toml")
sc = sc.with_duration(DURATION_S)
print(f"scenario {sc.name!r}: {sc.n} robots, dt {sc.dt_s:g} s, {sc.duration_s:g} s")

with tempfile.TemporaryDirectory() as tmp:
    # 2. Fly it: one process, fixed step; logs go to tmp.
    result = batch.run(sc, tmp)
    s = result.summary
    print(f"{result.ticks} ticks in {result.wall_time_s:.2f} s of wall time")

    # 3. The figures the summary holds (summary.json on disk has the same).
    print(f"min separation      {s['min_separation']:.3f} (r = {s['r']:g})")
    print(f"separation violations {s['separation_violations']}")
    print(f"max |omega|         {s['max_abs_omega']:.3f} rad/s")

    # 4. The log: one row per robot per tick.
    log = pq.read_table(Path(tmp) / "trajectory.parquet", columns=["tick", "id", "x", "y"])
    last = log.filter(pc.equal(log["tick"], pc.max(log["tick"]))).to_pylist()
    for row in last:
        print(f"robot {row['id']} at the end: x {row['x']:+7.3f}  y {row['y']:+7.3f}")
