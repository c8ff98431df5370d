"""Convex closed paths as implicit functions.

A path is the zero level set of phi: R^2 -> R. Every path gives, for positions
``p`` of shape (..., 2) in metres (local ENU) or the paper's unit-less L:

* ``phi(p)`` -> (...,) the path error e = phi(p),
* ``grad(p)`` -> (..., 2) the normal n = grad phi,
* ``hess(p)`` -> (..., 2, 2) the Hessian H of phi.

The GVF needs phi to be C^2 and regular (n != 0) near the path.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Callable, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Path(Protocol):
    """Anything with phi, grad and hess over (..., 2) positions."""

    def phi(self, p: np.ndarray) -> np.ndarray: ...

    def grad(self, p: np.ndarray) -> np.ndarray: ...

    def hess(self, p: np.ndarray) -> np.ndarray: ...


def _rotation(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return np.array([[c, -s], [s, c]])


@dataclass(frozen=True)
class _Framed:
    """Shared centre/rotation handling: local coordinates p' = R(-rot) (p - c)."""

    center: tuple[float, float] = (0.0, 0.0)
    rotation: float = 0.0  # rad, counter-clockwise; the seed's "pi/4 clockwise" is -pi/4
    _rot: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_rot", _rotation(float(self.rotation)))

    def _local(self, p: np.ndarray) -> np.ndarray:
        # row vectors: p' = (p - c) R  equals R^T (p - c)
        return (np.asarray(p, dtype=float) - np.asarray(self.center, dtype=float)) @ self._rot

    def _grad_world(self, g_local: np.ndarray) -> np.ndarray:
        return g_local @ self._rot.T

    def _hess_world(self, h_local: np.ndarray) -> np.ndarray:
        return self._rot @ h_local @ self._rot.T


@dataclass(frozen=True)
class Ellipse(_Framed):
    """phi = (x'/a)^2 + (y'/b)^2 - 1 in the ellipse's centred, rotated frame.

    Parameters
    ----------
    a, b : semi-axes along the ellipse's own x' and y' axes (same unit as p).
    center : centre in the world frame.
    rotation : rad, counter-clockwise from world +x to the ellipse's x' axis.
    """

    a: float = 1.0
    b: float = 1.0

    def __init__(self, a: float, b: float, center=(0.0, 0.0), rotation: float = 0.0) -> None:
        if not (np.isfinite(a) and np.isfinite(b) and a > 0 and b > 0):
            raise ValueError(f"Ellipse semi-axes must be finite and > 0, got a={a!r}, b={b!r}")
        object.__setattr__(self, "a", float(a))
        object.__setattr__(self, "b", float(b))
        object.__setattr__(self, "center", (float(center[0]), float(center[1])))
        object.__setattr__(self, "rotation", float(rotation))
        _Framed.__post_init__(self)

    def terms(self, p: np.ndarray) -> tuple:
        """(phi, grad_x, grad_y, H_xx, H_xy, H_yx, H_yy) at p (..., 2) in one frame change
        (see :func:`guidance.gvf.path_terms`); the Hessian entries are constants."""
        from guidance import kernels  # numba is imported when a path is first evaluated, not on import

        p = np.asarray(p, dtype=float)
        k = self.kernel_consts.tolist()
        e, gx, gy = kernels.ellipse_terms(p[..., 0], p[..., 1], *k[:8])
        return e, gx, gy, *k[8:]

    @cached_property
    def kernel_consts(self) -> np.ndarray:
        """(cx, cy, R00, R01, R10, R11, 1/a^2, 1/b^2, H_xx, H_xy, H_yx, H_yy): the frame and
        the constant Hessian, as guidance.kernels takes them."""
        h = self._hess_world(np.diag([2.0 / self.a**2, 2.0 / self.b**2]))
        return np.array([*self.center, *self._rot.ravel(), 1.0 / self.a**2, 1.0 / self.b**2, *h.ravel()])

    def phi(self, p: np.ndarray) -> np.ndarray:
        q = self._local(p)
        return (q[..., 0] / self.a) ** 2 + (q[..., 1] / self.b) ** 2 - 1.0

    def grad(self, p: np.ndarray) -> np.ndarray:
        q = self._local(p)
        g = np.stack((2.0 * q[..., 0] / self.a**2, 2.0 * q[..., 1] / self.b**2), axis=-1)
        return self._grad_world(g)

    def hess(self, p: np.ndarray) -> np.ndarray:
        h = self._hess_world(np.diag([2.0 / self.a**2, 2.0 / self.b**2]))
        shape = np.shape(p)[:-1] + (2, 2)
        return np.broadcast_to(h, shape)

    def point_at(self, angle_rad: np.ndarray, level: float = 0.0) -> np.ndarray:
        """Points on the level set phi = level at parametric angle (..., ) -> (..., 2)."""
        scale = np.sqrt(1.0 + level)
        t = np.asarray(angle_rad, dtype=float)
        local = np.stack((scale * self.a * np.cos(t), scale * self.b * np.sin(t)), axis=-1)
        return local @ self._rot.T + np.asarray(self.center)

    def perimeter(self) -> float:
        """Ramanujan's second approximation (relative error < 1e-9 for b/a > 0.2)."""
        a, b = self.a, self.b
        hh = ((a - b) / (a + b)) ** 2
        return float(np.pi * (a + b) * (1 + 3 * hh / (10 + np.sqrt(4 - 3 * hh))))


