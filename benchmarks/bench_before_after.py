"""Did a change move the benchmarks? bench_batch and bench_jsbsim on two code trees, interleaved.

Each benchmark already reports ratios against a baseline it measures in the same run (the
batch runner against its all-pairs search and against N = 50; the fixed-wing runner against
bare JSBSim). This script runs them on the code before a change and after it, alternating
the trees round by round so that both see the same machine, and tables each ratio side by
side with its spread over the rounds: the change is within noise when the two trees' ranges
overlap.

    git worktree add --detach ../base COMMIT
    python benchmarks/bench_before_after.py --before ../base --after . --doc docs/bench_before_after.md
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from _doc import load, write_doc  # noqa: E402


def _run(tree: Path, script: str, args: list[str], out: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    cmd = [sys.executable, f"benchmarks/{script}", *args, "--json", str(out)]
    r = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"{tree}: {script} failed:\n{r.stderr[-2000:]}")
    return json.loads(out.read_text())


def _batch_figures(d: dict) -> dict[str, float]:
    rows = {r["n"]: r for r in d["rows"]}
    ap = {r["n"]: r for r in d["all_pairs"]}
    f = {f"batch: N = {n} agent-steps/s" : rows[n]["agent_steps_per_s"] for n in sorted(rows)}
    for n in sorted(ap):
        if n in rows:
            f[f"batch: N = {n} cell list / all pairs (ratio)"] = rows[n]["agent_steps_per_s"] / ap[n]["agent_steps_per_s"]
    return f


def _jsbsim_figures(d: dict) -> dict[str, float]:
    f = {}
    for r in d["rows"]:
        f[f"jsbsim: {r['n']} aircraft runner / bare (ratio)"] = r["ratio"]
        f[f"jsbsim: {r['n']} aircraft general path / bare (ratio)"] = r["ratio_general_path"]
    return f


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--before", type=Path, required=True, help="the code tree before the change")
    ap.add_argument("--after", type=Path, default=ROOT, help="the code tree after it (default: this one)")
    ap.add_argument("--rounds", type=int, default=2, help="bench_batch rounds per tree")
    ap.add_argument("--jsbsim-sizes", type=int, nargs="+", default=[10, 50])
    ap.add_argument("--jsbsim-repeats", type=int, default=3)
    ap.add_argument("--work", type=Path, default=Path("/tmp/bench_before_after"), help="JSON files go here")
    ap.add_argument("--doc", type=Path, default=None, help="also write the table here (markdown)")
    a = ap.parse_args(argv)
    start_load = load()
    a.work.mkdir(parents=True, exist_ok=True)
    trees = {"before": a.before.resolve(), "after": a.after.resolve()}
    figures: dict[str, dict[str, list[float]]] = {"before": {}, "after": {}}
    for k in range(a.rounds):
        for name, tree in trees.items():
            d = _run(tree, "bench_batch.py", [], a.work / f"batch_{name}_{k}.json")
            for key, v in _batch_figures(d).items():
                figures[name].setdefault(key, []).append(v)
            print(f"bench_batch round {k + 1}, {name}: done", flush=True)
    for name, tree in trees.items():
        d = _run(tree, "bench_jsbsim.py", ["--sizes", *map(str, a.jsbsim_sizes), "--repeats", str(a.jsbsim_repeats)],
                 a.work / f"jsbsim_{name}.json")
        for key, v in _jsbsim_figures(d).items():
            figures[name].setdefault(key, []).append(v)
        print(f"bench_jsbsim, {name}: done", flush=True)

    def commit(tree: Path) -> str:
        r = subprocess.run(["git", "-C", str(tree), "describe", "--always", "--dirty"], capture_output=True, text=True)
        return r.stdout.strip() or "unknown"

    lines = [f"Before: `{commit(trees['before'])}`; after: `{commit(trees['after'])}`. bench_batch "
             f"{a.rounds} rounds per tree, alternating; bench_jsbsim once per tree (its ratio is the median "
             f"of {a.jsbsim_repeats} paired rounds). Each figure: the value per round (min-max when several). "
             "Within noise when the ranges overlap, or differ by less than the spread between rounds of one tree.",
             "", "| figure | before | after | after / before (mean) |", "|---|---|---|---|"]

    def cell(v: list[float]) -> str:
        fmt = (lambda x: f"{x:,.0f}") if max(v) > 100 else (lambda x: f"{x:.2f}")
        return fmt(v[0]) if len(v) == 1 else f"{fmt(min(v))}-{fmt(max(v))}"

    for key in figures["before"]:
        b, n = figures["before"][key], figures["after"].get(key, [float("nan")])
        lines.append(f"| {key} | {cell(b)} | {cell(n)} | {(sum(n) / len(n)) / (sum(b) / len(b)):.2f} |")
    print("\n".join(lines))
    if a.doc:
        write_doc(a.doc, "Benchmarks before and after a change", lines, start_load)
    return 0


if __name__ == "__main__":
    sys.exit(main())
