"""One companion's decision in one compiled call (guidance.kernels.decide_single,
decide_states) against the array path it replaces (GuidanceCore.decide_one): the same
numbers, on random encounters of every shipped scenario whose guidance takes it, with the
lead, rate bands, distrusted rates and active constraints all exercised."""

from __future__ import annotations

import copy
import math
import random
from dataclasses import astuple, replace

import numpy as np
import pytest

from comms.neighbour_msg import NeighbourState
from shoal import scenario
from shoal.exchange import PairSet
from shoal.sitl import OwnState, decide_companion
from guidance.types import NeighbourRate
from shoal.swarm import core_from_scenario, spec_from_scenario

FAST = ["fw_mother_ship", "arduplane_ellipse", "mother_ship", "pair_overtaking"]
GENERAL = ["fw_counter_rotating", "counter_rotating"]  # group relations: decide_one's arrays


def _libm_like_numpy() -> bool:
    """numpy's sin, cos and arctan2 give libm's bits here (on machines where numpy uses
    its own SIMD versions they may differ in the last bit, and then only closeness holds)."""
    x = np.random.default_rng(0).uniform(-10.0, 10.0, 20000)
    return (np.array_equal(np.sin(x), [math.sin(v) for v in x])
            and np.array_equal(np.cos(x), [math.cos(v) for v in x])
            and np.array_equal(np.arctan2(x, x[::-1]), [math.atan2(a, b) for a, b in zip(x, x[::-1])]))


EXACT = _libm_like_numpy()


def _same(a, b) -> None:
    if EXACT:
        assert a == b
    else:
        assert a[3] == b[3] and np.allclose(a[:3], b[:3], rtol=0.0, atol=1e-12)


def _core(name, change=None):
    sc = scenario.load(f"scenarios/{name}.toml")
    if change is not None:
        sc = change(sc)
    sp = spec_from_scenario(sc)
    return sp, core_from_scenario(sc, sp)


def _encounter(rng, sp, aid):
    """A random own state and up to 7 neighbours around it, some of them close enough for
    active constraints."""
    m = int(rng.integers(0, min(8, sp.n)))
    others = [q for q in range(sp.n) if q != aid]
    j = np.asarray(rng.choice(others, size=m, replace=False), dtype=np.int64)
    x, y = rng.uniform(-300.0, 300.0, 2)
    own = (float(x), float(y), float(rng.uniform(-4, 4)), float(rng.uniform(5, 30)),
           float(rng.uniform(-0.3, 0.3)) if rng.random() < 0.8 else 0.0)
    pos = np.array([x, y]) + rng.normal(0.0, 30.0, (m, 2))
    c, s = rng.uniform(-4, 4, m), rng.uniform(5, 30, m)
    return own, j, pos, c, s, rng.uniform(-0.3, 0.3, m) * (rng.random(m) < 0.8)


# guidance the kernel must hand to decide_one (single_fast False), and one it covers itself
VARIANTS = {
    "wind": (lambda sc: replace(sc, aircraft=replace(sc.aircraft, wind_enu_m_s=(4.0, -2.0, 0.0))), False),
    "u-turn guard": (lambda sc: replace(sc, guidance=replace(sc.guidance, max_outward_deg=100.0)), False),
    "superellipse": (lambda sc: replace(sc, path=replace(sc.path, kind="superellipse", n=4.0)), False),
    "rates distrusted": (lambda sc: replace(sc, guidance=replace(sc.guidance, neighbour_rate=NeighbourRate.WORST_CASE)),
                         True),
}


@pytest.mark.parametrize("name", [*FAST, *(f"fw_mother_ship+{v}" for v in VARIANTS)])
def test_decide_single_is_decide_one(name):
    base, _, variant = name.partition("+")
    change, fast = VARIANTS[variant] if variant else (None, True)
    sp, core = _core(base, change)
    assert core.single_fast is fast
    rng = np.random.default_rng(11)
    active = 0
    for _ in range(1500):
        aid = int(rng.integers(sp.n))
        own, j, pos, c, s, w = _encounter(rng, sp, aid)
        m = j.size
        spread = None
        if rng.random() < 0.3:  # a rate band on some pairs (guidance.stale), none on others
            spread = rng.uniform(0.0, 0.1, m)
            spread[rng.random(m) < 0.3] = np.nan
        ps = PairSet(i=np.full(m, aid), j=j, pos=pos, vel=s[:, None] * np.stack((np.cos(c), np.sin(c)), -1), omega=w,
                     known=rng.random(m) < 0.7, r_c3bf_m=sp.r_c3bf_m[aid] * rng.uniform(1.0, 1.5, m),
                     age=np.zeros(m), lost=np.zeros(m, dtype=bool), spread=spread)
        got = core.decide_single(aid, *own, ps)
        d = core.decide_one(aid, *own, ps)
        _same(got, (float(d.omega[aid]), float(d.omega_ref[aid]), float(d.u_safe[aid]), int(d.n_active[aid])))
        active += got[3] > 0
    assert active > 50  # the constraints were exercised, not only the GVF (70 in 1500 for the pair)


