"""Start-up cost of the ``shoal`` command line, against ``python -c pass`` in the same run.

Each command is started as a fresh process (``python -m shoal.cli ...``, what the ``shoal``
console script runs) and timed from start to exit (wall clock), with its peak resident set
size (``ru_maxrss`` from ``wait4``). The commands:

* ``python -c pass`` -- the interpreter's own start, the floor under every command;
* ``shoal --help``;
* ``shoal check`` of a shipped kinematic and a shipped fixed-wing scenario (the latter measures
  the airframe's roll response on JSBSim once, then remembers it: fdm.roll_response);
* ``shoal run`` of 1 s of a shipped kinematic and fixed-wing scenario (``--quiet``).

The commands are run round-robin, ``--repeats`` times each after one unmeasured warm-up round
(which writes the bytecode, numba and roll-response caches a user's first command writes once),
so each sees the same machine load; reported: median, min and max wall time, the median less
``python -c pass``'s, and the median peak RSS. ``PYTHONDONTWRITEBYTECODE`` is removed from the
commands' environment: an installed package has its bytecode compiled.

``--before DIR`` also runs every command against another checkout of shoal (e.g. an export of
an older commit) in the same rounds, as a second column.

Run: ``.venv/bin/python benchmarks/bench_cli.py [--repeats 7] [--before DIR] [--doc docs/bench_cli.md]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _doc import load, write_doc  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent

COMMANDS = [
    ("python -c pass", ["-c", "pass"]),
    ("shoal --help", ["-m", "shoal.cli", "--help"]),
    ("shoal check scenarios/mother_ship.toml", ["-m", "shoal.cli", "check", "scenarios/mother_ship.toml"]),
    ("shoal check scenarios/fw_mother_ship.toml", ["-m", "shoal.cli", "check", "scenarios/fw_mother_ship.toml"]),
    ("shoal run scenarios/mother_ship.toml --duration 1", ["-m", "shoal.cli", "run", "scenarios/mother_ship.toml",
                                                           "--duration", "1", "--quiet", "--force", "--out", "{out}"]),
    ("shoal run scenarios/fw_mother_ship.toml --duration 1", ["-m", "shoal.cli", "run",
                                                              "scenarios/fw_mother_ship.toml", "--duration", "1",
                                                              "--quiet", "--force", "--out", "{out}"]),
]


# where a short run's time goes: each phase timed in one fresh process, in the order a run
# meets them (each line pays only for what the lines above have not already loaded)
PHASES = r"""
import sys, time, json
t = [time.perf_counter()]
out = []
def mark(name):
    now = time.perf_counter(); out.append((name, now - t[0])); t[0] = now
