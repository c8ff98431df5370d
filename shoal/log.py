"""Run logs on disk: Parquet files written in row groups as the run goes.

A :class:`TableWriter` buffers rows and flushes a row group every ``flush_rows``
rows; closing it (also on an exception, through ``with``) flushes the rest, so a run
that fails part-way keeps everything logged up to the failure. The file is written under
a temporary name (created new, never through a link: :mod:`shoal.outdir`) and renamed to
its own when closed, so the name only ever holds a complete, readable Parquet file.

trajectory.parquet columns (DESIGN contract): t, id, group, x, y, heading, speed,
omega, omega_ref, u_safe, path_error, active, plus n_constraints (active C3BF
constraints of the robot); JSBSim runs add z, airspeed, bank, bank_cmd, lat, lon; MAVLink-in-the-loop runs add
cmd_latency_s (wall-clock, guidance decision to autopilot receipt) and cmd_age_s; runs
through the modelled neighbour exchange ([faults] / [stale]) add nbr_age_max (age of the
oldest neighbour state the aircraft holds, s), nbr_lost (neighbours it holds as lost) and
cooperating (false once the aircraft's autopilot has fallen back from GUIDED).

constraints.parquet: one row per logged directed pair (i considers j) with
t, i, j, psi, h, lg_i, lg_j, dist, in_ni, active, guarded, stage (v_hat_j . E v_hat_i),
assumption (p_hat_ij . E v_hat_i).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numba import njit

TRAJECTORY_SCHEMA = pa.schema([
    ("t", pa.float64()), ("id", pa.int32()), ("group", pa.string()),
    ("x", pa.float64()), ("y", pa.float64()), ("heading", pa.float64()),
    ("speed", pa.float64()), ("omega", pa.float64()), ("omega_ref", pa.float64()),
    ("u_safe", pa.float64()), ("path_error", pa.float64()), ("active", pa.bool_()),
    ("n_constraints", pa.int32()),
])

FIXED_WING_FIELDS = [("z", pa.float64()), ("airspeed", pa.float64()), ("bank", pa.float64()),
                     ("bank_cmd", pa.float64()), ("lat", pa.float64()), ("lon", pa.float64())]

CONSTRAINT_SCHEMA = pa.schema([
    ("t", pa.float64()), ("i", pa.int32()), ("j", pa.int32()), ("psi", pa.float64()),
    ("h", pa.float64()), ("lg_i", pa.float64()), ("lg_j", pa.float64()), ("dist", pa.float64()),
    ("in_ni", pa.bool_()), ("active", pa.bool_()), ("guarded", pa.bool_()),
    ("stage", pa.float64()), ("assumption", pa.float64()),
])


# the columns of the block constraint_rows returns (one float64 block: a single array to
# hand back from compiled code; the flags are 0/1, i and j whole numbers, cast at flush)
CONSTRAINT_ROW = ("i", "j", "psi", "h", "lg_i", "lg_j", "dist", "in_ni", "active", "guarded",
                  "course_i", "course_j", "xi", "yi", "xj", "yj")


@njit(cache=True)
def constraint_rows(pair_i, pair_j, terms, flags, course, pos, overtaking_only):
    """One tick's constraints.parquet rows in one pass: the pairs with Psi < 0 (and, with
    ``overtaking_only``, j in N_i), as a (K, 16) block with the columns ``CONSTRAINT_ROW``
    (the two courses and positions give the stage and assumption columns, derived when
    the log is flushed). ``terms``, ``flags``: the swarm law's per-pair blocks
    (guidance.swarm.SwarmStep)."""
    psi, in_ni = terms[7], flags[1]
    count = 0
    for k in range(psi.shape[0]):
        if psi[k] < 0.0 and (in_ni[k] or not overtaking_only):
            count += 1
    out = np.empty((count, 16))
    w = 0
    for k in range(psi.shape[0]):
        if not (psi[k] < 0.0 and (in_ni[k] or not overtaking_only)):
            continue
        i = pair_i[k]
        j = pair_j[k]
        row = out[w]
        # psi, h, lg_i, lg_j, dist are terms rows 7, 2, 4, 5, 6; in N_i, active, guarded flags rows 1-3
        row[0], row[1], row[2], row[3], row[4], row[5], row[6] = i, j, psi[k], terms[2, k], terms[4, k], \
            terms[5, k], terms[6, k]
        row[7], row[8], row[9] = in_ni[k], flags[2, k], flags[3, k]
        row[10], row[11], row[12], row[13], row[14], row[15] = course[i], course[j], pos[i, 0], pos[i, 1], \
            pos[j, 0], pos[j, 1]
        w += 1
    return out


MAVLINK_FIELDS = [("cmd_latency_s", pa.float64()), ("cmd_age_s", pa.float64())]


EXCHANGE_FIELDS = [("nbr_age_max", pa.float64()), ("nbr_lost", pa.int32()), ("cooperating", pa.bool_())]


def trajectory_schema(fixed_wing: bool, mavlink: bool = False, exchange: bool = False) -> pa.Schema:
    schema = TRAJECTORY_SCHEMA
    extra = ((FIXED_WING_FIELDS if fixed_wing else []) + (MAVLINK_FIELDS if mavlink else [])
             + (EXCHANGE_FIELDS if exchange else []))
    for name, typ in extra:
        schema = schema.append(pa.field(name, typ))
    return schema


class TableWriter:
    """Append column dicts of equal-length arrays; flushed to Parquet in row groups.

    A column given as a scalar (a tick's time, say) stands for that value on every row
    of its append. ``derive`` maps column names to functions of the flushed columns
    (a dict of arrays) that compute them at flush time, over many rows at once, rather
    than on every append (the trajectory's path error from the positions, for instance).
    Appended keys outside the schema are buffered for ``derive`` and not written; they
    may have more than one dimension (rows first).

    Every append copies its columns into per-column buffers at once, while the arrays are
    fresh in the caches: gathering a few hundred small arrays per column at flush time
    instead costs a cache miss per array and dominated the cost of a small run's log.
    Every append must give the keys of the first one."""

    def __init__(self, path: str | Path, schema: pa.Schema, flush_rows: int = 200_000,
                 derive: dict | None = None) -> None:
        self.path = Path(path)
        self.schema = schema
        self.flush_rows = int(flush_rows)
        self.derive = dict(derive or {})
        unknown = set(self.derive) - set(schema.names)
        if unknown:
            raise ValueError(f"{self.path.name}: derived columns {sorted(unknown)} are not in the schema")
        self.rows = 0
        self._cols: dict[str, np.ndarray] = {}  # name -> buffer (capacity, ...)
        self._keys = None
        self._fill = 0
        self._cap = 0
        self._reserved = 0  # rows the last reserve() made room for, until its commit()
        # dictionary encoding only where values repeat (names, ids, counts): on float columns
        # it finds nothing to share and costs most of the write
        repeating = [f.name for f in schema if pa.types.is_string(f.type) or pa.types.is_integer(f.type)]
        from shoal.outdir import open_new

        self._file, self._tmp = open_new(self.path)
        try:
            self._writer = pq.ParquetWriter(self._file, schema, compression="zstd", use_dictionary=repeating)
        except BaseException:
            self._file.close()
            self._tmp.unlink(missing_ok=True)
            raise

    def append(self, columns: dict) -> None:
        n = _rows(columns)
        if n == 0:
            return
        cols, start = self.reserve(n, columns)
        end = start + n
        for name, v in columns.items():
            cols[name][start:end] = v
        self.commit(n)

    def reserve(self, n: int, like: dict) -> tuple[dict, int]:
        """Room for ``n`` more rows, for a caller that fills the buffers itself: returns
        (the buffers by column name, the first free row). Rows written from there are
        taken in by :meth:`commit`; any buffer may be replaced by the next reserve or
        append, so take them again each time. ``like`` gives the columns as an append
        would (one row of each suffices): the keys of every append."""
        if like.keys() != self._keys:
            if self._keys is not None:
                raise ValueError(f"{self.path.name}: rows with the columns {sorted(like)}, "
                                 f"the first rows had {sorted(self._keys)}")
            self._keys = set(like)
            self._allocate(like, n)
        if self._fill + n > self._cap:
            self._grow(self._fill + n)
        self._reserved = n
        return self._cols, self._fill

    def commit(self, n: int) -> None:
        """Take in the ``n`` rows written after the last :meth:`reserve` (at most its ``n``)."""
        if not 0 <= n <= self._reserved:
            raise ValueError(f"{self.path.name}: commit of {n} rows, {self._reserved} reserved")
        self._reserved = 0
        end = self._fill + n
        self._fill = end
        if end >= self.flush_rows:
            self.flush()

    def _allocate(self, columns: dict, n: int) -> None:
        fields = {f.name: f.type for f in self.schema}
        self._cap = min(max(4096, n), max(self.flush_rows, n))
        for name, v in columns.items():
            typ = fields.get(name)
            if typ is not None and pa.types.is_string(typ):
                dtype, shape = object, ()
            elif typ is not None and pa.types.is_integer(typ):  # wide: the cast at flush checks the range
                dtype, shape = np.int64, ()
            elif typ is not None:
                dtype, shape = typ.to_pandas_dtype(), ()
            else:  # an extra buffered for derive: as given
                a = np.asarray(v)
                dtype, shape = a.dtype, a.shape[1:]
            self._cols[name] = np.empty((self._cap, *shape), dtype=dtype)

    def _grow(self, need: int) -> None:
        cap = max(need, min(2 * self._cap, max(self.flush_rows, need)))
        for name, buf in self._cols.items():
            new = np.empty((cap, *buf.shape[1:]), dtype=buf.dtype)
            new[:self._fill] = buf[:self._fill]
            self._cols[name] = new
        self._cap = cap

    def flush(self) -> None:
        if not self._fill or self._writer is None:
            return
        cols = {name: buf[:self._fill] for name, buf in self._cols.items()}
        for name, fn in self.derive.items():
            cols[name] = fn(cols)
        self._writer.write_table(pa.table({f.name: pa.array(cols[f.name], type=f.type) for f in self.schema},
                                          schema=self.schema))
        # the buffers are reused: write_table has written them out (a string column's
        # buffer holds references only, released with the next rows)
        self.rows += self._fill
        self._fill = 0

    def close(self) -> None:
        if self._writer is not None:
            from shoal.outdir import commit

            try:
                self.flush()
            finally:
                try:
                    self._writer.close()
                    self._file.close()
                    commit(self._tmp, self.path)  # complete: in place under its own name
                finally:
                    self._writer = None
                    self._cols = {}

    def __enter__(self) -> "TableWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _rows(columns: dict) -> int:
    """The row count of an append: the length of its first array column."""
    for v in columns.values():
        if type(v) is np.ndarray:  # the usual case, without np.ndim's dispatch
            if v.ndim:
                return v.shape[0]
        elif np.ndim(v):
            return len(v)
    raise ValueError(f"an append needs at least one array column, got {sorted(columns)}")


def read_table(path: str | Path) -> dict[str, np.ndarray]:
    """Read a Parquet log into a dict of numpy arrays (strings as object arrays)."""
    t = pq.read_table(path)
    return {name: t.column(name).to_numpy(zero_copy_only=False) for name in t.column_names}
