"""``shoal fly`` and ``shoal swarm``: real-time companions on real sockets and real Zenoh
sessions, against shoal's own simulated vehicle (always) and ArduPlane SITL (when
SHOAL_ARDUPLANE names its binary). Safety is judged from the autopilots' telemetry as a
separate recorder logged it, never from the companions' own counters."""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from aircraft.vehicle import RealtimeThread, Vehicle, VehicleConfig
from comms.ardupilot import PlaneMode
from comms.frames import course_ned_to_enu
from comms.zenoh_link import ZenohConfig
from guidance.fixedwing import bank_for_turn_rate, turn_rate_for_bank
from shoal import outdir, scenario
from shoal.flight_swarm import SwarmOptions, load_telemetry, parse_fault, run_swarm
from shoal.fly import FlyConfig, Flight, Phase, park_point

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "arduplane_ellipse.toml"
ARDUPLANE = os.environ.get("SHOAL_ARDUPLANE")


def _scenario(tmp_path: Path, count: int, interval_s: float) -> Path:
    text = SCENARIO.read_text().replace("count = 5", f"count = {count}").replace(
        "interval_s = 20.0", f"interval_s = {interval_s:g}")
    p = tmp_path / "swarm.toml"
    p.write_text(text)
    return p


def _held_before(csv_path: Path, join_s: float | None) -> float:
    """Seconds of a companion's flight under shoal, up to ``join_s`` after its first flying
    row (all of it if None), that its logged decisions had a constraint active: each
    decision's row counts until the next row."""
    rows = [r for r in csv.DictReader(csv_path.open()) if r["phase"] == "flying" and r["wall_s"]]
    if not rows:
        return 0.0
    t0 = float(rows[0]["wall_s"])
    end = math.inf if join_s is None else t0 + join_s
    held = 0.0
    for r, nxt in zip(rows, rows[1:]):
        t, t_next = float(r["wall_s"]), min(float(nxt["wall_s"]), end)
        if t >= end:
            break
        if r["n_constraints"] not in ("", "0"):
            held += max(0.0, t_next - t)
    return held


def _vehicle(sc, x: float, y: float, armed: bool = True, alt: float = 60.0) -> Vehicle:
    ac = sc.aircraft
    return Vehicle(VehicleConfig(port=0, sysid=1, origin_lat_deg=ac.origin_lat_deg, origin_lon_deg=ac.origin_lon_deg,
                                 origin_h_m=ac.origin_h_m, pos_enu_m=(x, y), alt_m=alt, airspeed_m_s=16.0,
                                 course_rad=float(course_ned_to_enu(0.0)), bank_limit_rad=math.radians(65.0),
                                 start_armed=armed))


def _zenoh(tag: str) -> ZenohConfig:
    return ZenohConfig(prefix=f"shoal/test_fly/{os.getpid()}/{tag}", mode="peer")


def _start_flying(f: Flight, timeout_s: float = 60.0) -> threading.Thread:
    """Run the flight in a thread; return once it is flying under shoal."""
    th = threading.Thread(target=f.run)
    th.start()
    t_end = time.monotonic() + timeout_s
    while f.phase is not Phase.FLYING and time.monotonic() < t_end and th.is_alive():
        time.sleep(0.1)
    assert f.phase is Phase.FLYING, f.reason
    return th


def test_bank_with_a_turn_gain_flies_the_asked_turn_rate_and_its_inverse_agrees():
    omega = np.array([-0.2, -0.05, 0.0, 0.1, 0.3])
    v = 20.0
    for k in (1.0, 0.745):
        bank = bank_for_turn_rate(omega, v, math.radians(80.0), k)
        assert np.all(np.sign(bank) == -np.sign(omega))  # right bank turns clockwise (omega < 0)
        np.testing.assert_allclose(turn_rate_for_bank(bank, v, k), omega, atol=1e-12)
    # less gain: more bank for the same rate
    assert abs(bank_for_turn_rate(0.2, v, 1.5, 0.745)) > abs(bank_for_turn_rate(0.2, v, 1.5, 1.0))