import numpy as np; mark("import numpy")
import pyarrow as pa, pyarrow.parquet; mark("import pyarrow")
import numba; mark("import numba")
from shoal.log import arrow_array; arrow_array("x", np.zeros(3), pa.float64()); mark("import shoal.log, a first log column (no pandas)")
from guidance import kernels; kernels.gvf_omega; mark("numba's start and its first cached kernel")
from fdm.jsbsim_fleet import make_trimmed_fdm; mark("import JSBSim and the fleet")
make_trimmed_fdm(47.0, 8.0, 100.0, 0.0, 20.0); mark("one trimmed JSBSim aircraft")
from shoal.scenario import load; from shoal import batch; mark("import shoal's scenario and runner")
batch.run(load(sys.argv[1]).with_duration(1.0), sys.argv[2]); mark("shoal.batch.run of 1 s, all loaded")
print(json.dumps(out))
"""


def phases(root: Path, scenario: str, out: Path) -> list[tuple[str, float]]:
    """[(phase, s)] of :data:`PHASES` in a fresh process."""
    import json
    import shutil

    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPATH"] = str(root)
    env.setdefault("SHOAL_CACHE_DIR", str(out.parent / "cache"))
    shutil.rmtree(out, ignore_errors=True)
    r = subprocess.run([sys.executable, "-c", PHASES, scenario, str(out)], cwd=root, env=env, text=True,
                       capture_output=True, timeout=600)
    if r.returncode != 0:
        raise SystemExit(f"phases in {root}: exit {r.returncode}\n{r.stderr[-2000:]}")
    return [tuple(x) for x in json.loads(r.stdout.strip().splitlines()[-1])]


def run_once(root: Path, args: list[str], out: Path) -> tuple[float, float]:
    """(wall s, peak RSS MB) of ``python ARGS`` started in ``root`` with it first on the path."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPATH"] = str(root)
    env.setdefault("SHOAL_CACHE_DIR", str(out.parent / "cache"))
    argv = [sys.executable, *[a.replace("{out}", str(out)) for a in args]]
    t0 = time.perf_counter()
    p = subprocess.Popen(argv, cwd=root, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    p.returncode = os.waitstatus_to_exitcode(status)
    err = p.stderr.read().decode(errors="replace")
    p.stderr.close()
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} in {root}: exit {p.returncode}\n{err[-2000:]}")
    return wall, usage.ru_maxrss / 1024.0  # Linux: KiB


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--before", type=Path, default=None, metavar="DIR",
                    help="another shoal checkout measured in the same rounds (the 'before' column)")
    ap.add_argument("--before-label", default=None, metavar="TEXT",
                    help="what --before is, for the doc (default: its path)")
    ap.add_argument("--doc", type=Path, default=None, help="write the table to this markdown file")
    args = ap.parse_args()
    load0 = load()
    roots = [("this checkout", ROOT)] + ([("before", args.before.resolve())] if args.before else [])
    res = {(r, name): [] for r, _ in roots for name, _ in COMMANDS}
    with tempfile.TemporaryDirectory(prefix="bench_cli_") as tmp:
        for k in range(args.repeats + 1):  # round 0: warm-up, not counted
            for label, root in roots:
                for name, cmd in COMMANDS:
                    out = Path(tmp) / label.replace(" ", "_") / "run"
                    out.parent.mkdir(parents=True, exist_ok=True)
                    got = run_once(root, cmd, out)
                    if k:
                        res[(label, name)].append(got)
            print(f"round {k}/{args.repeats} done", file=sys.stderr)
        scen = "scenarios/fw_mother_ship.toml"
        # the same cache directory as this checkout's rounds (their warm-up filled it)
        breakdown = [phases(ROOT, scen, Path(tmp) / "this_checkout" / "phases_run") for _ in range(args.repeats)]
    lines = ["| command | " + " | ".join(f"{lab}: median (min-max) s | less `python -c pass` s | peak RSS MB"
                                         for lab, _ in roots) + " |",
             "|---|" + "---|---|---|" * len(roots)]
    for name, _ in COMMANDS:
        cells = []
        for label, _ in roots:
            walls = [w for w, _ in res[(label, name)]]
            floor = statistics.median(w for w, _ in res[(label, "python -c pass")])
            rss = statistics.median(m for _, m in res[(label, name)])
            med = statistics.median(walls)
            cells.append(f"{med:.3f} ({min(walls):.3f}-{max(walls):.3f}) | {med - floor:+.3f} | {rss:.0f}")
        lines.append(f"| `{name}` | " + " | ".join(cells) + " |")
    names = [name for name, _ in breakdown[0]]
    total = statistics.median(sum(x for _, x in b) for b in breakdown)
    lines += ["", f"Where a 1 s `{scen}` run's time goes (this checkout; each phase timed inside one "
              f"fresh process, in the order a run meets them, median of {args.repeats}; in all "
              f"{total:.3f} s after the interpreter's start):", "", "| phase | median s |", "|---|---|"]
    lines += [f"| {name} | {statistics.median(b[k][1] for b in breakdown):.3f} |" for k, name in enumerate(names)]
    print("\n".join(lines))
    if args.doc:
        body = ["Each command is a fresh process, `python -m shoal.cli ...` (what the `shoal` script runs) "
                "with the checkout first on `PYTHONPATH`, against `python -c pass` in the same rounds: "
                f"{args.repeats} rounds after one unmeasured warm-up round (bytecode, numba and roll-response "
                "caches written once, as by a user's first command); wall time from start to exit, peak RSS "
                "from `wait4`; `PYTHONDONTWRITEBYTECODE` removed from the commands' environment"
                + (f"; 'before' is {args.before_label or args.before}" if args.before else "") + ".", "", *lines]
        write_doc(args.doc, "Command-line start-up", body, load0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
