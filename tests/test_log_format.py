"""trajectory.parquet as data tools see it, and docs/log_format.md against the real files.

Two short runs of shipped scenarios: the fixed-wing mother ship (JSBSim, still air, 60 s:
launches, so parked rows, then turns) and the kinematic mother ship (unicycles). The units
in each column's Parquet metadata are checked against the list below and against the
doc's tables; the doc's pandas, polars and DuckDB examples are run on the fixed-wing log
and must give summary.json's min separation."""

import math
import re
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from shoal import batch, scenario

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "log_format.md"

#: every column shoal writes and its unit (written out here, not taken from shoal.log)
UNITS = {
    "tick": "1", "t": "s", "id": "1", "group": "1", "x": "m", "y": "m", "course": "rad", "heading": "rad",
    "speed": "m/s", "omega": "rad/s", "omega_ref": "rad/s", "u_safe": "rad/s", "path_error": "1",
    "active": "1", "n_constraints": "1", "z": "m", "airspeed": "m/s", "bank": "rad", "bank_cmd": "rad",
    "lat_deg": "deg", "lon_deg": "deg", "cmd_latency_s": "s", "cmd_age_s": "s", "nbr_age_max": "s",
    "nbr_lost": "1", "cooperating": "1",
}
#: the C3BF's units from its formulas (guidance/c3bf.py): p in m, v in m/s, so h = p . v + |v| q
#: is m^2/s; Psi = dh/dt + gamma h^3 is m^2/s^2; Lg h^i = c . E v_i multiplies a turn rate
#: (rad/s) into m^2/s^2, so it is m^2/s. phi of the shipped paths ((x/a)^2 + (y/b)^2 - 1, ...)
#: is dimensionless.
CONSTRAINT_UNITS = {"t": "s", "i": "1", "j": "1", "psi": "m^2/s^2", "h": "m^2/s", "lg_i": "m^2/s", "lg_j": "m^2/s",
                    "dist": "m", "in_ni": "1", "active": "1", "guarded": "1", "stage": "1", "assumption": "1"}
POSITIONS = ("x", "y", "z", "lat_deg", "lon_deg", "path_error")


def _run(tmp_path_factory, name, duration_s):
    sc = scenario.load(ROOT / "scenarios" / f"{name}.toml").with_duration(duration_s)
    out = tmp_path_factory.mktemp(name)
    summary = batch.run(sc, out).summary
    return sc, out, summary, pq.read_table(out / "trajectory.parquet")


@pytest.fixture(scope="module")
def fw(tmp_path_factory):
    return _run(tmp_path_factory, "fw_mother_ship", 60.0)


@pytest.fixture(scope="module")
def uni(tmp_path_factory):
    return _run(tmp_path_factory, "mother_ship", 20.0)


def _np(table, name):
    return table.column(name).to_numpy(zero_copy_only=False)


def _units(schema):
    return {f.name: (f.metadata or {}).get(b"unit", b"").decode() for f in schema}


def test_every_column_carries_its_unit_in_the_parquet_metadata(fw, uni):
    sc, out, _, table = fw
    for tab in (table, uni[3]):
        got = _units(tab.schema)
        assert set(got) <= set(UNITS), set(got) - set(UNITS)
        assert got == {k: UNITS[k] for k in got}
        assert all((f.metadata or {}).get(b"description") for f in tab.schema)
    # the fixed-wing log has the JSBSim columns, the kinematic one not
    assert {"z", "lat_deg", "lon_deg"} <= set(table.column_names)
    assert "lat_deg" not in uni[3].column_names and "lat" not in table.column_names
    cons = pq.read_schema(out / "constraints.parquet")
    assert _units(cons) == CONSTRAINT_UNITS


def test_tick_is_an_integer_step_and_t_is_exact(fw, uni):
    for sc, _, _, table in (fw, uni):
        assert table.schema.field("tick").type == pa.int64()
        tick, t, ids = _np(table, "tick"), _np(table, "t"), _np(table, "id")
        for i in (0, sc.n - 1):
            assert np.array_equal(np.diff(tick[ids == i]), np.full((ids == i).sum() - 1, sc.log_every))
        assert tick[0] == 0 and tick[-1] == round(sc.duration_s / sc.dt_s)
        assert np.array_equal(t, np.round(tick * sc.dt_s, 9))
        # t = 4.1 matches exactly: the rows of one tick, one per robot
        at = t == 4.1
        assert at.sum() == sc.n and np.all(tick[at] == round(4.1 / sc.dt_s))


