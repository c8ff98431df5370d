"""Write docs/envelope.md (and its plot) from the results of the envelope sweeps.

    .venv/bin/python sweeps/envelope_report.py --holdout runs/holdout \
        [--points DIR ...] [--claim "LABEL=DIR" ...] [--also "LABEL=DIR" ...] [--out docs/envelope.md]

``--holdout`` is the output directory of ``shoal sweep sweeps/fw_envelope_holdout.toml``:
its results are the figures the safety claims rest on (shuffles picked before any tuning).
Each ``--also LABEL=DIR`` adds a table of another results directory (the tuning shuffles,
an earlier held-out set, a baseline) under that label, marked as not part of the claim. Every figure comes from
results.csv, i.e. from each run's logged trajectory (shoal.analysis); the page records the
date, the machine and this command.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from _doc import machine  # noqa: E402
from shoal.guarantee import ENVELOPE_AXES  # noqa: E402
from shoal.report import quantile  # noqa: E402
from shoal.sweep import read_results  # noqa: E402

CONDITIONS = {
    "still": "still air, perfect comms",
    "wind6_turb": "6 m/s constant wind (east) + MIL-F-8785C turbulence (W20 = 6 m/s, severity 3)",
    "delay250": "250 ms fixed delay on every neighbour link, stale measures on",
    "loss30": "30 % independent loss on every neighbour link, stale measures on",
    "wind6": "6 m/s constant wind (east), no turbulence",
    "wind3_turb": "3 m/s constant wind (east) + MIL-F-8785C turbulence (W20 = 3 m/s, severity 3)",
    "delay100": "100 ms fixed delay on every neighbour link, stale measures on",
    "correct": "kinematic, the correct GVF law",
    "published": "kinematic, the published GVF law",
}

AXES = tuple(ENVELOPE_AXES)  # shoal/envelope.json's axes, as shoal check reads them


def _condition(row: dict) -> dict:
    """A run's condition on the envelope's axes, from its override columns."""
    wind = row.get("aircraft.wind_enu_m_s") or ""
    w = json.loads(wind) if wind else [0.0, 0.0, 0.0]
    return {"wind_m_s": round(math.hypot(w[0], w[1]), 6),
            "turbulence_w20_m_s": _f(row.get("aircraft.turbulence.windspeed_20ft_m_s") or 0.0),
            "delay_s": _f(row.get("faults.delay.delay_s") or 0.0),
            "loss_p": _f(row.get("faults.loss.p") or 0.0)}


def envelope_points(*dirs: Path) -> list[dict]:
    """One entry per measured condition (pooled over the directories): its axes, the swarms,
    how many had a violation, the pair-ticks and the worst min separation."""
    pooled: dict[tuple, dict] = {}
    seen: set[str] = set()
    for d in dirs:
        for var, rows in _rows(d).items():
            for r in rows:
                if r["status"] != "ok" or r["run_id"] in seen:  # a directory given twice counts once
                    continue
                seen.add(r["run_id"])
                for col in ("separation_violations", "min_separation"):
                    if not math.isfinite(_f(r.get(col))):
                        raise SystemExit(f"envelope_report: {d}/results.csv, run {r['run_id']}: {col} is "
                                         f"{r.get(col)!r}, not a number")
                c = _condition(r)
                if not all(math.isfinite(c[a]) and c[a] >= 0 for a in AXES):
                    raise SystemExit(f"envelope_report: {d}/results.csv, run {r['run_id']}: condition {c}")
                key = tuple(c[a] for a in AXES)
                e = pooled.setdefault(key, {**c, "variants": [], "swarms": 0, "with_violation": 0,
                                            "pair_ticks": 0, "min_separation_m": math.inf})
                if var not in e["variants"]:
                    e["variants"].append(var)
                v = int(_f(r["separation_violations"]))
                e["swarms"] += 1
                e["with_violation"] += v > 0
                e["pair_ticks"] += v
                e["min_separation_m"] = min(e["min_separation_m"], _f(r["min_separation"]))
    return sorted(pooled.values(), key=lambda e: tuple(e[a] for a in AXES))


def _f(x) -> float:
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def _rows(out_dir: Path) -> dict[str, list[dict]]:
    _, rows = read_results(out_dir / "results.csv")
    by: dict[str, list[dict]] = {}
    latest: dict[str, dict] = {}
    for r in rows:
        if r["status"] == "ok" or latest.get(r["run_id"], {}).get("status") != "ok":
            latest[r["run_id"]] = r
    for r in latest.values():
        by.setdefault(r["variant"], []).append(r)
    return by


def _table(by: dict[str, list[dict]]) -> list[str]:
    head = ["condition", "swarms (ok)", "with a violation", "pair-ticks < r", "min separation: min / 5 % / median (m)",
            "horizontal min (m)", "swarms that used the vertical layer", "mean infeasible robot-ticks", "errors"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for var in [v for v in CONDITIONS if v in by] + [v for v in by if v not in CONDITIONS]:
        rows = by[var]
        ok = [r for r in rows if r["status"] == "ok"]
        seps = [_f(r["min_separation"]) for r in ok]
        viol = [int(_f(r["separation_violations"])) for r in ok]
        hor = [_f(r.get("min_horizontal_separation")) for r in ok]
        hor = [h for h in hor if math.isfinite(h)]
        vert = [_f(r.get("vertical_resolutions")) for r in ok]
        inf = [_f(r.get("infeasible_robot_ticks")) for r in ok]
        inf = [x for x in inf if math.isfinite(x)]
        q = lambda p: quantile(seps, p)  # noqa: E731
        rs = [_f(r["r"]) for r in ok]
        nd = 3 if rs and min(rs) < 5.0 else 2  # millimetres matter at the kinematic r = 0.6
        lines.append("| " + " | ".join([
            CONDITIONS.get(var, var), str(len(ok)), str(sum(v > 0 for v in viol)), str(sum(viol)),
            f"{q(0.0):.{nd}f} / {q(0.05):.{nd}f} / {q(0.5):.{nd}f}" if ok else "-",
            f"{min(hor):.{nd}f}" if hor else "-",
            str(sum(1 for v in vert if math.isfinite(v) and v > 0)) if any(math.isfinite(v) for v in vert) else "-",
            f"{sum(inf) / len(inf):.0f}" if inf else "-",
            str(len(rows) - len(ok))]) + " |")
    return lines


def _plot(by: dict[str, list[dict]], r: float, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    seps = {v: [_f(x["min_separation"]) for x in rows if x["status"] == "ok"] for v, rows in by.items()}
    allv = [s for xs in seps.values() for s in xs if math.isfinite(s)] + [r]
    lo, hi = min(allv) - 0.5, max(allv) + 0.5
    bins = [lo + (hi - lo) * k / 50 for k in range(51)]
    for k, (var, xs) in enumerate(seps.items()):
        ax.hist([x for x in xs if math.isfinite(x)], bins=bins, histtype="step", linewidth=1.6,
                label=f"{var} ({len(xs)} swarms)", color=f"C{k}")
    ax.axvline(r, color="r", linestyle=(0, (1, 1)), linewidth=1.4)
    ax.annotate(f"r = {r:g} m", xy=(r, 0.95), xycoords=("data", "axes fraction"), color="r", fontsize=8,
                ha="right")
    ax.set_xlabel("swarm's min separation (m; 3D where the vertical layer is on)")
    ax.set_ylabel("swarms")
    ax.set_title("Fixed-wing mother ship, held-out speed shuffles: closest approach per swarm")
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _envelope_section(pts: list[dict], r: float) -> list[str]:
    head = ["mean wind (m/s)", "turbulence W20 (m/s)", "fixed delay (s)", "loss", "swarms",
            "with a violation", "pair-ticks < r", "worst min separation (m)"]
    lines = ["## The envelope: every measured condition", "",
             "One row per condition, pooled over the held-out shuffles flown at it (the judged 100 and, "
             "for the other points, the first 20 of them: sweeps/fw_envelope_points.toml). All other "
             f"settings as judged. Rows with violations are outside the envelope (r = {r:g} m); "
             "`shoal check` warns about a scenario at or beyond them (shoal/envelope.json).", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for e in pts:
        lines.append("| " + " | ".join([f"{e['wind_m_s']:g}", f"{e['turbulence_w20_m_s']:g}", f"{e['delay_s']:g}",
                                        f"{100 * e['loss_p']:g} %", str(e["swarms"]), str(e["with_violation"]),
                                        str(e["pair_ticks"]), f"{e['min_separation_m']:.2f}"]) + " |")
    return lines + [""]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--holdout", required=True, type=Path)
    ap.add_argument("--also", action="append", default=[], metavar="LABEL=DIR")
    ap.add_argument("--claim", action="append", default=[], metavar="LABEL=DIR",
                    help="another held-out results directory whose figures are claims (e.g. the "
                         "counter-rotating swarms)")
    ap.add_argument("--sweep", type=Path, default=ROOT / "sweeps" / "fw_envelope_holdout.toml",
                    help="the held-out sweep file (for its shuffles)")
    ap.add_argument("--points", type=Path, action="append", default=[], metavar="DIR",
                    help="results of sweeps/fw_envelope_points.toml (the envelope's other points, on "
                         "held-out shuffles); pooled with --holdout into the envelope table and "
                         "shoal/envelope.json")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "envelope.md")
    ap.add_argument("--json", type=Path, default=ROOT / "shoal" / "envelope.json",
                    help="the machine-readable envelope `shoal check` warns with")
    args = ap.parse_args(argv)
    from shoal.sweep import load_sweep

    sw = load_sweep(args.sweep)
    seeds = f"{min(sw.seeds)}..{max(sw.seeds)}" if len(sw.seeds) > 1 else str(sw.seeds[0])
    by = _rows(args.holdout)
    if not by:
        ap.error(f"{args.holdout}/results.csv holds no runs")
    r = min(_f(x["r"]) for rows in by.values() for x in rows if x["status"] == "ok")
    img = args.out.parent / "img" / "envelope_min_separation.png"
    img.parent.mkdir(parents=True, exist_ok=True)
    _plot(by, r, img)
    cmd = " ".join(shlex.quote(a) for a in ["sweeps/envelope_report.py", *(argv if argv is not None else sys.argv[1:])])
    now = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    text = [
        "# Safety on held-out swarms, and the fixed-wing envelope: measured",
        "",
        f"Written by `{cmd}` on {now}, on {machine()}. Do not edit by hand: rerun the script.",
        "",
        f"The judged figures come from `{args.sweep.relative_to(ROOT) if args.sweep.is_relative_to(ROOT) else args.sweep}`: "
        "the fixed-wing mother ship "
        "(50 JSBSim aircraft, 360 s, r = 12 m, C3BF radius r + 6 m, lead 0.3 s, the wind-aware law and the "
        f"vertical layer on) on speed shuffles {seeds}, picked before they were flown and used by no test "
        "or tuning (the sweep file's header says how they were chosen). "
        "A violation is a pair-tick (two active aircraft at one logged 0.1 s tick) closer than r, "
        "recomputed from each run's trajectory.parquet (3D distance with the vertical layer; "
        "'horizontal min' is the plane's). Zero violations over N swarms bound the rate of swarms with a "
        "violation under these conditions at about 3/N (95 %), they do not show it is zero. "
        "The other held-out claims (each with its own sweep file) and the tuning sets follow as their "
        "own sections; the kinematic sections' separations are in the seed's length unit L.",
        "",
        "## Held-out shuffles (the claim)",
        "",
        *_table(by),
        "",
        f"![min separation per swarm](img/{img.name})",
        "",
    ]
    if args.points:
        pts = envelope_points(args.holdout, *args.points)
        text += _envelope_section(pts, r)
        first = next(x for rows in by.values() for x in rows if x["status"] == "ok")
        layer = _f(first.get("aircraft.vertical.layer_m"))
        env = {"written_by": cmd, "date": now, "machine": machine(), "r_m": r,
               "scenario": "scenarios/fw_mother_ship.toml with the settings of " + str(
                   args.sweep.relative_to(ROOT) if args.sweep.is_relative_to(ROOT) else args.sweep),
               # what every point shares, which shoal check compares a scenario against
               "settings": {"n_aircraft": int(_f(first["n_robots"])),
                            "vertical_layer_m": layer if math.isfinite(layer) else None},
               "axes": list(AXES), "points": pts}
        args.json.write_text(json.dumps(env, indent=1, allow_nan=False) + "\n")
        print(f"wrote {args.json}")
    for spec in args.claim:
        label, _, d = spec.rpartition("=")
        tb = _rows(Path(d))
        if tb:
            text += [f"## {label}", "", *_table(tb), ""]
    for spec in args.also:
        label, _, d = spec.rpartition("=")
        tb = _rows(Path(d))
        if tb:
            text += [f"## {label} (not part of the claim)", "", *_table(tb), ""]
    args.out.write_text("\n".join(text))
    print(f"wrote {args.out} and {img}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
