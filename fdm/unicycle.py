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
from guidance.jit import njit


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
    step allocates nothing. The sines, cosines and the wrap's mod are numpy's (compiled ones
    need not round as numpy's SIMD loops do, and the logs keep numpy's bits); the rest, plain
    IEEE arithmetic in the same order, is compiled (``_arc_prepare``, ``_arc_finish``)."""

    def __init__(self, n: int) -> None:
        # one allocation each, as numpy's temporaries were (the SIMD loops' alignment)
        self._w = [np.empty(n) for _ in range(11)]
        self._small = np.empty(n, dtype=np.bool_)

    def step(self, pos: np.ndarray, heading: np.ndarray, speed: np.ndarray, omega: np.ndarray, dt_s: float) -> None:
        """pos (N, 2) and heading (N,) stepped in place by dt_s at constant (speed, omega)."""
        h1, mid, q, sdt, s1, s0, c1, c0, cm, sm, t = self._w
        any_small = _arc_prepare(heading, speed, omega, float(dt_s), h1, mid, q, sdt, self._small)
        np.sin(h1, out=s1)
        np.sin(heading, out=s0)
        np.cos(h1, out=c1)
        np.cos(heading, out=c0)
        if any_small:  # a turn below 1e-9 rad flies straight along the mean heading
            np.cos(mid, out=cm)
            np.sin(mid, out=sm)
        _arc_finish(pos, h1, q, sdt, s1, s0, c1, c0, cm, sm, self._small, any_small, t)
        # guidance.angles.wrap_pi_incl_pi, into heading
        np.mod(t, 2 * np.pi, out=t)
        np.subtract(np.pi, t, out=heading)


@njit(cache=True)
def _arc_prepare(heading, speed, omega, dt_s, h1, mid, q, sdt, small):
    """The arc's angles and factors: h1 = heading + omega dt, the mean heading, speed / omega
    (speed / 1 for a turn below 1e-9 rad, flagged in ``small``) and speed dt; returns
    whether any turn is that small."""
    any_small = False
    for a in range(heading.shape[0]):
        dth = omega[a] * dt_s
        h1[a] = heading[a] + dth
        mid[a] = heading[a] + 0.5 * dth
        sm = abs(dth) < 1e-9
        small[a] = sm
        any_small |= sm
        q[a] = speed[a] / (1.0 if sm else omega[a])
        sdt[a] = speed[a] * dt_s
    return any_small


@njit(cache=True)
def _arc_finish(pos, h1, q, sdt, s1, s0, c1, c0, cm, sm, small, any_small, t):
    """The displacement s / w (sin h1 - sin h0, -(cos h1 - cos h0)), or s dt (cos, sin) of the
    mean heading for a small turn, added to pos; t = pi - h1 for the wrap."""
    for a in range(pos.shape[0]):
        if any_small and small[a]:
            pos[a, 0] += sdt[a] * cm[a]
            pos[a, 1] += sdt[a] * sm[a]
        else:
            pos[a, 0] += q[a] * (s1[a] - s0[a])
            pos[a, 1] += -q[a] * (c1[a] - c0[a])
        t[a] = np.pi - h1[a]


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
