"""The .tlogs of a shipped run through pymavlink's own log tools, run as programs.

One `shoal run scenarios/fw_mother_ship.toml --mavlink --tlog --tlog-start ...` of 20 s
(aircraft launched from the ship as it goes), and the same run without --tlog: recording
must not change what guidance decides. mavsummarize.py, mavflighttime.py, mavtogpx.py and
mavparms.py (installed by pymavlink next to the interpreter) read the tlogs; their output
is checked against the run's own trajectory.parquet."""

import math
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from pymavlink import mavutil

from shoal import batch, cli, scenario
from shoal.mavlink_loop import MavlinkOptions

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "fw_mother_ship.toml"
DURATION_S = 20.0
START = "2026-05-01T12:00:00Z"
START_UNIX_S = datetime(2026, 5, 1, 12, tzinfo=timezone.utc).timestamp()
EARTH_R_M = 6378100.0  # pymavlink.mavextra.distance_two's radius


def _tool(name: str) -> Path:
    """A pymavlink tool script: installed next to the interpreter (a venv's bin/), or on PATH."""
    here = Path(sys.executable).parent / name
    if here.exists():
        return here
    found = shutil.which(name)
    assert found, f"pymavlink's {name} is neither next to {sys.executable} nor on PATH"
    return Path(found)


def _run_tool(name: str, *args, cwd=None) -> str:
    env = dict(os.environ, TZ="UTC")  # the tools print local time
    p = subprocess.run([sys.executable, str(_tool(name)), *map(str, args)], capture_output=True, text=True,
                       timeout=120, env=env, cwd=cwd)
    assert p.returncode == 0, f"{name}: {p.stderr}"
    return p.stdout


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("tlog")
    assert cli.main(["run", str(SCENARIO), "--mavlink", "--tlog", "--tlog-start", START,
                     "--duration", str(DURATION_S), "--quiet", "--out", str(out)]) == 0
    plain = tmp_path_factory.mktemp("no_tlog")
    sc = scenario.load(SCENARIO).with_duration(DURATION_S)
    batch.run(sc, plain, mavlink=MavlinkOptions())
    table = pq.read_table(out / "trajectory.parquet")
    traj = {n: table.column(n).to_numpy(zero_copy_only=False) for n in table.column_names}
    return sc, out, plain, traj


def _aircraft(traj, i):
    """Rows of aircraft i while flying: t, x, y, lat, lon."""
    m = (traj["id"] == i) & traj["active"]
    return {k: traj[k][m] for k in ("t", "x", "y", "lat_deg", "lon_deg")}


def _picked(sc, traj):
    """Aircraft 0 (flying from t = 0) and the last one launched at least 5 s before the end."""
    first = {i: _aircraft(traj, i)["t"] for i in range(sc.n)}
    late = [i for i, t in first.items() if t.size and t[0] <= DURATION_S - 5.0]
    return [0, max(late, key=lambda i: first[i][0])]


def test_recording_does_not_change_guidance(runs):
    _, out, plain, _ = runs
    a, b = pq.read_table(out / "trajectory.parquet"), pq.read_table(plain / "trajectory.parquet")
    assert a.column_names == b.column_names and a.num_rows == b.num_rows
    for name in a.column_names:
        if name == "cmd_latency_s":  # wall-clock: the one column that differs run to run
            continue
        x, y = (t.column(name).to_numpy(zero_copy_only=False) for t in (a, b))
        same = np.array_equal(x, y) if x.dtype == object else np.array_equal(x, y, equal_nan=True)
        assert same and a.column(name).null_count == b.column(name).null_count, name


def test_tlog_starts_at_the_configured_time_and_carries_the_streams(runs):
    sc, out, _, traj = runs
    for i in _picked(sc, traj):
        launch_s = _aircraft(traj, i)["t"][0]
        m = mavutil.mavlink_connection(str(out / "tlogs" / f"aircraft_{i:03d}.tlog"))
        kinds, first_stamp, offsets, params = {}, None, [], {}
        while (msg := m.recv_match()) is not None:
            kinds[msg.get_type()] = kinds.get(msg.get_type(), 0) + 1
            first_stamp = msg._timestamp if first_stamp is None else first_stamp
            if msg.get_type() == "SYSTEM_TIME":
                offsets.append(msg.time_unix_usec * 1e-6 - msg.time_boot_ms * 1e-3)
            if msg.get_type() == "PARAM_VALUE":
                params[msg.param_id] = (msg.param_index, msg.param_count)
            if msg.get_type() == "HEARTBEAT":  # the vehicle's only (the companion's are left out)
                assert msg.get_srcSystem() == i + 1 and msg.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        assert first_stamp == pytest.approx(START_UNIX_S + launch_s, abs=1e-3)
        for k in ("GPS_RAW_INT", "SYS_STATUS", "SYSTEM_TIME", "STATUSTEXT", "PARAM_VALUE", "HEARTBEAT",
                  "GLOBAL_POSITION_INT"):
            assert kinds.get(k, 0) > 0, (i, kinds)
        flying_s = DURATION_S - launch_s
        assert kinds["GPS_RAW_INT"] == pytest.approx(2.0 * flying_s, abs=2)
        # the vehicle's UTC clock counts from the same start as the stamps
        assert np.allclose(offsets, START_UNIX_S, atol=2e-3)
        count = {c for _, c in params.values()}
        assert len(count) == 1 and len(params) == count.pop() >= 30  # every parameter, once
    summary = (out / "summary.json").read_text()
    assert f'"tlog_start_unix_s": {START_UNIX_S}' in summary


