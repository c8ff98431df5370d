"""The fixed-wing mother ship with MAVLink in the loop (real UDP sockets on loopback, one
endpoint per aircraft) against the same scenario flown directly; judged from the logs."""

import numpy as np
import pytest
from pymavlink import mavutil

from shoal import batch, scenario
from shoal.analysis import load_grid
from shoal.errors import ShoalError
from shoal.mavlink_loop import MavlinkOptions


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    sc = scenario.load("scenarios/fw_mother_ship.toml")
    d_dir, m_dir = tmp_path_factory.mktemp("direct"), tmp_path_factory.mktemp("mavlink")
    direct = batch.run(sc, d_dir).summary
    mav = batch.run(sc, m_dir, mavlink=MavlinkOptions(tlog=True)).summary
    return sc, (d_dir, direct, load_grid(d_dir / "trajectory.parquet")), \
        (m_dir, mav, load_grid(m_dir / "trajectory.parquet"))


def _closest(g):
    x, y, act = g["x"], g["y"], g["active"].astype(bool)
    best = np.inf
    for k in range(len(g.t)):
        a = np.flatnonzero(act[k])
        if a.size < 2:
            continue
        xa, ya = x[k][a], y[k][a]
        d = np.hypot(xa[:, None] - xa[None, :], ya[:, None] - ya[None, :])
        np.fill_diagonal(d, np.inf)
        best = min(best, d.min())
    return best


def test_same_separation_result_as_direct_flight(runs):
    sc, (_, direct, gd), (_, mav, gm) = runs
    r = sc.groups[0].r
    dd, dm = _closest(gd), _closest(gm)
    assert dd > r and dm > r, (dd, dm)
    assert mav["separation_violations"] == direct["separation_violations"] == 0
    assert gm["active"][-1].all() and mav["mavlink"]["vehicles"] == sc.n
    # guidance saw quantised MAVLink telemetry (1e-7 deg, cm/s), so the flights differ; the
    # closest approaches measured: 14.06 m direct, 16.90 m with MAVLink (r = 12 m)
    assert abs(dm - dd) < 0.5 * r
    assert np.max(np.abs(gm["bank"][gm["active"].astype(bool)])) <= sc.aircraft.bank_limit_rad
    assert mav["mavlink"]["fallbacks"] == 0 and mav["mavlink"]["vehicle_frames_dropped"] == 0


def test_log_records_command_latency(runs):
    sc, _, (_, mav, gm) = runs
    lat = gm["cmd_latency_s"]
    act = gm["active"].astype(bool)
    later = act & (np.cumsum(act, axis=0) > 5)  # a few ticks after each launch
    assert np.isfinite(lat[later]).all()
    assert (lat[later] > 0).all() and np.median(lat[later]) < 0.05
    assert np.allclose(gm["cmd_age_s"][later], 0.0)  # a target goes out every guidance tick
    assert mav["mavlink"]["cmd_latency_p99_s"] >= mav["mavlink"]["cmd_latency_median_s"] > 0


def test_each_link_is_a_tlog_that_mavlink_tools_read(runs):
    sc, _, (m_dir, mav, gm) = runs
    path = m_dir / "tlogs" / "aircraft_007.tlog"
    m = mavutil.mavlink_connection(str(path))
    kinds, rolls = {}, []
    while (msg := m.recv_match()) is not None:
        kinds[msg.get_type()] = kinds.get(msg.get_type(), 0) + 1
        if msg.get_type() == "SET_ATTITUDE_TARGET":
            assert msg.type_mask == 0b11000110 and msg.target_system == 8
            w, x, y, z = msg.q
            rolls.append(np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))
    for k in ("HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "SET_ATTITUDE_TARGET", "COMMAND_ACK"):
        assert kinds.get(k, 0) > 0, kinds
    # the streamed rolls are the logged bank commands of aircraft 7
    logged = gm["bank_cmd"][gm["active"][:, 7].astype(bool), 7]
    assert len(rolls) >= 0.9 * len(logged)
    assert np.allclose(np.sort(rolls)[[0, -1]], np.sort(logged)[[0, -1]], atol=1e-6)


def test_mavlink_needs_the_jsbsim_backend(tmp_path):
    sc = scenario.load("scenarios/pair_overtaking.toml")
    with pytest.raises(ShoalError, match="backend = 'jsbsim'"):
        batch.run(sc, tmp_path, mavlink=MavlinkOptions())
