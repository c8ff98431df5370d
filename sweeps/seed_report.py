"""Fly the seed's three simulations with both GVF laws and write docs/seed_simulations.md
(with the trajectory and panel plots in docs/img/).

    .venv/bin/python sweeps/seed_report.py [--out docs/seed_simulations.md]

Each of scenarios/pair_overtaking.toml, mother_ship.toml and counter_rotating.toml is flown
once per law with `shoal run`'s code path (shoal.batch, logs in a temporary directory);
every figure comes from the run's summary, i.e. from its logged trajectory
(shoal.analysis). The page records the date, the machine and this command.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from _doc import load, write_doc  # noqa: E402
from guidance import GvfLaw  # noqa: E402
from shoal import scenario  # noqa: E402
from shoal.cli import main_run  # noqa: E402

SCENARIOS = [("pair_overtaking", "pair"), ("mother_ship", "mother_ship"), ("counter_rotating", "counter_rotating")]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "seed_simulations.md")
    args = ap.parse_args(argv)
    load0 = load()
    img = args.out.parent / "img"
    img.mkdir(parents=True, exist_ok=True)
    rows = []
    with tempfile.TemporaryDirectory(prefix="seed_report_") as tmp:
        for name, stem in SCENARIOS:
            base = scenario.load(ROOT / "scenarios" / f"{name}.toml")
            for law in (GvfLaw.CORRECT, GvfLaw.PUBLISHED):
                out = Path(tmp) / f"{name}-{law.value}"
                s = main_run(base.with_gvf_law(law), out, plots=True, quiet=True)
                rows.append((base, law, s))
                # the README shows the correct law's plots (and both for the counter-rotating swarms)
                if law is GvfLaw.CORRECT or name == "counter_rotating":
                    suffix = f"_{law.value}" if name == "counter_rotating" else ""
                    for kind in ("trajectories", "panels"):
                        src = out / f"{kind}.png"
                        if src.exists() and not (name == "counter_rotating" and kind == "panels"):
                            shutil.copy(src, img / f"{stem}{suffix}_{kind}.png")
                print(f"{name} {law.value}: min separation {s['min_separation']:.3f}, "
                      f"violations {s['separation_violations']}", file=sys.stderr)
    text = [
        "One run per scenario and GVF law, the shipped scenario files (the seed's published "
        "parameters, sources in each file's header; the one-step margin on, docs/architecture.md "
        "item 14). phi is the path's implicit function, 0 on the path; \"free\" robots are those "
        "in no overtaking constraint during the final window nor the 3 time units before it "
        "(shoal.analysis.FREE_RECOVERY); the orbit error is the distance outside the band a robot "
        "flies when alone with the same law. Wall time includes writing the logs.",
        "",
        "| scenario | GVF law | robots | min separation (r) | pair-ticks < r | final max abs phi (all / free) "
        "| final orbit error (all / free) | max abs omega (limit) | wall s | x real time |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for base, law, s in rows:
        text.append(
            f"| {base.name} | {law.value} | {s['n_robots']} | {s['min_separation']:.3f} ({s['r']:g}) | "
            f"{s['separation_violations']} | {s['final_max_abs_path_error']:.3f} / "
            f"{s['final_max_abs_path_error_free']:.3f} | {s['final_max_abs_orbit_error']:.3f} / "
            f"{s['final_max_abs_orbit_error_free']:.3f} | {s['max_abs_omega']:.2f} ({s['omega_limit']:g}) | "
            f"{s['wall_time_s']:.1f} | {s['real_time_factor']:.1f} |")
    write_doc(args.out, "The seed's three simulations: measured", text, load0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
