"""The interface every flight-dynamics backend implements."""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


class CommandKind(enum.Enum):
    """What a backend's ``command`` array means."""

    TURN_RATE = "turn_rate"  # rad/s, counter-clockwise positive (unicycle)
    BANK_ANGLE = "bank_angle"  # rad, right wing down positive (fixed wing)


@dataclass(frozen=True)
class FleetState:
    """Snapshot of a fleet, local ENU frame, SI units, radians.

    Attributes
    ----------
    pos_m : (N, 2) horizontal position, x east, y north.
    course_rad : (N,) course over ground, counter-clockwise from +x (east).
    ground_speed_m_s : (N,) horizontal ground speed.
    turn_rate_rad_s : (N,) measured course rate, counter-clockwise positive.
    alt_m : (N,) height above the local origin (up), or None for planar models.
    airspeed_m_s : (N,) true airspeed, or None.
    bank_rad : (N,) bank angle, right wing down positive, or None.
    lat_deg, lon_deg : (N,) geodetic position, or None.
    vel : (N, 2) horizontal ground velocity when the backend measures it directly
        (read it as :attr:`vel_m_s`), else None.
    """

    pos_m: np.ndarray
    course_rad: np.ndarray
    ground_speed_m_s: np.ndarray
    turn_rate_rad_s: np.ndarray
    alt_m: np.ndarray | None = None
    airspeed_m_s: np.ndarray | None = None
    bank_rad: np.ndarray | None = None
    lat_deg: np.ndarray | None = None
    lon_deg: np.ndarray | None = None
    vel: np.ndarray | None = None

    @property
    def vel_m_s(self) -> np.ndarray:
        """(N, 2) horizontal ground velocity, ENU."""
        if self.vel is not None:
            return self.vel
        return self.ground_speed_m_s[:, None] * np.stack(
            (np.cos(self.course_rad), np.sin(self.course_rad)), axis=-1
        )


@runtime_checkable
class Fleet(Protocol):
    """A fleet of N vehicles stepped together.

    Step order is fixed: ``command(values)`` then ``step(dt_s)`` then ``state()``.
    """

    command_kind: CommandKind

    @property
    def n(self) -> int: ...

    def command(self, values: np.ndarray) -> None:
        """Set the (N,) command held until the next call (meaning: ``command_kind``)."""

    def step(self, dt_s: float) -> None:
        """Advance the fleet by ``dt_s`` seconds of simulated time."""

    def state(self) -> FleetState:
        """Return the state after the last ``step``."""

    def close(self) -> None:
        """Release resources (JSBSim instances, files)."""
