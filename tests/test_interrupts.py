"""Runs survive signals and faults (issue #14, item 4): SIGINT / SIGTERM mid-run leave a
readable trajectory.parquet with every finished tick and a summary saying the run was
interrupted; SITL hosts end with their launcher, even one killed with SIGKILL; a stopped
host is dropped, makes the run's status non-zero and never logs a mislabelled row.

Real processes, real signals, real files: ``shoal run`` in a subprocess, signalled once
its progress line shows it is flying."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from shoal import cli, scenario
from shoal.sitl import OUT_OF_STEP, run_sitl

ROOT = Path(__file__).resolve().parent.parent
PY = sys.executable
#: the stopped-host run: long enough that the host, continued after 3 s, finds the run going on
DURATION_STOPPED_S = 15.0


def _small_fw(tmp_path: Path, duration_s: float) -> Path:
    """fw_counter_rotating with 2 + 2 aircraft (a SITL run of a few seconds)."""
    src = (ROOT / "scenarios" / "fw_counter_rotating.toml").read_text()
    src = (src.replace("count = 25", "count = 2").replace("duration_s = 300.0", f"duration_s = {duration_s}")
           .replace("settle_s = 200.0", f"settle_s = {duration_s / 2}"))
    p = tmp_path / "small_fw.toml"
    p.write_text(src)
    return p


def _start(args: list[str]) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([PY, "-m", "shoal.cli", *args], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def _wait_for_progress(p: subprocess.Popen, timeout_s: float = 120.0) -> str:
    """Block until the run's progress line shows simulated time past 0 (it is mid-run)."""
    buf = ""
    deadline = time.monotonic() + timeout_s
    fd = p.stderr.fileno()
    os.set_blocking(fd, False)
    while time.monotonic() < deadline:
        try:
            chunk = os.read(fd, 4096).decode(errors="replace")
        except BlockingIOError:
            chunk = ""
        buf += chunk
        if "t = " in buf and "%" in buf:
            return buf
        if p.poll() is not None:
            break
        time.sleep(0.05)
    raise AssertionError(f"no progress line (exit {p.poll()}): {buf[-2000:]}")


def _finish(p: subprocess.Popen, timeout_s: float = 90.0) -> tuple[int, str]:
    os.set_blocking(p.stderr.fileno(), True)
    out, err = p.communicate(timeout=timeout_s)
    return p.returncode, out + err


