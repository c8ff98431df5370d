"""SITL: separate host processes, MAVLink inside each aircraft, Zenoh between them, a
lockstep clock. Judged from the merged log."""

import os
import random
import signal

import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from shoal import batch, cli, scenario
from shoal.analysis import load_grid
from shoal.errors import ShoalError
from shoal.sitl import OwnState, decide_companion, run_sitl

DURATION_S = 20.0
SHORT_S = 10.0
# fw-mother-ship in SITL vs batch: the launches and the flight agree; measured (README)
# max position difference 0.05 m over the first 30 s, 0.07 m at 40 s and 60 s
MS_DURATION_S = 40.0
MS_TOLERANCE_M = 0.25


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    sc = scenario.load("scenarios/fw_counter_rotating.toml").with_duration(DURATION_S)
    short = sc.with_duration(SHORT_S)
    a, b, c, e, d = (tmp_path_factory.mktemp(x) for x in ("sitl_a", "sitl_b", "sitl_c", "sitl_e", "batch"))
    sa = run_sitl(sc, a, hosts=2)
    sb = run_sitl(short, b, hosts=3)
    sc_ = run_sitl(short, c, hosts=1)
    se = run_sitl(short, e, hosts=2)
    batch.run(sc, d)
    return sc, (a, sa), (b, sb), (c, sc_), (e, se), d


def _log(out, until_s=None):
    t = pq.read_table(out / "trajectory.parquet")
    if until_s is not None:
        t = t.filter(pc.less_equal(t.column("t"), until_s + 1e-9))
    return t


def test_the_same_swarm_split_over_1_2_or_3_hosts_flies_bit_identical(runs):
    """Every aircraft decides from its own telemetry and the tick-k states of the aircraft
    the tick message names, sorted by id, in its own one-aircraft fleet: which host it is
    on plays no part, so the logs are equal, every column, every bit."""
    sc, (a, _), (b, _), (c, _), _, _ = runs
    la = _log(a, SHORT_S)
    assert la.num_rows == sc.n * (int(round(SHORT_S / sc.dt_s)) + 1)
    assert _log(b).equals(la)  # 3 hosts vs 2 hosts
    assert _log(c).equals(la)  # 1 host vs 2 hosts


def test_two_lockstep_runs_give_identical_logs(runs):
    sc, (a, _), _, _, (e, _), _ = runs
    assert _log(e).equals(_log(a, SHORT_S))


def test_no_tick_was_decided_without_its_states(runs):
    sc, *rest = runs
    for out, s in rest[:4]:
        st = s["sitl"]
        assert st["late_ticks"] == 0 and st["stale_telemetry"] == 0
        assert st["hosts_reporting"] == s["hosts"]
        assert st["deliveries_per_message"] == pytest.approx(sc.n - 1, rel=0.02)  # all-to-all
        assert 0 < st["latency_median_ms"] <= st["latency_p99_ms"] < 5000


def test_two_and_three_host_runs_fly_the_whole_swarm(runs):
    sc, (a, sa), (b, sb), *_ = runs
    for out, s, dur in ((a, sa, DURATION_S), (b, sb, SHORT_S)):
        g = load_grid(out / "trajectory.parquet")
        assert s["lost_hosts"] == [] and s["separation_violations"] == 0
        assert g["active"].all() and len(g.t) == int(round(dur / sc.dt_s)) + 1
        x, y = g["x"], g["y"]
        for k in range(len(g.t)):
            dd = np.hypot(x[k][:, None] - x[k][None, :], y[k][:, None] - y[k][None, :])
            np.fill_diagonal(dd, np.inf)
            assert dd.min() > sc.groups[0].r


def test_sitl_flight_is_safe_and_matches_batch(runs):
    sc, (a, sa), *_, d = runs
    g, gd = load_grid(a / "trajectory.parquet"), load_grid(d / "trajectory.parquet")
    assert np.abs(g["bank"]).max() <= sc.aircraft.bank_limit_rad
    # batch and SITL differ only by what crosses the wires: MAVLink telemetry (1e-7 deg,
    # cm/s) and f32 neighbour states; the swarm law amplifies small differences through
    # the overtakes (measured: README)
    diff = np.hypot(g["x"] - gd["x"], g["y"] - gd["y"])
    assert diff[g.t <= 5.0].max() < 0.5
    assert diff.max() < 6.0
    assert sa["separation_violations"] == 0