def test_the_decision_cap_leaves_a_slow_serial_autopilot_link_half_free():
    """Bank targets (51 bytes, 64 signed) take at most half a serial line's bytes: 57600 baud
    carries 5760 bytes/s, so at most 45 signed targets a second, 20 of them the position
    reports' decisions: 25 on arrivals. A fast line or UDP keeps the configured cap; never
    below the stream's own rate."""
    from shoal.fly import decision_cap_hz

    assert decision_cap_hz("/dev/ttyUSB0,57600", 100.0, 20.0, signed=True) == pytest.approx(0.5 * 5760 / 64 - 20)
    assert decision_cap_hz("/dev/ttyUSB0,57600", 100.0, 20.0, signed=False) == pytest.approx(0.5 * 5760 / 51 - 20)
    assert decision_cap_hz("/dev/ttyUSB0,115200", 100.0, 20.0, signed=True) == pytest.approx(70.0)
    assert decision_cap_hz("serial:/dev/ttyAMA0:921600", 100.0, 20.0, signed=True) == 100.0
    assert decision_cap_hz("udpin:0.0.0.0:14550", 100.0, 20.0, signed=True) == 100.0
    assert decision_cap_hz("/dev/ttyS1,9600", 100.0, 20.0, signed=True) == 20.0


def test_keyed_by_cells_a_silent_neighbour_far_off_is_no_link_fault_but_one_nearby_is():
    """Keyed by cells, a neighbour that flew out of the 3 x 3 cells heard goes silent while its
    liveliness token stays: that must not hand the aircraft back. One still flying (as last
    heard) within half a cell is expected to be heard, and its silence is a fault."""
    import dataclasses

    from comms.neighbour_msg import NeighbourState

    sc = scenario.load(SCENARIO)
    f = Flight(sc, FlyConfig(aid=0, autopilot="udpout:127.0.0.1:9", zenoh=_zenoh("cells"), exchange="spatial",
                             insecure=True))
    try:
        cell = f.cell_m
        assert cell == sc.guidance.sensing_range
        f.companion._view = dataclasses.replace(f.companion.view, pos_enu_m=(0.0, 0.0, 80.0))
        now = f._now_unix()
        f.link.alive_ids.update({1, 2, 3})  # 3: alive, never heard (position unknown)
        f.table.put(NeighbourState(1, 0, 5, now, 1.5 * cell, 0.0, 80.0, 0.0, 20.0, 0.0, 20.0), now)  # far, flying away
        assert f._audible_alive() == 0
        f.table.put(NeighbourState(2, 0, 5, now, 0.2 * cell, 0.0, 80.0, math.pi, 20.0, 0.0, 20.0), now)  # near
        assert f._audible_alive() == 1
        f.link.alive_ids.add(4)
        f.table.put(NeighbourState(4, 0, 5, now - 5.0, 0.6 * cell, 0.0, 80.0, math.pi, 20.0, 0.0, 20.0),
                    now - 5.0)  # heard 5 s ago heading this way: by now it is near
        assert f._audible_alive() == 2
        # the fault itself: silence longer than the timeout with audible neighbours, not shorter
        f._rx_seen = f.link.received
        t = time.monotonic()
        f._heard_neighbour_wall = t - 0.5 * f.cfg.zenoh_timeout_s
        assert f._zenoh_fault(t) is None
        f._heard_neighbour_wall = t - 2.0 * f.cfg.zenoh_timeout_s
        assert f._zenoh_fault(t).startswith("Zenoh lost: 2 neighbour(s) alive but no state")
    finally:
        f.companion.close()
        f.link.close()


def test_park_points_lie_outside_the_path_and_apart():
    sc = scenario.load(SCENARIO)
    path = sc.path.build()
    pts = np.array([park_point(sc, k, 5) for k in range(5)])
    assert np.all(path.phi(pts) > 0)
    d = np.hypot(*(pts[:, None] - pts[None]).transpose(2, 0, 1))
    assert d[np.triu_indices(5, 1)].min() > 300.0  # loiter circles (ArduPlane: 60-100 m) apart


