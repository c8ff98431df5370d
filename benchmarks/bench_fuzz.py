"""The fuzz benchmark of issue #14, run on demand: all three fuzzers, one page.

    .venv/bin/python benchmarks/bench_fuzz.py [--quick] [--doc docs/fuzz.md]

* ``fuzz_mavlink.py``: 1,000,000 mutated MAVLink frames of every message the simulated
  vehicle handles, through its parser and handler (0 handler exceptions and 0 non-finite
  states required);
* ``fuzz_neighbour.py``: 1,000,000 hostile neighbour payloads into the neighbour tables
  (0 unexpected exceptions required);
* ``fuzz_scenarios.py``: 520 hostile scenario files through ``shoal check`` and a bounded
  ``shoal run`` (0 tracebacks, 0 hangs, 0 blow-ups required).

Each runs as its own process with its default (or, with ``--quick``, a tenth of its)
count and writes its section; the page starts with the verdicts. Exit status 1 if any
fuzzer found a failure. About 5 minutes on a 2-core machine.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from benchmarks._doc import load, write_doc  # noqa: E402

FUZZERS = [  # (script, what it must show, arguments at full size, at --quick)
    ("fuzz_mavlink.py", "0 handler exceptions, 0 non-finite states", ["--frames", "1000000"],
     ["--frames", "100000", "--per-vehicle", "20000"]),
    ("fuzz_neighbour.py", "0 unexpected exceptions", ["--count", "1000000"], ["--count", "100000"]),
    ("fuzz_scenarios.py", "0 tracebacks, 0 hangs, 0 blow-ups", ["--files", "520"], ["--files", "60"]),
]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="a tenth of each count (a smoke run)")
    ap.add_argument("--doc", type=Path, default=None, help="write the page here (e.g. docs/fuzz.md)")
    args = ap.parse_args(argv)
    at_start = load()
    verdicts, sections = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for script, claim, full, quick in FUZZERS:
            doc = Path(tmp) / (script + ".md")
            cmd = [sys.executable, f"benchmarks/{script}", *(quick if args.quick else full), "--doc", str(doc)]
            print(f"== {script} {' '.join(quick if args.quick else full)}", flush=True)
            t0 = time.perf_counter()
            rc = subprocess.run(cmd, cwd=HERE.parent).returncode
            wall = time.perf_counter() - t0
            verdicts.append(f"| `{script}` | {claim} | {'**held**' if rc == 0 else f'**FAILED** (exit {rc})'} "
                            f"| {wall:.0f} s |")
            if doc.exists():
                text = doc.read_text().splitlines()
                # each fuzzer's page becomes a section: its title one level down
                sections += ["#" + line if line.startswith("# ") else line for line in text] + [""]
            else:
                sections += [f"## {script}", "", f"wrote no report (exit {rc})", ""]
    body = ["| fuzzer | required | verdict | wall time |", "|---|---|---|---|", *verdicts, "",
            "What each fuzzer feeds and counts is in its docstring (`benchmarks/fuzz_*.py`); the "
            "measures they exercise are in [security.md](security.md).", "", *sections]
    print("\n".join(verdicts))
    if args.doc is not None:
        write_doc(args.doc, "Fuzzing: MAVLink frames, neighbour payloads, scenario files", body, at_start)
    return 0 if all("held" in v for v in verdicts) else 1


if __name__ == "__main__":
    raise SystemExit(main())
