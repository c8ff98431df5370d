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
    shape = np.broadcast_shapes(np.shape(heading), np.shape(speed), np.shape(omega))
    new_pos = np.array(np.broadcast_to(np.asarray(pos, dtype=float), shape + (2,)))
    new_heading = np.array(np.broadcast_to(np.asarray(heading, dtype=float), shape))
    speed, omega = (np.broadcast_to(np.asarray(x, dtype=float), shape).reshape(-1) for x in (speed, omega))
    ArcStepper(speed.size).step(new_pos.reshape(-1, 2), new_heading.reshape(-1), speed, omega, dt_s)
    return new_pos, new_heading


class ArcStepper:
    """:func:`arc_step` in place, on work arrays allocated once for a fleet of ``n``: a
    step allocates nothing. numpy's own sin, cos and mod (not compiled ones: numpy's SIMD
    loops need not round as libm does, and the logs keep numpy's bits)."""

    def __init__(self, n: int) -> None:
        # one allocation each, as numpy's temporaries were (the SIMD loops' alignment)
        self._w = [np.empty(n) for _ in range(10)]
        self._small = np.empty(n, dtype=bool)

    def step(self, pos: np.ndarray, heading: np.ndarray, speed: np.ndarray, omega: np.ndarray, dt_s: float) -> None:
        """pos (N, 2) and heading (N,) stepped in place by dt_s at constant (speed, omega)."""
        dth, h1, mid, w, q, sdt, ax, ay, t1, t2 = self._w
        small = self._small
        np.multiply(omega, dt_s, out=dth)
        np.add(heading, dth, out=h1)
        np.less(np.abs(dth, out=t1), 1e-9, out=small)  # a turn below 1e-9 rad: straight along the mean heading
        np.copyto(w, omega)
        np.copyto(w, 1.0, where=small)
        np.divide(speed, w, out=q)
        np.multiply(speed, dt_s, out=sdt)
        np.multiply(0.5, dth, out=mid)
        np.add(heading, mid, out=mid)
        # x: s / w (sin h1 - sin h0), or s dt cos(mid)
        np.subtract(np.sin(h1, out=t1), np.sin(heading, out=t2), out=t1)
        np.multiply(q, t1, out=ax)
        np.multiply(sdt, np.cos(mid, out=t2), out=t2)
        np.copyto(ax, t2, where=small)
        # y: -s / w (cos h1 - cos h0), or s dt sin(mid)
        np.subtract(np.cos(h1, out=t1), np.cos(heading, out=t2), out=t1)
        np.multiply(np.negative(q, out=t2), t1, out=ay)
        np.multiply(sdt, np.sin(mid, out=t2), out=t2)
        np.copyto(ay, t2, where=small)
        pos[:, 0] += ax
        pos[:, 1] += ay
        # guidance.angles.wrap_pi_incl_pi, into heading
        np.subtract(np.pi, h1, out=t1)
        np.mod(t1, 2 * np.pi, out=t1)
        np.subtract(np.pi, t1, out=heading)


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
        self._arc = ArcStepper(n)

    @property
    def n(self) -> int:
        return len(self.pos)

    def command(self, values: np.ndarray) -> None:
        self._omega = np.asarray(values, dtype=float).reshape(self.n)

    def step(self, dt_s: float) -> None:
        # in place: state() and the logs take copies
        self._arc.step(self.pos, self.heading, self.speed, self._omega, dt_s)

    def place(self, index: np.ndarray, pos: np.ndarray, heading_rad: np.ndarray) -> None:
        """Teleport robots (used for robots riding a mother ship before launch)."""
        self.pos[index] = pos
        self.heading[index] = heading_rad

    def state(self) -> FleetState:
        return FleetState(pos_m=self.pos.copy(), course_rad=self.heading.copy(),
                          ground_speed_m_s=self.speed.copy(), turn_rate_rad_s=self._omega.copy())

    def close(self) -> None:
        pass
