"""The seed's swarm law written plainly with numpy over all N x N pairs: the baseline
benchmarks/bench_batch.py measures the runner against.

One tick is array arithmetic over every ordered pair (i, j), as one would write it from
the paper: the GVF reference turn rate on an ellipse, the C3BF terms of every pair, the
sensing-range mask and the overtaking rule (j in N_i when sigma_i Lg h^i > 0), the
closed-form solution of each robot's one-input QP (u_safe^i = sigma_i max_j sigma_i
u_safe^ij over the active constraints, omega = omega_ref + u_safe clipped to +/-
omega_max) and the exact unicycle arc over dt. No Python loop over robots or pairs, no
neighbour search, no compiled code, and no tuning either.

It lives beside the benchmark rather than in guidance/: it is a measuring stick, not a
second implementation of the law for the runs (guidance.kernels is the only one), and
tests/test_naive_law.py holds it to the runner's decisions so the ratio compares like
with like. It is configured as the runner's kinematic fused path is: known neighbour
rates, every pair overtaking, still air, no lead, the U-turn guard off, and the same
singularity guard on |Lg h^i|.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_EPS = 1e-12  # the seed's divisions by |p|, q and |v| guarded as the runner guards them


@dataclass(frozen=True)
class NaiveParams:
    """The law's parameters: the ellipse (semi-axes a, b, centre, rotation rad), the GVF's
    gains and law (``published``: differentiate along m_d rather than p_dot), the sensing
    range (m), the |Lg h^i| guard, and per robot (N,) sigma, r_c3bf_m, d, gamma,
    omega_max_rad_s."""

    a: float
    b: float
    center: tuple[float, float]
    rotation_rad: float
    ke: float
    kd: float
    published: bool
    sensing_range_m: float
    lg_guard: float
    sigma: np.ndarray
    r_c3bf_m: np.ndarray
    d: np.ndarray
    gamma: np.ndarray
    omega_max_rad_s: np.ndarray

    @classmethod
    def from_core(cls, core) -> "NaiveParams":
        """The parameters a guidance.core.GuidanceCore flies with (its path an Ellipse)."""
        sp, path = core.spec, core.path
        return cls(path.a, path.b, tuple(path.center), path.rotation, core.ke, core.kd,
                   core.law.name == "PUBLISHED", core.neighbours.radius, core.lg_guard,
                   *(np.asarray(x, dtype=float) for x in (sp.sigma, sp.r_c3bf_m, sp.d, sp.gamma,
                                                          sp.omega_max_rad_s)))


@dataclass
class NaiveDecision:
    """omega, omega_ref, u_safe (N,) rad/s; active (N, N) bool, [i, j]: i's constraint on j."""

    omega: np.ndarray
    omega_ref: np.ndarray
    u_safe: np.ndarray
    active: np.ndarray


def gvf_omega_ref(pos: np.ndarray, heading: np.ndarray, speed: np.ndarray, p: NaiveParams) -> np.ndarray:
    """omega_ref = (m_d x m_d_dot) / |m_d|^2 + k_d (m x m_d) / |m_d| on the ellipse
    phi = (x'/a)^2 + (y'/b)^2 - 1, m_d = sigma E n - k_e phi n, n = grad phi, E n = (n_y, -n_x)."""
    c, s = np.cos(p.rotation_rad), np.sin(p.rotation_rad)
    rot = np.array([[c, -s], [s, c]])
    local = (pos - np.asarray(p.center)) @ rot
    scale = np.array([1.0 / p.a ** 2, 1.0 / p.b ** 2])
    e = np.sum(local ** 2 * scale, axis=1) - 1.0
    n = (2.0 * local * scale) @ rot.T
    hess = rot @ np.diag(2.0 * scale) @ rot.T
    sig = p.sigma[:, None]
    en = np.stack((n[:, 1], -n[:, 0]), axis=1)
    md = sig * en - p.ke * e[:, None] * n
    m = np.stack((np.cos(heading), np.sin(heading)), axis=1)
    pdot = md if p.published else speed[:, None] * m
    hp = pdot @ hess.T
    ehp = np.stack((hp[:, 1], -hp[:, 0]), axis=1)
    md_dot = sig * ehp - p.ke * e[:, None] * hp - p.ke * np.sum(n * pdot, axis=1)[:, None] * n
    norm2 = np.sum(md ** 2, axis=1)
    cross = md[:, 0] * md_dot[:, 1] - md[:, 1] * md_dot[:, 0]
    return cross / norm2 + p.kd * (m[:, 0] * md[:, 1] - m[:, 1] * md[:, 0]) / np.sqrt(norm2)


