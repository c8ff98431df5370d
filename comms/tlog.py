"""Telemetry logs (.tlog) in the format MAVProxy, QGroundControl and pymavlink read.

A .tlog is a plain sequence of records: an 8-byte big-endian unsigned timestamp in
microseconds since the Unix epoch, then one raw MAVLink frame. :class:`TlogWriter`
takes the timestamp from a clock the caller supplies (in lockstep runs: the run's start
time plus the simulated time, so the log replays at simulated speed; see
:class:`shoal.mavlink_loop.MavlinkOptions` for the start time).

pymavlink's log tools judge a log by its vehicle messages: ``mavsummarize.py`` counts an
autonomous section each time a non-GCS HEARTBEAT without the GUIDED/AUTO flag follows
one with it, so a companion's own HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER, base_mode 0)
interleaved with the vehicle's would count one section a second. ``omit_heartbeats_of``
leaves the HEARTBEATs of that system id (the companion's) out of the log.
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Callable

_TS = struct.Struct(">Q")

_HEARTBEAT_ID = 0  # MAVLINK_MSG_ID_HEARTBEAT
_V2_MAGIC, _V1_MAGIC = 0xFD, 0xFE


def frame_source_and_id(frame: bytes) -> tuple[int, int] | None:
    """(system id, message id) of a raw MAVLink 1 or 2 frame, None if it is too short
    or has no known start marker (MAVLink 2: magic, len, incompat, compat, seq, sysid,
    compid, msgid 24-bit little-endian; MAVLink 1: magic, len, seq, sysid, compid, msgid)."""
    if len(frame) >= 10 and frame[0] == _V2_MAGIC:
        return frame[5], frame[7] | (frame[8] << 8) | (frame[9] << 16)
    if len(frame) >= 6 and frame[0] == _V1_MAGIC:
        return frame[3], frame[5]
    return None


class TlogWriter:
    """Append MAVLink frames with timestamps to ``path``.

    Parameters
    ----------
    path : file to create (truncated).
    clock_us : returns the timestamp for the next record, microseconds since the epoch.
    omit_heartbeats_of : a system id whose HEARTBEATs are not recorded (see the module
        docstring), or None to record every frame.
    """

    def __init__(self, path: str | Path, clock_us: Callable[[], int], omit_heartbeats_of: int | None = None) -> None:
        self.path = Path(path)
        self._clock_us = clock_us
        self._omit = None if omit_heartbeats_of is None else (int(omit_heartbeats_of), _HEARTBEAT_ID)
        self._f = open(self.path, "wb")
        self.frames = 0
        self.omitted = 0

    def __call__(self, frame: bytes) -> None:
        """Record one frame (the hook :class:`comms.mavlink_link.UdpLink` calls)."""
        if self._f is None:
            return
        frame = bytes(frame)
        if self._omit is not None and frame_source_and_id(frame) == self._omit:
            self.omitted += 1
            return
        self._f.write(_TS.pack(max(0, int(self._clock_us()))) + frame)
        self.frames += 1

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None

    def __enter__(self) -> "TlogWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