@pytest.mark.parametrize("name", ["fw_counter_rotating", "fw_mother_ship"])
def test_the_decision_is_the_swarm_law_and_ignores_arrival_order(name):
    """decide_companion gives aircraft i what GuidanceCore.decide gives it for the whole
    swarm, from the same states (group relations, U-turn guard and all); shuffling the
    neighbour states changes no bit."""
    from comms.neighbour_msg import NeighbourState
    from shoal.swarm import core_from_scenario, initial_states, spec_from_scenario

    sc = scenario.load(f"scenarios/{name}.toml")
    sp = spec_from_scenario(sc)
    core = core_from_scenario(sc, sp)
    cr = scenario.load("scenarios/fw_counter_rotating.toml")  # a start with everyone flying
    cr_sp = spec_from_scenario(cr)
    pos, head, act, _ = initial_states(cr, cr_sp, core_from_scenario(cr, cr_sp).path)
    assert len(pos) == sp.n
    rng = np.random.default_rng(4)
    w = rng.uniform(-0.1, 0.1, sp.n)
    # states as they go on the wire (f32) so both sides see the same numbers
    f = lambda v: float(np.float32(v))  # noqa: E731
    nb = [NeighbourState(j, int(sp.group[j]), 7, 0.7, f(pos[j, 0]), f(pos[j, 1]), 100.0, f(head[j]),
                         f(sp.airspeed_m_s[j]), f(w[j]), f(sp.airspeed_m_s[j])) for j in range(sp.n)]
    P = np.array([(s.x_m, s.y_m) for s in nb])
    C = np.array([s.course_rad for s in nb])
    S = np.array([s.ground_speed_m_s for s in nb])
    W = np.array([s.omega_rad_s for s in nb])
    V = S[:, None] * np.stack((np.cos(C), np.sin(C)), -1)
    full = core.decide(P, V, C, S, np.ones(sp.n, bool), W)
    assert full.n_active.sum() > 0  # some constraints are active at this start
    for aid in range(sp.n):
        s = nb[aid]
        own = OwnState(s.x_m, s.y_m, 100.0, s.course_rad, s.ground_speed_m_s, s.airspeed_m_s, 0.0, 0.0, 0.0,
                       s.omega_rad_s)
        others = [x for x in nb if x.aircraft_id != aid]
        d = decide_companion(core, aid, own, others)
        assert d.omega == pytest.approx(full.omega[aid], abs=1e-12)
        assert d.n_constraints == full.n_active[aid]
        random.Random(aid).shuffle(others)
        assert decide_companion(core, aid, own, others) == d
    # parked neighbours are not neighbours, unless launched at this tick
    from dataclasses import replace

    parked = [replace(x, parked=True) if x.aircraft_id != 1 else x for x in nb[1:]]
    own0 = OwnState(nb[0].x_m, nb[0].y_m, 100.0, nb[0].course_rad, nb[0].ground_speed_m_s, 20.0, 0.0, 0.0,
                    0.0, 0.0)
    alone = decide_companion(core, 0, own0, [nb[1]])
    assert decide_companion(core, 0, own0, parked) == alone


@pytest.fixture(scope="module")
def mother_ship(tmp_path_factory):
    sc = scenario.load("scenarios/fw_mother_ship.toml").with_duration(MS_DURATION_S)
    a, d = tmp_path_factory.mktemp("ms_sitl"), tmp_path_factory.mktemp("ms_batch")
    s = run_sitl(sc, a, hosts=2)
    batch.run(sc, d)
    return sc, a, s, d


def test_mother_ship_launches_in_sitl_as_in_batch(mother_ship):
    """The launcher runs the ship on the states the hosts report and puts the launches in
    the tick message; the hosts launch their aircraft there. Same launches as batch (tick
    for tick), no pair of launched aircraft closer than r (recomputed from the merged
    log), positions within the documented tolerance of batch."""
    sc, a, s, d = mother_ship
    g, gd = load_grid(a / "trajectory.parquet"), load_grid(d / "trajectory.parquet")
    assert s["lost_hosts"] == [] and s["sitl"]["late_ticks"] == 0
    assert np.array_equal(g["active"], gd["active"])  # every launch at the same tick
    launched = g["active"][-1].sum()
    assert launched >= 10 and s["n_launched"] == launched == len(s["launches"])
    r = sc.groups[0].r
    x, y, act = g["x"], g["y"], g["active"]
    for k in range(len(g.t)):
        idx = np.flatnonzero(act[k])
        if idx.size < 2:
            continue
        dd = np.hypot(x[k][idx, None] - x[k][None, idx], y[k][idx, None] - y[k][None, idx])
        np.fill_diagonal(dd, np.inf)
        assert dd.min() > r
    assert s["separation_violations"] == 0
    # parked aircraft ride the ship: inactive, logged without a position (null: docs/log_format.md)
    waiting = ~act
    assert waiting.any() and np.isnan(x[waiting]).all() and np.isnan(y[waiting]).all()
    diff = np.where(act, np.hypot(x - gd["x"], y - gd["y"]), 0.0)
    assert diff.max() < MS_TOLERANCE_M