def decide(pos: np.ndarray, heading: np.ndarray, speed: np.ndarray, omega_last: np.ndarray,
           p: NaiveParams) -> NaiveDecision:
    """The swarm law at the true states: pos (N, 2), heading, speed, omega_last (N,)."""
    omega_ref = gvf_omega_ref(pos, heading, speed, p)
    vel = speed[:, None] * np.stack((np.cos(heading), np.sin(heading)), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):  # the diagonal i = j: 0 ** (d - 1)
        return _decide_pairs(pos, vel, omega_ref, omega_last, p)


def _decide_pairs(pos, vel, omega_ref, omega_last, p: NaiveParams) -> NaiveDecision:
    n = len(pos)
    # every ordered pair [i, j]: p = p_j - p_i, v = v_j - v_i
    px = pos[None, :, 0] - pos[:, None, 0]
    py = pos[None, :, 1] - pos[:, None, 1]
    vx = vel[None, :, 0] - vel[:, None, 0]
    vy = vel[None, :, 1] - vel[:, None, 1]
    dist = np.sqrt(px ** 2 + py ** 2)
    vnorm = np.sqrt(vx ** 2 + vy ** 2)
    pv = px * vx + py * vy
    r = p.r_c3bf_m[:, None]
    d = p.d[:, None]
    rho = r * (dist / r) ** d
    q = np.sqrt(np.maximum(dist ** 2 - rho ** 2, 0.0))
    h = pv + vnorm * q
    rho_dot = d * (dist / r) ** (d - 1.0) * pv / np.maximum(dist, _EPS)
    lf = vnorm ** 2 + vnorm * (pv - rho * rho_dot) / np.maximum(q, _EPS)
    scale = np.where(vnorm > _EPS, q / np.maximum(vnorm, _EPS), 0.0)
    cx = px + vx * scale
    cy = py + vy * scale
    lg_i = cx * vel[:, None, 1] - cy * vel[:, None, 0]
    lg_j = cy * vel[None, :, 0] - cx * vel[None, :, 1]
    psi = lf + lg_i * omega_ref[:, None] + lg_j * omega_last[None, :] + p.gamma[:, None] * h ** 3
    sensed = (px ** 2 + py ** 2 <= p.sensing_range_m ** 2) & ~np.eye(n, dtype=bool)
    s_lg = p.sigma[:, None] * lg_i
    active = sensed & (s_lg > 0.0) & (psi < 0.0) & (s_lg >= p.lg_guard)
    u_ij = np.where(active, -psi / lg_i, 0.0)
    u_safe = p.sigma * np.max(p.sigma[:, None] * u_ij, axis=1, initial=0.0)
    omega = np.clip(omega_ref + u_safe, -p.omega_max_rad_s, p.omega_max_rad_s)
    return NaiveDecision(omega, omega_ref, u_safe, active)


def step(pos: np.ndarray, heading: np.ndarray, speed: np.ndarray, omega: np.ndarray,
         dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The unicycle's exact arc over dt_s at constant (speed, omega): new pos, heading in (-pi, pi]."""
    dth = omega * dt_s
    small = np.abs(dth) < 1e-9
    w = np.where(small, 1.0, omega)
    mid = heading + 0.5 * dth
    dx = np.where(small, speed * dt_s * np.cos(mid), speed / w * (np.sin(heading + dth) - np.sin(heading)))
    dy = np.where(small, speed * dt_s * np.sin(mid), -speed / w * (np.cos(heading + dth) - np.cos(heading)))
    new_heading = np.pi - np.mod(np.pi - (heading + dth), 2.0 * np.pi)
    return pos + np.stack((dx, dy), axis=1), new_heading


def tick(pos, heading, speed, omega_last, p: NaiveParams, dt_s: float):
    """One tick: decide at the present state, then step; returns (pos, heading, omega)."""
    dec = decide(pos, heading, speed, omega_last, p)
    pos, heading = step(pos, heading, speed, dec.omega, dt_s)
    return pos, heading, dec.omega
