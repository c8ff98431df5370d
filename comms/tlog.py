"""Telemetry logs (.tlog) in the format MAVProxy, QGroundControl and pymavlink read.

A .tlog is a plain sequence of records: an 8-byte big-endian unsigned timestamp in
microseconds since the Unix epoch, then one raw MAVLink frame. :class:`TlogWriter`
takes the timestamp from a clock the caller supplies (simulated time in lockstep runs,
so the log replays at simulated speed and is deterministic).
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Callable

_TS = struct.Struct(">Q")


class TlogWriter:
    """Append MAVLink frames with timestamps to ``path``.

    Parameters
    ----------
    path : file to create (truncated).
    clock_us : returns the timestamp for the next record, microseconds since the epoch.
    """

    def __init__(self, path: str | Path, clock_us: Callable[[], int]) -> None:
        self.path = Path(path)
        self._clock_us = clock_us
        self._f = open(self.path, "wb")
        self.frames = 0

    def __call__(self, frame: bytes) -> None:
        """Record one frame (the hook :class:`comms.mavlink_link.UdpLink` calls)."""
        if self._f is None:
            return
        self._f.write(_TS.pack(max(0, int(self._clock_us()))) + bytes(frame))
        self.frames += 1

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None

    def __enter__(self) -> "TlogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
