"""A SITL host's log: an Arrow IPC stream, one record batch per tick, readable up to the last
complete tick of a host killed mid-run.

Part of :mod:`shoal.sitl`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa


class StreamLog:
    """A host's log as an Arrow IPC stream, one record batch per tick, flushed at once:
    a host killed mid-run leaves every tick it finished readable (Parquet would not)."""

    def __init__(self, path: str, schema) -> None:
        self.schema = schema
        self._f = open(path, "wb")
        self._w = pa.ipc.new_stream(self._f, schema)

    def append(self, columns: dict) -> None:
        arrays = [pa.array(np.asarray(columns[f.name], dtype=object) if pa.types.is_string(f.type)
                           else columns[f.name], type=f.type) for f in self.schema]
        self._w.write_batch(pa.record_batch(arrays, schema=self.schema))
        self._f.flush()

    def close(self) -> None:
        if self._w is not None:
            self._w.close()
            self._f.close()
            self._w = None


def read_stream_log(path: str | Path) -> dict[str, np.ndarray] | None:
    """Every complete batch of a host log (a truncated tail is ignored)."""
    batches = []
    try:
        with open(path, "rb") as f:
            reader = pa.ipc.open_stream(f)
            while True:
                try:
                    batches.append(reader.read_next_batch())
                except StopIteration:
                    break
    except (pa.ArrowInvalid, OSError):
        pass  # the stream ended mid-batch (host killed): keep what was complete
    if not batches:
        return None
    t = pa.Table.from_batches(batches)
    return {n: t.column(n).to_numpy(zero_copy_only=False) for n in t.column_names}

