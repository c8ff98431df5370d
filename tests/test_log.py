"""shoal.log.TableWriter: what goes in comes out, in row groups, with derived columns."""

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from shoal.log import TableWriter

SCHEMA = pa.schema([("t", pa.float64()), ("id", pa.int32()), ("name", pa.string()), ("v", pa.float64()),
                    ("ok", pa.bool_()), ("norm", pa.float64())])


def _appends(rng, ticks, n):
    for k in range(ticks):
        yield {"t": 0.1 * k, "id": np.arange(n), "name": np.array([f"a{i}" for i in range(n)], dtype=object),
               "v": rng.normal(size=n), "ok": rng.random(n) < 0.5, "_p": rng.normal(size=(n, 2))}


@pytest.mark.parametrize("flush_rows", [7, 1000, 200_000])
def test_appended_rows_come_back_in_order_with_derived_columns(tmp_path, flush_rows):
    """Scalar columns repeat over their append, 2-D extras feed ``derive`` and are not
    written, the buffers grow past their first size (5000 rows > 4096) and row groups of
    ``flush_rows`` split nothing."""
    rng = np.random.default_rng(1)
    sent = list(_appends(rng, 500, 10))
    path = tmp_path / "x.parquet"
    with TableWriter(path, SCHEMA, flush_rows=flush_rows,
                     derive={"norm": lambda c: np.hypot(c["_p"][:, 0], c["_p"][:, 1])}) as w:
        for cols in sent:
            w.append(cols)
    got = pq.read_table(path)
    assert got.schema == SCHEMA and got.num_rows == 5000 == w.rows
    np.testing.assert_array_equal(got.column("t").to_numpy(), np.repeat([c["t"] for c in sent], 10))
    np.testing.assert_array_equal(got.column("id").to_numpy(), np.tile(np.arange(10), 500))
    assert got.column("name").to_pylist()[:3] == ["a0", "a1", "a2"]
    np.testing.assert_array_equal(got.column("v").to_numpy(), np.concatenate([c["v"] for c in sent]))
    np.testing.assert_array_equal(got.column("ok").to_numpy(), np.concatenate([c["ok"] for c in sent]))
    p = np.concatenate([c["_p"] for c in sent])
    np.testing.assert_array_equal(got.column("norm").to_numpy(), np.hypot(p[:, 0], p[:, 1]))
    if flush_rows == 7:
        assert pq.ParquetFile(path).num_row_groups == 500  # a flush whenever 7 rows are buffered


def test_an_append_must_give_the_first_appends_columns(tmp_path):
    rng = np.random.default_rng(2)
    first, second = list(_appends(rng, 2, 3))
    del second["ok"]
    with TableWriter(tmp_path / "x.parquet", SCHEMA, derive={"norm": lambda c: c["_p"][:, 0]}) as w:
        w.append(first)
        with pytest.raises(ValueError, match="columns"):
            w.append(second)
    assert pq.read_table(tmp_path / "x.parquet").num_rows == 3  # what was appended is kept


def test_an_id_too_large_for_its_column_is_an_error_not_a_wrap(tmp_path):
    w = TableWriter(tmp_path / "x.parquet", SCHEMA, derive={"norm": lambda c: c["v"]})
    w.append({"t": 0.0, "id": np.array([2**40]), "name": np.array(["a"], dtype=object), "v": np.zeros(1),
              "ok": np.ones(1, bool)})
    with pytest.raises(pa.ArrowInvalid):
        w.close()


def test_reserve_and_commit_for_callers_that_fill_the_buffers(tmp_path):
    """What shoal.fast_tick does: rows written into the reserved buffers, fewer committed
    than reserved, mixed with appends; commits beyond the reservation and other keys refused."""
    schema = pa.schema([("t", pa.float64()), ("v", pa.float64())])
    w = TableWriter(tmp_path / "r.parquet", schema, flush_rows=5)
    like = {"v": np.empty(1), "t": 0.0}
    bufs, row = w.reserve(3, like)
    assert row == 0
    bufs["v"][0:3] = [1.0, 2.0, 3.0]
    bufs["t"][0:3] = 0.5
    w.commit(2)  # fewer rows than reserved: the third is not taken
    w.append({"v": np.array([4.0, 5.0, 6.0, 7.0]), "t": 1.0})  # 6 rows: a row group is flushed
    bufs, row = w.reserve(1, like)
    assert row == 0
    with pytest.raises(ValueError, match="commit of 5 rows"):
        w.commit(5)
    with pytest.raises(ValueError, match="the first rows had"):
        w.reserve(1, {"v": np.empty(1)})
    w.close()
    got = pq.read_table(tmp_path / "r.parquet")
    np.testing.assert_array_equal(got.column("v").to_numpy(), [1.0, 2.0, 4.0, 5.0, 6.0, 7.0])
    np.testing.assert_array_equal(got.column("t").to_numpy(), [0.5, 0.5, 1.0, 1.0, 1.0, 1.0])


