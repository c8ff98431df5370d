"""Run logs on disk: Parquet files written in row groups as the run goes.

A :class:`TableWriter` buffers rows and flushes a row group every ``flush_rows``
rows; closing it (also on an exception, through ``with``) flushes the rest, so a run
that fails part-way keeps everything logged up to the failure.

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


# one tick's logged pairs as constraint_rows returns them: float block columns, bool block columns
CONSTRAINT_FLOATS = ("psi", "h", "lg_i", "lg_j", "dist", "course_i", "course_j", "xi", "yi", "xj", "yj")
CONSTRAINT_FLAGS = ("in_ni", "active", "guarded")


@njit(cache=True)
def constraint_rows(pair_i, pair_j, psi, h, lg_i, lg_j, dist, in_ni, active, guarded, course, pos,
                    overtaking_only):
    """One tick's constraints.parquet rows in one pass: the pairs with Psi < 0 (and, with
    ``overtaking_only``, j in N_i), as a float block (K, 11) with the columns
    ``CONSTRAINT_FLOATS`` (the two courses and positions for the stage and assumption
    columns, derived when the log is flushed), a bool block (K, 3) ``CONSTRAINT_FLAGS``
    and (K, 2) int32 (i, j)."""
    count = 0
    for k in range(psi.shape[0]):
        if psi[k] < 0.0 and (in_ni[k] or not overtaking_only):
            count += 1
    f = np.empty((count, 11))
    b = np.empty((count, 3), dtype=np.bool_)
    ij = np.empty((count, 2), dtype=np.int32)
    w = 0
    for k in range(psi.shape[0]):
        if not (psi[k] < 0.0 and (in_ni[k] or not overtaking_only)):
            continue
        i = pair_i[k]
        j = pair_j[k]
        f[w, 0], f[w, 1], f[w, 2], f[w, 3], f[w, 4] = psi[k], h[k], lg_i[k], lg_j[k], dist[k]
        f[w, 5], f[w, 6] = course[i], course[j]
        f[w, 7], f[w, 8], f[w, 9], f[w, 10] = pos[i, 0], pos[i, 1], pos[j, 0], pos[j, 1]
        b[w, 0], b[w, 1], b[w, 2] = in_ni[k], active[k], guarded[k]
        ij[w, 0] = i
        ij[w, 1] = j
        w += 1
    return f, b, ij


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
    than on every append (the trajectory's path error from x and y, for instance).
    Appended keys outside the schema are buffered for ``derive`` and not written."""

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
        self._buf: list[tuple[int, dict]] = []
        self._buffered = 0
        # dictionary encoding only where values repeat (names, ids, counts): on float columns
        # it finds nothing to share and costs most of the write
        repeating = [f.name for f in schema if pa.types.is_string(f.type) or pa.types.is_integer(f.type)]
        self._writer = pq.ParquetWriter(self.path, schema, compression="zstd", use_dictionary=repeating)

    def append(self, columns: dict) -> None:
        n = _rows(columns)
        if n == 0:
            return
        self._buf.append((n, columns))
        self._buffered += n
        if self._buffered >= self.flush_rows:
            self.flush()

    def flush(self) -> None:
        if not self._buf or self._writer is None:
            return
        cols = {}
        strings = {f.name for f in self.schema if pa.types.is_string(f.type)}
        counts = np.array([n for n, _ in self._buf])
        for name, first in self._buf[0][1].items():
            parts = [b[name] for _, b in self._buf]
            if np.ndim(first) == 0:  # a column given as one value per append
                cols[name] = np.repeat(np.array(parts, dtype=object if name in strings else None), counts)
                continue
            if name in strings:
                parts = [np.asarray(p, dtype=object) for p in parts]
            cols[name] = np.concatenate(parts)
        for name, fn in self.derive.items():
            cols[name] = fn(cols)
        self._writer.write_table(pa.table({f.name: pa.array(cols[f.name], type=f.type) for f in self.schema},
                                          schema=self.schema))
        self.rows += self._buffered
        self._buf, self._buffered = [], 0

    def close(self) -> None:
        if self._writer is not None:
            try:
                self.flush()
            finally:
                self._writer.close()
                self._writer = None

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