@pytest.mark.parametrize("name", FAST)
def test_decide_companion_from_states_is_the_array_path(name):
    """decide_companion's compiled path (range filter, velocities and law in one call) gives
    what the PairSet + decide_one path gives; the neighbours' order changes no bit."""
    sp, core = _core(name)
    arrays = copy.copy(core)
    arrays.single_fast = False  # decide_companion's array branch (PairSet, decide_one), as other guidance takes
    rng = np.random.default_rng(12)
    f = lambda v: float(np.float32(v))  # noqa: E731  (as on the wire)
    active = 0
    for _ in range(800):
        aid = int(rng.integers(sp.n))
        own, j, pos, c, s, w = _encounter(rng, sp, aid)
        pos = pos * rng.choice([1.0, 8.0])  # some neighbours beyond the sensing range
        nb = [NeighbourState(int(q), int(sp.group[q]), 1, 0.0, f(pos[k, 0]), f(pos[k, 1]), 100.0, f(c[k]), f(s[k]),
                             f(w[k]), f(s[k])) for k, q in enumerate(j)]
        o = OwnState(own[0], own[1], 100.0, own[2], own[3], own[3], 0.0, 0.0, 0.0, own[4])
        got = decide_companion(core, aid, o, nb)
        _same(astuple(decide_companion(arrays, aid, o, nb)), astuple(got))  # the same function's array branch
        random.Random(aid).shuffle(nb)
        assert decide_companion(core, aid, o, nb) == got
        active += got.n_constraints > 0
    assert active > 10  # (16 in 800 for the pair)


@pytest.mark.parametrize("name", GENERAL)
def test_guidance_the_kernel_does_not_cover_takes_the_array_path(name):
    sp, core = _core(name)
    assert not core.single_fast  # group relations
    rng = np.random.default_rng(13)
    aid = 1
    own, j, pos, c, s, w = _encounter(rng, sp, aid)
    m = j.size
    ps = PairSet(i=np.full(m, aid), j=j, pos=pos, vel=s[:, None] * np.stack((np.cos(c), np.sin(c)), -1), omega=w,
                 known=np.ones(m, dtype=bool), r_c3bf_m=np.full(m, sp.r_c3bf_m[aid]), age=np.zeros(m),
                 lost=np.zeros(m, dtype=bool))
    d = core.decide_one(aid, *own, ps)
    assert core.decide_single(aid, *own, ps) == (float(d.omega[aid]), float(d.omega_ref[aid]),
                                                 float(d.u_safe[aid]), int(d.n_active[aid]))
    with pytest.raises(ValueError, match="decide_states: this guidance needs decide_one"):
        core.decide_states(aid, *own, np.zeros((0, 6)))


@pytest.mark.parametrize("bad", [1.5, -1.0, "n", math.nan, math.inf])
def test_decide_states_names_a_neighbour_id_outside_the_roster(bad):
    """The compiled call checks every row's id before using any (a bad one is an error,
    even in a row beyond the sensing range, and whatever its place among the rows)."""
    sp, core = _core("fw_mother_ship")
    assert core.single_fast
    own = (0.0, 0.0, 0.3, 20.0, 0.0)
    good = np.array([[1.0, 30.0, 5.0, 0.3, 18.0, 0.0]])
    assert core.decide_states(0, *own, good)[3] >= 0
    far = [2.0, 1e6, 1e6, 0.0, 18.0, 0.0]
    far[0] = float(sp.n) if bad == "n" else bad
    for rows in ([far, good[0]], [good[0], far]):
        with pytest.raises(ValueError, match=f"neighbour ids must be whole numbers 0..{sp.n - 1}"):
            core.decide_states(0, *own, np.array(rows))
