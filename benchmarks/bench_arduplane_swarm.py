"""ArduPlane SITL swarms flown by ``shoal swarm``, measured: separation from the autopilots'
telemetry, joining, overtakes, turn-rate tracking, companion CPU and latency, and how many
aircraft this machine carries in real time.

    python benchmarks/bench_arduplane_swarm.py --arduplane ../shared/ardupilot/arduplane \\
        --doc docs/arduplane_swarm.md [--duration 300] [--capacity 8,10,12]

Runs, one after the other (real time, about 35 minutes in all with the defaults):

1. clean: scenarios/arduplane_ellipse.toml, 5 aircraft, ``--duration`` s after the last launch;
2. faults: the same with companion 1 killed (SIGKILL) 60 s and companion 3's Zenoh session
   cut 120 s after the last launch;
3. capacity: the same scenario with N aircraft launched 10 s apart, 90 s after the last
   launch, for each N of ``--capacity``: the autopilots' real-time factor (their clocks
   against the recorder's), companion latency and CPU.

The scenario was not tuned on these runs: its gains and margins are the fixed-wing ones
scaled to ArduPlane's speeds, written before the first ArduPlane flight; each figure rests
on one run (one flight of N aircraft), which bounds nothing about a failure rate.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from _doc import load, write_doc  # noqa: E402

from shoal import scenario  # noqa: E402
from shoal.flight_swarm import SwarmOptions, parse_fault, run_swarm  # noqa: E402

SCENARIO = ROOT / "scenarios" / "arduplane_ellipse.toml"


def _variant(tmp: Path, name: str, count: int, interval_s: float) -> Path:
    text = SCENARIO.read_text().replace("count = 5", f"count = {count}").replace(
        "interval_s = 20.0", f"interval_s = {interval_s:g}")
    p = tmp / f"{name}.toml"
    p.write_text(text)
    return p


def _fmt(v, nd=2) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}f}"
    return str(v)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--arduplane", default=os.environ.get("SHOAL_ARDUPLANE"), help="ArduPlane SITL binary")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "bench_arduplane")
    ap.add_argument("--doc", type=Path, default=None)
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--capacity", default="8,10,12", help="aircraft counts for the capacity runs ('' = none)")
    ap.add_argument("--skip", default="", help="comma list of runs to skip: clean, faults")
    ap.add_argument("--note", action="append", default=[],
                    help="a paragraph to print under the table (e.g. where rows of different runs differ)")
    ap.add_argument("--from-json", type=Path, nargs="+", default=None,
                    help="fly nothing: write the doc from earlier runs' results.json (later files add rows)")
    a = ap.parse_args()
    if a.from_json is not None:
        results, load0, base = {}, None, None
        for f in a.from_json:
            saved = json.loads(f.read_text())
            for name, s in saved["results"].items():
                s.setdefault("_base", saved["base"])
                results.setdefault(name, s)  # the first file's run of a name wins
            load0 = load0 or saved["load0"]
            base = base or Path(saved["base"])
        return _write(a, results, load0, base)
    if not a.arduplane:
        print("no ArduPlane binary: pass --arduplane or set SHOAL_ARDUPLANE", file=sys.stderr)
        return 2
    load0 = load()
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = a.out / stamp
    base.mkdir(parents=True, exist_ok=True)
    skip = set(filter(None, a.skip.split(",")))
    runs = []
    if "clean" not in skip:
        runs.append(("clean", 5, 20.0, a.duration, ()))
    if "faults" not in skip:
        runs.append(("faults", 5, 20.0, a.duration, (parse_fault("1@60", "kill"), parse_fault("3@120", "cut_zenoh"))))
    for n in filter(None, a.capacity.split(",")):
        runs.append((f"capacity{int(n)}", int(n), 10.0, 90.0, ()))
    results = {}
    for name, n, interval, dur, faults in runs:
        sc = scenario.load(_variant(base, name, n, interval))
        print(f"== {name}: {n} aircraft, {dur:g} s after the last launch", flush=True)
        t = time.monotonic()
        s = run_swarm(sc, base / name, SwarmOptions(vehicles="arduplane", arduplane=a.arduplane, duration_s=dur,
                                                   plots=True, faults=faults, progress=False))
        s["_wall"] = time.monotonic() - t
        s["_load"] = load()
        s["_base"] = str(base)
        results[name] = s
        print(json.dumps({k: v for k, v in s.items() if k not in ("aircraft", "overtake_events")}, default=str),
              flush=True)
        (base / "results.json").write_text(json.dumps({"results": results, "load0": load0, "base": str(base)},
                                                      default=str))
    return _write(a, results, load0, base)


def _write(a, results: dict, load0: str, base: Path) -> int:
    if a.doc is None:
        return 0
    img = base / "clean" / "swarm_xy.png"
    if img.exists():  # the README's picture: the clean five-aircraft flight
        import shutil

        shutil.copyfile(img, ROOT / "docs" / "img" / "arduplane_swarm.png")
    body = ["shoal swarm over ArduPlane SITL (4.7.0-dev, `--model plane`, real time), one `shoal fly` "
            "companion per aircraft over TCP MAVLink, neighbour states over a Zenoh router on this machine. "
            "Separation is recomputed from a separate recorder's telemetry (10 Hz grid, positions "
            "interpolated between the autopilots' reports), not from the companions' counters. "
            f"Logs: `{base.relative_to(ROOT) if base.is_relative_to(ROOT) else base}` (not in the repository).",
            "", "The scenario (`scenarios/arduplane_ellipse.toml`) was written before the first ArduPlane flight "
            "and not tuned on these runs. Each row is one flight: it shows these flights were clean, it does "
            "not bound a failure rate.", "",
            "| run | aircraft | flown after last launch (s) | pair-ticks < r (3D / horizontal) | min separation 3D (m) "
            "| all joined | overtakes (outside) | turn-rate error median / p95 (deg/s) | telemetry-to-command "
            "latency p50 / p99 (ms) | companion CPU per flight-s | autopilot real-time factor (min) | load at end "
            "| logs |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, s in results.items():
        body.append(
            f"| {name} | {s['n_aircraft']} | {s['duration_after_last_launch_s']:g} | {s['pair_ticks_below_r_3d']} / "
            f"{s['pair_ticks_below_r_xy']} | {_fmt(s['min_separation_3d_m'])} | {s['all_joined']} | "
            f"{s['overtakes']} ({s['overtakes_outside']}) | {_fmt(s['turn_error_median_deg_s'])} / "
            f"{_fmt(s['turn_error_p95_deg_s'])} | {_fmt(s['latency_p50_ms'], 1)} / {_fmt(s['latency_p99_ms'], 1)} | "
            f"{_fmt(s['companion_cpu_per_flight_s_mean'], 3)} | {_fmt(s['autopilot_real_time_factor_min'], 3)} | "
            f"{s['_load'].split(' (')[0].replace('load average ', '')} | `{Path(s.get('_base', base)).name}` |")
    for note in a.note:
        body += ["", note]
    body += ["", "r = 15 m (the C3BF works with r + 10 m). Turn-rate error: |achieved course rate - the rate "
             "commanded one decision earlier|, over every decision under shoal, pooled; it includes the roll "
             "transients of every C3BF manoeuvre, which is why p95 is far above the median. Latency: from a "
             "position report's arrival at the companion to the SET_ATTITUDE_TARGET computed from it leaving. "
             "CPU: the companion process's user + system seconds per second of its flight. Real-time factor: "
             "the autopilot's boot clock against the recorder's wall clock over the run (1.0 = keeps up).", ""]
    for name, s in results.items():
        body.append(f"**{name}**: per aircraft")
        body.append("")
        body.append("| aircraft | exit | reason | joined after (s) | path distance at the end (m) | turn gain (measured) |")
        body.append("|---|---|---|---|---|---|")
        for p in s["aircraft"]:
            body.append(f"| {p['aircraft']} | {_fmt(p['exit_code'])} | {p['reason']} | {_fmt(p['join_time_s'], 1)} | "
                        f"{_fmt(p['median_path_distance_end_m'], 1)} | {_fmt(p['turn_gain_final'], 3)} |")
        ev = s["overtake_events"]
        if ev:
            body.append("")
            body.append("Overtakes (t after the first aircraft came under shoal; path distance of each, + = outside): "
                        + "; ".join(f"{e['overtaker']} passed {e['overtaken']} at {e['t_s']:.0f} s "
                                    f"({e['overtaker_path_m']:+.0f} m vs {e['overtaken_path_m']:+.0f} m)" for e in ev))
        if s["faults"]:
            body.append("")
            body.append("Faults: " + "; ".join(f"{f['kind']} companion {f['aid']} at {f['after_s']:g} s after the "
                                               "last launch" for f in s["faults"]))
        body.append("")
    write_doc(a.doc, "ArduPlane SITL swarms (`shoal swarm`)", body, load0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