def test_spatially_keyed_exchange_flies_the_same_swarm_with_fewer_deliveries(runs, tmp_path):
    """Cells of the sensing range: each companion subscribes to its 3 x 3 cells and waits
    only for the aircraft the tick message puts there; those are all it can need, so
    the flight equals the all-to-all one (bit for bit) with fewer deliveries."""
    sc, (a, sa), *_ = runs
    s = run_sitl(sc.with_duration(SHORT_S), tmp_path, hosts=2, exchange="spatial")
    assert s["sitl"]["exchange"] == "spatial" and s["sitl"]["late_ticks"] == 0
    assert s["sitl"]["deliveries_per_message"] < 0.8 * sa["sitl"]["deliveries_per_message"]
    assert _log(tmp_path).equals(_log(a, SHORT_S))
    with pytest.raises(ShoalError, match="sensing range"):
        run_sitl(sc, tmp_path, exchange="spatial", cell_m=10.0)


def test_a_killed_host_is_reported_and_the_rest_fly_on(tmp_path):
    sc = scenario.load("scenarios/fw_counter_rotating.toml").with_duration(10.0)
    killed = {}

    def kill_at_tick_40(k, procs):
        if k == 40 and not killed:
            os.kill(procs[1].pid, signal.SIGKILL)
            killed["tick"] = k

    s = run_sitl(sc, tmp_path, hosts=3, on_tick=kill_at_tick_40, tick_timeout_s=30.0)
    assert killed and s["lost_hosts"] == ["host1"]
    t = pq.read_table(tmp_path / "trajectory.parquet")
    ids, ts = t.column("id").to_numpy(), t.column("t").to_numpy()
    n_ticks = int(round(10.0 / sc.dt_s)) + 1
    host1 = set(np.array_split(np.arange(sc.n), 3)[1].tolist())
    for aid in range(sc.n):
        rows = int(np.sum(ids == aid))
        if aid in host1:
            assert 35 <= rows <= 41  # logged up to its death, nothing it finished is lost
        else:
            assert rows == n_ticks  # everyone else flew the whole run
    assert ts.max() == pytest.approx(10.0)


def test_sitl_refuses_what_it_cannot_fly(tmp_path):
    with pytest.raises(ShoalError, match="backend = 'jsbsim'"):
        run_sitl(scenario.load("scenarios/pair_overtaking.toml"), tmp_path)
    with pytest.raises(ShoalError, match="exchange"):
        run_sitl(scenario.load("scenarios/fw_mother_ship.toml"), tmp_path, exchange="gossip")


def test_cli_mode_sitl(tmp_path, capsys):
    rc = cli.main(["run", "scenarios/fw_counter_rotating.toml", "--out", str(tmp_path), "--mode", "sitl",
                   "--hosts", "2", "--duration", "3", "--quiet"])
    assert rc == 0 and (tmp_path / "trajectory.parquet").exists()
    assert "min_separation" in capsys.readouterr().out


def test_realtime_clock_paces_the_flight(tmp_path):
    import time

    sc = scenario.load("scenarios/fw_counter_rotating.toml").with_duration(3.0)
    seen = {}

    def stamp(k, procs):
        seen.setdefault("first", time.perf_counter())
        seen["last"], seen["k"] = time.perf_counter(), k

    s = run_sitl(sc, tmp_path, hosts=2, realtime=True, on_tick=stamp)
    assert s["clock"] == "realtime" and s["lost_hosts"] == []
    # tick k is released no earlier than k dt after tick 0 was, and on_tick(0) runs before
    # that release: ticks 0 and 30 are stamped at least 3 s apart, with no tolerance needed
    assert seen["k"] == 30
    assert seen["last"] - seen["first"] >= 3.0
    assert s["separation_violations"] == 0
