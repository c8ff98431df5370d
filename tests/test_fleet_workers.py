"""The JSBSim fleet over worker processes (fdm.fleet_workers, ``shoal run --workers``).

Bit-identical logs whatever the number of workers (the fast tick, turbulence, a mother
ship's parking and launches, the vertical layers' altitude offsets), a dead worker ending
the run with an error naming it and its aircraft, and no worker outliving its parent
(SIGKILL, SIGTERM, an exception, Ctrl-C through the CLI)."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from shoal import batch, scenario
from shoal.errors import ShoalError
from tests.fw_support import fw_mother_ship, fw_scenario
from tests.proc_support import process_gone

ROOT = Path(__file__).resolve().parent.parent


def _band(n=7, duration_s=15.0, turbulence=True, log_every=1):
    doc = {
        "scenario": {"name": "workers", "backend": "jsbsim", "duration_s": duration_s, "dt_s": 0.1,
                     "settle_s": duration_s, "constraint_log": "all_negative", "log_every": log_every},
        "aircraft": {"altitude_m": 100.0, "bank_limit_deg": 45.0, "bank_cmd_margin_deg": 2.0,
                     "fdm_rate_hz": 120.0, "controller_rate_hz": 40.0, "r_margin_m": 6.0},
        "path": {"kind": "ellipse", "a": 250.0, "b": 160.0, "rotation_rad": -0.7},
        "guidance": {"ke": 1.0, "kd": 1.0, "sensing_range": 150.0, "verlet_skin": 30.0, "lg_guard": 5.0},
        "speeds": {"linspace": [14.0, 26.0], "shuffle_seed": 5},
        "group": [{"name": "swarm", "count": n, "r": 12.0, "d": 0.6, "gamma": 7e-5,
                   "init": {"kind": "band", "level_min": -0.2, "level_max": 0.6, "seed": 3, "clearance_r": 2.0}}],
    }
    if turbulence:
        doc["aircraft"]["turbulence"] = {"windspeed_20ft_m_s": 6.0, "severity": 3, "seed": 11}
    return scenario.parse(doc, "<test workers: band>")


def _mother_ship():
    """fw_mother_ship.toml with 5 aircraft: parked on the ship, launched one by one (general path)."""
    return fw_mother_ship(5, 40.0, "<test workers: mother ship>")


def _head_on_vertical(tmp_path):
    text = fw_scenario(name="head-on", duration_s=12.0, speeds=[22.0, 22.0, 18.0],
                       positions=[[-65.0, 1.0], [65.0, -1.0], [0.0, 300.0]], headings_rad=[0.0, np.pi, 0.0],
                       aircraft="bank_limit_deg = 8.0\nvertical = { layer_m = 13.0 }",
                       guidance="ke = 0.01\nlg_guard = 5.0", path='kind = "circle"\nradius = 2000.0')
    f = tmp_path / "head_on.toml"
    f.write_text(text)
    return scenario.load(f)


def _assert_same_logs(a_dir: Path, b_dir: Path) -> None:
    names = sorted(p.name for p in a_dir.glob("*.parquet"))
    assert names and names == sorted(p.name for p in b_dir.glob("*.parquet"))
    for name in names:
        a, b = pq.read_table(a_dir / name), pq.read_table(b_dir / name)
        assert a.schema == b.schema and a.num_rows == b.num_rows > 0, name
        for col in a.column_names:
            x, y = a.column(col), b.column(col)
            assert x.null_count == y.null_count, f"{name}: {col}: nulls differ"
            x, y = x.to_numpy(zero_copy_only=False), y.to_numpy(zero_copy_only=False)
            if x.dtype.kind == "f":  # by the bits: NaN is NaN, -0.0 is not 0.0
                assert np.array_equal(x.view(np.uint64), y.view(np.uint64)), f"{name}: column {col} differs"
            else:
                assert np.array_equal(x, y), f"{name}: column {col} differs"


@pytest.mark.parametrize("case", ["band-turbulence-fast-tick", "band-fast-tick-every-3rd-logged",
                                  "band-general-path", "mother-ship", "vertical-layers"])
def test_logs_are_bit_identical_whatever_the_number_of_workers(tmp_path, case):
    sc = {"band-turbulence-fast-tick": _band, "band-fast-tick-every-3rd-logged": lambda: _band(log_every=3),
          "band-general-path": lambda: _band(log_every=3),
          "mother-ship": _mother_ship,
          "vertical-layers": lambda: _head_on_vertical(tmp_path)}[case]()
    # with workers the turn rates are decided first and the log's pairs once the step has begun
    # (shoal.batch, shoal.fast_tick): one process decides them together
    fast = case != "band-general-path"
    runs = {w: batch.run(sc, tmp_path / f"w{w}", write_summary=False, metrics=False, workers=w, fast_tick=fast)
            for w in (1, 2, 3)}
    for w in (2, 3):
        _assert_same_logs(tmp_path / "w1", tmp_path / f"w{w}")
        assert runs[w].summary["fast_ticks"] == runs[1].summary["fast_ticks"]
        # the Verlet list rebuilt on the same ticks (pairs in the same order, above 200 aircraft too)
        assert runs[w].summary["neighbour_list_builds"] == runs[1].summary["neighbour_list_builds"]
    if case.startswith("band-") and "fast-tick" in case:
        assert runs[1].summary["fast_ticks"] == round(sc.duration_s / sc.dt_s) + 1  # the compiled tick ran
    if case == "band-general-path":
        assert runs[2].summary["fast_ticks"] == 0
        assert pq.read_table(tmp_path / "w2" / "constraints.parquet").num_rows > 20  # pairs logged (82 here)
    if case == "vertical-layers":
        assert runs[2].summary["vertical_triggers"] == runs[1].summary["vertical_triggers"] > 0
        z = pq.read_table(tmp_path / "w2" / "trajectory.parquet").column("z").to_numpy()
        assert np.ptp(z) > 5.0  # the altitude offsets reached the aircraft in the workers


@pytest.mark.parametrize("fast", [True, False])
def test_only_a_fleet_of_workers_decides_the_turn_rates_apart(tmp_path, monkeypatch, fast):
    """The turn rates alone before the commands, the logged tick again after: worth it only
    while worker processes fly the step; one process would pay both on its critical path."""
    from guidance.core import GuidanceCore

    calls = []
    real = GuidanceCore.cell_results
    monkeypatch.setattr(GuidanceCore, "cell_results", lambda self, *a: calls.append(1) or real(self, *a))
    sc = _band(duration_s=3.0, turbulence=False)
    for w in (1, 2):
        calls.clear()
        batch.run(sc, tmp_path / f"w{w}", write_summary=False, metrics=False, workers=w, fast_tick=fast)
        ticks = round(sc.duration_s / sc.dt_s) + 1
        # the general path's turn rates come through decide (pair_blocks=False) -> cell_results
        assert len(calls) == (0 if w == 1 else ticks - 1), (w, len(calls))  # the last tick begins no step


def test_a_fleet_of_workers_reads_what_a_single_process_fleet_reads():
    from fdm.fleet_workers import WorkerFleet
    from fdm.jsbsim_fleet import JsbsimFleet

    pos = np.array([[0.0, 0.0], [80.0, 0.0], [0.0, 80.0], [80.0, 80.0]])
    kw = dict(course_rad=[0.0, 0.5, 1.0, 1.5], airspeed_m_s=[18.0, 20.0, 22.0, 24.0], controller_rate_hz=40.0,
              parked=[False, False, True, False])
    with JsbsimFleet(45.0, 8.0, pos, **kw) as one, WorkerFleet(45.0, 8.0, pos, workers=2, **kw) as two:
        assert two.workers == 2 and len(set(two.worker_pids)) == 2
        for k in range(12):
            for f in (one, two):
                if k == 4:
                    f.launch([2])
                if k == 8:
                    f.park([1], [10.0, 10.0], 0.3)
                f.command(np.radians([10.0, -15.0, 20.0, 5.0]) * np.cos(k))
                f.step(0.1)
            assert np.array_equal(one.block, two.block) and np.array_equal(one.heading_rad(), two.heading_rad())
        assert np.array_equal(one.flying, two.flying) and one.aircraft_fdm_steps == two.aircraft_fdm_steps
        with pytest.raises(AttributeError, match="worker processes"):
            two.controllers


def test_a_step_begun_early_flies_what_step_flies_and_nothing_may_come_between():
    from fdm.fleet_workers import WorkerFleet
    from fdm.flight_controller import FlightMode
    from fdm.jsbsim_fleet import JsbsimFleet

    pos = np.array([[0.0, 0.0], [80.0, 0.0], [0.0, 80.0]])
    kw = dict(course_rad=[0.0, 0.5, 1.0], airspeed_m_s=[18.0, 20.0, 22.0], controller_rate_hz=40.0)
    with JsbsimFleet(45.0, 8.0, pos, **kw) as one, WorkerFleet(45.0, 8.0, pos, workers=2, **kw) as two:
        for k in range(6):
            bank = np.radians([10.0, -15.0, 20.0]) * np.cos(k)
            for f in (one, two):
                f.command(bank)
                before = (f.block.copy(), f.heading_rad())
                f.begin_step(0.1)
                # while the workers fly, the state and headings read are the last step's
                assert np.array_equal(f.block, before[0]) and np.array_equal(f.heading_rad(), before[1])
                f.step(0.1)
            assert np.array_equal(one.block, two.block) and np.array_equal(one.heading_rad(), two.heading_rad())
        two.begin_step(0.1)
        with pytest.raises(RuntimeError, match="finished by step"):
            two.command(np.zeros(3))
        with pytest.raises(RuntimeError, match="finished by step"):
            two.set_mode(FlightMode.WINGS_LEVEL)
        with pytest.raises(RuntimeError, match="already in flight"):
            two.begin_step(0.1)
        with pytest.raises(RuntimeError, match="24 FDM steps asked, 12 begun"):
            two.step(0.2)
        two.step(0.1)  # the begun step, still in flight, is finished by a step of its length
        one.step(0.1)
        assert np.array_equal(one.block, two.block) and one.sim_time_s == two.sim_time_s


def test_a_dead_worker_ends_the_run_naming_itself_and_its_aircraft():
    from fdm.fleet_workers import WorkerDied, WorkerFleet

    pos = np.column_stack((np.arange(5) * 60.0, np.zeros(5)))
    with WorkerFleet(45.0, 8.0, pos, 0.0, 20.0, workers=2) as fleet:
        fleet.step(0.1)
        victim = fleet.worker_pids[1]
        os.kill(victim, signal.SIGKILL)
        assert process_gone(victim)
        with pytest.raises(WorkerDied, match=rf"JSBSim worker 1 \(pid {victim}\) died \(killed by SIGKILL\); "
                                             r"it flew aircraft \[1, 3\]"):
            for _ in range(3):
                fleet.command(np.zeros(5))
                fleet.step(0.1)
        survivor = fleet.worker_pids[0]
    assert process_gone(survivor)  # close() stopped the other one


def test_a_dead_worker_in_a_batch_run_is_a_clear_shoal_error(tmp_path, monkeypatch):
    from fdm.fleet_workers import WorkerFleet

    killed = []
    step = WorkerFleet.step

    def step_and_kill(self, dt_s):
        if not killed and self.sim_time_s >= 1.0:
            killed.append(self.worker_pids[0])
            os.kill(killed[0], signal.SIGKILL)
            process_gone(killed[0])
        step(self, dt_s)

    monkeypatch.setattr(WorkerFleet, "step", step_and_kill)
    with pytest.raises(ShoalError, match=r"<test workers: band>: JSBSim worker 0 \(pid \d+\) died "
                                         r"\(killed by SIGKILL\); it flew aircraft \[0, 2, 4\]"):
        batch.run(_band(n=5, duration_s=5.0, turbulence=False), tmp_path / "out", workers=2)


_HOLDER = textwrap.dedent("""
    import sys, time
    import numpy as np
    from fdm.fleet_workers import WorkerFleet
    fleet = WorkerFleet(45.0, 8.0, np.array([[0.0, 0.0], [80.0, 0.0]]), 0.0, 20.0, workers=2)
    print(*fleet.worker_pids, flush=True)
    if sys.argv[1] == "raise":
        raise RuntimeError("the parent fails")
    while True:
        fleet.step(0.1)
