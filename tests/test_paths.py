"""Paths: phi, gradient and Hessian against central differences and closed forms."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from guidance.paths import Circle, Ellipse, ImplicitPath, Superellipse, check_path_derivatives

PATHS = [
    Circle(3.0, center=(1.0, -2.0)),
    Ellipse(25.0, 13.0, rotation=-np.pi / 4),
    Ellipse(10.0, 7.0, center=(5.0, 5.0), rotation=0.3),
    Superellipse(6.0, 4.0, n=4.0, center=(-1.0, 2.0), rotation=0.7),
]


@pytest.mark.parametrize("path", PATHS, ids=lambda p: type(p).__name__)
def test_gradient_and_hessian_match_central_differences(path):
    rng = np.random.default_rng(1)
    pts = rng.uniform(-30, 30, size=(200, 2))
    g_err, h_err = check_path_derivatives(path, pts, step=1e-4)
    scale_g = np.abs(path.grad(pts)).max()
    scale_h = np.abs(path.hess(pts)).max()
    assert g_err <= 1e-6 * scale_g
    assert h_err <= 1e-5 * max(scale_h, 1e-12)


def test_ellipse_rotation_convention_is_counter_clockwise():
    # rotated pi/4 clockwise (rotation = -pi/4): the major axis points along (1, -1)
    e = Ellipse(25.0, 13.0, rotation=-np.pi / 4)
    tip = 25.0 * np.array([1.0, -1.0]) / np.sqrt(2.0)
    assert e.phi(tip) == pytest.approx(0.0, abs=1e-12)
    assert e.phi(25.0 * np.array([1.0, 1.0]) / np.sqrt(2.0)) > 2.0  # minor axis is only 13


def test_point_at_lies_on_requested_level():
    e = Ellipse(20.0, 12.0, center=(3.0, 4.0), rotation=0.4)
    t = np.linspace(0, 2 * np.pi, 50)
    for level in (-0.5, 0.0, 1.2):
        assert np.allclose(e.phi(e.point_at(t, level)), level, atol=1e-12)


def test_circle_is_exact_on_radius_and_perimeter():
    c = Circle(4.0)
    assert c.phi(np.array([4.0, 0.0])) == 0.0
    assert c.perimeter() == pytest.approx(2 * np.pi * 4.0, rel=1e-12)


def test_user_implicit_path_is_checked_like_the_builtins():
    # the unit circle written by hand as phi = x^2 + y^2 - 1
    path = ImplicitPath(lambda p: p[..., 0] ** 2 + p[..., 1] ** 2 - 1,
                        lambda p: 2 * p,
                        lambda p: np.broadcast_to(2 * np.eye(2), p.shape[:-1] + (2, 2)))
    g_err, h_err = check_path_derivatives(path, np.random.default_rng(0).normal(size=(20, 2)))
    assert g_err < 1e-8 and h_err < 1e-8
    # a wrong gradient is caught
    wrong = ImplicitPath(path.phi_fn, lambda p: p, path.hess_fn)
    assert check_path_derivatives(wrong, np.ones((3, 2)))[0] > 0.5


@pytest.mark.parametrize("bad", [dict(a=0.0, b=1.0), dict(a=1.0, b=-2.0), dict(a=np.nan, b=1.0)])
def test_bad_ellipse_is_rejected(bad):
    with pytest.raises(ValueError, match="semi-axes"):
        Ellipse(**bad)


def test_superellipse_exponent_below_two_is_rejected():
    with pytest.raises(ValueError, match="exponent"):
        Superellipse(1.0, 1.0, n=1.5)


@settings(max_examples=60, deadline=None)
@given(st.floats(2.0, 8.0), st.floats(0.5, 10), st.floats(0.5, 10), st.floats(-3, 3))
def test_superellipse_is_convex(n, a, b, rot):
    # convexity of the sub-level set: the Hessian of phi is positive semi-definite
    s = Superellipse(a, b, n=n, rotation=rot)
    p = np.random.default_rng(0).uniform(-2 * max(a, b), 2 * max(a, b), size=(64, 2))
    hess = s.hess(p)
    eig = np.linalg.eigvalsh(hess)
    # tolerance relative to the Hessian's size (values reach ~1e8 for thin, high-n shapes)
    assert eig.min() >= -1e-12 * np.abs(hess).max()


def test_ellipse_terms_match_phi_grad_hess():
    """The one-frame-change ``terms`` hot path gives what phi, grad and hess give."""
    from guidance.gvf import path_terms

    rng = np.random.default_rng(7)
    pts = rng.uniform(-900.0, 900.0, size=(50, 2))
    for path in (Ellipse(450.0, 280.0, center=(30.0, -20.0), rotation=-np.pi / 4), Circle(300.0, (5.0, 7.0))):
        e, nx, ny, hxx, hxy, hyx, hyy = path.terms(pts)
        h = path.hess(pts)
        np.testing.assert_allclose(e, path.phi(pts), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(np.stack((nx, ny), -1), path.grad(pts), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(np.broadcast_to([[hxx, hxy], [hyx, hyy]], h.shape), h, rtol=1e-12, atol=1e-18)

        class Generic:  # the same path without ``terms``: path_terms falls back to phi/grad/hess
            phi, grad, hess = path.phi, path.grad, path.hess

        for a, b in zip(path_terms(Generic(), pts), path.terms(pts)):
            np.testing.assert_allclose(np.broadcast_to(a, e.shape), np.broadcast_to(b, e.shape),
                                       rtol=1e-12, atol=1e-15)
