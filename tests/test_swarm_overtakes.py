"""shoal swarm's pass counter (shoal.flight_swarm.overtakes) on tracks built by hand: a pass
after both aircraft joined the path is counted with its side; an order change while one is
still converging to the path is counted apart, not as an overtake."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shoal import scenario
from shoal.flight_swarm import overtakes

ROOT = Path(__file__).resolve().parent.parent


def _track(sc, t, theta, offset_m):
    """A track at path angle theta (rad, about the centre), offset_m outside the ellipse."""
    a, b = sc.path.a, sc.path.b
    cx, cy = sc.path.center
    # a point at offset from the ellipse along the radial direction, enough for phi's sign
    k = 1.0 + offset_m / np.hypot(a * np.cos(theta), b * np.sin(theta))
    return {"wall_s": t, "x_m": cx + k * a * np.cos(theta), "y_m": cy + k * b * np.sin(theta)}


def _rows(t0, t1):
    return [{"phase": "flying", "wall_s": str(t0)}, {"phase": "flying", "wall_s": str(t1)}]


def _bump(peak_m):
    """On the path, swinging peak_m out (or in) around the pass at t = 30 s."""
    return lambda t: peak_m * np.exp(-(((t - 30.0) / 8.0) ** 2))


def _two(sc, fast_offset_at, slow_offset_at):
    t = np.arange(0.0, 60.0, 0.1)
    sigma = 1.0 if sc.groups[0].direction.name.lower().startswith("clock") else -1.0
    # clockwise: the angle decreases; the fast one starts 0.5 rad behind and gains 1 rad in 60 s
    slow = _track(sc, t, 1.0 - sigma * 0.01 * t, slow_offset_at(t))
    fast = _track(sc, t, 1.5 - sigma * (0.01 * t + t / 60.0), fast_offset_at(t))
    return {0: slow, 1: fast}, {0: _rows(0.0, 59.9), 1: _rows(0.0, 59.9)}


def test_a_pass_after_both_joined_is_counted_with_its_side():
    sc = scenario.load(ROOT / "scenarios" / "arduplane_ellipse.toml")
    tel, rows = _two(sc, _bump(20.0), lambda t: np.zeros_like(t))  # fast swings 20 m out, slow on the path
    ov = overtakes(tel, sc, rows)
    assert ov["count"] == 1 and ov["outside"] == 1 and ov["while_joining"] == 0, ov
    e = ov["events"][0]
    assert e["overtaker"] == 1 and e["overtaken"] == 0 and e["overtaker_path_m"] > e["overtaken_path_m"]
    tel, rows = _two(sc, _bump(-20.0), lambda t: np.zeros_like(t))  # the fast one passes inside
    ov = overtakes(tel, sc, rows)
    assert ov["count"] == 1 and ov["outside"] == 0, ov


def test_an_order_change_while_one_still_converges_is_not_an_overtake():
    sc = scenario.load(ROOT / "scenarios" / "arduplane_ellipse.toml")
    # the slow one converges from 80 m outside, reaching the path only at t = 50 s, after the pass
    tel, rows = _two(sc, lambda t: np.zeros_like(t), lambda t: np.maximum(80.0 * (1 - t / 50.0), 0.0))
    ov = overtakes(tel, sc, rows)
    assert ov["count"] == 0 and ov["outside"] == 0 and ov["while_joining"] == 1, ov