def _hosts_of(out: Path) -> list[int]:
    """Pids of live processes whose command line names ``out`` (the SITL hosts' spec does)."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().decode(errors="replace")
            state = (d / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if "shoal.sitl" in cmd and str(out) in cmd and state != "Z":
            pids.append(int(d.name))
    return pids


def _check_interrupted_log(out: Path, sig_name: str, n: int) -> dict:
    summary = json.loads((out / "summary.json").read_text())  # valid JSON, or this raises
    assert summary["interrupted"] == sig_name
    k = summary["ticks_done"]
    assert k > 0
    t = pq.read_table(out / "trajectory.parquet")
    ticks = np.unique(t.column("t").to_numpy())
    # every finished tick, every robot, nothing past the last one
    assert t.num_rows == n * (k + 1) and len(ticks) == k + 1
    assert summary["rows_logged"] == t.num_rows and summary["rows_missing"] == 0
    assert "min_separation" in summary and summary["separation_violations"] == 0
    return summary


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_mid_batch_run_leaves_every_finished_tick_and_an_interrupted_summary(tmp_path, sig):
    out = tmp_path / "out"
    # a long run (20,000 s of pair_overtaking): signalled once it is flying
    p = _start(["run", "scenarios/pair_overtaking.toml", "--out", str(out), "--duration", "20000"])
    _wait_for_progress(p)
    p.send_signal(sig)
    rc, text = _finish(p)
    assert rc == 128 + sig, text
    assert "Traceback" not in text
    s = _check_interrupted_log(out, sig.name, 2)
    assert pq.read_table(out / "constraints.parquet").num_rows >= 0  # whole, readable
    assert s["ticks_done"] < s["ticks"]
    assert not list(out.glob(".*.tmp"))  # every output renamed into place


def test_sigterm_mid_sitl_run_merges_the_log_and_leaves_no_host(tmp_path):
    sc_path = _small_fw(tmp_path, 60.0)
    out = tmp_path / "out"
    p = _start(["run", str(sc_path), "--mode", "sitl", "--hosts", "2", "--out", str(out)])
    _wait_for_progress(p)
    assert len(_hosts_of(out)) == 2
    p.send_signal(signal.SIGTERM)
    rc, text = _finish(p)
    assert rc == 143, text
    assert "Traceback" not in text
    _check_interrupted_log(out, "SIGTERM", 4)
    assert _hosts_of(out) == []


def test_a_sitl_launcher_killed_with_sigkill_leaves_no_host_within_5_s(tmp_path):
    sc_path = _small_fw(tmp_path, 60.0)
    out = tmp_path / "out"
    p = _start(["run", str(sc_path), "--mode", "sitl", "--hosts", "2", "--out", str(out)])
    _wait_for_progress(p)
    hosts = _hosts_of(out)
    assert len(hosts) == 2
    p.kill()
    p.wait()
    t0 = time.monotonic()
    while _hosts_of(out) and time.monotonic() - t0 < 5.0:
        time.sleep(0.05)
    left = _hosts_of(out)
    assert left == [], f"hosts {left} still running {time.monotonic() - t0:.1f} s after the launcher's SIGKILL"
    # each host closed its own log on the way out: every tick it logged is readable
    from shoal.sitl import read_stream_log

    for nm in ("host0", "host1"):
        part = read_stream_log(out / f"host_{nm}.arrows")
        assert part is not None and len(part["t"]) >= 2


def test_a_stopped_host_is_dropped_makes_the_status_non_zero_and_logs_no_mislabelled_row(tmp_path):
    """SIGSTOP a host for 3 s at tick 20, then SIGCONT: the launcher drops it (no answer
    within the tick timeout, or its liveliness lease expired) and ends it, the others fly
    on, and none of its rows is labelled with a tick its aircraft did not fly."""
    sc = scenario.load(_small_fw(tmp_path, DURATION_STOPPED_S))
    seen = {}

    continued = threading.Event()

    def cont(pid):
        os.kill(pid, signal.SIGCONT)
        continued.set()

    def stop_host_at_20(k, procs):
        if k == 20 and "pid" not in seen:
            seen["pid"], seen["procs"] = procs[1].pid, procs
            os.kill(procs[1].pid, signal.SIGSTOP)
            threading.Timer(3.0, cont, (procs[1].pid,)).start()
        elif k == 30:  # the one host left flies fast: hold the clock until host1 is back and has ended
            assert continued.wait(10.0)
            t0 = time.monotonic()
            while procs[1].poll() is None and time.monotonic() - t0 < 8.0:
                time.sleep(0.05)

    s = run_sitl(sc, tmp_path / "out", hosts=2, on_tick=stop_host_at_20, tick_timeout_s=2.0)
    assert s["lost_hosts"] == ["host1"]
    assert cli.run_status(s) == 1  # the command's exit status: the run is incomplete
    # dropped, it was sent SIGTERM and ended on SIGCONT (or, had it seen a tick first, found
    # itself out of step): either way it flew no further
    assert seen["procs"][1].returncode in (143, OUT_OF_STEP)
    assert s["rows_dropped_out_of_step"] == 0  # the host itself logged nothing past its tick
    t = pq.read_table(tmp_path / "out" / "trajectory.parquet")
    ids, ts = t.column("id").to_numpy(), t.column("t").to_numpy()
    n_ticks = int(round(DURATION_STOPPED_S / sc.dt_s))
    last = s["last_tick_done"]["host1"]  # the last tick it finished; stopped before tick 20's release
    assert last == 19
    for aid in range(4):
        mine = np.sort(ts[ids == aid])
        # one row per tick, at the tick's own time; the lost host's aircraft end at its last
        # tick (or the next, had it logged that tick's row before it stopped), never later
        end = n_ticks if aid < 2 else len(mine) - 1
        assert aid < 2 or last <= end <= last + 1
        assert mine == pytest.approx(np.arange(end + 1) * sc.dt_s, abs=1e-9), aid
    # the safety metrics cover every row logged, the lost host's included
    assert s["rows_logged"] == t.num_rows and s["rows_missing"] == 4 * (n_ticks + 1) - t.num_rows > 0
    assert s["min_separation"] > 0 and s["separation_violations"] == 0


_RELEASE_WINDOW_PROBE = """
import os, signal, sys, time
from shoal.sitl import host
host._end_with_launcher(None)
with host._RELEASING:
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(0.2)  # the signal has been delivered: the window holds it
    print("logged inside the window", flush=True)
