"""The two 50-aircraft fixed-wing scenarios, flown with ``shoal run`` on JSBSim.

Each scenario runs once for this module (module-scoped fixture) and every test reads
the written trajectory.parquet itself: distances, bank, altitude and frames are
recomputed here from the logged columns, never taken from the runner's counters.
"""

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from fdm.geo import GeoOrigin, geodetic_to_enu
from shoal import cli, scenario

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
DESIGN_COLUMNS = {"tick", "t", "id", "group", "x", "y", "course", "heading", "speed", "omega", "omega_ref",
                  "u_safe", "path_error", "active"}
JSBSIM_COLUMNS = {"z", "airspeed", "bank", "bank_cmd", "lat_deg", "lon_deg"}
POSITIONS = {"x", "y", "z", "lat_deg", "lon_deg", "path_error"}  # null on parked (not active) rows

pytestmark = pytest.mark.slow


@dataclass
class Flown:
    sc: scenario.Scenario
    t: np.ndarray  # (T,)
    cols: dict  # name -> (T, N)
    columns: list
    summary: dict

    def __getitem__(self, k):
        return self.cols[k]


@pytest.fixture(scope="module", params=["fw_mother_ship", "fw_counter_rotating"])
def flown(request, tmp_path_factory):
    path = SCENARIOS / f"{request.param}.toml"
    out = tmp_path_factory.mktemp(request.param)
    assert cli.main(["run", str(path), "--out", str(out), "--quiet"]) == 0
    table = pq.read_table(out / "trajectory.parquet")
    raw = {name: table.column(name).to_numpy(zero_copy_only=False) for name in table.column_names}
    n = int(raw["id"].max()) + 1
    order = np.lexsort((raw["id"], raw["t"]))
    assert len(order) % n == 0
    cols = {k: v[order].reshape(-1, n) for k, v in raw.items()}
    assert np.all(cols["id"] == np.arange(n))  # every tick holds every aircraft once
    summary = json.loads((out / "summary.json").read_text())
    return Flown(scenario.load(path), cols["t"][:, 0], cols, table.column_names, summary)


def _pairs(n):
    return np.triu_indices(n, 1)


def test_log_carries_the_design_and_jsbsim_columns(flown):
    assert DESIGN_COLUMNS | JSBSIM_COLUMNS <= set(flown.columns)
    active = flown["active"].astype(bool)
    for k in JSBSIM_COLUMNS | {"x", "y", "course", "heading", "speed", "omega"}:
        assert np.all(np.isfinite(flown[k][active])), k
        if k in POSITIONS:
            assert np.all(np.isnan(flown[k][~active])), k
    assert flown.sc.n == 50 and flown["x"].shape[1] == 50
    assert np.allclose(np.diff(flown.t), flown.sc.dt_s * flown.sc.log_every)


def test_every_aircraft_joins_the_swarm(flown):
    active = flown["active"].astype(bool)
    assert active[-1].all()
    # once in the swarm, always in it
    assert not np.any(active[:-1] & ~active[1:])


def test_no_two_aircraft_ever_closer_than_r(flown):
    """Every pair of active aircraft at every logged tick, and between ticks along the
    straight segment joining consecutive positions (the closest approach of linear
    relative motion), stays at least r apart."""
    r = min(g.r for g in flown.sc.groups)
    x, y = flown["x"], flown["y"]
    active = flown["active"].astype(bool)
    i, j = _pairs(x.shape[1])
    min_tick = np.inf
    min_between = np.inf
    for s in range(0, len(flown.t) - 1, 500):
        e = min(s + 501, len(flown.t))
        dx = x[s:e, i] - x[s:e, j]
        dy = y[s:e, i] - y[s:e, j]
        both = active[s:e, i] & active[s:e, j]
        d = np.where(both, np.hypot(dx, dy), np.inf)
        min_tick = min(min_tick, d.min())
        # segment from tick k to k+1 (both ends active): p(u) = p0 + u (p1 - p0), u in [0, 1]
        ok = both[:-1] & both[1:]
        px, py = dx[:-1], dy[:-1]
        qx, qy = dx[1:] - px, dy[1:] - py
        qq = qx * qx + qy * qy
        u = np.clip(-(px * qx + py * qy) / np.where(qq > 0, qq, 1.0), 0.0, 1.0)
        dm = np.hypot(px + u * qx, py + u * qy)
        min_between = min(min_between, np.where(ok, dm, np.inf).min())
    assert min_tick >= r, f"closest pair {min_tick:.2f} m < r = {r} m"
    assert min_between >= r, f"closest approach between ticks {min_between:.2f} m < r = {r} m"
    # the runner's own summary agrees with the log (and is not what this test relies on)
    assert flown.summary["min_separation"] == pytest.approx(min_tick, rel=1e-9)
    assert flown.summary["separation_violations"] == 0


