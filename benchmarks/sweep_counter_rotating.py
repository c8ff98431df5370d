"""How robust is the counter-rotating result to the (unpublished) start?

Runs the shipped counter-rotating scenario for several band-deployment seeds with both
GVF laws and reports, per run, the separation violations split by pair type
(blue-blue, red-red, blue-red) and the closest approach. Run on demand:

    .venv/bin/python benchmarks/sweep_counter_rotating.py [--seeds 8]
"""

from __future__ import annotations

import argparse
import tempfile
from dataclasses import replace

import numpy as np

from guidance import GvfLaw
from shoal import batch, scenario
from shoal.analysis import load_grid


def violations_by_kind(out: str, groups: np.ndarray, r: float) -> dict[str, int]:
    g = load_grid(f"{out}/trajectory.parquet")
    x, y = g["x"], g["y"]
    iu = np.triu_indices(x.shape[1], 1)
    close = np.hypot(x[:, iu[0]] - x[:, iu[1]], y[:, iu[0]] - y[:, iu[1]]) < r
    gi, gj = groups[iu[0]], groups[iu[1]]
    return {"blue-blue": int(close[:, (gi == 0) & (gj == 0)].sum()),
            "red-red": int(close[:, (gi == 1) & (gj == 1)].sum()),
            "blue-red": int(close[:, gi != gj].sum())}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=8)
    args = ap.parse_args()
    base = scenario.load("scenarios/counter_rotating.toml")
    groups = np.concatenate([np.full(gr.count, k) for k, gr in enumerate(base.groups)])
    print(f"| seed | law | violations (blue-blue / red-red / blue-red) | min separation |")
    print(f"|---|---|---|---|")
    clean = {GvfLaw.CORRECT: 0, GvfLaw.PUBLISHED: 0}
    for seed in range(1, args.seeds + 1):
        gs = (replace(base.groups[0], init=replace(base.groups[0].init, seed=seed)),
              replace(base.groups[1], init=replace(base.groups[1].init, seed=seed + 100)))
        for law in (GvfLaw.PUBLISHED, GvfLaw.CORRECT):
            sc = replace(base, groups=gs).with_gvf_law(law)
            with tempfile.TemporaryDirectory() as out:
                s = batch.run(sc, out).summary
                k = violations_by_kind(out, groups, base.groups[0].r)
            clean[law] += s["separation_violations"] == 0
            print(f"| {seed} | {law.value} | {s['separation_violations']} ({k['blue-blue']} / "
                  f"{k['red-red']} / {k['blue-red']}) | {s['min_separation']:.3f} |", flush=True)
    for law, c in clean.items():
        print(f"{law.value}: {c}/{args.seeds} starts without a violation")


if __name__ == "__main__":
    main()
