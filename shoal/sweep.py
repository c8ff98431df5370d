"""Parameter sweeps: a grid over scenario keys x named variants x seeds, run in parallel.

A sweep file (TOML) names a base scenario and what to vary::

    [sweep]
    scenario = "../scenarios/mother_ship.toml"   # relative to the sweep file
    seeds = 5                 # 0..4, or an explicit list [3, 7, 11], or {first = 100, count = 5}
    seed_key = "speeds.shuffle_seed"             # dotted key receiving the seed
    duration_s = 20.0         # optional: cut every run to this (like ``shoal run --duration``)

    [grid]                    # every combination of these values
    "guidance.ke" = [0.1, 0.3, 1.0]
    "group[0].gamma" = [0.5, 1.0]

    [variants]                # optional named sets of fixed overrides, crossed with the grid
    correct = { "guidance.gvf_law" = "correct" }
    published = { "guidance.gvf_law" = "published" }

    [report]                  # optional
    x = "guidance.ke"         # the plots' x axis (default: the first grid key)
    title = "..."

One run = one grid point x variant x seed. Its overrides are written into the base
scenario's raw TOML dict by dotted key (tables created as needed; ``group[0]`` or
``group.0`` index the ``[[group]]`` array, ``group.blue`` picks the group named blue),
then :func:`shoal.scenario.parse` validates the result, so any scenario key works,
including sections added later. Each run flies in a worker process ('spawn') with its
own log directory ``OUT/runs/<run_id>/``; the safety figures come from the logged
trajectory (:func:`shoal.analysis.summarize`), after which the Parquet logs are deleted
unless ``keep_logs``. One row per run is appended (and flushed) to ``OUT/results.csv``;
a resumed sweep skips the run ids already there with status ``ok``.

Run ids hold the grid point's index, the variant, the seed and a hash of the run's
complete scenario document (after the overrides) and duration: a changed base scenario
or duration gives new ids, so stale rows are never taken for current ones.
"""

from __future__ import annotations

import copy
import csv
import hashlib
import itertools
import json
import math
import os
import re
import shutil
import sys
import time
import tomllib
import traceback
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from shoal.errors import ShoalError, quote
from shoal.outdir import write_json
from shoal.schema import MAX_DURATION_S, Key, Section, check_sections, positive, read_toml

# the sweep file's schema: read by the scenario's engine (shoal.schema), same messages
SWEEP_KEYS = {
    "scenario": Key("str", required=True, what="the path of a scenario file",
                    doc="the base scenario, relative to the sweep file"),
    "seeds": Key("value", default=1, doc="a count N (seeds 0..N-1), a list of seeds or {first = N, count = M}"),
    "seed_key": Key("str", default=None, what="a dotted key such as 'faults.seed'",
                    doc="the scenario key receiving each run's seed"),
    "duration_s": positive("s", default=None, hi=MAX_DURATION_S, doc="cut every run to this"),
    "name": Key("str", default=None, doc="the sweep's name (default: the file's stem)"),
    "description": Key("str", default=""),
}
REPORT_KEYS = {
    "x": Key("str", default=None, doc="the plots' x axis, a grid key (default: the first)"),
    "title": Key("str", default=None),
}
TOP_KEYS = {"sweep", "grid", "variants", "report"}
#: at most this many runs in one sweep (grid points x variants x seeds)
MAX_RUNS = 100_000

_VARIANT_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")
_SEGMENT = re.compile(r"^([^\[\]]+)((?:\[\d+\])*)$")

# results.csv columns before and after the override columns
ID_COLUMNS = ["run_id", "point", "variant", "seed"]
METRIC_COLUMNS = [
    "duration_s", "status", "error", "n_robots", "n_launched", "r",
    "separation_violations", "min_separation",
    "final_max_abs_path_error", "max_abs_path_error",
    "max_abs_omega", "omega_limit", "mean_abs_u_safe", "mean_omega_sq",
    "infeasible_robot_ticks", "min_horizontal_separation", "vertical_resolutions",
    "wall_time_s", "sim_wall_time_s", "real_time_factor", "finished_at",
]


class SweepError(ShoalError):
    """A sweep file is wrong, or a sweep cannot go on: the message names the file and the key."""


# --------------------------------------------------------------------------- dotted keys


