"""Are the logs of the shipped scenarios bit-identical between two versions of the code?

A refactor that claims "behaviour unchanged" is held to it here: every case below is flown by
one code tree and then another, and every column of every Parquet log, every CSV and every
summary figure is compared value for value (bytes of the Arrow buffers, not a tolerance).
Only the fields that measure the wall clock or the machine differ from run to run; they are
listed in WALL_CLOCK and reported as skipped, never silently.

    python benchmarks/logs_identical.py record DIR [--tree PATH]   # fly every case with PATH's code
    python benchmarks/logs_identical.py compare BASE NEW [--doc docs/logs_identical.md]

``record`` runs ``python -m shoal.cli run`` with the tree first on PYTHONPATH, so a checkout of
an older commit (``git worktree add --detach ../base COMMIT``) records the baseline.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# (case name, scenario, extra arguments). Every shipped scenario that runs without the third-party
# ArduPlane binary, in full, plus the MAVLink-in-the-loop and lockstep-SITL paths on short runs.
CASES: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("pair_overtaking", "scenarios/pair_overtaking.toml", ()),
    ("mother_ship", "scenarios/mother_ship.toml", ()),
    ("counter_rotating", "scenarios/counter_rotating.toml", ()),
    ("fw_mother_ship", "scenarios/fw_mother_ship.toml", ()),
    ("fw_counter_rotating", "scenarios/fw_counter_rotating.toml", ()),
    ("fw_link_cut", "scenarios/fw_link_cut.toml", ("--mavlink",)),  # its fault cuts the MAVLink link
    ("fw_mother_ship_mavlink_30s", "scenarios/fw_mother_ship.toml",
     ("--mavlink", "--duration", "30", "--tlog", "--tlog-start", "2026-01-01T00:00:00Z")),
    ("fw_mother_ship_sitl_20s", "scenarios/fw_mother_ship.toml",
     ("--mode", "sitl", "--duration", "20", "--insecure")),
)

# Columns, summary keys and files that measure the wall clock or the host, not the flight: they
# differ between two runs of the same code (base against base, measured), so they are skipped and
# listed. `source` is the scenario's path (the tree's), run paths are normalised to <out>.
WALL_CLOCK = {"cmd_latency_s", "wall_s", "cpu_s", "elapsed_s", "wall_time_s", "real_time_factor",
              "agent_steps_per_s", "fdm_step_wall_s", "cmd_latency_max_s", "cmd_latency_median_s",
              "cmd_latency_p99_s", "flight_real_time_factor", "setup_s", "deliveries_per_s", "hosts",
              "latency_median_ms", "latency_p99_ms", "e2e_median_ms", "e2e_p99_ms", "workers", "dropped",
              "fetch_requests", "fetched_states", "started_utc", "finished_utc", "host", "python", "versions",
              "source",
              # the SITL hosts' deliveries: a state is counted when its receiver drains it, and an
              # aircraft still parked on its ship decides nothing, so nothing waits for its queue: a
              # host may close with some of the last tick's states still in it (at 744d0b8: 16-72
              # of 492,450 uncounted in 5 of 30 runs of fw_mother_ship_sitl_20s, the logs identical;
              # traced in one: every uncounted state was on its way to an aircraft parked all run)
              "deliveries", "deliveries_per_message", "latency_samples"}
# the lockstep SITL hosts' exchange counters (summed in summary.json's sitl section too:
# sitl.dropped, fetch_requests, fetched_states, hosts' CPU and time split) (fetches, duplicates, latency histogram) follow the wall clock
WALL_CLOCK_FILES = (".stats.json",)


def record(out: Path, tree: Path, only: list[str] | None) -> None:
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONPATH=str(tree))
    head = subprocess.run(["git", "-C", str(tree), "describe", "--always", "--dirty"], capture_output=True, text=True)
    (out / "tree_commit.txt").write_text((head.stdout.strip() or "unknown") + "\n")
    for name, scenario, extra in CASES:
        if only and name not in only:
            continue
        t0 = time.monotonic()
        cmd = [sys.executable, "-m", "shoal.cli", "run", str(tree / scenario), "--out", str(out / name),
               "--force", "--quiet", *extra]
        r = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
        status = "ok" if r.returncode == 0 else f"exit {r.returncode}"
        print(f"{name}: {status} in {time.monotonic() - t0:.0f} s", flush=True)
        (out / f"{name}.log").write_text(r.stdout + r.stderr)
        if r.returncode != 0:
            print(r.stderr[-2000:], file=sys.stderr)


def _flat(obj, prefix=""):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _flat(v, f"{prefix}{k}.")
    else:
        yield prefix[:-1], obj


def _wall(key: str) -> bool:
    return any(part in WALL_CLOCK for part in key.split("."))


def _same(a, b) -> bool:
    """Bit for bit: floats by their bits (Arrow's equals has NaN != NaN), nulls where they are."""
    import numpy as np
    import pyarrow as pa

    a, b = a.combine_chunks(), b.combine_chunks()
    if len(a) != len(b) or a.null_count != b.null_count:
        return False
    if not pa.types.is_floating(a.type):
        return a.equals(b)
    if a.null_count and not a.is_null().equals(b.is_null()):
        return False
    x, y = a.fill_null(0.0).to_numpy(), b.fill_null(0.0).to_numpy()
    return x.view(np.uint8).tobytes() == y.view(np.uint8).tobytes()


def compare_dirs(base: Path, new: Path) -> tuple[list[str], list[str], int]:
    """(differences, skipped wall-clock fields, number of values compared) for one case."""
    import pyarrow.parquet as pq

    diffs: list[str] = []
    skipped: set[str] = set()
    n = 0
    names = sorted({p.relative_to(base).as_posix() for p in base.rglob("*") if p.is_file()}
                   | {p.relative_to(new).as_posix() for p in new.rglob("*") if p.is_file()})
    for rel in names:
        a, b = base / rel, new / rel
        if rel.startswith("keys/") or rel.endswith((".png", ".log", ".key", ".pub")) or rel == "tree_commit.txt":
            continue
        if rel.endswith(WALL_CLOCK_FILES):
            skipped.add(f"{rel}:*")
            continue
        if not a.exists() or not b.exists():
            diffs.append(f"{rel}: only in {'new' if not a.exists() else 'base'}")
            continue
        if rel.endswith(".parquet"):
            ta, tb = pq.read_table(a), pq.read_table(b)
            if ta.schema.names != tb.schema.names:
                diffs.append(f"{rel}: columns {ta.schema.names} != {tb.schema.names}")
            for col in ta.schema.names:
                if col not in tb.schema.names:
                    continue
                if col in WALL_CLOCK:
                    skipped.add(f"{rel}:{col}")
                    continue
                n += ta.num_rows
                if ta.schema.field(col).type != tb.schema.field(col).type:
                    diffs.append(f"{rel}:{col}: type {ta.schema.field(col).type} != {tb.schema.field(col).type}")
                elif not _same(ta.column(col), tb.column(col)):
                    diffs.append(f"{rel}:{col}: values differ")
            if ta.schema.metadata != tb.schema.metadata or any(
                    ta.schema.field(c).metadata != tb.schema.field(c).metadata
                    for c in ta.schema.names if c in tb.schema.names):
                diffs.append(f"{rel}: metadata differs")
        elif rel.endswith(".json"):
            fa = dict(_flat(json.loads(a.read_text().replace(str(base), "<out>"))))
            fb = dict(_flat(json.loads(b.read_text().replace(str(new), "<out>"))))
            for k in sorted(set(fa) | set(fb)):
                if _wall(k):
                    skipped.add(f"{rel}:{k}")
                    continue
                n += 1
                if fa.get(k, "<absent>") != fb.get(k, "<absent>"):
                    diffs.append(f"{rel}:{k}: {fa.get(k, '<absent>')!r} != {fb.get(k, '<absent>')!r}")
        elif rel.endswith(".tlog"):
            n += 1
            if a.read_bytes() != b.read_bytes():
                diffs.append(f"{rel}: bytes differ")
        else:
            n += 1
            if a.read_bytes() != b.read_bytes():
                diffs.append(f"{rel}: bytes differ")
    return diffs, sorted(skipped), n


def _commit(d: Path) -> str:
    f = d / "tree_commit.txt"
    return f.read_text().strip() if f.exists() else "not recorded"


def compare(base: Path, new: Path, doc: Path | None) -> int:
    rows, bad = [], 0
    for name, scenario, extra in CASES:
        if not (base / name).is_dir() or not (new / name).is_dir():
            rows.append((name, scenario, extra, "missing", [], []))
            bad += 1
            continue
        diffs, skipped, n = compare_dirs(base / name, new / name)
        rows.append((name, scenario, extra, f"{n} values", diffs, skipped))
        bad += bool(diffs)
        print(f"{name}: {'IDENTICAL' if not diffs else f'{len(diffs)} differences'} ({n} values compared)")
        for d in diffs[:20]:
            print("   ", d)
    if doc is not None:
        sys.path.insert(0, str(ROOT / "benchmarks"))
        from _doc import load, write_doc
        body = ["Every case is flown by the code before and after a change; every Parquet column "
                "(Arrow buffers compared exactly), CSV, .tlog and summary value must match. Fields "
                "that measure the wall clock are listed as skipped.", "",
                f"Before: `{_commit(base)}`; after: `{_commit(new)}`.", "",
                "| case | command | compared | result | wall-clock fields skipped |", "|---|---|---|---|---|"]
        for name, scenario, extra, what, diffs, skipped in rows:
            cmd = " ".join(["shoal run", scenario, *extra])
            res = "identical" if what != "missing" and not diffs else (
                "missing" if what == "missing" else f"{len(diffs)} differ: " + "; ".join(diffs[:3]))
            rows_skipped = ", ".join(s.split(":", 1)[1] for s in skipped) or "none"
            body.append(f"| {name} | `{cmd}` | {what} | {res} | {rows_skipped} |")
        write_doc(doc, "Logs before and after a change", body, load())
    return 1 if bad else 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record", help="fly every case with a code tree's shoal")
    r.add_argument("out", type=Path)
    r.add_argument("--tree", type=Path, default=ROOT, help="the code tree to fly (default: this one)")
    r.add_argument("--only", nargs="*", help="case names (default: all)")
    c = sub.add_parser("compare", help="compare two recorded directories")
    c.add_argument("base", type=Path)
    c.add_argument("new", type=Path)
    c.add_argument("--doc", type=Path, help="also write the table here (e.g. docs/logs_identical.md)")
    a = ap.parse_args(argv)
    if a.cmd == "record":
        record(a.out, a.tree.resolve(), a.only)
        return 0
    return compare(a.base, a.new, a.doc)


if __name__ == "__main__":
    sys.exit(main())