def test_bank_stays_within_its_limit(flown):
    ac = flown.sc.aircraft
    active = flown["active"].astype(bool)
    bank = np.abs(flown["bank"][active])
    cmd = np.abs(flown["bank_cmd"][active])
    assert bank.max() <= ac.bank_limit_rad, f"max |bank| {math.degrees(bank.max()):.2f} deg"
    assert cmd.max() <= ac.bank_cmd_limit_rad + 1e-12
    assert cmd.max() == pytest.approx(ac.bank_cmd_limit_rad)  # the limit is actually reached
    assert flown.summary["bank_within_limit"] is True


def test_constant_airspeed_and_common_altitude(flown):
    ac = flown.sc.aircraft
    active = flown["active"].astype(bool)
    speeds = np.concatenate([g.speeds for g in flown.sc.groups])
    z = flown["z"][active]
    assert np.abs(z - ac.altitude_m).max() < 5.0  # z is up, metres above the origin
    v_err = np.abs(flown["airspeed"] - speeds[None, :])[active]
    assert v_err.max() < 2.0
    assert np.median(v_err) < 0.2
    # still air: the ground speed is the airspeed
    assert np.abs(flown["speed"] - flown["airspeed"])[active].max() < 0.5


def test_lat_lon_are_the_enu_position(flown):
    ac = flown.sc.aircraft
    origin = GeoOrigin(ac.origin_lat_deg, ac.origin_lon_deg, ac.origin_h_m)
    a = flown["active"].astype(bool)
    e, n, u = geodetic_to_enu(flown["lat_deg"][a], flown["lon_deg"][a], flown["z"][a] + ac.origin_h_m, origin)
    assert np.abs(e - flown["x"][a]).max() < 0.01
    assert np.abs(n - flown["y"][a]).max() < 0.01
    assert 45.0 < flown["lat_deg"][a].min() and flown["lat_deg"][a].max() < 49.0  # a few hundred m around 47 N


def test_course_is_the_ground_track_and_bank_sign_turns_right(flown):
    """course = course over ground (ENU, counter-clockwise from east); a right bank
    (positive) turns the aircraft clockwise (course decreasing)."""
    active = flown["active"].astype(bool)
    both = active[:-1] & active[1:]
    dx, dy = np.diff(flown["x"], axis=0), np.diff(flown["y"], axis=0)
    track = np.arctan2(dy, dx)
    mid = flown["course"][:-1] + 0.5 * np.angle(np.exp(1j * np.diff(flown["course"], axis=0)))
    err = np.angle(np.exp(1j * (track - mid)))[both]
    assert np.abs(err).max() < math.radians(2.0)
    rate = np.angle(np.exp(1j * np.diff(flown["course"], axis=0))) / np.diff(flown.t)[:, None]
    bank = flown["bank"][:-1]
    steady = both & (np.abs(bank) > math.radians(10.0)) & (np.abs(np.diff(flown["bank"], axis=0)) < 0.01)
    assert steady.sum() > 100
    assert np.mean(np.sign(rate[steady]) == -np.sign(bank[steady])) > 0.99


def test_swarm_settles_around_the_path(flown):
    """Mother ship: most aircraft end on the path, the overtaking ones just outside it.
    Counter-rotating: the reds fly on the path, the blues in a ring outside them (the
    seed's 'dynamic boundary'). Bands are documented in the scenario files."""
    sc = flown.sc
    final = flown.t >= flown.t[-1] - sc.final_window_s
    phi = flown["path_error"][final]
    assert np.abs(phi).max() <= sc.max_path_error
    group = flown["group"][0]
    if sc.name == "fw-mother-ship":
        assert np.median(np.abs(phi)) < 0.3
    else:
        red, blue = phi[:, group == "red"], phi[:, group == "blue"]
        assert np.median(np.abs(red)) < 0.2 and np.abs(red).max() < 1.0
        assert np.median(blue) > np.median(red) + 0.5
        assert np.percentile(blue, 10) > 0.0  # blues outside the path, bar a few