def _split_key(key: str) -> list[str | int]:
    """'group[0].init.seed' -> ['group', 0, 'init', 'seed']; 'group.0.r' -> ['group', 0, 'r']."""
    if not isinstance(key, str) or not key or key.strip() != key:
        raise ValueError("expected a non-empty dotted key such as 'guidance.ke'")
    parts: list[str | int] = []
    for seg in key.split("."):
        m = _SEGMENT.match(seg)
        if not m:
            raise ValueError(f"bad segment {quote(seg)}")
        head, idx = m.group(1), m.group(2)
        parts.append(int(head) if head.isdigit() else head)
        parts.extend(int(i) for i in re.findall(r"\[(\d+)\]", idx))
    return parts


def set_dotted(data: dict, key: str, value: Any) -> None:
    """Set ``key`` (dotted, see the module doc) in the nested TOML dict ``data``.

    Missing tables are created; raises ValueError when the path runs into a value that is
    not a table, an index out of range, or a group name that does not exist."""
    parts = _split_key(key)
    node: Any = data
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        here = ".".join(str(p) for p in parts[:depth]) or "the document"
        if isinstance(node, list):
            if isinstance(part, int):
                if not 0 <= part < len(node):
                    raise ValueError(f"index {part} out of range: {here} has {len(node)} entries")
                idx = part
            else:
                names = [t.get("name") if isinstance(t, dict) else None for t in node]
                if part not in names:
                    raise ValueError(f"{here} has no entry named {quote(part)} (names: {names})")
                idx = names.index(part)
            if last:
                node[idx] = value
                return
            node = node[idx]
        elif isinstance(node, dict):
            if isinstance(part, int):
                raise ValueError(f"{here} is a table, not an array: cannot index it with {part}")
            if last:
                node[part] = value
                return
            if part not in node:
                node[part] = {}
            node = node[part]
        else:
            raise ValueError(f"{here} is a value ({quote(node)}), not a table")


