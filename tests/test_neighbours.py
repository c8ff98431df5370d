"""Neighbour search equals the all-pairs answer; the Verlet list stays exact."""

import numpy as np
from hypothesis import example, given, settings, strategies as st

from guidance.neighbours import VerletPairs, pairs_within


def _brute(pos, radius, members=None):
    idx = np.arange(len(pos)) if members is None else np.asarray(members)
    out = set()
    for a in idx:
        for b in idx:
            if a != b and np.hypot(*(pos[b] - pos[a])) <= radius:
                out.add((int(a), int(b)))
    return out


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 300), st.floats(0.2, 5.0), st.integers(0, 1000), st.floats(1.0, 40.0))
@example(12, 2.0, 1, 10.0)  # the compiled all-pairs search
@example(260, 2.0, 1, 20.0)  # the cell list (above _BRUTE_FORCE_MAX)
def test_cell_list_matches_all_pairs(n, radius, seed, extent):
    pos = np.random.default_rng(seed).uniform(-extent, extent, size=(n, 2))
    i, j = pairs_within(pos, radius)
    got = set(zip(i.tolist(), j.tolist()))
    assert got == _brute(pos, radius)
    assert len(got) == len(i)  # no duplicates


def test_members_restrict_the_pairs():
    pos = np.random.default_rng(2).uniform(-5, 5, size=(120, 2))
    members = np.arange(0, 120, 3)
    i, j = pairs_within(pos, 2.0, members)
    assert set(zip(i.tolist(), j.tolist())) == _brute(pos, 2.0, members)


def test_infinite_range_gives_every_pair():
    pos = np.random.default_rng(0).normal(size=(70, 2))
    i, j = pairs_within(pos, np.inf)
    assert len(i) == 70 * 69


def test_verlet_list_is_exact_while_robots_move():
    rng = np.random.default_rng(5)
    pos = rng.uniform(0, 30, size=(400, 2))
    vl = VerletPairs(2.0, skin=0.8)
    for step in range(60):
        pos = pos + rng.normal(scale=0.05, size=pos.shape)
        members = np.arange(400) if step < 30 else np.arange(0, 400, 2)
        i, j = vl.pairs(pos, members)
        ri, rj = pairs_within(pos, 2.0, members)
        assert set(zip(i.tolist(), j.tolist())) == set(zip(ri.tolist(), rj.tolist()))
    assert 2 <= vl.builds < 60  # it did reuse its list