@pytest.mark.parametrize("typ", [pa.float64(), pa.int32(), pa.int64(), pa.bool_(), pa.string()])
@pytest.mark.parametrize("n", [0, 1, 7, 8, 9, 1000])
def test_columns_built_from_buffers_equal_pyarrows_own(typ, n):
    """arrow_array (which spares every run pandas' import) equals pa.array, nulls included."""
    from shoal.log import arrow_array

    rng = np.random.default_rng(n)
    for mask in (None, rng.random(n) < 0.3, np.ones(n, bool)):
        if pa.types.is_string(typ):
            v = np.array([str(rng.choice(["a", "mother", "bé", ""])) for _ in range(n)], dtype=object)
        elif pa.types.is_boolean(typ):
            v = rng.random(n) < 0.5
        elif pa.types.is_floating(typ):
            v = np.where(rng.random(n) < 0.1, np.nan, rng.normal(size=n))
        else:
            v = rng.integers(-2**31, 2**31, n)
        got = arrow_array("c", v, typ, mask)
        got.validate(full=True)
        want = pa.array(v, type=typ, mask=mask)

        def cells(a):  # NaN is a value, not a null, and equal to itself here
            return ["nan" if isinstance(x, float) and x != x else x for x in a.to_pylist()]

        assert got.type == want.type and got.null_count == want.null_count and cells(got) == cells(want)


def test_writing_and_reading_a_log_does_not_import_pandas(tmp_path):
    import subprocess
    import sys

    code = ("import sys, numpy as np\n"
            "from tests.test_log import SCHEMA\n"
            "from shoal.log import TableWriter\n"
            "w = TableWriter(sys.argv[1], SCHEMA, derive={'norm': lambda c: c['v']})\n"
            "w.append({'t': 0.0, 'id': np.arange(3), 'name': np.array(['a', 'b', 'c'], dtype=object),"
            " 'v': np.zeros(3), 'ok': np.ones(3, bool)})\n"
            "w.close()\n"
            "from shoal.log import read_table\n"
            "assert list(read_table(sys.argv[1])['name']) == ['a', 'b', 'c']\n"
            "print('pandas' in sys.modules)\n")
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "x.parquet")], cwd=root, text=True,
                         capture_output=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
    assert pq.read_table(tmp_path / "x.parquet").num_rows == 3


def test_columns_read_from_buffers_equal_pyarrows_to_numpy():
    """read_table's numpy_column equals to_numpy over several chunks, with
    nulls in float, integer, boolean and string columns and sliced chunks."""
    from shoal.log import numpy_column

    rng = np.random.default_rng(3)
    chunks = []
    for n in (5, 17, 64):
        m = rng.random(n) < 0.3
        chunks.append(pa.table({
            "f": pa.array(rng.normal(size=n), mask=m), "i": pa.array(rng.integers(0, 9, n), type=pa.int32(), mask=m),
            "i_full": pa.array(rng.integers(0, 9, n)), "b": pa.array(rng.random(n) < 0.5),
            "b_null": pa.array(rng.random(n) < 0.5, mask=m), "s": pa.array([f"g{k}" for k in range(n)], mask=m)}))
    t = pa.concat_tables(chunks)
    assert t.column("f").num_chunks == 3
    for name in t.column_names:
        for col in (t.column(name), t.column(name).slice(4, 60)):
            got, want = numpy_column(col), col.to_numpy(zero_copy_only=False)
            assert got.dtype == want.dtype and got.shape == want.shape, name
            if got.dtype.kind == "f":
                assert np.array_equal(got, want, equal_nan=True), name
            else:
                assert list(got) == list(want), name