def _gps_span_s(log: Path) -> tuple[float, float]:
    """Simulated times of the first and last GPS_RAW_INT of a tlog (what the tools measure)."""
    m = mavutil.mavlink_connection(str(log))
    stamps = []
    while (msg := m.recv_match(type="GPS_RAW_INT")) is not None:
        stamps.append(msg._timestamp - START_UNIX_S)
    return stamps[0], stamps[-1]


def _path_length_m(a, span):
    """The logged track's length between the simulated times ``span``."""
    m = (a["t"] >= span[0] - 1e-6) & (a["t"] <= span[1] + 1e-6)
    return float(np.sum(np.hypot(np.diff(a["x"][m]), np.diff(a["y"][m]))))


def test_mavsummarize_finds_the_gps_track_time_and_distance(runs):
    sc, out, _, traj = runs
    for i in _picked(sc, traj):
        a = _aircraft(traj, i)
        log = out / "tlogs" / f"aircraft_{i:03d}.tlog"
        text = _run_tool("mavsummarize.py", log)
        assert "No GPS data found" not in text, text
        started = datetime.fromtimestamp(START_UNIX_S + a["t"][0], timezone.utc).strftime("%Y-%m-%d %H:%M")
        assert f"Log started at about {started}" in text, text
        dist = float(re.search(r"Total distance : ([\d.]+)m", text).group(1))
        # GPS_RAW_INT at 2 Hz: the chords of the track between its first and last fix
        assert dist == pytest.approx(_path_length_m(a, _gps_span_s(log)), rel=0.01), text
        mm, ss = map(int, re.search(r"Total time \(mm:ss\):\s+(\d+):(\d+)", text).groups())
        assert abs(60 * mm + ss - (DURATION_S - a["t"][0])) <= 1.0, text
        assert "Autonomous sections: 1" in text, text  # GUIDED from start to end
        lat0, lon0 = map(float, re.search(r"Travelled from \(([-\d.]+), ([-\d.]+)\)", text).groups())
        assert math.hypot(math.radians(lat0 - a["lat_deg"][0]) * EARTH_R_M,
                          math.radians(lon0 - a["lon_deg"][0]) * EARTH_R_M * math.cos(math.radians(lat0))) < 15.0


def test_mavflighttime_gives_the_flying_time(runs):
    sc, out, _, traj = runs
    for i in _picked(sc, traj):
        a = _aircraft(traj, i)
        log = out / "tlogs" / f"aircraft_{i:03d}.tlog"
        text = _run_tool("mavflighttime.py", log)
        # its rule: in the air while GPS_RAW_INT (3D fix) ground speed > 3 m/s, from its first
        # such fix to its last, each time cut to the whole second
        span = _gps_span_s(log)
        assert a["t"][0] <= span[0] <= a["t"][0] + sc.dt_s + 1e-6 and span[1] > DURATION_S - 0.6
        mm, ss = map(int, re.search(r"Total time in air: (\d+):(\d+)", text).groups())
        assert 60 * mm + ss > 0 and abs(60 * mm + ss - (span[1] - span[0])) <= 1.0, text
        dist = float(re.search(r"Total distance travelled: ([\d.]+) meters", text).group(1))
        assert dist == pytest.approx(_path_length_m(a, span), rel=0.01), text


def test_mavtogpx_writes_the_track(runs, tmp_path):
    sc, out, _, traj = runs
    for i in _picked(sc, traj):
        a = _aircraft(traj, i)
        log = tmp_path / f"aircraft_{i:03d}.tlog"
        shutil.copy(out / "tlogs" / log.name, log)  # the GPX lands next to its log
        text = _run_tool("mavtogpx.py", log)
        n = int(re.search(r"with (\d+) points", text).group(1))
        pts = [(float(p.get("lat")), float(p.get("lon"))) for p in ET.parse(f"{log}.gpx").getroot().iter()
               if p.tag.endswith("trkpt")]
        assert n == len(pts) > 2.0 * (DURATION_S - a["t"][0])
        lat, lon = np.array(pts).T
        # every point lies on the logged track (within the 1e-7 deg quantisation and a tick's travel)
        k = np.cos(np.radians(a["lat_deg"][0])) * EARTH_R_M
        d = np.hypot(np.radians(lat[:, None] - a["lat_deg"][None, :]) * EARTH_R_M,
                     np.radians(lon[:, None] - a["lon_deg"][None, :]) * k).min(axis=1)
        assert d.max() < 0.5, d.max()


def test_mavparms_prints_the_vehicles_parameters(runs):
    sc, out, _, traj = runs
    for i in _picked(sc, traj):
        log = out / "tlogs" / f"aircraft_{i:03d}.tlog"
        text = _run_tool("mavparms.py", log)
        got = dict(line.split() for line in text.splitlines() if line.strip())
        m = mavutil.mavlink_connection(str(log))
        count = m.recv_match(type="PARAM_VALUE").param_count
        assert len(got) == count >= 30
        assert float(got["SYSID_THISMAV"]) == float(got["MAV_SYSID"]) == i + 1
        assert float(got["ROLL_LIMIT_DEG"]) == pytest.approx(math.degrees(sc.aircraft.bank_limit_rad), abs=1e-4)
        assert float(got["SYSID_MYGCS"]) == 255