def test_parked_rows_have_null_positions(fw):
    sc, _, summary, table = fw
    active = _np(table, "active")
    assert 0 < (~active).sum() < len(active)  # the run launches aircraft: there are parked rows
    for name in POSITIONS:
        col = table.column(name)
        assert col.null_count == (~active).sum(), name
        assert np.all(np.isfinite(_np(table, name)[active])), name


def test_heading_is_the_airframe_and_course_the_ground_track(fw, uni):
    sc, _, _, table = fw
    a = _np(table, "active")
    dh = np.degrees(np.abs(np.angle(np.exp(1j * (_np(table, "heading") - _np(table, "course"))))))[a]
    bank = np.degrees(np.abs(_np(table, "bank")))[a]
    level, turning = bank < 1.0, bank > 10.0
    assert level.sum() > 1000 and turning.sum() > 200
    # still air: wings level, heading = course within the sideslip left by the roll response;
    # in a turn the model's uncoordinated sideslip shows (measured: median 2.2-2.7 deg, max 6.9)
    assert np.median(dh[level]) < 0.2
    assert 0.5 < np.median(dh[turning]) < 10.0 and dh.max() < 15.0
    # unicycles point where they go
    ut = uni[3]
    assert np.array_equal(_np(ut, "heading"), _np(ut, "course"))


def _naive_min_distance(table):
    """The query a user writes first: every pair of rows at one tick, no filter."""
    tick, x, y = _np(table, "tick"), _np(table, "x"), _np(table, "y")
    best = math.inf
    for k in np.unique(tick):
        m = tick == k
        xs, ys = x[m], y[m]
        d = np.sqrt((xs[:, None] - xs[None, :]) ** 2 + (ys[:, None] - ys[None, :]) ** 2)
        d = d[np.triu_indices(len(xs), 1)]
        d = d[~np.isnan(d)]
        if d.size:
            best = min(best, float(d.min()))
    return best


def test_naive_min_distance_is_the_summary_min_separation(fw, uni):
    for _, _, summary, table in (fw, uni):
        assert _naive_min_distance(table) == pytest.approx(summary["min_separation"], rel=1e-12)


def _doc_tables():
    """{column: unit} of every table row of docs/log_format.md, per section heading."""
    out, section = {}, None
    for line in DOC.read_text().splitlines():
        if line.startswith("## "):
            section = line[3:].strip()
        m = re.match(r"\| `(\w+)` \| (\w+) \| ([^|]+?) \|", line)
        if m and section in ("trajectory.parquet", "constraints.parquet"):
            out.setdefault(section, {})[m.group(1)] = (m.group(2), m.group(3).strip())
    return out


def test_the_doc_lists_every_column_with_its_unit_and_type(fw):
    _, out, _, table = fw
    doc = _doc_tables()
    assert {k: u for k, (_, u) in doc["trajectory.parquet"].items()} == UNITS
    assert {k: u for k, (_, u) in doc["constraints.parquet"].items()} == CONSTRAINT_UNITS
    for section, schema in (("trajectory.parquet", table.schema),
                            ("constraints.parquet", pq.read_schema(out / "constraints.parquet"))):
        for f in schema:
            assert doc[section][f.name][0] == str(f.type), (section, f.name)


def _examples():
    """The doc's pandas, polars and DuckDB examples: the python blocks after each label."""
    text = DOC.read_text()
    found = {}
    for label in ("pandas", "polars", "DuckDB"):
        m = re.search(rf"^{label}:\n\n```python\n(.*?)```", text, re.M | re.S)
        assert m, f"docs/log_format.md has no {label} example"
        found[label] = m.group(1)
    return found


@pytest.mark.parametrize("label", ["pandas", "polars", "DuckDB"])
def test_the_doc_examples_run_on_a_real_log(fw, label):
    sc, out, summary, _ = fw
    code = _examples()[label]
    code, k = re.subn(r'^run = ".*?"', f"run = {str(out)!r}", code, flags=re.M)
    assert k == 1, "the example names its run directory once, as run = \"...\""
    ns: dict = {}
    exec(compile(code, f"docs/log_format.md ({label})", "exec"), ns)
    assert ns["min_separation"] == pytest.approx(summary["min_separation"], rel=1e-12)
    assert ns["rows_at_4_1"] == sc.n
