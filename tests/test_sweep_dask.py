"""`shoal sweep --scheduler`: the Dask engine gives the local pool's results.csv, survives a dead
worker, and records a run that raises as an error row (shoal/sweep_dask.py)."""

import csv
import json
import os
import signal
import threading
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from shoal import cli
from shoal.sweep import load_sweep, run_sweep
from shoal.sweep_dask import DaskEngine, fly

distributed = pytest.importorskip("distributed", reason="the Dask engine needs `pip install shoal[dask]`")

ROOT = Path(__file__).resolve().parents[1]
MOTHER_SHIP = ROOT / "scenarios" / "mother_ship.toml"
# the wall-clock columns: measured, so never equal between two sweeps
WALL_COLUMNS = {"wall_time_s", "sim_wall_time_s", "real_time_factor", "finished_at"}
WALL_SUMMARY = {"wall_time_s", "real_time_factor", "agent_steps_per_s"}

SWEEP = """\
seeds = 2
seed_key = "speeds.shuffle_seed"
duration_s = 3.0
[grid]
"guidance.ke" = [0.3, 1.0]
"group[0].gamma" = [0.5, 2.0]
"""


def _write(tmp: Path, body: str) -> Path:
    f = tmp / "sweep.toml"
    f.write_text(f'[sweep]\nscenario = "{MOTHER_SHIP}"\n' + body)
    return f


def _table(out: Path) -> tuple[list[str], dict[str, dict]]:
    with (out / "results.csv").open(newline="") as f:
        reader = csv.DictReader(f)
        rows = list(reader)
        header = list(reader.fieldnames)
    by_id = {r["run_id"]: r for r in rows}
    assert len(by_id) == len(rows), "a run recorded twice"
    return header, by_id


def _assert_same_results(a: Path, b: Path, n: int) -> None:
    """Same header, same run ids, every column of every row equal (the wall-clock ones: both measured)."""
    ha, ra = _table(a)
    hb, rb = _table(b)
    assert ha == hb
    assert len(ra) == n and ra.keys() == rb.keys()
    for rid, row in ra.items():
        other = rb[rid]
        assert row["status"] == "ok", row
        for col in ha:
            if col in WALL_COLUMNS:
                assert row[col] and other[col], (rid, col)
            else:
                assert row[col] == other[col], (rid, col, row[col], other[col])


@pytest.fixture(scope="module")
def local_results(tmp_path_factory):
    """The sweep flown by the local process pool (the reference), with its logs."""
    tmp = tmp_path_factory.mktemp("local")
    sw = load_sweep(_write(tmp, SWEEP))
    out = tmp / "out"
    res = run_sweep(sw, out, jobs=2, keep_logs=True, progress=None)
    assert (res.ok, res.errors) == (len(sw.runs), 0)
    return sw, out