def test_a_lost_neighbour_stays_an_obstacle_until_forgotten():
    from comms.neighbour_msg import NeighbourState
    from shoal.sitl import OwnState

    sc = scenario.load(SCENARIO)
    f = Flight(sc, FlyConfig(aid=0, autopilot="udpout:127.0.0.1:9", zenoh=_zenoh("lost"), age_by="arrival"))
    try:
        own = OwnState(0.0, 180.0, 80.0, math.pi, 18.0, 17.0, 0.0, 0.0, 0.0, 0.0)
        t0 = 1000.0
        f.table.put(NeighbourState(1, 0, 5, t0, -60.0, 180.0, 80.0, math.pi, 20.0, 0.0, 19.0), t0)
        ps, _ = f.pairs_now(t0 + 0.2, own)
        assert list(ps.j) == [1] and not ps.lost[0]
        f.table.mark_lost(1)  # its Zenoh session went away (killed, cut)
        ps, _ = f.pairs_now(t0 + 0.4, own)
        assert list(ps.j) == [1] and ps.lost[0] and not ps.known[0]  # an obstacle, worst-case turn rate
        ps, _ = f.pairs_now(t0 + sc.stale.forget_after_s + 2.0, own)
        assert ps.j.size == 0  # forgotten after forget_after_s
    finally:
        f.companion.close()
        f.link.close()


def test_fly_waits_for_the_pilot_to_select_guided_unless_told_to_take_control():
    sc = scenario.load(SCENARIO)
    v = _vehicle(sc, 0.0, 100.0)  # flying, armed, in FBWB
    with RealtimeThread(v) as rt:
        f = Flight(sc, FlyConfig(aid=0, autopilot=f"udpout:127.0.0.1:{v.address[1]}", zenoh=_zenoh("consent"),
                                 airborne_timeout_s=4.0, duration_s=20.0))  # (duration: a failure ends)
        assert f.run() == 3 and "the pilot did not select GUIDED" in f.reason
        assert rt.vehicle.plane_mode is PlaneMode.FLY_BY_WIRE_B  # never switched


def test_fly_never_arms_a_disarmed_aircraft_and_gives_up_saying_why():
    sc = scenario.load(SCENARIO)
    v = _vehicle(sc, 0.0, 100.0, armed=False)
    with RealtimeThread(v) as rt:
        f = Flight(sc, FlyConfig(aid=0, autopilot=f"udpout:127.0.0.1:{v.address[1]}", zenoh=_zenoh("arm"),
                                 airborne_timeout_s=3.0, connect_timeout_s=20.0, duration_s=20.0))
        code = f.run()
        assert code == 3 and "not airborne" in f.reason
        assert not rt.vehicle.armed and rt.vehicle.plane_mode is PlaneMode.FLY_BY_WIRE_B


def test_fly_joins_the_path_then_hands_back_when_its_telemetry_stops(tmp_path):
    sc = scenario.load(SCENARIO)
    v = _vehicle(sc, -40.0, 60.0)
    with RealtimeThread(v) as rt:
        f = Flight(sc, FlyConfig(aid=0, autopilot=f"udpout:127.0.0.1:{v.address[1]}", zenoh=_zenoh("tel"),
                                 out=tmp_path, telemetry_timeout_s=1.5, take_control=True))
        th = _start_flying(f)
        assert rt.vehicle.plane_mode is PlaneMode.GUIDED
        time.sleep(35.0)
        own = f.own_state()
        path = sc.path.build()
        p = np.array([[own.x, own.y]])
        dist = float(path.phi(p)[0] / np.hypot(*path.grad(p)[0]))
        assert abs(dist) < 15.0, f"not on the path after 35 s: {dist:.1f} m off"
        rt.vehicle.link.cut = True  # the autopilot link goes silent
        t_cut = time.monotonic()
        th.join(10.0)
        assert not th.is_alive()
        assert f.exit_code == 3 and f.reason.startswith("telemetry lost")
        assert f.handback_wall_s - t_cut < 1.5 + 1.0  # noticed within its timeout (and a report)
    rows = list(csv.DictReader(open(tmp_path / "fly_0.csv")))
    flying = [r for r in rows if r["phase"] == "flying" and r["omega_cmd_rad_s"]]
    assert len(flying) > 300  # a decision per position report, 10-20 Hz
    summary = json.loads((tmp_path / "fly_0.json").read_text())
    assert summary["exit_code"] == 3 and summary["latency_p99_ms"] is not None
    # the scenario says 0.745 (ArduPlane); shoal's vehicle turns coordinated: the estimate moves up
    assert summary["turn_gain_final"] > 0.8


