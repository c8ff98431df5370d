"""`shoal sweep`: grid x variants x seeds in worker processes, results.csv, resume, report."""

import csv
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from shoal import cli, scenario
from shoal.sweep import SweepError, load_sweep, read_results, run_sweep, run_one, set_dotted

ROOT = Path(__file__).resolve().parents[1]
MOTHER_SHIP = ROOT / "scenarios" / "mother_ship.toml"


def _write(tmp_path: Path, body: str, name: str = "sweep.toml") -> Path:
    f = tmp_path / name
    f.write_text(f'[sweep]\nscenario = "{MOTHER_SHIP}"\n' + body)
    return f


TINY = """\
seeds = 2
seed_key = "speeds.shuffle_seed"
duration_s = 3.0
[grid]
"guidance.ke" = [0.3, 1.0]
"group[0].gamma" = [0.5, 2.0]
"""


def _rows(out: Path) -> list[dict]:
    with (out / "results.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def test_set_dotted_creates_tables_and_indexes_groups():
    d = {"guidance": {"ke": 1.0}, "group": [{"name": "blue", "r": 1.0}, {"name": "red", "r": 1.0}]}
    set_dotted(d, "guidance.ke", 2.0)
    set_dotted(d, "faults.loss.p", 0.1)  # tables created as needed
    set_dotted(d, "group[1].r", 3.0)
    set_dotted(d, "group.0.d", 0.5)
    set_dotted(d, "group.blue.init.seed", 7)
    assert d["guidance"]["ke"] == 2.0 and d["faults"] == {"loss": {"p": 0.1}}
    assert d["group"][1]["r"] == 3.0 and d["group"][0]["d"] == 0.5
    assert d["group"][0]["init"] == {"seed": 7}
    for bad in ("guidance.ke.x", "group[5].r", "group.green.r", "guidance[0]", "a..b"):
        with pytest.raises(ValueError):
            set_dotted(d, bad, 1)


def test_tiny_sweep_applies_overrides_and_resumes(tmp_path):
    f = _write(tmp_path, TINY)
    sw = load_sweep(f)
    assert len(sw.runs) == 2 * 2 * 2 and len({r.run_id for r in sw.runs}) == 8
    out = tmp_path / "out"
    res = run_sweep(sw, out, jobs=2, progress=None)
    assert (res.total, res.ran, res.ok, res.errors) == (8, 8, 8, 0)
    rows = _rows(out)
    assert len(rows) == 8 and all(r["status"] == "ok" for r in rows)
    by_id = {r["run_id"]: r for r in rows}
    for run in sw.runs:
        row = by_id[run.run_id]
        assert float(row["guidance.ke"]) == run.values["guidance.ke"]
        assert float(row["group[0].gamma"]) == run.values["group[0].gamma"]
        assert int(row["seed"]) == run.seed and float(row["duration_s"]) == 3.0
        # the overrides reached the flown scenario (its summary records the parameters)
        s = json.loads((out / "runs" / run.run_id / "summary.json").read_text())
        assert s["parameters"]["ke"] == run.values["guidance.ke"]
        assert s["parameters"]["groups"][0]["gamma"] == run.values["group[0].gamma"]
        assert s["parameters"]["duration_s"] == 3.0
        # the Parquet logs were summarised, then deleted (no --keep-logs)
        assert not (out / "runs" / run.run_id / "trajectory.parquet").exists()
        for k in ("min_separation", "separation_violations", "final_max_abs_path_error", "max_abs_omega",
                  "mean_abs_u_safe", "mean_omega_sq", "wall_time_s"):
            assert np.isfinite(float(row[k]))
    # the seed reached the scenario: speeds shuffled with it
    run = sw.runs[1]
    sc = scenario.parse(run.data, "x")
    speeds = np.linspace(6.0, 11.0, 50)
    np.random.RandomState(run.seed).shuffle(speeds)
    speeds[-3:] += 10.0
    assert np.allclose(sc.groups[0].speeds, speeds)

    def pick(ke, gamma, seed):
        return next(r for r in rows if float(r["guidance.ke"]) == ke
                    and float(r["group[0].gamma"]) == gamma and int(r["seed"]) == seed)

    # a different ke, gamma or seed flies differently
    a = pick(0.3, 0.5, 0)
    for b in (pick(1.0, 0.5, 0), pick(0.3, 2.0, 0), pick(0.3, 0.5, 1)):
        assert a["mean_omega_sq"] != b["mean_omega_sq"]

    # resume: nothing re-runs
    mtimes = {p: p.stat().st_mtime_ns for p in (out / "runs").glob("*/summary.json")}
    res = run_sweep(load_sweep(f), out, jobs=2, progress=None)
    assert (res.skipped, res.ran) == (8, 0) and len(_rows(out)) == 8
    assert {p: p.stat().st_mtime_ns for p in mtimes} == mtimes
    # drop two rows (and tear the last line, as a crash mid-write would): only those two re-run
    lines = (out / "results.csv").read_text().splitlines(keepends=True)
    gone = {lines[1].split(",")[0], lines[2].split(",")[0]}
    (out / "results.csv").write_text("".join([lines[0]] + lines[3:]) + "p00x-torn,0,")
    res = run_sweep(load_sweep(f), out, jobs=2, progress=None)
    assert (res.skipped, res.ran, res.ok) == (6, 2, 2)
    ok = [r for r in _rows(out) if r["status"] == "ok"]
    assert len(ok) == 8 and {r["run_id"] for r in ok} == {r.run_id for r in sw.runs}
    for p, t in mtimes.items():
        assert (p.stat().st_mtime_ns != t) == (p.parent.name in gone)

    # report: one table row per grid point, the plots
    assert cli.main(["sweep", str(f), "--out", str(out), "--report-only"]) == 0
    md = (out / "report.md").read_text()
    counts, dist = md.split("## Distribution of the runs' min separation")
    table = [ln for ln in counts.splitlines() if ln.startswith("| 0.3 |") or ln.startswith("| 1.0 |")]
    assert len(table) == 4 and all("| 2 |" in ln for ln in table)  # 2 seeds each
    # the distribution table: per cell, min <= median <= max of the two runs' own min separations
    by_cell = {}
    for r in ok:
        by_cell.setdefault((r["guidance.ke"], r["group[0].gamma"]), []).append(float(r["min_separation"]))
    rows = [ln.split("|")[1:-1] for ln in dist.splitlines() if ln.startswith("| 0.3 |") or ln.startswith("| 1.0 |")]
    assert len(rows) == 4
    for cells in rows:
        seps = by_cell[(cells[0].strip(), cells[1].strip())]
        lo, med, hi = float(cells[3]), float(cells[6]), float(cells[7])
        assert lo == pytest.approx(min(seps), abs=5e-4) and hi == pytest.approx(max(seps), abs=5e-4)
        assert med == pytest.approx(sum(seps) / 2, abs=1e-3)  # two runs: the median is their mean
    for png in ("violations.png", "min_separation.png", "min_separation.hist.png", "effort.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # a changed duration is another configuration: new run ids, nothing taken from the old rows
    assert not {r.run_id for r in load_sweep(f, duration_s=2.0).runs} & {r.run_id for r in sw.runs}


def test_a_seed_range_is_the_same_sweep_as_its_list(tmp_path):
    ranged = load_sweep(_write(tmp_path, 'seed_key = "speeds.shuffle_seed"\nseeds = {first = 300, count = 4}\n', "a.toml"))
    listed = load_sweep(_write(tmp_path, 'seed_key = "speeds.shuffle_seed"\nseeds = [300, 301, 302, 303]\n', "b.toml"))
    assert [r.seed for r in ranged.runs] == [300, 301, 302, 303]
    assert [r.run_id for r in ranged.runs] == [r.run_id for r in listed.runs]


def test_failed_runs_are_recorded_and_the_others_finish(tmp_path, capsys):
    f = _write(tmp_path, """\
seeds = [4]
seed_key = "speeds.shuffle_seed"
duration_s = 2.0
[grid]
"group[0].gamma" = [1.0, -1.0]
[variants]
lo = { "guidance.kd" = 1.0 }
hi = { "guidance.kd" = 3.0 }
""")
    sw = load_sweep(f)
    out = tmp_path / "out"
    # one valid run fails inside its worker: its run directory is taken by a file
    victim = next(r for r in sw.runs if r.values["group[0].gamma"] == 1.0 and r.variant == "hi")
    (out / "runs").mkdir(parents=True)
    (out / "runs" / victim.run_id).write_text("in the way")
    rc = cli.main(["sweep", str(f), "--out", str(out), "--jobs", "2", "--keep-logs"])
    err = capsys.readouterr().err
    assert rc == 1  # some runs failed
    assert "[4/4]" in err and "ETA" in err
    rows = {r["run_id"]: r for r in _rows(out)}
    assert len(rows) == 4
    for run in sw.runs:
        row = rows[run.run_id]
        if run.values["group[0].gamma"] < 0:  # out of range: refused, named by key and files
            assert row["status"] == "error"
            assert "[group[0].gamma]" in row["error"] and str(f) in row["error"]
            assert str(MOTHER_SHIP) in row["error"]
        elif run is victim:
            assert row["status"] == "error" and "Error" in row["error"]
        else:
            assert row["status"] == "ok" and row["guidance.kd"] == "1.0"
            assert (out / "runs" / run.run_id / "trajectory.parquet").exists()  # --keep-logs
    md = (out / "report.md").read_text()
    assert "## Failed runs" in md and victim.run_id in md


def test_run_one_never_raises(tmp_path):
    row = run_one({"run_id": "x", "data": {"scenario": {}}, "label": "f.toml", "duration_s": None,
                   "run_dir": str(tmp_path / "x")})
    assert row["status"] == "error" and "f.toml" in row["error"]


@pytest.mark.parametrize("body, where", [
    ('seeds = 2\n', "[sweep.seed_key]"),
    ('[grid]\n"guidance.kee" = [1.0, 2.0]\n', '[grid.guidance.kee]'),
    ('[grid]\n"guidance.ke" = 0.3\n', "[grid.guidance.ke]"),
    ('[grid]\n"guidance.ke" = []\n', "[grid.guidance.ke]"),
    ('[grid]\n"guidance.ke" = ["fast", "slow"]\n', "[grid.guidance.ke]"),
    ('[grid]\n"guidance.ke.x" = [1.0]\n', "[grid.guidance.ke.x]"),
    ('[grid]\n"group[3].r" = [1.0]\n', "[grid.group[3].r]"),
    ('[grid]\n"guidance.ke" = [0.3]\n[variants]\na = { "guidance.ke" = 1.0 }\n', "[variants.a.guidance.ke]"),
    ('[grid]\n"guidance.ke" = [0.3]\n[variants]\na = { "guidance.kdd" = 1.0 }\n', "[variants.a]"),
    ('seed_key = "speeds.shuffle_seed"\nseeds = -1\n', "[sweep.seeds]"),
    ('seed_key = "guidance.gvf_law"\nseeds = [1, 2]\n', "[sweep.seed_key]"),
    ('seed_key = "speeds.shuffle_seed"\nseeds = {first = 5, count = 0}\n', "[sweep.seeds]"),
    ('seed_key = "speeds.shuffle_seed"\nseeds = {first = 5}\n', "[sweep.seeds]"),
    ('seed_key = "speeds.shuffle_seed"\nseeds = {first = 5, count = 2.5}\n', "[sweep.seeds]"),
    ('[grid]\n"guidance.ke" = [0.3]\n[report]\nx = "guidance.kd"\n', "[report.x]"),
    ('duration = 3\n', "[sweep.duration]"),
    ('[gird]\n', "[gird]"),
])
def test_bad_sweep_files_name_the_key(tmp_path, body, where, capsys):
    f = _write(tmp_path, body)
    with pytest.raises(SweepError) as exc:
        load_sweep(f)
    assert where in str(exc.value) and str(f) in str(exc.value)
    assert cli.main(["sweep", str(f), "--out", str(tmp_path / "o")]) == 2
    assert where in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("key, value", [("duration_s", "-1.0"), ("duration_s", "nan"), ("description", "3"),
                                        ("name", "[1]")])
def test_a_sweep_key_and_the_scenario_key_it_mirrors_fail_with_one_message(tmp_path, key, value):
    """Both files are read by one schema engine (shoal.schema): the same fault, the same words."""
    sweep_file = tmp_path / "s.toml"
    sweep_file.write_text(f'[sweep]\nscenario = "{MOTHER_SHIP}"\n{key} = {value}\n')
    with pytest.raises(SweepError) as sweep_err:
        load_sweep(sweep_file)
    doc = tomllib.loads(MOTHER_SHIP.read_text())
    doc["scenario"][key] = tomllib.loads(f"v = {value}")["v"]
    with pytest.raises(scenario.ScenarioError) as scen_err:
        scenario.parse(doc, "sc.toml")
    sweep_msg = str(sweep_err.value).split(f"[sweep.{key}] ", 1)[1]
    scen_msg = str(scen_err.value).split(f"[scenario.{key}] ", 1)[1]
    assert sweep_msg == scen_msg and sweep_msg.startswith("expected "), (sweep_msg, scen_msg)


def test_sweep_file_errors_have_the_scenario_shape(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("[sweep]\nseeds = 2\n")
    with pytest.raises(SweepError, match=r": \[sweep.scenario\] missing; expected the path of a scenario file$"):
        load_sweep(f)
    f.write_text(f'[sweep]\nscenario = "{MOTHER_SHIP}"\n[report]\ncolour = "red"\n')
    with pytest.raises(SweepError, match=r": \[report.colour\] unknown key; expected one of title, x$"):
        load_sweep(f)
    with pytest.raises(SweepError, match=r"\[--duration\] expected a number in \(0, 1e\+06\] \(s\), got -2"):
        load_sweep(_write(tmp_path, ""), duration_s=-2.0)


def test_missing_scenario_and_report_without_results(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text('[sweep]\nscenario = "nope.toml"\n')
    with pytest.raises(SweepError, match=r"\[sweep.scenario\] cannot read"):
        load_sweep(f)
    g = _write(tmp_path, '[grid]\n"guidance.ke" = [0.3]\n', "g.toml")
    assert cli.main(["sweep", str(g), "--out", str(tmp_path / "o"), "--report-only"]) == 2
    assert "results.csv" in capsys.readouterr().err


def test_shipped_example_sweep_loads():
    sw = load_sweep(ROOT / "sweeps" / "mother_ship_gains.toml", seeds=2, duration_s=5.0)
    assert len(sw.runs) == 3 * 3 * 2 * 2
    assert {r.overrides["guidance.gvf_law"] for r in sw.runs} == {"correct", "published"}


def _children(pid: int) -> set[int]:
    """Every descendant of ``pid`` (from /proc)."""
    kids: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            kids.setdefault(ppid, []).append(int(d.name))
    out, todo = set(), [pid]
    while todo:
        for c in kids.get(todo.pop(), []):
            out.add(c)
            todo.append(c)
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to find the worker processes")
@pytest.mark.parametrize("sig", ["SIGTERM", "SIGKILL"])
def test_a_stopped_sweep_leaves_no_worker_flying(tmp_path, sig):
    import signal
    import subprocess
    import sys
    import time

    # 600 s runs (some 30 CPU-s each): both are in flight when the signal comes
    f = _write(tmp_path, 'seeds = 4\nseed_key = "speeds.shuffle_seed"\nduration_s = 600.0\n')
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "shoal.cli", "sweep", str(f), "--out", str(out), "--jobs", "2"],
                            cwd=ROOT, stderr=subprocess.PIPE, text=True)
    workers: set[int] = set()
    deadline = time.monotonic() + 60
    while len(workers) < 2 and time.monotonic() < deadline:  # wait until both workers are up
        time.sleep(0.2)
        workers = {c for c in _children(proc.pid) if "spawn_main" in Path(f"/proc/{c}/cmdline").read_text(errors="replace")} \
            if proc.poll() is None else set()
    assert len(workers) >= 2, "the sweep never started its workers"
    time.sleep(1.0)
    sent = time.monotonic()
    proc.send_signal(getattr(signal, sig))
    _, err = proc.communicate(timeout=60)
    if sig == "SIGTERM":
        assert proc.returncode == 143 and "terminated" in err and "resumes" in err
        # it stopped the runs in flight rather than waiting for them to finish
        assert time.monotonic() - sent < 10.0
        assert not [w for w in workers if _alive(w)], "the sweep exited before its workers"
        assert (out / "results.csv").read_text().startswith("run_id,")  # the header is there, not truncated
        assert not read_results(out / "results.csv")[1]  # no run was recorded as done
    deadline = time.monotonic() + 15
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not [w for w in workers if _alive(w)], f"workers outlived the sweep after {sig}"
