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

from guidance import kernels
from guidance.paths import Path
from guidance.types import GvfLaw

E = np.array([[0.0, 1.0], [-1.0, 0.0]])


def rot_e(v: np.ndarray) -> np.ndarray:
    """E v for vectors (..., 2): (v_y, -v_x)."""
    return np.stack((v[..., 1], -v[..., 0]), axis=-1)


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Planar cross product a_x b_y - a_y b_x over (..., 2) -> (...,)."""
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def unit(angle_rad: np.ndarray) -> np.ndarray:
    """(cos, sin) of an angle (a course, a heading) (...,) -> (..., 2)."""
    h = np.asarray(angle_rad, dtype=float)
    return np.stack((np.cos(h), np.sin(h)), axis=-1)


def path_terms(path: Path, p: np.ndarray) -> tuple:
    """(e, n_x, n_y, H_xx, H_xy, H_yx, H_yy) of the path at positions p (..., 2): the path
    error, its normal and its Hessian as separate components (scalars broadcast).

    Uses ``path.terms(p)`` when the path has it (one frame change for all three, the
    guidance hot path), else ``phi``, ``grad`` and ``hess``."""
    terms = getattr(path, "terms", None)
    if terms is not None:
        return terms(p)
    n = path.grad(p)
    h = path.hess(p)
    return path.phi(p), n[..., 0], n[..., 1], h[..., 0, 0], h[..., 0, 1], h[..., 1, 0], h[..., 1, 1]


def field(path: Path, p: np.ndarray, ke: float | np.ndarray, direction: float | np.ndarray = 1
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Field vector m_d at positions p (..., 2).

    Returns (m_d (..., 2), e (...,), n (..., 2)). ``ke`` and ``direction`` broadcast
    over the leading axes.
    """
    m_d, e, n, _ = _field(path, p, ke, direction, 0.0, 0.0)
    return m_d, e, n


def field_rate(path: Path, p: np.ndarray, p_dot: np.ndarray, ke, direction=1) -> np.ndarray:
    """Time derivative of m_d(p(t)) along p_dot (..., 2) -> (..., 2)."""
    p_dot = np.asarray(p_dot, dtype=float)
    return _field(path, p, ke, direction, p_dot[..., 0], p_dot[..., 1])[3]


def _field(path, p, ke, direction, pdx, pdy):
    """(m_d, e, n, m_d_dot along (pdx, pdy)), vectors as (..., 2)."""
    t = path_terms(path, p)
    mdx, mdy, ddx, ddy = kernels.gvf_field(*t, direction, ke, pdx, pdy)
    vec = lambda x, y: np.stack(np.broadcast_arrays(x, y), axis=-1)  # noqa: E731
    return vec(mdx, mdy), np.broadcast_to(t[0], np.shape(mdx)), vec(t[1], t[2]), vec(ddx, ddy)


def omega_ref(path: Path, p: np.ndarray, course_rad: np.ndarray, ground_speed_m_s: np.ndarray,
              ke: float | np.ndarray, kd: float | np.ndarray, direction: float | np.ndarray = 1,
              law: GvfLaw = GvfLaw.CORRECT) -> np.ndarray:
    """Turn rate (rad/s, counter-clockwise positive) that aligns the velocity with the GVF.

    Parameters
    ----------
    path : the path (phi, grad, hess).
    p : (..., 2) positions.
    course_rad : (...,) course, rad, counter-clockwise from +x.
    ground_speed_m_s : (...,) ground speed (m/s, or any length per second).
    ke, kd : GVF convergence gain and heading gain (> 0); broadcast over leading axes.
    direction : sigma, +1 clockwise, -1 counter-clockwise; broadcasts.
    law : GvfLaw.CORRECT differentiates m_d along the actual velocity,
        GvfLaw.PUBLISHED along m_d (the seed's simulator).

    Returns
    -------
    (...,) omega_ref.

    Computed by one compiled kernel (guidance.kernels): this runs for the whole fleet
    every guidance tick.
    """
    if law is not GvfLaw.CORRECT and law is not GvfLaw.PUBLISHED:  # pragma: no cover - enum exhausted
        raise ValueError(f"unknown GVF law {law!r}")
    return kernels.gvf_omega(*path_terms(path, p), direction, ke, kd, course_rad, ground_speed_m_s,
                             law is GvfLaw.PUBLISHED)


def omega_ref_fleet(path: Path, pos: np.ndarray, course_rad: np.ndarray, ground_speed_m_s: np.ndarray,
                    ke: float, kd: float, sigma: np.ndarray, law: GvfLaw = GvfLaw.CORRECT) -> np.ndarray:
    """:func:`omega_ref` for a fleet: pos (N, 2), course_rad, ground_speed_m_s, sigma (N,),
    scalar gains.

    The guidance tick's call: on an ellipse (or circle) one compiled pass does the path
    terms and the turn rate together; other paths go through :func:`omega_ref`."""
    consts = getattr(path, "kernel_consts", None)
    if consts is None:
        return omega_ref(path, pos, course_rad, ground_speed_m_s, ke, kd, sigma, law)
    out = np.empty(len(pos))
    f8 = lambda x: np.ascontiguousarray(x, dtype=float)  # noqa: E731
    kernels.gvf_omega_ellipse(f8(pos), f8(course_rad), f8(ground_speed_m_s), f8(sigma),
                              float(ke), float(kd), law is GvfLaw.PUBLISHED, consts, out)
    return out
