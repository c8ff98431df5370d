"""The batch runner's compiled fixed-wing tick (shoal.fast_tick) against its general path.

Each case runs the same JSBSim scenario twice, with ``fast_tick`` on and off, and asserts
that every column of both logs is equal bit for bit, and that the fast tick really took
the ticks it should (counted in the summary) and that the run without it took none."""


import numpy as np
import pyarrow.parquet as pq
import pytest

from shoal import batch, scenario
from shoal.fast_tick import TRAJECTORY_BLOCK, FastTick
from tests.fw_support import fw_mother_ship


def _band(n=8, lead_s=0.0, constraint_log="overtaking", log_every=1, duration_s=40.0, wind=None):
    doc = {
        "scenario": {"name": "fast-tick", "backend": "jsbsim", "duration_s": duration_s, "dt_s": 0.1,
                     "settle_s": duration_s, "constraint_log": constraint_log, "log_every": log_every},
        "aircraft": {"altitude_m": 100.0, "bank_limit_deg": 45.0, "bank_cmd_margin_deg": 2.0,
                     "fdm_rate_hz": 120.0, "controller_rate_hz": 40.0, "r_margin_m": 6.0},
        "path": {"kind": "ellipse", "a": 250.0, "b": 160.0, "rotation_rad": -0.7},
        "guidance": {"ke": 1.0, "kd": 1.0, "sensing_range": 150.0, "verlet_skin": 30.0, "lg_guard": 5.0,
                     "lead_s": lead_s},
        "speeds": {"linspace": [14.0, 26.0], "shuffle_seed": 5},
        "group": [{"name": "swarm", "count": n, "r": 12.0, "d": 0.6, "gamma": 7e-5,
                   "init": {"kind": "band", "level_min": -0.2, "level_max": 0.6, "seed": 3, "clearance_r": 2.0}}],
    }
    if wind is not None:
        doc["aircraft"]["wind_enu_m_s"] = wind
    return scenario.parse(doc, "<test fast tick>")


def _small_mother_ship():
    """fw_mother_ship.toml with 6 aircraft: launches (general path) then the swarm (fast)."""
    return fw_mother_ship(6, 60.0, "<test fast tick: small mother ship>")


def _core_and_fleet(sc):
    """The guidance core and the JSBSim fleet (adapter) of ``sc``, as batch.run makes them."""
    from shoal.fleets import make_fleet
    from shoal.swarm import core_from_scenario, initial_states, spec_from_scenario

    spec = spec_from_scenario(sc)
    core = core_from_scenario(sc, spec)
    pos, heading, active, _ = initial_states(sc, spec, core.path)
    return core, make_fleet(sc, spec, pos, heading, parked=~active)


def _both(sc, tmp_path):
    fast = batch.run(sc, tmp_path / "fast", write_summary=False, metrics=False)
    slow = batch.run(sc, tmp_path / "general", write_summary=False, metrics=False, fast_tick=False)
    assert slow.summary["fast_ticks"] == 0
    for name in ("trajectory.parquet", "constraints.parquet"):
        if not (tmp_path / "general" / name).exists():
            assert not (tmp_path / "fast" / name).exists()
            continue
        a, b = pq.read_table(tmp_path / "fast" / name), pq.read_table(tmp_path / "general" / name)
        assert a.schema == b.schema and a.num_rows == b.num_rows > 0, name
        for col in a.column_names:
            assert a.column(col).equals(b.column(col)), f"{name}: column {col} differs"
    return fast.summary, tmp_path / "fast"


@pytest.mark.parametrize("kw", [{}, {"lead_s": 0.3, "constraint_log": "all_negative"},
                                {"log_every": 3, "constraint_log": "none"}],
                         ids=["overtaking-log", "lead-all-negative", "every-3rd-no-constraints"])
def test_fast_tick_logs_are_the_general_paths_bit_for_bit(tmp_path, kw):
    sc = _band(**kw)
    s, out = _both(sc, tmp_path)
    assert s["fast_ticks"] == round(sc.duration_s / sc.dt_s) + 1  # every tick: all fly from t = 0
    assert s["neighbour_list_builds"] > 1  # the fast tick rebuilt the Verlet list on the way
    if kw.get("constraint_log", "overtaking") != "none":
        c = pq.read_table(out / "constraints.parquet")
        assert c.num_rows > 0 and np.any(c.column("active").to_numpy())  # the C3BF acted


