"""Paired real-time swarms: do decisions on a neighbour's arrival change how the swarm flies?

``shoal fly`` decides on each own position report and, by default, also as soon as a
neighbour's state within sensing range arrives (``--decide-on arrival``; ``own``: reports
only). tests/test_fly.py flies three of shoal's own vehicles with three companions in real
time and asks, among other things, that the slowest aircraft (aircraft 0, overtaken by the
other two and never overtaking) ends on the path: its median distance from the path over the
last 10 s below 10 m. One run in five failed that with the arrival rule in session 14 (74 m:
held outside by an active constraint for about 10 s), with separation clean. This script
counts it: ``--runs`` pairs of the same swarm (the test's scenario: tests/test_fly.py's
``_scenario(3, 12 s)``, 60 s after the last launch, secured), one with each rule, in
alternating order, and reports per rule the runs whose slowest aircraft ended off the path,
the median and largest end distance, the closest pair (3-D, from the recorder's telemetry)
and the pairs below the safety radius. Nothing here was tuned on these runs; they are the
swarm the test flies.

Run: ``.venv/bin/python benchmarks/swarm_decide_rules.py [--runs 5] [--doc] [--from-rows FILE]``
(about 130 s per run, 2 runs per pair; ``--doc`` writes docs/swarm_decide_rules.md;
``--from-rows`` reports the JSON lines an earlier run printed, without flying).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(ROOT))
import _doc  # noqa: E402

OFF_PATH_M = 10.0  # tests/test_fly.py's bound on the slowest aircraft's median end distance


def _scenario(tmp: Path) -> Path:
    """tests/test_fly.py's three-aircraft swarm (its _scenario(tmp, 3, 12.0))."""
    text = (ROOT / "scenarios" / "arduplane_ellipse.toml").read_text()
    text = text.replace("count = 5", "count = 3").replace("interval_s = 20.0", "interval_s = 12")
    p = tmp / "swarm.toml"
    p.write_text(text)
    return p


def fly_once(rule: str, tmp: Path, k: int) -> dict:
    from shoal import scenario
    from shoal.flight_swarm import SwarmOptions, run_swarm

    sc = scenario.load(_scenario(tmp))
    out = tmp / f"run_{rule}_{k}"
    t0 = time.monotonic()
    s = run_swarm(sc, out, SwarmOptions(vehicles="shoal", duration_s=60.0, progress=False, decide_on=rule))
    a0 = s["aircraft"][0]
    return {"rule": rule, "k": k, "end_m": a0["median_path_distance_end_m"],
            "closest_m": s["min_separation_3d_m"],
            "below_r": s["pair_ticks_below_r_3d"], "exits": [a["exit_code"] for a in s["aircraft"]],
            "overtakes": s["overtakes"], "outside": s["overtakes_outside"], "wall_s": time.monotonic() - t0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5, help="pairs of runs (one with each rule)")
    ap.add_argument("--doc", action="store_true", help="write docs/swarm_decide_rules.md")
    ap.add_argument("--from-rows", type=Path, default=None, metavar="FILE",
                    help="report the runs printed by an earlier run (its JSON lines) instead of flying")
    args = ap.parse_args()
    if args.runs < 1:
        ap.error("--runs must be at least 1")
    load0 = _doc.load()
    print(load0, flush=True)
    rows = []
    if args.from_rows is not None:
        rows = [json.loads(x) for x in args.from_rows.read_text().splitlines() if x.startswith('{"rule"')]
        args.runs = len(rows) // 2
    else:
        with tempfile.TemporaryDirectory(prefix="shoal_rules_") as d:
            tmp = Path(d)
            for k in range(args.runs):
                for rule in (("own", "arrival") if k % 2 == 0 else ("arrival", "own")):
                    r = fly_once(rule, tmp, k)
                    rows.append(r)
                    print(json.dumps(r), flush=True)
    lines = ["| rule | runs | slowest aircraft off the path at the end (> 10 m) | its end distance: median, "
             "largest (m) | closest pair, smallest over the runs (m) | pair ticks below r | every exit 0 |",
             "|---|---|---|---|---|---|---|"]
    verdict = {}
    for rule in ("own", "arrival"):
        rs = [r for r in rows if r["rule"] == rule]
        ends = sorted(r["end_m"] for r in rs if r["end_m"] is not None)
        off = sum(1 for r in rs if r["end_m"] is None or r["end_m"] >= OFF_PATH_M)
        closest = [r["closest_m"] for r in rs if r["closest_m"] is not None]
        med = ends[len(ends) // 2] if ends else float("nan")
        lines.append(f"| {rule} | {len(rs)} | {off} | {med:.1f}, {max(ends, default=float('nan')):.1f} | "
                     f"{min(closest, default=float('nan')):.1f} | {sum(r['below_r'] for r in rs)} | "
                     f"{all(e == 0 for r in rs for e in r['exits'])} |")
        verdict[rule] = {"runs": len(rs), "off_path": off, "below_r": sum(r["below_r"] for r in rs)}
    with_overtakes = sum(1 for r in rows if r["overtakes"])
    # what the counts can tell: with no run off the path out of m, a failure rate p would show
    # none that often, (1 - p)^m
    m = min(v["runs"] for v in verdict.values())
    caveat = (f"What this shows and does not: {with_overtakes} of the {len(rows)} runs saw an overtake "
              f"complete. The failure seen before came with an aircraft held outside by an active "
              f"constraint, so these runs rarely reached that situation. With none off the path in {m} runs "
              f"of a rule, a failure rate of 1 in 5 would still give that result "
              f"{100 * 0.8 ** m:.0f} % of the time. So this does not clear either rule; it bounds how often the "
              f"test's swarm fails (0 of {m} each).")
    lines += ["", caveat]
    print("\n".join(lines))
    print(json.dumps(verdict))
    if args.doc:
        src = ""
        if args.from_rows is not None:
            from datetime import datetime, timezone

            done = datetime.fromtimestamp(args.from_rows.stat().st_mtime, timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
            src = f" (flown by an earlier run of this script, its last line written {done}; reported with --from-rows)"
        body = [__doc__.split("\n\n")[1].replace("\n", " "), "",
                f"{args.runs} pairs of runs, alternating which rule flies first{src}.", "", *lines, "",
                "Every run:", "", "```", *(json.dumps(r) for r in rows), "```", "",
                f"Verdict: {json.dumps(verdict)}"]
        _doc.write_doc(ROOT / "docs" / "swarm_decide_rules.md",
                       "Real-time swarms: deciding on arrivals or on own reports", body, load0)


if __name__ == "__main__":
    main()