def test_sigterm_makes_shoal_fly_hand_the_aircraft_back(tmp_path):
    import zenoh

    from shoal.flight_swarm import _free_port

    sc = scenario.load(SCENARIO)
    v = _vehicle(sc, 0.0, 100.0)
    router = f"tcp/127.0.0.1:{_free_port()}"  # a router of its own: no scouting on the network
    with RealtimeThread(v) as rt, zenoh.open(ZenohConfig(mode="router", listen=(router,)).to_zenoh()):
        p = subprocess.Popen([sys.executable, "-m", "shoal.cli", "fly", str(SCENARIO), "--id", "0", "--autopilot",
                              f"udpout:127.0.0.1:{v.address[1]}", "--out", str(tmp_path), "--handback", "LOITER",
                              "--zenoh", router, "--zenoh-prefix", _zenoh("sig").prefix, "--take-control", "--insecure"],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        try:
            t_end = time.monotonic() + 60.0
            while rt.vehicle.plane_mode is not PlaneMode.GUIDED and time.monotonic() < t_end:
                time.sleep(0.2)
            assert rt.vehicle.plane_mode is PlaneMode.GUIDED
            time.sleep(2.0)
            p.send_signal(signal.SIGTERM)
            out, _ = p.communicate(timeout=20)
        finally:
            if p.poll() is None:
                p.kill()
        assert p.returncode == 143, out
        assert rt.vehicle.plane_mode is PlaneMode.LOITER
    text = (tmp_path / "fly_0.json").read_text()
    s = json.loads(text)
    assert "SIGTERM" in s["reason"] and s["handback_accepted"] and s["handback_mode"] == "LOITER"
    assert text == outdir.dumps(s) + "\n"  # written by shoal's one summary writer (NaN as null)


def _check_swarm(s: dict, out: Path, n: int) -> dict:
    tel = load_telemetry(out)
    assert sorted(tel) == list(range(n))
    traj = pq.read_table(out / "trajectory.parquet").to_pydict()
    assert set(traj["id"]) == set(range(n)) and len(traj["id"]) == s["telemetry_rows"]
    assert s["grid_ticks"] > 0 and s["min_separation_3d_m"] is not None
    return tel


def test_three_shoal_vehicles_fly_as_a_swarm_of_three_fly_processes_in_real_time(tmp_path):
    sc = scenario.load(_scenario(tmp_path, 3, 12.0))
    out = tmp_path / "run"
    s = run_swarm(sc, out, SwarmOptions(vehicles="shoal", duration_s=60.0, progress=False))
    _check_swarm(s, out, 3)
    for name in ["summary.json"] + [f"fly/fly_{i}.json" for i in range(3)]:  # one writer, one format
        text = (out / name).read_text()
        assert text == outdir.dumps(json.loads(text)) + "\n", name
    assert s["zenoh_security"] == "mtls+acl"  # secured by default: tls router, mTLS, ACL
    assert s["pair_ticks_below_r_3d"] == 0, s["closest_pair"]
    for a in s["aircraft"]:
        assert a["exit_code"] == 0 and "end time" in a["reason"], a
        # reached the path, within 75 s of flying under shoal not counting the time an overtaking
        # constraint held it (the law sending it outside on purpose). The bound was first on the
        # join time alone: most runs join at 54-56 s, but two (94.8 and 95.1 s, 2026-12-18) had
        # aircraft 0, the slowest and first up, held by a constraint in 55 % of its decisions
        held_s = _held_before(out / "fly" / f"fly_{a['aircraft']}.csv", a["join_time_s"])
        if not (a["join_time_s"] is not None and a["join_time_s"] - held_s < 75.0):
            pytest.fail(f"aircraft {a['aircraft']} joined at {a['join_time_s']} s, {held_s:.1f} s of it under an "
                        f"active constraint (bound 75 s without it); {a}")
        sig = a["mavlink_signing"]  # keys made in OUT/keys: each vehicle has its passphrase, all signed
        assert sig["confirmed"] and sig["result"] == "already" and sig["refused"] == 0, sig
        assert a["latency_p99_ms"] is not None and a["turn_error_p95_deg_s"] is not None
    # decisions on a neighbour's arrival as well as on the own report, the arrival ones spaced
    # by the cap at least (the log's wall times, one row per decision in order)
    for i in range(3):
        j = json.loads((out / "fly" / f"fly_{i}.json").read_text())
        assert j["decide_on"] == "arrival" and j["decisions_on_report"] > 100, j
        rows = [r for r in csv.DictReader((out / "fly" / f"fly_{i}.csv").open()) if r["trigger"]]
        on = [r["trigger"] for r in rows]
        assert on.count("arrival") == j["decisions_on_arrival"] > 20 and on.count("own") == j["decisions_on_report"]
        wall = [float(r["wall_s"]) for r in rows]
        gaps = [b - a for a, b, t in zip(wall, wall[1:], on[1:]) if t == "arrival"]
        assert min(gaps) >= 0.8 / j["max_decision_hz"], min(gaps)
        assert all(r["latency_s"] == "" for r in rows if r["trigger"] == "arrival")
    # the slowest is overtaken, never overtakes: it ends on the path (the others may be passing outside)
    assert s["aircraft"][0]["median_path_distance_end_m"] < 10.0, s["aircraft"][0]
    assert s["overtakes"] == s["overtakes_outside"]
    assert s["turn_error_median_deg_s"] is not None and s["latency_p50_ms"] is not None


def test_a_swarm_keyed_by_cells_deciding_on_own_reports_flies_as_safely_hearing_its_neighbours(tmp_path):
    """shoal swarm --exchange spatial: each companion hears the 3 x 3 cells of the sensing
    range around it (comms/zenoh_link.py); separation judged from the recorder's telemetry.
    Flown with --decide-on own (the other test flies the default rule)."""
    sc = scenario.load(_scenario(tmp_path, 3, 12.0))
    out = tmp_path / "run"
    s = run_swarm(sc, out, SwarmOptions(vehicles="shoal", duration_s=40.0, progress=False, exchange="spatial",
                                        decide_on="own"))
    _check_swarm(s, out, 3)
    assert s["pair_ticks_below_r_3d"] == 0, s["closest_pair"]
    for i in range(3):
        j = json.loads((out / "fly" / f"fly_{i}.json").read_text())
        assert j["exchange"] == "spatial" and j["cell_m"] == sc.guidance.sensing_range, j
        assert j["decide_on"] == "own" and j["decisions_on_arrival"] == 0 and j["decisions_on_report"] > 100, j
        assert j["exit_code"] == 0 and j["zenoh_received"] > 100, j
        rows = [r for r in csv.DictReader((out / "fly" / f"fly_{i}.csv").open()) if r["trigger"]]
        assert max(int(r["n_neighbours"]) for r in rows) >= 1  # neighbours in range were heard and used


def test_a_second_run_into_the_same_directory_is_refused(tmp_path):
    (tmp_path / "summary.json").write_text("{}")
    sc = scenario.load(SCENARIO)
    with pytest.raises(Exception, match="already holds a run"):
        run_swarm(sc, tmp_path, SwarmOptions(vehicles="shoal", progress=False))


@pytest.mark.parametrize("field, value", [("exchange", "cells"), ("decide_on", "report")])
def test_swarm_options_are_checked_before_anything_starts(tmp_path, field, value):
    from dataclasses import replace

    sc = scenario.load(SCENARIO)
    opts = replace(SwarmOptions(vehicles="shoal", progress=False), **{field: value})
    with pytest.raises(Exception, match=f"--{field.replace('_', '-')} must be"):
        run_swarm(sc, tmp_path / "run", opts)
    assert not (tmp_path / "run").exists()


_SWARM_HOLDER = """
import sys
from shoal import scenario
from shoal.flight_swarm import SwarmOptions, run_swarm
run_swarm(scenario.load(sys.argv[1]), sys.argv[2], SwarmOptions(vehicles="shoal", duration_s=600.0, progress=False,
                                                                 insecure=True))
"""


def test_a_swarm_killed_outright_leaves_no_vehicle_or_companion_flying(tmp_path):
    """SIGKILL gives shoal swarm no chance to stop its children: the kernel does (each is
    started with PR_SET_PDEATHSIG through shoal.lifeline), so no simulated vehicle flies on
    and no companion keeps commanding one."""
    from shoal import lifeline
    from tests.proc_support import descendants, describe, process_gone

    if not lifeline.supported():
        pytest.skip("PR_SET_PDEATHSIG needs Linux prctl: swarm children cannot be tied to their parent here")
    sc_path = _scenario(tmp_path, 2, 5.0)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    err = tmp_path / "holder.err"
    with err.open("w") as ef:
        p = subprocess.Popen([sys.executable, "-c", _SWARM_HOLDER, str(sc_path), str(tmp_path / "run")], cwd=ROOT,
                             env=env, stdout=subprocess.DEVNULL, stderr=ef)
    kids: dict[int, str] = {}
    try:
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and p.poll() is None:
            kids = descendants(p.pid)
            if sum("flight_swarm vehicle" in c for c in kids.values()) >= 2 and \
                    sum(" fly " in c for c in kids.values()) >= 2:
                break
            time.sleep(0.2)
        assert p.poll() is None, err.read_text()
        assert sum("flight_swarm vehicle" in c for c in kids.values()) >= 2, kids
        time.sleep(1.0)
        p.kill()
        p.wait(timeout=30)
        for pid, cmd in kids.items():
            if not process_gone(pid, within_s=30.0):
                logs = {f.name: f.read_text()[-600:] for f in sorted((tmp_path / "run").glob("fly/*.log"))}
                pytest.fail(f"{cmd} outlived its killed shoal swarm: {describe(pid)}; logs {logs}")
    finally:
        if p.poll() is None:
            p.kill()
        for pid in kids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


def test_fault_options_are_checked():
    assert parse_fault("2@30", "kill").aid == 2
    for bad in ("2", "x@3", "1@-2", "1@soon"):
        with pytest.raises(Exception, match="--kill"):
            parse_fault(bad, "kill")


@pytest.mark.skipif(not ARDUPLANE, reason="SHOAL_ARDUPLANE is not set: no ArduPlane SITL binary to fly "
                    "(.ci/run sets it to ../shared/ardupilot/arduplane when that file exists)")
def test_three_arduplanes_take_off_join_orbit_and_survive_a_killed_companion_and_a_cut_link(tmp_path):
    """3 ArduPlane SITL aircraft take off from the launch queue and join; companion 1 is
    SIGKILLed (ArduPlane's own fallback flies it to its guided point, still in GUIDED) and
    companion 2's Zenoh session is cut (it must notice and hand back, RTL); separation is
    recomputed from a recorder's telemetry."""
    sc = scenario.load(_scenario(tmp_path, 3, 15.0))
    out = tmp_path / "run"
    s = run_swarm(sc, out, SwarmOptions(vehicles="arduplane", arduplane=ARDUPLANE, duration_s=70.0, progress=False,
                                        faults=(parse_fault("1@15", "kill"), parse_fault("2@35", "cut_zenoh"))))
    tel = _check_swarm(s, out, 3)
    assert s["pair_ticks_below_r_3d"] == 0, s["closest_pair"]
    a0, a1, a2 = s["aircraft"]
    assert a0["exit_code"] == 0 and a0["join_time_s"] is not None and a0["median_path_distance_end_m"] < 10.0, a0
    assert all(a["join_time_s"] is not None for a in (a1, a2)), (a1, a2)
    assert a1["exit_code"] is None  # killed: no report of its own
    assert a2["exit_code"] == 3 and a2["reason"].startswith("Zenoh lost"), a2
    for a in (a0, a2):  # each companion gave its disarmed ArduPlane the key, then flew signed
        sig = a["mavlink_signing"]
        assert sig["result"] == "set up" and sig["confirmed"] and sig["refused"] == 0, sig
    # the killed companion's aircraft: ArduPlane stays in GUIDED and heads for the park point
    d1 = tel[1]
    assert d1["mode"][-1] == "GUIDED"
    park = park_point(sc, 1, 3)
    assert math.hypot(d1["x_m"][-1] - park[0], d1["y_m"][-1] - park[1]) < 200.0
    # the cut one was handed back
    assert tel[2]["mode"][-1] == "RTL"
    assert s["turn_error_median_deg_s"] is not None and s["latency_p99_ms"] is not None
    for a in (a0,):
        assert 0.6 < a["turn_gain_final"] < 0.9  # ArduPlane's 0.745, measured in flight


def test_a_mode_change_by_someone_else_ends_the_companions_control_for_good(tmp_path):
    sc = scenario.load(SCENARIO)
    v = _vehicle(sc, 0.0, 100.0)
    with RealtimeThread(v) as rt:
        f = Flight(sc, FlyConfig(aid=0, autopilot=f"udpout:127.0.0.1:{v.address[1]}", zenoh=_zenoh("pilot"),
                                 take_control=True))
        th = _start_flying(f)
        sent = f.companion.counters.attitude_targets_sent
        assert sent > 0
        from aircraft.companion import Companion, CompanionConfig

        with Companion(CompanionConfig(vehicle=v.address, own_system=254, target_system=1)) as gcs:
            gcs.spin(5.0, until=lambda c: c.view.heard)
            pending = gcs.set_mode(PlaneMode.FLY_BY_WIRE_B)  # a ground station's (the pilot's) switch
            gcs.spin(5.0, until=lambda c: pending.done)
            assert pending.accepted
        th.join(10.0)
        assert not th.is_alive() and f.exit_code == 3 and "left GUIDED for FLY_BY_WIRE_B" in f.reason
        time.sleep(1.0)
        assert rt.vehicle.plane_mode is PlaneMode.FLY_BY_WIRE_B  # not taken back, not changed


def test_launch_homes_lie_on_a_line_across_the_runway_or_on_a_circle(tmp_path):
    from shoal.scenario import LaunchSpec

    line = LaunchSpec(homes="line", spacing_m=40.0, heading_deg=90.0, center=(10.0, 20.0)).home_enu(3)
    # runway heading east: homes spread north-south about the centre, 40 m apart
    np.testing.assert_allclose(line, [[10.0, 60.0], [10.0, 20.0], [10.0, -20.0]], atol=1e-9)
    circ = LaunchSpec(homes="circle", spacing_m=50.0).home_enu(8)
    rad = np.hypot(circ[:, 0], circ[:, 1])
    np.testing.assert_allclose(rad, rad[0])
    assert np.hypot(*(circ[1] - circ[0])) > 40.0
    assert LaunchSpec(interval_s=15.0).launch_time_s(3) == 45.0


@pytest.mark.parametrize("patch, words", [
    ('homes = "line"', 'homes = "spiral"', ),
    ("join_alt_m = 40.0", "join_alt_m = 90.0"),
])
def test_a_bad_launch_section_is_refused_naming_the_key(tmp_path, patch, words):
    text = SCENARIO.read_text().replace(patch, words)
    p = tmp_path / "bad.toml"
    p.write_text(text)
    key = words.split(" =")[0]
    with pytest.raises(scenario.ScenarioError, match=rf"\[launch\.{key}\]"):
        scenario.load(p)