@pytest.fixture(scope="module")
def cluster():
    """A running cluster of 2 worker processes (1 thread each), reached by its tcp:// address."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c:
        yield c


def test_a_dask_sweep_gives_the_local_engines_results_row_for_row(tmp_path, local_results, cluster):
    sw, local_out = local_results
    out = tmp_path / "out"
    lines = []
    # a running cluster, no shared directory: the run directories come back with the rows
    with DaskEngine(cluster.scheduler_address) as engine:
        res = run_sweep(sw, out, keep_logs=True, engine=engine, progress=lines.append)
    assert (res.total, res.ran, res.ok, res.errors) == (8, 8, 8, 0)
    assert f"8 runs on the Dask cluster at {cluster.scheduler_address} (2 worker(s)" in lines[0]
    _assert_same_results(local_out, out, 8)
    for run in sw.runs:
        mine, ref = out / "runs" / run.run_id, local_out / "runs" / run.run_id
        # the logs the workers sent back: every column of every log equal
        for log in ("trajectory.parquet", "constraints.parquet"):
            assert pq.read_table(mine / log).equals(pq.read_table(ref / log)), (run.run_id, log)
        s_mine, s_ref = (json.loads((d / "summary.json").read_text()) for d in (mine, ref))
        assert {k: v for k, v in s_mine.items() if k not in WALL_SUMMARY} == \
               {k: v for k, v in s_ref.items() if k not in WALL_SUMMARY}
    # resumed: nothing left to run, nothing flown
    with DaskEngine(cluster.scheduler_address) as engine:
        res = run_sweep(sw, out, engine=engine, progress=None)
    assert (res.skipped, res.ran) == (8, 0)


def test_a_killed_worker_has_its_run_retried_and_the_sweep_completes(tmp_path, local_results, cluster):
    sw, local_out = local_results
    out = tmp_path / "out"
    engine = DaskEngine(cluster.scheduler_address)
    killed: dict = {}

    def kill_one_in_flight() -> None:
        # once the engine has connected, SIGKILL a worker process while it flies a run
        deadline = time.monotonic() + 60
        while engine.client is None and time.monotonic() < deadline:
            time.sleep(0.05)
        client = engine.client
        pids = client.run(os.getpid)
        while time.monotonic() < deadline:
            busy = client.run(lambda dask_worker: [str(ts.key) for ts in dask_worker.state.executing])
            for addr, keys in busy.items():
                if keys and addr in pids:
                    os.kill(pids[addr], signal.SIGKILL)
                    killed.update(addr=addr, pid=pids[addr], keys=keys)
                    return
            time.sleep(0.05)

    killer = threading.Thread(target=kill_one_in_flight, daemon=True)
    killer.start()
    with engine:
        res = run_sweep(sw, out, engine=engine, progress=None)
        killer.join(timeout=5)
        assert killed, "no worker was killed: the runs never showed up as executing"
        assert killed["addr"] not in engine.client.scheduler_info(n_workers=-1)["workers"]
    assert killed["keys"][0].startswith("shoal-p")  # it was flying one of the sweep's runs
    # every run completed, the one in flight too (on another worker), with the same figures
    assert (res.ran, res.ok, res.errors) == (8, 8, 0)
    _assert_same_results(local_out, out, 8)
    with pytest.raises(ProcessLookupError):
        os.kill(killed["pid"], 0)


def test_a_run_that_raises_is_an_error_row_on_a_local_cluster(tmp_path, capsys):
    f = _write(tmp_path, 'seeds = [4, 5]\nseed_key = "speeds.shuffle_seed"\nduration_s = 2.0\n'
                         '[grid]\n"group[0].gamma" = [1.0, 2.0]\n')
    sw = load_sweep(f)
    out = tmp_path / "out"
    # one run fails inside its worker: its run directory is taken by a file (the workers write
    # into --out themselves on a LocalCluster)
    victim = sw.runs[1]
    (out / "runs").mkdir(parents=True)
    (out / "runs" / victim.run_id).write_text("in the way")
    rc = cli.main(["sweep", str(f), "--out", str(out), "--scheduler", "local", "--workers", "2", "--keep-logs"])
    err = capsys.readouterr().err
    assert rc == 1  # a run failed
    assert "4 runs on a LocalCluster at tcp://" in err and "(2 worker(s), 2 thread(s)" in err
    assert "dashboard http://" in err and "[4/4]" in err
    _, rows = _table(out)
    assert len(rows) == 4
    for run in sw.runs:
        row = rows[run.run_id]
        if run is victim:  # the run's own exception, not a worker death (never retried)
            assert row["status"] == "error" and row["error"].startswith("NotADirectoryError"), row["error"]
        else:
            assert row["status"] == "ok"
            assert (out / "runs" / run.run_id / "trajectory.parquet").exists()  # --keep-logs
    assert not list(out.glob(".shoal-shared-dir*"))  # the visibility marker is cleaned up


def test_a_worker_that_cannot_see_the_shared_dir_records_an_error_row(tmp_path):
    # the marker this sweep wrote is not there: the run is refused on that worker, nothing flies
    res = fly({"run_id": "p000-x", "data": {}, "label": "x", "duration_s": 2.0, "run_dir": "unused"},
              str(tmp_path / "elsewhere"), "token")
    assert res["files"] is None and res["row"]["status"] == "error"
    assert "cannot see the shared directory" in res["row"]["error"] and "--shared-dir" in res["row"]["error"]
    assert not (tmp_path / "elsewhere").exists()


def test_a_worker_that_joined_late_with_other_versions_flies_nothing(tmp_path):
    # the start-up check saw only the workers present then; each task carries the client's versions
    from shoal.sweep_dask import _worker_versions

    theirs = dict(_worker_versions(), numpy="0.0.1")
    res = fly({"run_id": "p000-x", "data": {}, "label": "x", "duration_s": 2.0, "run_dir": str(tmp_path / "r")},
              None, "token", theirs)
    assert res["files"] is None and res["row"]["status"] == "error"
    assert "other versions" in res["row"]["error"] and "numpy" in res["row"]["error"], res["row"]["error"]
    assert not (tmp_path / "r").exists()


def test_file_names_a_worker_sends_back_stay_inside_the_run_directory(tmp_path):
    from shoal.sweep_dask import _write_run_dir

    for bad in ("../escaped.txt", "/tmp/abs.txt", "a/../../b.txt"):
        with pytest.raises(OSError, match="outside its run directory"):
            _write_run_dir(tmp_path / "runs" / "r1", {"summary.json": b"{}", bad: b"x"})
    assert not (tmp_path / "escaped.txt").exists() and not (tmp_path / "runs" / "r1").exists()
    _write_run_dir(tmp_path / "runs" / "r1", {"summary.json": b"{}", "sub/log.parquet": b"y"})
    assert (tmp_path / "runs" / "r1" / "sub" / "log.parquet").read_bytes() == b"y"


def test_cluster_flags_are_checked(tmp_path, capsys):
    f = _write(tmp_path, SWEEP)
    assert cli.main(["sweep", str(f), "--out", str(tmp_path / "o"), "--workers", "2"]) == 2
    assert "--workers is for --scheduler" in capsys.readouterr().err
    assert cli.main(["sweep", str(f), "--out", str(tmp_path / "o"), "--scheduler", "local", "--jobs", "2"]) == 2
    assert "--jobs is for the local worker processes" in capsys.readouterr().err
    assert cli.main(["sweep", str(f), "--out", str(tmp_path / "o"), "--scheduler", "8786"]) == 2
    assert "expected 'local' or a scheduler address" in capsys.readouterr().err


def test_the_default_sweep_does_not_import_dask():
    import subprocess
    import sys

    code = ("import sys; from shoal import cli, sweep, report; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed')))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to find the Dask worker processes")
@pytest.mark.parametrize("sig, status", [("SIGINT", 130), ("SIGTERM", 143)])
def test_a_stopped_dask_sweep_leaves_no_worker_running(tmp_path, sig, status):
    import subprocess
    import sys

    from tests.test_sweep import _alive, _children

    # 6000 s runs (some 300 CPU-s each): both workers are flying when the signal comes, and
    # a sweep that waited for them would take minutes, not the seconds a stop takes
    f = _write(tmp_path, 'seeds = 4\nseed_key = "speeds.shuffle_seed"\nduration_s = 6000.0\n')
    out = tmp_path / "out"
    proc = subprocess.Popen([sys.executable, "-m", "shoal.cli", "sweep", str(f), "--out", str(out),
                             "--scheduler", "local", "--workers", "2"], cwd=ROOT, stderr=subprocess.PIPE, text=True,
                            # a job started in the background inherits SIGINT ignored (POSIX shells): undone
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        kids: set[int] = set()
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and proc.poll() is None:  # the cluster's processes are up and flying
            time.sleep(0.5)
            kids = _children(proc.pid)
            if len(kids) >= 2 and (out / "results.csv").exists():
                break
        assert proc.poll() is None and len(kids) >= 2, "the sweep never started its cluster"
        time.sleep(3.0)
        kids = _children(proc.pid)
        sent = time.monotonic()
        proc.send_signal(getattr(signal, sig))
        _, err = proc.communicate(timeout=90)
        # SIGINT: 130, or (1 run in 3 here) killed by SIGINT at interpreter exit, after the message,
        # from Dask's own shutdown: a shell reports 130 for both
        assert proc.returncode in ((status, -signal.SIGINT) if sig == "SIGINT" else (status,)), err
        assert "resumes" in err, err
        assert time.monotonic() - sent < 60.0, "the sweep waited for its runs instead of stopping them"
        assert (out / "results.csv").read_text().startswith("run_id,")  # the header is whole
        deadline = time.monotonic() + 20
        while any(_alive(k) for k in kids) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not [k for k in kids if _alive(k)], f"Dask processes outlived the sweep after {sig}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