def _flatten(table: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            out.update(_flatten(v, key))
        else:
            out[key] = v
    return out


def format_value(v: Any) -> str:
    """How an override value is written in results.csv and shown in reports."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float, str)):
        return repr(v) if isinstance(v, float) else str(v)
    return json.dumps(v, default=str)


# --------------------------------------------------------------------------- sweep file


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: grid point x variant x seed."""

    run_id: str
    point: int  # index of the grid point
    variant: str  # "" without variants
    seed: int | None
    values: dict[str, Any]  # grid values of this point (key -> value)
    overrides: dict[str, Any]  # every override applied, in order (grid, variant, seed)
    data: dict  # the scenario document after the overrides


@dataclass
class Sweep:
    file: str
    scenario_file: str
    base: dict  # the scenario's raw TOML dict
    grid: list[tuple[str, list]]
    variants: dict[str, dict[str, Any]]  # name -> {key: value}; {"": {}} without variants
    seeds: tuple  # ints, or (None,) without a seed key
    seed_key: str | None
    duration_s: float | None
    name: str
    report_x: str | None
    report_title: str | None
    runs: list[RunSpec] = field(default_factory=list)

    @property
    def grid_keys(self) -> list[str]:
        return [k for k, _ in self.grid]

    @property
    def variant_keys(self) -> list[str]:
        keys: list[str] = []
        for ov in self.variants.values():
            keys += [k for k in ov if k not in keys]
        return keys

    @property
    def override_columns(self) -> list[str]:
        """Override columns of results.csv (the seed is in the 'seed' column)."""
        return self.grid_keys + [k for k in self.variant_keys if k not in self.grid_keys]

    @property
    def columns(self) -> list[str]:
        return ID_COLUMNS + self.override_columns + METRIC_COLUMNS

    def label(self) -> str:
        """The 'file' name given to scenario.parse: errors name the scenario and the sweep."""
        return f"{self.scenario_file} (sweep {self.file})"


def _fail(file: str, where: str, msg: str):
    raise SweepError(f"{file}: [{where}] {msg}")


def load_sweep(path: str | Path, *, seeds: int | None = None, duration_s: float | None = None,
               validate: bool = True) -> Sweep:
    """Read a sweep file, expand its runs, and check every key against the scenario.

    ``seeds``/``duration_s`` override the file's (the CLI's --seeds and --duration).
    A key none of whose values the scenario accepts is a sweep-file error; a value the
    scenario refuses only in some runs (out of range, say) makes those runs fail alone.
    """
    file = str(path)
    doc = read_toml(path, "sweep", SweepError)
    check_sections(file, doc, TOP_KEYS, SweepError)
    if not isinstance(doc.get("sweep"), dict):
        _fail(file, "sweep", "missing section (it names the scenario: scenario = \"...\")")
    sw = Section(file, "sweep", doc["sweep"], SWEEP_KEYS, SweepError)

    # base scenario
    scen = sw.get("scenario")
    if not scen:
        sw.fail("scenario", f"expected {SWEEP_KEYS['scenario'].expected()}, got {quote(scen)}")
    scen_path = Path(scen) if Path(scen).is_absolute() else Path(path).parent / scen
    scen_path = Path(os.path.normpath(scen_path))
    try:
        base = tomllib.loads(scen_path.read_bytes().decode("utf-8"))
    except OSError as exc:
        _fail(file, "sweep.scenario", f"cannot read {scen_path}: {exc.strerror or exc}")
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        _fail(file, "sweep.scenario", f"{scen_path} is not valid TOML: {exc}")

    # seeds
    seed_key = sw.get("seed_key")
    raw_seeds = seeds if seeds is not None else sw.get("seeds")
    where = "--seeds" if seeds is not None else "sweep.seeds"
    if isinstance(raw_seeds, dict):
        # a range: {first = 30000, count = 1000} is 30000..30999
        if set(raw_seeds) != {"first", "count"} or not all(
                isinstance(raw_seeds[k], int) and not isinstance(raw_seeds[k], bool) for k in ("first", "count")):
            _fail(file, where, f"a seed range is {{first = N, count = M}} with integers, got {quote(raw_seeds)}")
        if raw_seeds["count"] < 1 or raw_seeds["first"] < 0:
            _fail(file, where, f"a seed range needs first >= 0 and count >= 1, got {quote(raw_seeds)}")
        if raw_seeds["count"] > MAX_RUNS:
            _fail(file, where, f"a seed range of {raw_seeds['count']:,} seeds: at most {MAX_RUNS:,} runs per sweep")
        raw_seeds = list(range(raw_seeds["first"], raw_seeds["first"] + raw_seeds["count"]))
    if isinstance(raw_seeds, bool) or not isinstance(raw_seeds, (int, list)):
        _fail(file, where, f"expected a count >= 1, a list of integer seeds or {{first = N, count = M}}, "
                           f"got {quote(raw_seeds)}")
    if isinstance(raw_seeds, int):
        if raw_seeds < 1:
            _fail(file, where, f"expected a count >= 1, got {raw_seeds}")
        if raw_seeds > MAX_RUNS:
            _fail(file, where, f"{raw_seeds:,} seeds: at most {MAX_RUNS:,} runs per sweep")
        seed_list = list(range(raw_seeds))
    else:
        if not raw_seeds or not all(isinstance(s, int) and not isinstance(s, bool) for s in raw_seeds):
            _fail(file, where, f"expected a non-empty list of integers, got {quote(raw_seeds)}")
        if len(set(raw_seeds)) != len(raw_seeds):
            _fail(file, where, f"repeats a seed: {raw_seeds}")
        seed_list = list(raw_seeds)
    if seed_key is None:
        if len(seed_list) > 1 or isinstance(raw_seeds, list):
            _fail(file, "sweep.seed_key", f"missing: {len(seed_list)} seed(s) given but no key to receive them")
        seed_list = [None]

    # duration: --duration is checked as the file's key would be
    dur = sw.get("duration_s")
    if duration_s is not None:
        dur = duration_s
        if isinstance(dur, bool) or not isinstance(dur, (int, float)) or not (0 < dur <= MAX_DURATION_S):
            _fail(file, "--duration", f"expected {SWEEP_KEYS['duration_s'].expected()}, got {quote(dur)}")
        dur = float(dur)

    # grid
    grid_t = doc.get("grid", {})
    if not isinstance(grid_t, dict):
        _fail(file, "grid", "must be a table of \"dotted.key\" = [values]")
    grid: list[tuple[str, list]] = []
    for key, vals in _flatten_grid(file, grid_t).items():
        try:
            _split_key(key)
        except ValueError as exc:
            _fail(file, f"grid.{key}", str(exc))
        if not isinstance(vals, list) or not vals:
            _fail(file, f"grid.{key}", f"expected a non-empty list of values, got {quote(vals)}")
        if len({json.dumps(v, sort_keys=True, default=str) for v in vals}) != len(vals):
            _fail(file, f"grid.{key}", f"repeats a value: {vals}")
        if key == seed_key:
            _fail(file, f"grid.{key}", "is the seed key; give the seeds in [sweep] seeds")
        grid.append((key, vals))
    n_runs = math.prod(len(v) for _, v in grid) * len(seed_list)
    if n_runs > MAX_RUNS:
        _fail(file, "grid", f"{' x '.join(str(len(v)) for _, v in grid)} values x {len(seed_list)} seed(s) = "
                            f"{n_runs:,} runs: at most {MAX_RUNS:,} per sweep")

    # variants
    var_t = doc.get("variants")
    variants: dict[str, dict[str, Any]] = {}
    if var_t is None:
        variants[""] = {}
    else:
        if not isinstance(var_t, dict) or not var_t:
            _fail(file, "variants", "must be a table of name = { \"dotted.key\" = value, ... }")
        for name, ov in var_t.items():
            if not _VARIANT_NAME.match(name):
                _fail(file, f"variants.{name}", "variant names may hold letters, digits, '_', '-', '.'")
            if not isinstance(ov, dict) or not ov:
                _fail(file, f"variants.{name}", f"expected a table of overrides, got {quote(ov)}")
            flat = _flatten(ov)
            for key in flat:
                try:
                    _split_key(key)
                except ValueError as exc:
                    _fail(file, f"variants.{name}.{key}", str(exc))
                if key in dict(grid):
                    _fail(file, f"variants.{name}.{key}", "is also a grid key; give it in one place")
                if key == seed_key:
                    _fail(file, f"variants.{name}.{key}", "is the seed key")
            variants[name] = flat

    # report
    rep = Section(file, "report", doc.get("report", {}), REPORT_KEYS, SweepError)
    x = rep.get("x")
    if x is not None and x not in dict(grid):
        rep.fail("x", f"{quote(x)} is not a grid key; grid keys are {[k for k, _ in grid]}")
    title = rep.get("title")
    sw.get("description")
    name = sw.get("name")
    if name is None:
        name = Path(file).stem

    sweep = Sweep(file=file, scenario_file=str(scen_path), base=base, grid=grid, variants=variants,
                  seeds=tuple(seed_list), seed_key=seed_key, duration_s=dur, name=name,
                  report_x=x, report_title=title)
    sweep.runs = _expand(sweep)
    if validate:
        _check_keys(sweep)
    return sweep


def _flatten_grid(file: str, grid_t: dict) -> dict[str, Any]:
    """Grid keys may be quoted ("guidance.ke" = [...]) or nested ([grid.guidance] ke = [...])."""
    out: dict[str, Any] = {}
    for k, v in grid_t.items():
        if isinstance(v, dict):
            for kk, vv in _flatten_grid(file, v).items():
                out[f"{k}.{kk}"] = vv
        else:
            out[k] = v
    return out


def _apply(sweep: Sweep, overrides: dict[str, Any], where: dict[str, str]) -> dict:
    data = copy.deepcopy(sweep.base)
    for key, value in overrides.items():
        try:
            set_dotted(data, key, value)
        except ValueError as exc:
            _fail(sweep.file, where.get(key, key), f"cannot set it in {sweep.scenario_file}: {exc}")
    return data


def _where(sweep: Sweep) -> dict[str, str]:
    w = {k: f"grid.{k}" for k in sweep.grid_keys}
    for name, ov in sweep.variants.items():
        for k in ov:
            w.setdefault(k, f"variants.{name}.{k}")
    if sweep.seed_key:
        w[sweep.seed_key] = f"sweep.seed_key = {sweep.seed_key!r}"
    return w


def _run_hash(data: dict, duration_s: float | None) -> str:
    text = json.dumps({"scenario": data, "duration_s": duration_s}, sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()[:10]


def _expand(sweep: Sweep) -> list[RunSpec]:
    where = _where(sweep)
    runs = []
    keys = sweep.grid_keys
    points = list(itertools.product(*[vals for _, vals in sweep.grid])) if keys else [()]
    for pi, combo in enumerate(points):
        values = dict(zip(keys, combo))
        for vname, vov in sweep.variants.items():
            for seed in sweep.seeds:
                ov = dict(values) | vov
                if sweep.seed_key is not None:
                    ov[sweep.seed_key] = seed
                data = _apply(sweep, ov, where)
                rid = f"p{pi:03d}" + (f"-{vname}" if vname else "") + \
                      (f"-s{seed}" if seed is not None else "") + f"-{_run_hash(data, sweep.duration_s)}"
                runs.append(RunSpec(run_id=rid, point=pi, variant=vname, seed=seed, values=values,
                                    overrides=ov, data=data))
    return runs


def _parse_error(sweep: Sweep, overrides: dict[str, Any]) -> str | None:
    from shoal import scenario

    data = _apply(sweep, overrides, _where(sweep))
    try:
        sc = scenario.parse(data, sweep.label())
        if sweep.duration_s is not None:
            sc.with_duration(sweep.duration_s)
    except ShoalError as exc:
        return str(exc)
    except Exception as exc:  # a scenario section's own bug: report it, do not crash the sweep
        return f"{type(exc).__name__}: {exc}"
    return None


def _check_keys(sweep: Sweep) -> None:
    """Each grid key, the seed key and each variant, alone on the base scenario: a key none
    of whose values parses (unknown key, wrong type) is an error of the sweep file."""
    for key, vals in sweep.grid:
        errs = [_parse_error(sweep, {key: v}) for v in vals]
        if all(errs):
            _fail(sweep.file, f"grid.{key}", f"no value of this key is accepted by the scenario: {errs[0]}")
    if sweep.seed_key is not None:
        errs = [_parse_error(sweep, {sweep.seed_key: s}) for s in sweep.seeds]
        if all(errs):
            _fail(sweep.file, "sweep.seed_key", f"{sweep.seed_key!r} does not take the seeds: {errs[0]}")
    for name, ov in sweep.variants.items():
        if ov:
            err = _parse_error(sweep, ov)
            if err:
                _fail(sweep.file, f"variants.{name}", f"not accepted by the scenario: {err}")


# --------------------------------------------------------------------------- one run (worker)


def trajectory_effort(traj_path: str | Path) -> dict[str, float]:
    """Turn-rate effort over active robot-ticks, from trajectory.parquet:
    ``mean_abs_u_safe`` (mean |u_safe|, the C3BF's correction of the GVF rate) and
    ``mean_omega_sq`` (mean omega^2, rad^2/s^2)."""
    import numpy as np
    import pyarrow.parquet as pq

    t = pq.ParquetFile(traj_path).read(columns=["active", "u_safe", "omega"])
    act = t.column("active").to_numpy(zero_copy_only=False).astype(bool)
    if not act.any():
        return {"mean_abs_u_safe": 0.0, "mean_omega_sq": 0.0}
    u = t.column("u_safe").to_numpy()[act]
    w = t.column("omega").to_numpy()[act]
    return {"mean_abs_u_safe": float(np.mean(np.abs(u))), "mean_omega_sq": float(np.mean(w * w))}


def run_one(task: dict) -> dict:
    """Fly one run (in a worker process); always returns a results row, never raises."""
    t0 = time.perf_counter()
    run_dir = Path(task["run_dir"])
    row: dict[str, Any] = {"run_id": task["run_id"], "duration_s": task.get("duration_s")}
    try:
        from shoal import batch, scenario

        from shoal import resources

        sc = scenario.parse(task["data"], task["label"])
        if task.get("duration_s") is not None:
            sc = sc.with_duration(task["duration_s"])
        row["duration_s"] = sc.duration_s
        resources.check(sc)
        if run_dir.exists():
            shutil.rmtree(run_dir)
        res = batch.run(sc, run_dir, write_summary=False)
        s = res.summary
        traj = run_dir / "trajectory.parquet"
        s.update(trajectory_effort(traj))
        r = s.get("r")
        row.update({
            "status": "ok", "error": "",
            "n_robots": s.get("n_robots"), "n_launched": s.get("n_launched"),
            "r": min(r) if isinstance(r, list) else r,
            "separation_violations": s.get("separation_violations"),
            "min_separation": s.get("min_separation"),
            "final_max_abs_path_error": s.get("final_max_abs_path_error"),
            "max_abs_path_error": s.get("max_abs_path_error"),
            "max_abs_omega": s.get("max_abs_omega"), "omega_limit": s.get("omega_limit"),
            "mean_abs_u_safe": s["mean_abs_u_safe"], "mean_omega_sq": s["mean_omega_sq"],
            "infeasible_robot_ticks": s.get("infeasible_robot_ticks"),
            # with [aircraft.vertical] min_separation is 3D; this is the plane's (blank otherwise)
            "min_horizontal_separation": s.get("min_horizontal_separation"),
            "vertical_resolutions": s.get("vertical_resolutions"),
            "sim_wall_time_s": s.get("wall_time_s"), "real_time_factor": s.get("real_time_factor"),
        })
        s["sweep_overrides"] = task.get("overrides", {})
        write_json(run_dir / "summary.json", s)
        if not task.get("keep_logs"):
            for name in ("trajectory.parquet", "constraints.parquet"):
                (run_dir / name).unlink(missing_ok=True)
    except Exception as exc:  # recorded as an error row; the sweep goes on
        msg = str(exc) if isinstance(exc, ShoalError) else f"{type(exc).__name__}: {exc}"
        row.update({"status": "error", "error": " ".join(msg.split())})
        try:
            run_dir.mkdir(parents=True, exist_ok=True)
            (run_dir / "error.txt").write_text(traceback.format_exc())
        except OSError:
            pass
    row["wall_time_s"] = time.perf_counter() - t0
    return row


# --------------------------------------------------------------------------- results.csv


def read_results(path: str | Path) -> tuple[list[str] | None, list[dict[str, str]]]:
    """(header, rows) of a results.csv; a torn last line (crash mid-write) is dropped."""
    p = Path(path)
    if not p.exists() or p.stat().st_size == 0:
        return None, []
    with p.open(newline="") as f:
        reader = csv.DictReader(f)
        header = list(reader.fieldnames or [])
        # a row cut short has None for its missing fields (None as a key: too many fields)
        rows = [r for r in reader if r.get("status") in ("ok", "error") and None not in r
                and None not in r.values()]
    return header, rows


class ResultsFile:
    """results.csv, appended one flushed row at a time."""

    def __init__(self, path: Path, columns: list[str]) -> None:
        self.path, self.columns = path, columns
        header, _ = read_results(path)
        if header is not None and header != columns:
            raise SweepError(f"{path}: written with other columns, by another sweep or an older shoal "
                             f"(columns {header} differ from {columns}); use another --out or move the "
                             f"file away")
        new = header is None
        if not new:
            with path.open("rb") as f:  # a crash mid-row leaves no newline: start a fresh line
                f.seek(-1, os.SEEK_END)
                torn = f.read(1) != b"\n"
        self.f = path.open("a", newline="")
        if not new and torn:
            self.f.write("\n")
        self.w = csv.DictWriter(self.f, fieldnames=columns, extrasaction="ignore")
        if new:
            self.w.writeheader()
            self._flush()

    def append(self, row: dict) -> None:
        self.w.writerow({k: _cell(row.get(k)) for k in self.columns})
        self._flush()

    def _flush(self) -> None:
        self.f.flush()
        os.fsync(self.f.fileno())

    def close(self) -> None:
        self.f.close()


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


# --------------------------------------------------------------------------- the sweep


@dataclass
class SweepOutcome:
    total: int  # runs in the sweep
    skipped: int  # already ok in results.csv
    ran: int
    ok: int
    errors: int
    wall_time_s: float
    results: Path


ProgressFn = Callable[[str], None]


def _stderr(line: str) -> None:
    sys.stderr.write(line + "\n")
    sys.stderr.flush()


def _hms(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


def _brief(row: dict) -> str:
    if row.get("status") != "ok":
        return f"ERROR {row.get('error', '')[:200]}"
    return (f"viol {row['separation_violations']}  min sep {row['min_separation']:.3f}"
            f" (r {row['r']:g})  path err {row['final_max_abs_path_error']:.3f}"
            f"  |u_safe| {row['mean_abs_u_safe']:.3f}  {row['wall_time_s']:.1f} s")


#: one task of an engine: the run and the dict :func:`run_one` takes
Task = tuple[RunSpec, dict]
#: how an engine hands back a finished run: ``record(run, row)``, row as :func:`run_one` returns it
RecordFn = Callable[[RunSpec, dict], None]


class Engine:
    """What runs a sweep's tasks: the local process pool (:class:`LocalPool`) or a Dask cluster
    (:class:`shoal.sweep_dask.DaskEngine`). :func:`run_sweep` writes results.csv from the rows an
    engine hands to ``record``, the same code whichever engine flew the run."""

    #: whether :func:`run_sweep` flies a few ticks here first (:func:`warm_kernels`): the workers
    #: share this machine's numba cache
    warm_here = False

    def prepare(self, out: Path) -> None:
        """Get ready to fly runs whose directories go under ``out/runs/`` (called once, when
        there is something to run, before :meth:`describe`)."""

    def describe(self, n_tasks: int) -> str:
        """Where the runs fly, for the progress line 'sweep NAME: N runs on ...'."""
        raise NotImplementedError

    def run(self, tasks: list[Task], record: RecordFn) -> None:
        """Fly every task and call ``record(run, row)`` once per task as each finishes, in the
        calling thread; on KeyboardInterrupt (Ctrl-C, SIGTERM) stop what is in flight and re-raise."""
        raise NotImplementedError


def warm_kernels(task: dict) -> None:
    """Fly a few ticks of one run here, before the workers start, so that numba's cache
    holds the kernels a run compiles on its first ticks: worker processes compiling the same
    kernels into one empty cache at the same moment can load each other's half-written
    entries and die with a segfault (seen here: a cold cache killed a two-process sweep in 1
    of 2 tries; with this, 0 of 6). A run that fails here fails again in its worker, as a row."""
    import tempfile

    from shoal import scenario

    try:
        dt_s = scenario.parse(task["data"], task["label"]).dt_s
    except Exception:  # noqa: BLE001 -- the run fails again in its worker, as a row
        return
    with tempfile.TemporaryDirectory(prefix="shoal-warm-") as tmp:
        run_one(dict(task, run_dir=str(Path(tmp) / "run"), duration_s=3 * dt_s, keep_logs=False))


class LocalPool(Engine):
    """``jobs`` worker processes on this machine ('spawn'); a worker that dies makes its run an error row."""

    def __init__(self, jobs: int | None = None) -> None:
        self.jobs = max(1, int(jobs or os.cpu_count() or 1))
        self.warm_here = self.jobs > 1

    def describe(self, n_tasks: int) -> str:
        return f"{min(self.jobs, n_tasks)} worker process(es)"

    def run(self, tasks: list[Task], record: RecordFn) -> None:
        _run_pool(tasks, self.jobs, record)


def run_sweep(sweep: Sweep, out_dir: str | Path, *, jobs: int | None = None, keep_logs: bool = False,
              progress: ProgressFn | None = _stderr, engine: Engine | None = None) -> SweepOutcome:
    """Run every run of ``sweep`` not yet ok in ``out_dir/results.csv``, ``jobs`` at a time
    on this machine, or on ``engine`` when given (``jobs`` is then the engine's business)."""
    from shoal import resources, scenario

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    engine = engine or LocalPool(jobs)
    results_path = out / "results.csv"
    rf = ResultsFile(results_path, sweep.columns)
    _, old = read_results(results_path)
    done = {r["run_id"] for r in old if r["status"] == "ok"}
    todo = [r for r in sweep.runs if r.run_id not in done]
    total, skipped = len(sweep.runs), len(sweep.runs) - len(todo)
    t0 = time.perf_counter()
    counts = {"ran": 0, "ok": 0, "errors": 0}
    if progress and skipped:
        progress(f"sweep {sweep.name}: {skipped}/{total} runs already done in {results_path}, "
                 f"{len(todo)} to go")

    def record(run: RunSpec, row: dict) -> None:
        full = {"run_id": run.run_id, "point": run.point, "variant": run.variant,
                "seed": "" if run.seed is None else run.seed,
                "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S")}
        full.update({k: format_value(v) for k, v in run.overrides.items() if k != sweep.seed_key})
        full.update(row)
        rf.append(full)
        counts["ran"] += 1
        counts["ok" if full.get("status") == "ok" else "errors"] += 1
        if progress:
            k = counts["ran"]
            el = time.perf_counter() - t0
            eta = el / k * (len(todo) - k)
            progress(f"[{skipped + k}/{total}] elapsed {_hms(el)}  ETA {_hms(eta)}  {run.run_id}: {_brief(full)}")

    # runs the scenario refuses are recorded at once, without a worker
    tasks = []
    for run in todo:
        try:
            sc = scenario.parse(copy.deepcopy(run.data), sweep.label())
            if sweep.duration_s is not None:
                sc = sc.with_duration(sweep.duration_s)
            resources.check(sc)  # a run beyond the bounds (ticks, memory) fails alone, at once
        except Exception as exc:
            msg = str(exc) if isinstance(exc, ShoalError) else f"{type(exc).__name__}: {exc}"
            record(run, {"status": "error", "error": " ".join(msg.split()), "wall_time_s": 0.0,
                         "duration_s": sweep.duration_s})
            continue
        tasks.append((run, {"run_id": run.run_id, "data": run.data, "label": sweep.label(),
                            "duration_s": sweep.duration_s, "run_dir": str(out / "runs" / run.run_id),
                            "keep_logs": keep_logs,
                            "overrides": {k: v for k, v in run.overrides.items()}}))
    try:
        if tasks:
            engine.prepare(out)
            if engine.warm_here:
                warm_kernels(tasks[0][1])
            if progress:
                progress(f"sweep {sweep.name}: {len(tasks)} runs on {engine.describe(len(tasks))}")
            engine.run(tasks, record)
    finally:
        rf.close()
    return SweepOutcome(total=total, skipped=skipped, ran=counts["ran"], ok=counts["ok"],
                        errors=counts["errors"], wall_time_s=time.perf_counter() - t0,
                        results=results_path)


def _worker_init(parent_pid: int) -> None:
    """A worker dies with the sweep: on Linux the kernel sends it SIGTERM when the parent
    exits, however it exits (even SIGKILL), so no orphan keeps flying a run nobody records."""
    if sys.platform.startswith("linux"):
        import ctypes
        import signal

        try:
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(signal.SIGTERM))  # PR_SET_PDEATHSIG
        except OSError:
            pass
    if os.getppid() != parent_pid:  # the parent died before the death signal was armed
        os._exit(1)


_SINGLE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _as_they_finish(futs):
    """``futs`` as they finish, waiting at most 0.1 s at a time: a SIGINT or SIGTERM the kernel
    hands to the executor's own threads does not interrupt a long wait in the main thread;
    Python raises it there when the short wait ends (shoal.sweep_dask._completed, the same)."""
    pending = set(futs)
    while pending:
        done, pending = wait(pending, timeout=0.1, return_when=FIRST_COMPLETED)
        yield from done


def _run_pool(tasks: list[Task], jobs: int, record: RecordFn) -> None:
    import multiprocessing

    # one BLAS thread per worker: the workers already fill the cores
    saved = {k: os.environ.get(k) for k in _SINGLE_THREAD}
    for k, v in _SINGLE_THREAD.items():
        os.environ.setdefault(k, v)
    ex = ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), mp_context=multiprocessing.get_context("spawn"),
                             initializer=_worker_init, initargs=(os.getpid(),))
    try:
        futs = {ex.submit(run_one, task): run for run, task in tasks}
        for fut in _as_they_finish(futs):
            run = futs[fut]
            try:
                row = fut.result()
            except BrokenProcessPool as exc:
                row = {"status": "error", "error": f"worker process died: {exc}", "wall_time_s": 0.0}
            except Exception as exc:  # e.g. the task could not be sent
                row = {"status": "error", "error": f"{type(exc).__name__}: {exc}", "wall_time_s": 0.0}
            record(run, row)
    except BaseException:  # Ctrl-C or SIGTERM: drop what has not started; the rows written stay
        # the runs in flight too (a resumed sweep redoes them); taken before shutdown(), which
        # forgets the executor's processes
        in_flight = list((getattr(ex, "_processes", None) or {}).values())
        for proc in in_flight:
            proc.terminate()
        ex.shutdown(wait=False, cancel_futures=True)
        for proc in in_flight:
            proc.join(timeout=5.0)
        raise
    else:
        ex.shutdown(wait=True)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
