"""Pairs of robots within a sensing range, without an all-pairs search.

Up to ``_BRUTE_FORCE_MAX`` robots a compiled all-pairs check (guidance.kernels) is
the cheapest. Above, a uniform cell list (cell side = range) bins the positions;
each robot is compared only with the robots in its own and the eight surrounding
cells. The cell list is vectorised: sorting, run-length lookup and pair expansion
use numpy primitives, so cost grows with N times the local density, not with N^2.
"""

from __future__ import annotations

import numpy as np

from guidance import kernels

_BRUTE_FORCE_MAX = 200  # up to this many robots the compiled all-pairs check is cheaper


def pairs_within(pos: np.ndarray, radius: float, members: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Directed pairs (i, j), i != j, with |pos_j - pos_i| <= radius.

    Parameters
    ----------
    pos : (N, 2) positions.
    radius : sensing range (> 0; ``inf`` means every pair).
    members : optional (M,) integer indices of the robots to consider (e.g. the
        active ones); others never appear in a pair.

    Returns
    -------
    (i, j) : two (P,) int64 arrays of indices into ``pos``; both (i, j) and (j, i)
    are present. Order is unspecified.
    """
    pos = np.asarray(pos, dtype=float)
    idx = np.arange(len(pos)) if members is None else np.asarray(members, dtype=np.int64)
    m = len(idx)
    if m < 2:
        empty = np.empty(0, dtype=np.int64)
        return empty, empty
    if not radius > 0:
        raise ValueError(f"sensing radius must be > 0, got {radius!r}")
    if m <= _BRUTE_FORCE_MAX or not np.isfinite(radius):
        return kernels.pairs_all(np.ascontiguousarray(pos), idx, float(radius) ** 2)
    a, b = _cell_pairs(pos[idx], float(radius))
    return idx[a], idx[b]


_OFFSETS = np.array([(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)], dtype=np.int64)


def _cell_pairs(pos: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    n = len(pos)
    cell = np.floor(pos / radius).astype(np.int64)
    cell -= cell.min(axis=0) - 1  # at least 1, so neighbour offsets stay >= 0
    ny = int(cell[:, 1].max()) + 2
    key = cell[:, 0] * ny + cell[:, 1]
    order = np.argsort(key, kind="stable")
    skey = key[order]
    head = np.empty(n, dtype=bool)
    head[0] = True
    np.not_equal(skey[1:], skey[:-1], out=head[1:])
    starts = np.flatnonzero(head)
    ukeys = skey[starts]
    counts = np.diff(np.append(starts, n))
    offs = _OFFSETS[:, 0] * ny + _OFFSETS[:, 1]
    # only the distinct occupied cells need a lookup; robots share their cell's result
    qkeys = ukeys[:, None] + offs[None, :]  # (C, 9)
    loc = np.searchsorted(ukeys, qkeys)
    loc_c = np.minimum(loc, len(ukeys) - 1)
    found = ukeys[loc_c] == qkeys
    ncount = np.where(found, counts[loc_c], 0)  # (C, 9)
    nstart = starts[loc_c]
    # per robot (sorted order): its cell's row
    cell_of = np.cumsum(head) - 1  # (n,) row into ukeys
    rc = ncount[cell_of].ravel()  # (n*9,)
    rs = nstart[cell_of].ravel()
    total = int(rc.sum())
    owner = np.repeat(np.repeat(np.arange(n), 9), rc)
    first = np.cumsum(rc) - rc
    within = np.arange(total) - np.repeat(first, rc)
    other = np.repeat(rs, rc) + within
    spos = pos[order]
    dx = spos[other, 0] - spos[owner, 0]
    dy = spos[other, 1] - spos[owner, 1]
    keep = dx * dx + dy * dy <= radius * radius
    keep &= owner != other
    return order[owner[keep]], order[other[keep]]


class VerletPairs:
    """Reuses a pair list built at ``radius + skin`` until some robot has moved more
    than ``skin / 2`` since the build (or the member set changed); each call returns
    exactly the pairs within ``radius``, the same set :func:`pairs_within` gives.

    Holds only the positions and pairs of the last build: no clock, no I/O.
    """

    def __init__(self, radius: float, skin: float) -> None:
        if not radius > 0:
            raise ValueError(f"sensing radius must be > 0, got {radius!r}")
        if not skin >= 0:
            raise ValueError(f"Verlet skin must be >= 0, got {skin!r}")
        self.radius = float(radius)
        self.skin = float(skin) if np.isfinite(radius) else 0.0
        self.radius2 = self.radius * self.radius
        self.half_skin2 = (self.skin / 2) ** 2  # a robot may move this far (squared) before a rebuild
        self.builds = 0
        # the last build: positions (N, 2), candidate pairs within radius + skin (a compiled
        # check may filter them itself: guidance.kernels.decide_all)
        self.ref: np.ndarray | None = None
        self._members: np.ndarray | None = None
        self._members_src: np.ndarray | None = None
        self.ci = self.cj = np.empty(0, dtype=np.int64)

    def pairs(self, pos: np.ndarray, members: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
        """Directed pairs within ``radius`` among ``members`` (all robots if None)."""
        pos = np.asarray(pos, dtype=float)
        mem = np.arange(len(pos)) if members is None else np.asarray(members, dtype=np.int64)
        if not np.isfinite(self.radius):
            return pairs_within(pos, self.radius, mem)
        self.refresh(pos, mem)
        return kernels.pairs_closer(pos, self.ci, self.cj, self.radius2)

    def refresh(self, pos: np.ndarray, mem: np.ndarray) -> None:
        """Rebuild the list at ``pos`` if it was not built for ``mem`` or some member has moved
        more than the half skin since (then pairs within ``radius`` may be missing)."""
        if not self.built_for(pos, mem) or kernels.max_displacement2(pos, self.ref, mem) > self.half_skin2:
            self.build(pos, mem)

    def built_for(self, pos: np.ndarray, mem: np.ndarray) -> bool:
        """Whether the current list was built for these members (its positions may be stale)."""
        return (self.ref is not None and self.ref.shape == pos.shape
                # the same read-only array as last time cannot have changed
                and ((mem is self._members_src and not mem.flags.writeable) or np.array_equal(mem, self._members)))

    def build(self, pos: np.ndarray, mem: np.ndarray) -> None:
        """Build the list now: the pairs among ``mem`` within radius + skin at ``pos``."""
        self.ci, self.cj = pairs_within(pos, self.radius + self.skin, mem)
        self.ref = np.array(pos, dtype=float)
        self._members = mem.copy()
        self._members_src = mem
        self.builds += 1


class CellSorted:
    """The work arrays of :func:`guidance.kernels.decide_cells` for a fleet of ``n``: the
    robots' cell-sorted order (kept from tick to tick: robots change cells rarely, so each
    tick's sort is an almost free insertion sort), the cell-sorted structure of arrays the
    pair loops read, and the per-robot results. Allocated once; nothing per tick.

    No candidate list is kept: each tick searches the cells (side = the sensing range) in the
    same loop that evaluates the pairs, each unordered pair once."""

    def __init__(self, n: int, radius: float) -> None:
        if not (radius > 0 and np.isfinite(radius)):
            raise ValueError(f"the cell search needs a finite sensing radius > 0, got {radius!r}")
        self.radius = float(radius)
        self.first = True  # the next tick sorts from scratch
        self.order = np.arange(n, dtype=np.int64)
        self.keys = np.empty(n, dtype=np.int64)
        self.soa = np.empty((14, n))
        self.known = np.empty(n, dtype=np.bool_)
        self.cells = np.empty((2, n + 1), dtype=np.int64)
        self.pairs = 0  # directed pairs within range at the last tick
        # the results: two sets used in turn, so a tick's arrays stay valid through the next
        # tick (the runner passes a tick's omega back as the next one's omega_last)
        self._out = [tuple(np.empty(n) for _ in range(3)) + (np.empty(n, dtype=np.int64),) for _ in range(2)]
        self._turn = 0

    def outputs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """This tick's (omega_ref, u_safe, omega, n_active) arrays to fill."""
        self._turn ^= 1
        return self._out[self._turn]