class Circle(Ellipse):
    """phi = |p - c|^2 / R^2 - 1 (an ellipse with a = b = radius)."""

    def __init__(self, radius: float, center=(0.0, 0.0)) -> None:
        super().__init__(radius, radius, center=center, rotation=0.0)

    @property
    def radius(self) -> float:
        return self.a


@dataclass(frozen=True)
class Superellipse(_Framed):
    """phi = |x'/a|^n + |y'/b|^n - 1 with n >= 2: convex, C^2, a rounded rectangle for large n.

    n = 2 is the ellipse; n = 4 is the classic "squircle" for a = b.
    """

    a: float = 1.0
    b: float = 1.0
    n: float = 4.0

    def __init__(self, a: float, b: float, n: float = 4.0, center=(0.0, 0.0),
                 rotation: float = 0.0) -> None:
        if not (a > 0 and b > 0):
            raise ValueError(f"Superellipse semi-axes must be > 0, got a={a!r}, b={b!r}")
        if not n >= 2:
            raise ValueError(f"Superellipse exponent n must be >= 2 (C^2 and convex), got {n!r}")
        object.__setattr__(self, "a", float(a))
        object.__setattr__(self, "b", float(b))
        object.__setattr__(self, "n", float(n))
        object.__setattr__(self, "center", (float(center[0]), float(center[1])))
        object.__setattr__(self, "rotation", float(rotation))
        _Framed.__post_init__(self)

    def _uv(self, p):
        q = self._local(p)
        return q[..., 0] / self.a, q[..., 1] / self.b

    def phi(self, p: np.ndarray) -> np.ndarray:
        u, v = self._uv(p)
        return np.abs(u) ** self.n + np.abs(v) ** self.n - 1.0

    def grad(self, p: np.ndarray) -> np.ndarray:
        u, v = self._uv(p)
        n = self.n
        g = np.stack((n / self.a * np.sign(u) * np.abs(u) ** (n - 1),
                      n / self.b * np.sign(v) * np.abs(v) ** (n - 1)), axis=-1)
        return self._grad_world(g)

    def hess(self, p: np.ndarray) -> np.ndarray:
        u, v = self._uv(p)
        n = self.n
        hl = np.zeros(np.shape(u) + (2, 2))
        hl[..., 0, 0] = n * (n - 1) / self.a**2 * np.abs(u) ** (n - 2)
        hl[..., 1, 1] = n * (n - 1) / self.b**2 * np.abs(v) ** (n - 2)
        return self._rot @ hl @ self._rot.T


@dataclass(frozen=True)
class ImplicitPath:
    """A user's own path: three callables over (..., 2) positions.

    ``phi(p) -> (...,)``, ``grad(p) -> (..., 2)``, ``hess(p) -> (..., 2, 2)``.
    Use :func:`check_path_derivatives` to verify grad and hess by finite differences.
    """

    phi_fn: Callable[[np.ndarray], np.ndarray]
    grad_fn: Callable[[np.ndarray], np.ndarray]
    hess_fn: Callable[[np.ndarray], np.ndarray]

    def phi(self, p: np.ndarray) -> np.ndarray:
        return np.asarray(self.phi_fn(np.asarray(p, dtype=float)), dtype=float)

    def grad(self, p: np.ndarray) -> np.ndarray:
        return np.asarray(self.grad_fn(np.asarray(p, dtype=float)), dtype=float)

    def hess(self, p: np.ndarray) -> np.ndarray:
        return np.asarray(self.hess_fn(np.asarray(p, dtype=float)), dtype=float)


def check_path_derivatives(path: Path, points: np.ndarray, step: float = 1e-5) -> tuple[float, float]:
    """Largest absolute error of grad and hess against central differences at ``points`` (M, 2).

    Returns (grad_error, hess_error). Useful to validate an :class:`ImplicitPath`.
    """
    pts = np.asarray(points, dtype=float)
    eye = np.eye(2) * step
    g_fd = np.stack([(path.phi(pts + eye[k]) - path.phi(pts - eye[k])) / (2 * step) for k in range(2)], -1)
    h_fd = np.stack([(path.grad(pts + eye[k]) - path.grad(pts - eye[k])) / (2 * step) for k in range(2)], -1)
    return float(np.max(np.abs(g_fd - path.grad(pts)))), float(np.max(np.abs(h_fd - path.hess(pts))))