def test_fast_tick_takes_over_once_the_ship_has_launched_everyone(tmp_path):
    sc = _small_mother_ship()
    s, out = _both(sc, tmp_path)
    n_ticks = round(sc.duration_s / sc.dt_s) + 1
    assert 0 < s["fast_ticks"] < n_ticks  # the launches took the general path, the swarm the fast one
    t = pq.read_table(out / "trajectory.parquet")
    active = t.column("active").to_numpy().reshape(n_ticks, -1)
    first_all = int(np.argmax(active.all(axis=1)))
    assert n_ticks - first_all == s["fast_ticks"]


def test_fast_tick_is_not_built_where_the_general_path_must_run(tmp_path):
    windy = _band(duration_s=2.0, wind=[3.0, 1.0, 0.0])
    assert batch.run(windy, tmp_path / "w", write_summary=False, metrics=False).summary["fast_ticks"] == 0
    counter = scenario.load("scenarios/fw_counter_rotating.toml").with_duration(1.0)
    assert batch.run(counter, tmp_path / "c", write_summary=False, metrics=False).summary["fast_ticks"] == 0
    kinematic = scenario.load("scenarios/pair_overtaking.toml").with_duration(1.0)
    assert batch.run(kinematic, None, write_summary=False).summary["fast_ticks"] == 0


def test_fast_tick_refuses_a_trajectory_block_laid_out_otherwise():
    class Log:
        columns = TRAJECTORY_BLOCK[::-1]
        writer = None

    core, fleet = _core_and_fleet(_band(duration_s=1.0))
    try:
        assert FastTick.build(core, fleet, Log(), None, True, None) is None
        Log.columns = TRAJECTORY_BLOCK
        assert FastTick.build(core, fleet, Log(), None, True, None) is not None
    finally:
        fleet.close()


def test_limit_bank_is_numpys_maximum_then_minimum():
    from shoal.fast_tick import _BANK_CMD, limit_bank

    rng = np.random.default_rng(4)
    x = np.concatenate((rng.normal(0.0, 1.0, 200), [np.nan, 0.0, -0.0, np.inf, -np.inf, 0.75, -0.75]))
    lim = 0.75
    want = np.minimum(np.maximum(x, -lim), lim)
    buf = np.zeros((x.size + 3, len(TRAJECTORY_BLOCK)))
    got = x.copy()
    limit_bank(got, lim, buf, 2)
    np.testing.assert_array_equal(got, want)  # NaN where NaN
    assert np.array_equal(np.signbit(got), np.signbit(want))
    np.testing.assert_array_equal(buf[2:2 + x.size, _BANK_CMD], want)
    assert not buf[:2].any() and not buf[2 + x.size:].any()
    assert not np.delete(buf[2:2 + x.size], _BANK_CMD, axis=1).any()  # only the bank_cmd column
    quiet = x.copy()
    limit_bank(quiet, lim, np.empty((0, len(TRAJECTORY_BLOCK))), -1)  # no log this tick
    np.testing.assert_array_equal(quiet, want)


def test_fast_tick_refuses_buffers_too_small_for_the_tick():
    """Compiled code does not check its indices: the kernel checks the room it was given."""
    from shoal.fast_tick import _BANK_CMD, limit_bank

    class Short:  # a writer that reserves one row fewer than asked for
        def reserve(self, n, like):
            m = n - 1
            return {"_f": np.empty((m, len(TRAJECTORY_BLOCK))), "_pos": np.empty((m, 2)), "t": np.empty(m)}, 0

        def commit(self, n):
            raise AssertionError("nothing may be committed")

    class Log:
        columns = TRAJECTORY_BLOCK
        writer = Short()

    core, fleet = _core_and_fleet(_band(duration_s=1.0))
    n = core.spec.n
    try:
        fast = FastTick.build(core, fleet, Log(), None, True, None)
        with pytest.raises(ValueError, match="trajectory buffers have no room"):
            fast(0.0, np.zeros(n), True)
        assert fast.ticks == 0
        assert fast(0.0, np.zeros(n), False).shape == (n,)  # unlogged ticks need no room
    finally:
        fleet.close()
    with pytest.raises(ValueError, match="no room"):
        limit_bank(np.zeros(4), 0.5, np.empty((3, len(TRAJECTORY_BLOCK))), 0)
    assert _BANK_CMD == TRAJECTORY_BLOCK.index("bank_cmd")
