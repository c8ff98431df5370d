"""Run logs on disk: Parquet files written in row groups as the run goes.

A :class:`TableWriter` buffers rows and flushes a row group every ``flush_rows``
rows; closing it (also on an exception, through ``with``) flushes the rest, so a run
that fails part-way keeps everything logged up to the failure. The file is written under
a temporary name (created new, never through a link: :mod:`shoal.outdir`) and renamed to
its own when closed, so the name only ever holds a complete, readable Parquet file.

trajectory.parquet columns (docs/log_format.md: every column with its unit and frame; the
unit and a description are in each Parquet field's metadata, keys ``unit`` and
``description``, from :data:`COLUMNS`): tick, t, id, group, x, y, course, heading, speed,
omega, omega_ref, u_safe, path_error, active, n_constraints; JSBSim runs add z, airspeed,
bank, bank_cmd, lat_deg, lon_deg; MAVLink-in-the-loop runs add cmd_latency_s (wall-clock,
guidance decision to autopilot receipt) and cmd_age_s; runs through the modelled neighbour
exchange ([faults] / [stale]) add nbr_age_max (age of the oldest neighbour state the
aircraft holds, s), nbr_lost (neighbours it holds as lost) and cooperating (false once the
aircraft's autopilot has fallen back from GUIDED). ``tick`` is the guidance step k and
``t`` = k dt_s rounded to 1e-9 s (so ``t = 4.1`` matches exactly). A robot not in the swarm
(``active`` false: parked aboard the mother ship, or a lost SITL host's) has null
positions (x, y, z, lat_deg, lon_deg) and path_error.

constraints.parquet: one row per logged directed pair (i considers j) with
t, i, j, psi, h, lg_i, lg_j, dist, in_ni, active, guarded, stage (v_hat_j . E v_hat_i),
assumption (p_hat_ij . E v_hat_i).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from guidance.jit import njit

from guidance.kernels import Flag, Term

#: unit and description of every logged column (the Parquet field metadata, keys b"unit"
#: and b"description"; docs/log_format.md). Positions are ENU about the scenario's origin
#: (x east, y north, z up); angles counter-clockwise from east (ENU), radians, unless named.
COLUMNS: dict[str, tuple[str, str]] = {
    "tick": ("1", "guidance step k (t = k dt_s)"),
    "t": ("s", "simulated time k dt_s, rounded to 1e-9 s"),
    "id": ("1", "robot id, 0..N-1"),
    "group": ("1", "the robot's group name"),
    "x": ("m", "position east of the origin (ENU; kinematic runs: the scenario's length unit); null while not active"),
    "y": ("m", "position north of the origin (ENU; kinematic runs: the scenario's length unit); null while not active"),
    "course": ("rad", "course over ground, atan2(v_north, v_east): counter-clockwise from east"),
    "heading": ("rad", "airframe heading (yaw), counter-clockwise from east; the course for a unicycle"),
    "speed": ("m/s", "ground speed"),
    "omega": ("rad/s", "commanded turn rate, counter-clockwise positive"),
    "omega_ref": ("rad/s", "the GVF's turn rate before the safety filter"),
    "u_safe": ("rad/s", "the C3BF safety correction (omega - omega_ref)"),
    "path_error": ("1", "GVF level-set value phi of the position (0 on the path; dimensionless for the shipped paths); null while not active"),
    "active": ("1", "in the swarm (false: parked aboard the mother ship, or a lost host's aircraft)"),
    "n_constraints": ("1", "active C3BF constraints of the robot"),
    "z": ("m", "height above the origin (up); null while not active"),
    "airspeed": ("m/s", "true airspeed"),
    "bank": ("rad", "bank (roll) angle, right wing down positive"),
    "bank_cmd": ("rad", "commanded bank, right wing down positive"),
    "lat_deg": ("deg", "WGS-84 latitude, north positive; null while not active"),
    "lon_deg": ("deg", "WGS-84 longitude, east positive; null while not active"),
    "cmd_latency_s": ("s", "wall-clock time from the guidance decision to the autopilot applying it"),
    "cmd_age_s": ("s", "simulated age of the command the autopilot holds"),
    "nbr_age_max": ("s", "age of the oldest neighbour state the robot holds"),
    "nbr_lost": ("1", "neighbours the robot holds as lost"),
    "cooperating": ("1", "false once the aircraft's autopilot has left GUIDED"),
    # constraints.parquet
    "i": ("1", "robot that considers the constraint"),
    "j": ("1", "its neighbour"),
    "psi": ("m^2/s^2", "C3BF constraint value Psi = Lf h + Lg h^i omega_i + Lg h^j omega_j + gamma h^3 (< 0: active)"),
    "h": ("m^2/s", "C3BF barrier value h = p . v + |v| q"),
    "lg_i": ("m^2/s", "Lg h^i, the barrier's rate per unit turn rate of robot i"),
    "lg_j": ("m^2/s", "Lg h^j, the barrier's rate per unit turn rate of robot j"),
    "dist": ("m", "distance between i and j (kinematic runs: the scenario's length unit)"),
    "in_ni": ("1", "sigma_i Lg h^i > 0: j is in i's overtaking set N_i"),
    "guarded": ("1", "in N_i with Psi < 0 but |Lg h^i| below the guard, hence ignored"),
    "stage": ("1", "v_hat_j . E v_hat_i"),
    "assumption": ("1", "p_hat_ij . E v_hat_i"),
}

#: trajectory columns written as null on rows whose robot is not active (parked, lost)
NULL_WHEN_INACTIVE = ("x", "y", "path_error", "z", "lat_deg", "lon_deg")


#: constraints.parquet's own meaning of a name the trajectory uses too
CONSTRAINT_COLUMNS = {"t": ("s", "simulated time, rounded to 1e-9 s"),
                      "active": ("1", "in N_i, Psi < 0 and not guarded: enforced by the safety filter")}


def _field(name: str, typ: pa.DataType, own: dict | None = None) -> pa.Field:
    unit, desc = (own or {}).get(name) or COLUMNS[name]
    return pa.field(name, typ, metadata={b"unit": unit.encode(), b"description": desc.encode()})


def _schema(fields, own: dict | None = None) -> pa.Schema:
    return pa.schema([_field(n, t, own) for n, t in fields])


TRAJECTORY_SCHEMA = _schema([
    ("tick", pa.int64()), ("t", pa.float64()), ("id", pa.int32()), ("group", pa.string()),
    ("x", pa.float64()), ("y", pa.float64()), ("course", pa.float64()), ("heading", pa.float64()),
    ("speed", pa.float64()), ("omega", pa.float64()), ("omega_ref", pa.float64()),
    ("u_safe", pa.float64()), ("path_error", pa.float64()), ("active", pa.bool_()),
    ("n_constraints", pa.int32()),
])

FIXED_WING_FIELDS = [("z", pa.float64()), ("airspeed", pa.float64()), ("bank", pa.float64()),
                     ("bank_cmd", pa.float64()), ("lat_deg", pa.float64()), ("lon_deg", pa.float64())]

CONSTRAINT_SCHEMA = _schema([
    ("t", pa.float64()), ("i", pa.int32()), ("j", pa.int32()), ("psi", pa.float64()),
    ("h", pa.float64()), ("lg_i", pa.float64()), ("lg_j", pa.float64()), ("dist", pa.float64()),
    ("in_ni", pa.bool_()), ("active", pa.bool_()), ("guarded", pa.bool_()),
    ("stage", pa.float64()), ("assumption", pa.float64()),
], CONSTRAINT_COLUMNS)

#: the resolution ``t`` is rounded to (s): k dt_s in floating point is 4.1000000000000005 at
#: k = 41, dt_s = 0.1; rounded, it is the double nearest 4.1, so ``WHERE t = 4.1`` finds it
T_DECIMALS = 9
T_RESOLUTION_S = 10.0 ** -T_DECIMALS  # 1e-9 s


def tick_columns(dt_s: float) -> dict:
    """``derive`` entries for the ``tick`` and ``t`` columns from the appended times ``t``
    (k dt_s): tick = round(t / dt_s), t rounded to :data:`T_RESOLUTION_S`."""
    dt = float(dt_s)
    return {"tick": lambda c: np.rint(np.asarray(c["t"], dtype=float) / dt).astype(np.int64),
            "t": lambda c: np.round(np.asarray(c["t"], dtype=float), T_DECIMALS)}


def inactive_nulls() -> dict:
    """``nulls`` entries: the position columns and path_error are null where ``active`` is false."""
    return {name: (lambda c: ~np.asarray(c["active"], dtype=bool)) for name in NULL_WHEN_INACTIVE}


# the columns of the block constraint_rows returns (one float64 block: a single array to
# hand back from compiled code; the flags are 0/1, i and j whole numbers, cast at flush)
CONSTRAINT_ROW = ("i", "j", "psi", "h", "lg_i", "lg_j", "dist", "in_ni", "active", "guarded",
                  "course_i", "course_j", "xi", "yi", "xj", "yj")


# the swarm law's block rows constraint_rows reads, as ints for the compiled code
_H, _LG_I, _LG_J, _DIST, _PSI = Term.H.value, Term.LG_I.value, Term.LG_J.value, Term.DIST.value, Term.PSI.value
_IN_NI, _ACTIVE, _GUARDED = Flag.IN_NI.value, Flag.ACTIVE.value, Flag.GUARDED.value


@njit(cache=True)
def constraint_rows(pair_i, pair_j, terms, flags, course, pos, overtaking_only):
    """One tick's constraints.parquet rows in one pass: the pairs with Psi < 0 (and, with
    ``overtaking_only``, j in N_i), as a (K, 16) block with the columns ``CONSTRAINT_ROW``
    (the two courses and positions give the stage and assumption columns, derived when
    the log is flushed). ``terms``, ``flags``: the swarm law's per-pair blocks,
    rows guidance.kernels.Term and Flag (guidance.swarm_law.SwarmStep)."""
    psi, in_ni = terms[_PSI], flags[_IN_NI]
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
        row[0], row[1], row[2], row[3], row[4], row[5], row[6] = i, j, psi[k], terms[_H, k], terms[_LG_I, k], \
            terms[_LG_J, k], terms[_DIST, k]
        row[7], row[8], row[9] = in_ni[k], flags[_ACTIVE, k], flags[_GUARDED, k]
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
        schema = schema.append(_field(name, typ))
    return schema


_NUMPY_TYPE = {pa.int8(): np.int8, pa.int16(): np.int16, pa.int32(): np.int32, pa.int64(): np.int64,
               pa.uint8(): np.uint8, pa.uint16(): np.uint16, pa.uint32(): np.uint32, pa.uint64(): np.uint64,
               pa.float32(): np.float32, pa.float64(): np.float64}


def arrow_array(name: str, values, typ: pa.DataType, mask=None) -> pa.Array:
    """``values`` (one column's buffer) as an Arrow array of ``typ``, null where ``mask``
    is True: equal to ``pa.array(values, type=typ, mask=mask)``, built from the buffers
    here because ``pa.array`` imports pandas whenever it is installed (about 0.4 s of every
    run, benchmarks/bench_cli.py). Integers are range-checked as ``pa.array`` would;
    strings, booleans and numbers are the only types the logs use."""
    values = np.asarray(values)
    n = len(values)
    validity, nulls = None, 0
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        nulls = int(mask.sum())
        if nulls:
            validity = pa.py_buffer(np.packbits(~mask, bitorder="little"))
    if pa.types.is_boolean(typ):
        data = pa.py_buffer(np.packbits(values.astype(bool), bitorder="little"))
        return pa.Array.from_buffers(typ, n, [validity, data], null_count=nulls)
    if pa.types.is_string(typ):
        encoded = [str(v).encode("utf-8") for v in values]
        offsets = np.zeros(n + 1, dtype=np.int32)
        np.cumsum([len(e) for e in encoded], out=offsets[1:])
        return pa.Array.from_buffers(typ, n, [validity, pa.py_buffer(offsets), pa.py_buffer(b"".join(encoded))],
                                     null_count=nulls)
    dtype = _NUMPY_TYPE.get(typ)
    if dtype is None:
        raise TypeError(f"column {name}: no log column has the type {typ}")
    if np.issubdtype(dtype, np.integer) and n:
        live = values[~mask] if nulls else values
        info = np.iinfo(dtype)
        if live.size and (live.min() < info.min or live.max() > info.max):
            raise pa.ArrowInvalid(f"column {name}: values outside {typ}'s range "
                                  f"({live.min()} .. {live.max()})")
    data = np.ascontiguousarray(values, dtype=dtype)
    return pa.Array.from_buffers(typ, n, [validity, pa.py_buffer(data)], null_count=nulls)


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
    Every append must give the keys of the first one. ``nulls`` maps column names to
    functions of the flushed columns giving a boolean mask of the rows written as null
    there (the positions of parked robots, :func:`inactive_nulls`); a column of ``nulls``
    missing from the schema is left alone."""

    def __init__(self, path: str | Path, schema: pa.Schema, flush_rows: int = 200_000,
                 derive: dict | None = None, nulls: dict | None = None) -> None:
        self.path = Path(path)
        self.schema = schema
        self.flush_rows = int(flush_rows)
        self.derive = dict(derive or {})
        self.nulls: dict = {}
        self.set_nulls(nulls or {})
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

    def set_nulls(self, nulls: dict) -> None:
        """Set the ``nulls`` rule (see the class docstring) for the rows flushed from now on."""
        self.nulls = {k: v for k, v in nulls.items() if k in self.schema.names}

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
        masks = {name: np.asarray(fn(cols), dtype=bool) for name, fn in self.nulls.items()}
        self._writer.write_table(pa.table({f.name: arrow_array(f.name, cols[f.name], f.type, masks.get(f.name))
                                           for f in self.schema}, schema=self.schema))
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
    t = pq.ParquetFile(path).read()  # not pq.read_table: its dataset layer imports pandas when installed
    return {name: numpy_column(t.column(name)) for name in t.column_names}


def numpy_column(col: pa.ChunkedArray) -> np.ndarray:
    """One column as numpy, equal to ``col.to_numpy(zero_copy_only=False)`` (nulls as NaN
    in float columns, integers with nulls as float, strings and booleans with nulls as
    objects), read from the Arrow buffers because ``to_numpy`` imports pandas whenever it
    is installed (:func:`arrow_array`)."""
    typ, parts = col.type, []
    for ch in col.chunks:
        n, off = len(ch), ch.offset
        nulls = ch.null_count
        if pa.types.is_string(typ) or (nulls and pa.types.is_boolean(typ)):
            parts.append(np.array(ch.to_pylist(), dtype=object))
            continue
        data = ch.buffers()[1]
        if pa.types.is_boolean(typ):
            bits = np.unpackbits(np.frombuffer(data, dtype=np.uint8), bitorder="little")
            parts.append(bits[off:off + n].astype(bool))
            continue
        dtype = _NUMPY_TYPE.get(typ)
        if dtype is None:
            raise TypeError(f"no log column has the type {typ}")
        a = np.frombuffer(data, dtype=dtype, count=off + n)[off:].copy()
        if nulls:
            valid = np.unpackbits(np.frombuffer(ch.buffers()[0], dtype=np.uint8), bitorder="little")
            a = a.astype(np.float64)
            a[~valid[off:off + n].astype(bool)] = np.nan
        parts.append(a)
    if not parts:
        return np.array([], dtype=object if pa.types.is_string(typ) else _NUMPY_TYPE.get(typ, bool))
    return parts[0] if len(parts) == 1 else np.concatenate(parts)