print("never reached", flush=True)
"""


def test_sigterm_inside_a_hosts_release_window_waits_for_the_log_write_then_ends_the_host():
    """The window from a tick's done report to its log write holds SIGTERM (else the
    launcher would count a tick the host never logged, the stopped-host race above): the
    code inside runs to its end, the signal is raised as the window closes, the host ends
    143. Outside the window SIGTERM ends the host at once."""
    r = subprocess.run([PY, "-c", _RELEASE_WINDOW_PROBE], cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert r.returncode == 143, r.stderr
    assert r.stdout.splitlines() == ["logged inside the window"]
    outside = _RELEASE_WINDOW_PROBE.replace("with host._RELEASING:", "if True:")
    r = subprocess.run([PY, "-c", outside], cwd=ROOT, capture_output=True, text=True, timeout=30)
    assert r.returncode == 143 and r.stdout == "", (r.returncode, r.stdout)


def test_when_every_host_goes_silent_the_run_ends_with_an_error_a_merged_log_and_no_host(tmp_path):
    """One host, stopped at tick 10 and never continued: the clock has no one to wait for.
    The run ends with a ShoalError naming the tick (no traceback from the lockstep layer),
    the ticks flown are merged into a readable log, and the stopped host is ended."""
    from shoal.errors import ShoalError

    sc = scenario.load(_small_fw(tmp_path, DURATION_STOPPED_S))
    seen = {}

    def stop_at_10(k, procs):
        if k == 10 and "p" not in seen:
            seen["p"] = procs[0]
            os.kill(procs[0].pid, signal.SIGSTOP)

    try:
        with pytest.raises(ShoalError, match="tick 10"):
            run_sitl(sc, tmp_path / "out", hosts=1, on_tick=stop_at_10, tick_timeout_s=1.0)
    finally:
        p = seen.get("p")
        if p is not None and p.poll() is None:
            os.kill(p.pid, signal.SIGCONT)
    t = pq.read_table(tmp_path / "out" / "trajectory.parquet")
    ts = t.column("t").to_numpy()
    assert t.num_rows > 0 and ts.max() <= 10 * sc.dt_s + 1e-9
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["lost_hosts"] == ["host0"] and summary["rows_logged"] == t.num_rows
    p = seen["p"]
    p.wait(timeout=10.0)
    assert p.returncode is not None


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), 0.0, -1.0])
def test_a_tick_timeout_that_is_not_a_sensible_number_is_refused(tmp_path, bad):
    from shoal.errors import ShoalError

    sc = scenario.load(_small_fw(tmp_path, DURATION_STOPPED_S))
    with pytest.raises(ShoalError, match="tick timeout"):
        run_sitl(sc, tmp_path / "out", hosts=1, tick_timeout_s=bad)
