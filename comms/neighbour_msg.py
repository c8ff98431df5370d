"""The neighbour-state message companions exchange (over Zenoh or in memory).

Wire format, version 1, little-endian, 48 bytes, no padding::

    offset size type  field
       0    2  char   magic "SH"
       2    1  u8     version (= 1)
       3    1  u8     flags: bit 0 = omega is the applied turn rate (known);
                          bit 1 = parked (not flying: waiting on a mother ship / the
                          ground; not a neighbour to avoid)
       4    2  u16    aircraft id
       6    2  u16    group index
       8    4  u32    sequence number (per sender, wraps)
      12    8  f64    t_s: sender's simulated (or UTC) time of the state, s
      20    4  f32    x_m: east, local ENU, m
      24    4  f32    y_m: north, m
      28    4  f32    z_m: up, m
      32    4  f32    course_rad: course over ground, counter-clockwise from east
      36    4  f32    ground_speed_m_s
      40    4  f32    omega_rad_s: last applied turn rate, counter-clockwise
      44    4  f32    airspeed_m_s

f32 keeps 0.06 mm resolution at 1 km from the origin, ample for r of metres.

The parked bit was added to version 1 without a version bump: a flying aircraft's
message is byte-for-byte what it was, and a receiver that predates the bit rejects a
parked aircraft's message (reason ``flags``), i.e. does not treat it as a neighbour,
which is what the bit means. Other flag bits stay reserved and are rejected.
:func:`from_wire` rejects (raises :class:`WireError` with a reason) anything that is
not exactly this: wrong length, magic, version, non-finite or implausible values.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

MAGIC = b"SH"
VERSION = 1
_FMT = struct.Struct("<2sBBHHIdfffffff")
SIZE = _FMT.size  # 48
FLAG_OMEGA_KNOWN = 0x01
FLAG_PARKED = 0x02
_KNOWN_FLAGS = FLAG_OMEGA_KNOWN | FLAG_PARKED

# plausibility limits: a state outside these is dropped, not flown on
MAX_ABS_POS_M = 1.0e6
MAX_SPEED_M_S = 200.0
MAX_ABS_OMEGA_RAD_S = 20.0


class WireError(ValueError):
    """A payload that is not a valid neighbour state; ``reason`` is a short counter key."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@dataclass(frozen=True)
class NeighbourState:
    """One aircraft's state as its neighbours see it (local ENU, SI, radians)."""

    aircraft_id: int
    group: int
    seq: int
    t_s: float
    x_m: float
    y_m: float
    z_m: float
    course_rad: float
    ground_speed_m_s: float
    omega_rad_s: float
    airspeed_m_s: float
    omega_known: bool = True
    parked: bool = False  # not flying (on a mother ship): not a neighbour


def to_wire(s: NeighbourState) -> bytes:
    """Encode; raises WireError if the state would not decode (so bad data never leaves)."""
    flags = (FLAG_OMEGA_KNOWN if s.omega_known else 0) | (FLAG_PARKED if s.parked else 0)
    try:
        data = _FMT.pack(MAGIC, VERSION, flags, s.aircraft_id, s.group, s.seq & 0xFFFFFFFF, s.t_s,
                         s.x_m, s.y_m, s.z_m, s.course_rad, s.ground_speed_m_s, s.omega_rad_s,
                         s.airspeed_m_s)
    except struct.error as exc:
        raise WireError("encode", str(exc)) from None
    from_wire(data)  # same checks as the receiver
    return data


def from_wire(data: bytes) -> NeighbourState:
    """Decode and validate one payload."""
    if len(data) != SIZE:
        raise WireError("length", f"expected {SIZE} bytes, got {len(data)}")
    (magic, version, flags, aid, group, seq, t_s, x, y, z, course, gs, omega,
     tas) = _FMT.unpack(data)
    if magic != MAGIC:
        raise WireError("magic", f"expected {MAGIC!r}, got {magic!r}")
    if version != VERSION:
        raise WireError("version", f"expected version {VERSION}, got {version}")
    if flags & ~_KNOWN_FLAGS:
        raise WireError("flags", f"unknown flag bits 0x{flags:02x}")
    values = (t_s, x, y, z, course, gs, omega, tas)
    if not all(math.isfinite(v) for v in values):
        raise WireError("non_finite", "a field is NaN or infinite")
    if max(abs(x), abs(y), abs(z)) > MAX_ABS_POS_M:
        raise WireError("implausible", f"position beyond {MAX_ABS_POS_M:g} m")
    if not (0.0 <= gs <= MAX_SPEED_M_S and 0.0 <= tas <= MAX_SPEED_M_S):
        raise WireError("implausible", f"speed outside [0, {MAX_SPEED_M_S:g}] m/s")
    if abs(omega) > MAX_ABS_OMEGA_RAD_S:
        raise WireError("implausible", f"|omega| above {MAX_ABS_OMEGA_RAD_S:g} rad/s")
    if abs(course) > 2 * math.pi:
        raise WireError("implausible", "course outside [-2 pi, 2 pi]")
    return NeighbourState(aircraft_id=aid, group=group, seq=seq, t_s=t_s, x_m=x, y_m=y, z_m=z,
                          course_rad=course, ground_speed_m_s=gs, omega_rad_s=omega,
                          airspeed_m_s=tas, omega_known=bool(flags & FLAG_OMEGA_KNOWN),
                          parked=bool(flags & FLAG_PARKED))
