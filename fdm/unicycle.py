"""The seed paper's unicycle with constant speed, vectorised over a fleet.

    p_dot = s (cos theta, sin theta),  theta_dot = omega

integrated exactly for a turn rate held constant over each step (zero-order hold):
the robot moves along a circular arc, so the step size changes only how often the
command is updated, never the path flown for a given command.
"""

from __future__ import annotations

import math

import numpy as np

from fdm.base import CommandKind, FleetState
from guidance.angles import wrap_pi_incl_pi
from guidance.jit import njit


def arc_step(pos: np.ndarray, heading: np.ndarray, speed: np.ndarray, omega: np.ndarray,
             dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact unicycle flow over dt_s for constant (speed, omega).

    pos (N, 2), heading/speed/omega (N,) -> (new pos (N, 2), new heading (N,), wrapped).
    guidance.stale.predict is the same arc with its own arithmetic (docs/architecture.md,
    design choice 17): the two are kept apart because merging them changes logged bits.
    """
    pos = np.asarray(pos, dtype=float)
    shape = np.broadcast_shapes(np.shape(heading), np.shape(speed), np.shape(omega))
    heading, speed, omega = (np.ascontiguousarray(np.broadcast_to(np.asarray(x, dtype=float), shape))
                             for x in (heading, speed, omega))
    out_pos, out_heading = np.empty(pos.shape), np.empty(heading.shape)
    arc_into(np.ascontiguousarray(pos).reshape(-1, 2), heading.reshape(-1), speed.reshape(-1), omega.reshape(-1),
             float(dt_s), out_pos.reshape(-1, 2), out_heading.reshape(-1))
    return out_pos, out_heading


@njit(cache=True)
def arc_into(pos, heading, speed, omega, dt_s, out_pos, out_heading):
    """:func:`arc_step` into ``out_pos`` (N, 2), ``out_heading`` (N,), which may be ``pos``
    and ``heading`` themselves (each robot is read before it is written). The turn of less
    than 1e-9 rad a step is flown as a straight line along the mean heading; the heading is
    wrapped into (-pi, pi] as guidance.angles.wrap_pi_incl_pi does."""
    for a in range(pos.shape[0]):
        h0 = heading[a]
        s = speed[a]
        w = omega[a]
        dth = w * dt_s
        h1 = h0 + dth
        if abs(dth) < 1e-9:
            ax = s * dt_s * math.cos(h0 + 0.5 * dth)
            ay = s * dt_s * math.sin(h0 + 0.5 * dth)
        else:
            ax = s / w * (math.sin(h1) - math.sin(h0))
            ay = -s / w * (math.cos(h1) - math.cos(h0))
        out_pos[a, 0] = pos[a, 0] + ax
        out_pos[a, 1] = pos[a, 1] + ay
        out_heading[a] = np.pi - np.mod(np.pi - h1, 2 * np.pi)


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
        # in place: state() and the logs take copies
        arc_into(self.pos, self.heading, self.speed, self._omega, float(dt_s), self.pos, self.heading)

    def place(self, index: np.ndarray, pos: np.ndarray, heading_rad: np.ndarray) -> None:
        """Teleport robots (used for robots riding a mother ship before launch)."""
        self.pos[index] = pos
        self.heading[index] = heading_rad

    def state(self) -> FleetState:
        return FleetState(pos_m=self.pos.copy(), course_rad=self.heading.copy(),
                          ground_speed_m_s=self.speed.copy(), turn_rate_rad_s=self._omega.copy())

    def close(self) -> None:
        pass
