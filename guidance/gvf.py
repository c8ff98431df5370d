"""Guiding vector field (GVF) and heading controller.

Frames: local ENU (or the paper's unit-less plane), heading/course counter-clockwise
from +x, radians. ``E = [[0, 1], [-1, 0]]`` rotates by -pi/2. The orbit direction
sigma is +1 for clockwise (the seed paper's convention) and -1 for counter-clockwise.

Field:               m_d = sigma E n - k_e e n
Field rate:          m_d_dot = (sigma E - k_e e I) H p_dot - k_e (n . p_dot) n
Heading controller:  omega_ref = (m_d x m_d_dot) / |m_d|^2 + k_d (m x m_d_hat)

with a x b = a_x b_y - a_y b_x and m the unit velocity (Kapitanyuk et al., "A guiding
vector-field algorithm for path-following control of nonholonomic mobile robots",
IEEE TCST 2017). :class:`~guidance.types.GvfLaw` selects p_dot: the aircraft's actual
velocity (CORRECT, default) or the field vector m_d (PUBLISHED, the seed's simulations).
"""

from __future__ import annotations

import numpy as np

from guidance.paths import Path
from guidance.types import GvfLaw

E = np.array([[0.0, 1.0], [-1.0, 0.0]])


def rot_e(v: np.ndarray) -> np.ndarray:
    """E v for vectors (..., 2): (v_y, -v_x)."""
    return np.stack((v[..., 1], -v[..., 0]), axis=-1)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Planar cross product a_x b_y - a_y b_x over (..., 2) -> (...,)."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def unit(heading_rad: np.ndarray) -> np.ndarray:
    """(cos, sin) of a heading (...,) -> (..., 2)."""
    h = np.asarray(heading_rad, dtype=float)
    return np.stack((np.cos(h), np.sin(h)), axis=-1)


def field(path: Path, p: np.ndarray, ke: float | np.ndarray, direction: float | np.ndarray = 1
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Field vector m_d at positions p (..., 2).

    Returns (m_d (..., 2), e (...,), n (..., 2)). ``ke`` and ``direction`` broadcast
    over the leading axes.
    """
    n = path.grad(p)
    e = path.phi(p)
    sigma = np.asarray(direction, dtype=float)[..., None]
    k = np.asarray(ke, dtype=float)[..., None]
    m_d = sigma * rot_e(n) - k * e[..., None] * n
    return m_d, e, n


def field_rate(path: Path, p: np.ndarray, p_dot: np.ndarray, ke, direction=1) -> np.ndarray:
    """Time derivative of m_d(p(t)) along p_dot (..., 2) -> (..., 2)."""
    m_d, e, n = field(path, p, ke, direction)
    return _field_rate(path, p, p_dot, e, n, ke, direction)


def _field_rate(path, p, p_dot, e, n, ke, direction):
    hp = np.einsum("...ij,...j->...i", path.hess(p), p_dot)
    sigma = np.asarray(direction, dtype=float)[..., None]
    k = np.asarray(ke, dtype=float)[..., None]
    n_dot_pdot = np.sum(n * p_dot, axis=-1, keepdims=True)
    return sigma * rot_e(hp) - k * e[..., None] * hp - k * n_dot_pdot * n


def omega_ref(path: Path, p: np.ndarray, heading: np.ndarray, speed: np.ndarray,
              ke: float | np.ndarray, kd: float | np.ndarray, direction: float | np.ndarray = 1,
              law: GvfLaw = GvfLaw.CORRECT) -> np.ndarray:
    """Turn rate (rad/s, counter-clockwise positive) that aligns the velocity with the GVF.

    Parameters
    ----------
    path : the path (phi, grad, hess).
    p : (..., 2) positions.
    heading : (...,) course, rad, counter-clockwise from +x.
    speed : (...,) ground speed (length/time).
    ke, kd : GVF convergence gain and heading gain (> 0); broadcast over leading axes.
    direction : sigma, +1 clockwise, -1 counter-clockwise; broadcasts.
    law : GvfLaw.CORRECT differentiates m_d along the actual velocity,
        GvfLaw.PUBLISHED along m_d (the seed's simulator).

    Returns
    -------
    (...,) omega_ref.
    """
    m_d, e, n = field(path, p, ke, direction)
    m = unit(heading)
    if law is GvfLaw.CORRECT:
        p_dot = np.asarray(speed, dtype=float)[..., None] * m
    elif law is GvfLaw.PUBLISHED:
        p_dot = m_d
    else:  # pragma: no cover - enum exhausted
        raise ValueError(f"unknown GVF law {law!r}")
    md_dot = _field_rate(path, p, p_dot, e, n, ke, direction)
    norm2 = np.sum(m_d * m_d, axis=-1)
    norm2 = np.maximum(norm2, 1e-300)
    m_d_hat = m_d / np.sqrt(norm2)[..., None]
    return cross(m_d, md_dot) / norm2 + np.asarray(kd, dtype=float) * cross(m, m_d_hat)
