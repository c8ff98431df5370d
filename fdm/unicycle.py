"""The seed paper's unicycle with constant speed, vectorised over a fleet.

    p_dot = s (cos theta, sin theta),  theta_dot = omega

integrated exactly for a turn rate held constant over each step (zero-order hold):
the robot moves along a circular arc, so the step size changes only how often the
command is updated, never the path flown for a given command.
"""

from __future__ import annotations

import numpy as np

from fdm.base import CommandKind, FleetState
from guidance.angles import wrap_pi_incl_pi


def arc_step(pos: np.ndarray, heading: np.ndarray, speed: np.ndarray, omega: np.ndarray,
             dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact unicycle flow over dt_s for constant (speed, omega).

    pos (N, 2), heading/speed/omega (N,) -> (new pos (N, 2), new heading (N,), wrapped).
    guidance.stale.predict is the same arc with its own arithmetic (docs/architecture.md,
    design choice 17): the two are kept apart because merging them changes logged bits.
    """
    dth = omega * dt_s
    h1 = heading + dth
    small = np.abs(dth) < 1e-9
    safe_w = np.where(small, 1.0, omega)
    ax = np.where(small, speed * dt_s * np.cos(heading + 0.5 * dth),
                  speed / safe_w * (np.sin(h1) - np.sin(heading)))
    ay = np.where(small, speed * dt_s * np.sin(heading + 0.5 * dth),
                  -speed / safe_w * (np.cos(h1) - np.cos(heading)))
    return pos + np.stack((ax, ay), axis=-1), wrap_pi_incl_pi(h1)


class UnicycleFleet:
    """N constant-speed unicycles commanded by turn rate (rad/s, counter-clockwise).

    Parameters
    ----------
    pos : (N, 2) initial positions; heading_rad : (N,) initial courses;
    speed : (N,) constant speeds (> 0).
    """

    command_kind = CommandKind.TURN_RATE

    def __init__(self, pos: np.ndarray, heading_rad: np.ndarray, speed: np.ndarray) -> None:
        self.pos = np.array(pos, dtype=float).reshape(-1, 2)
        n = len(self.pos)
        self.heading = wrap_pi_incl_pi(np.broadcast_to(np.asarray(heading_rad, dtype=float), (n,)).copy())
        self.speed = np.broadcast_to(np.asarray(speed, dtype=float), (n,)).copy()
        if np.any(~np.isfinite(self.pos)) or np.any(~np.isfinite(self.heading)):
            raise ValueError("unicycle initial state must be finite")
        if np.any(self.speed <= 0):
            raise ValueError(f"unicycle speeds must be > 0, got min {self.speed.min()!r}")
        self._omega = np.zeros(n)

    @property
    def n(self) -> int:
        return len(self.pos)

    def command(self, values: np.ndarray) -> None:
        self._omega = np.asarray(values, dtype=float).reshape(self.n)

    def step(self, dt_s: float) -> None:
        self.pos, self.heading = arc_step(self.pos, self.heading, self.speed, self._omega, dt_s)

    def place(self, index: np.ndarray, pos: np.ndarray, heading_rad: np.ndarray) -> None:
        """Teleport robots (used for robots riding a mother ship before launch)."""
        self.pos[index] = pos
        self.heading[index] = heading_rad

    def state(self) -> FleetState:
        return FleetState(pos_m=self.pos.copy(), course_rad=self.heading.copy(),
                          ground_speed_m_s=self.speed.copy(), turn_rate_rad_s=self._omega.copy())

    def close(self) -> None:
        pass