""")


@pytest.mark.parametrize("how", ["SIGKILL", "SIGTERM", "raise"])
def test_workers_do_not_outlive_their_parent(how):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    p = subprocess.Popen([sys.executable, "-c", _HOLDER, how], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env=env, cwd=ROOT)
    try:
        pids = [int(x) for x in p.stdout.readline().split()]
        assert len(pids) == 2, p.stderr.read()
        if how != "raise":
            os.kill(p.pid, getattr(signal, how))
        p.wait(timeout=60)
        if how == "raise":
            assert p.returncode == 1 and "the parent fails" in p.stderr.read()
        else:
            assert p.returncode == -getattr(signal, how)
        for pid in pids:
            assert process_gone(pid), f"worker {pid} outlived its parent ({how})"
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


def test_ctrl_c_ends_a_run_with_workers_cleanly(tmp_path):
    f = tmp_path / "band.toml"
    f.write_text(fw_scenario(name="band", duration_s=600.0, speeds=[16.0, 20.0, 24.0],
                             positions=[[300.0, 0.0], [0.0, 300.0], [-300.0, 0.0]],
                             headings_rad=[1.57, 3.14, -1.57], guidance="ke = 1.0"))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    p = subprocess.Popen([sys.executable, "-m", "shoal.cli", "run", str(f), "--out", str(tmp_path / "out"),
                          "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=env, cwd=ROOT)
    try:
        deadline = time.monotonic() + 120
        workers = []
        while len(workers) < 2 and time.monotonic() < deadline and p.poll() is None:
            out = subprocess.run(["pgrep", "-P", str(p.pid)], capture_output=True, text=True).stdout
            workers = [int(x) for x in out.split()]
            time.sleep(0.2)
        assert len(workers) == 2, "the run's two workers never appeared"
        time.sleep(1.0)  # flying
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=120)
        assert p.returncode == 130, err
        assert "interrupted by SIGINT" in err
        for pid in workers:
            assert process_gone(pid), f"worker {pid} outlived the interrupted run"
        assert pq.read_table(tmp_path / "out" / "trajectory.parquet").num_rows > 0
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()


@pytest.mark.parametrize("args, message", [
    (["--workers", "2", "--mavlink"], "MAVLink in the loop runs in one process"),
    (["--workers", "2", "--mode", "sitl"], "--workers splits a batch run's JSBSim fleet"),
    (["--workers", "0"], "expected a whole number >= 1 or 'auto'"),
])
def test_workers_are_refused_where_they_do_not_apply(tmp_path, args, message):
    f = tmp_path / "two.toml"
    f.write_text(fw_scenario(name="two", duration_s=1.0, speeds=[18.0, 22.0], positions=[[300.0, 0.0], [0.0, 300.0]],
                             headings_rad=[1.57, 3.14], guidance="ke = 1.0"))
    r = subprocess.run([sys.executable, "-m", "shoal.cli", "run", str(f), "--out", str(tmp_path / "out"), *args],
                       capture_output=True, text=True, cwd=ROOT,
                       env={**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])})
    assert r.returncode == 2 and message in r.stderr, r.stderr


def test_the_unicycle_backend_refuses_workers(tmp_path):
    sc = scenario.load(ROOT / "scenarios" / "pair_overtaking.toml")
    assert sc.backend is scenario.Backend.UNICYCLE
    with pytest.raises(ShoalError, match="backend 'unicycle' runs in one process"):
        batch.run(sc, None, workers=2)


def test_auto_workers_picks_one_per_core_only_where_workers_pay():
    from shoal.fleets import AUTO_WORKERS_MIN_AIRCRAFT_S, auto_workers

    fw = scenario.load(ROOT / "scenarios" / "fw_mother_ship.toml")  # 50 aircraft, 360 s: 18,000 aircraft-s
    assert fw.n * fw.duration_s >= AUTO_WORKERS_MIN_AIRCRAFT_S
    assert auto_workers(fw, mavlink=False, cores=2) == 2
    assert auto_workers(fw, mavlink=False, cores=4) == 4
    assert auto_workers(fw, mavlink=False, cores=64) == fw.n // 10  # at least 10 aircraft a worker
    for count, want in ((15, 1), (25, 2)):  # long enough for workers, but 10 aircraft a worker at least
        assert auto_workers(fw_mother_ship(count, 1e4, "<count>"), mavlink=False, cores=2) == want
    assert auto_workers(fw, mavlink=True, cores=2) == 1  # MAVLink in the loop: one process
    from dataclasses import replace

    from shoal.modes import Mode

    assert auto_workers(replace(fw, mode=Mode.SITL), mavlink=False, cores=2) == 1  # SITL: its own hosts
    short = fw.with_duration(AUTO_WORKERS_MIN_AIRCRAFT_S / fw.n * 0.99)
    assert auto_workers(short, mavlink=False, cores=2) == 1  # starting workers would cost more than they save
    assert auto_workers(short.with_duration(AUTO_WORKERS_MIN_AIRCRAFT_S / fw.n), mavlink=False, cores=2) == 2
    kin = scenario.load(ROOT / "scenarios" / "mother_ship.toml")
    assert auto_workers(kin.with_duration(1e6), mavlink=False, cores=2) == 1  # unicycles: one process


def test_the_cli_default_is_auto_and_the_summary_says_what_it_picked(tmp_path):
    f = tmp_path / "two.toml"
    f.write_text(fw_scenario(name="two", duration_s=1.0, speeds=[18.0, 22.0], positions=[[300.0, 0.0], [0.0, 300.0]],
                             headings_rad=[1.57, 3.14], guidance="ke = 1.0"))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    for args, want in (([], 1), (["--workers", "2"], 2)):  # 2 aircraft-seconds: auto flies one process
        out = tmp_path / f"out{len(args)}"
        r = subprocess.run([sys.executable, "-m", "shoal.cli", "run", str(f), "--out", str(out), "--quiet", *args],
                           capture_output=True, text=True, cwd=ROOT, env=env)
        assert r.returncode == 0, r.stderr
        assert json.loads((out / "summary.json").read_text())["workers"] == want
    a, b = (pq.read_table(tmp_path / f"out{k}" / "trajectory.parquet") for k in (0, 2))
    assert a.equals(b)


def test_the_summary_counts_the_workers_that_flew():
    s = batch.run(_mother_ship().with_duration(0.3), None, write_summary=False, metrics=False, workers=8).summary
    assert s["workers"] == 5  # 5 aircraft: one worker each, not the 8 asked for
