"""Overtaking rule and swarm law (seed paper, Definition "Overtaking" and eq. u_safe_coop).

For each directed pair (i overtakes j) with C3BF terms from :func:`guidance.c3bf.pair_terms`:

* overtaking rule, both orbit directions: j is in N_i when sigma_i Lg h^i > 0;
* a constraint is *active* when j in N_i, Psi < 0 and |Lg h^i| >= the singularity
  guard; then u_safe^ij = -Psi / Lg h^i (which has the sign of sigma_i);
* swarm law: u_safe^i = sigma_i max_j (sigma_i u_safe^ij), 0 with no active constraint;
* omega_i = omega_ref_i + u_safe^i, clipped to +/- omega_max_i.

omega_j in Psi is the neighbour's last applied turn rate when known, otherwise the
worst case: the term Lg h^j omega_j is replaced by -|Lg h^j| omega_max_j (seed,
Remark on local information). A static obstacle has v_j = 0, so Lg h^j = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from guidance import kernels
from guidance.kernels import N_FLAGS, N_TERMS, Flag, Term
from guidance.c3bf import PairTerms, pair_terms, terms_xy
from guidance.gvf import rot_e


@dataclass(slots=True)
class Constraints:
    """Per-pair results, each (P,): the terms, Psi, u_safe^ij and the rule's flags.

    in_ni : sigma_i Lg h^i > 0 (j is in N_i); active : in_ni, Psi < 0 and not guarded;
    guarded : in N_i with Psi < 0 but |Lg h^i| below the guard, hence ignored.
    """

    terms: PairTerms
    psi: np.ndarray
    u_ij: np.ndarray
    in_ni: np.ndarray
    active: np.ndarray
    guarded: np.ndarray


def pair_constraints(p_i: np.ndarray, v_i: np.ndarray, omega_ref_i: np.ndarray,
                     p_j: np.ndarray, v_j: np.ndarray, omega_j: np.ndarray,
                     omega_j_known: np.ndarray, omega_max_j: np.ndarray,
                     r_c3bf_m: np.ndarray, d: np.ndarray, gamma: np.ndarray, sigma_i: np.ndarray,
                     lg_guard: float) -> Constraints:
    """Evaluate the overtaking rule and u_safe^ij for P directed pairs.

    All array arguments are per pair: positions/velocities (P, 2), the rest (P,)
    (scalars broadcast). ``omega_j_known`` is a bool mask; where False the worst case
    -|Lg h^j| omega_max_j is used. Pass v_j = 0 and omega_j = 0 for static obstacles.
    ``r_c3bf_m`` (the C3BF's working radius, m), ``d``, ``gamma`` are robot i's (the
    overtaker's) parameters.
    """
    t = pair_terms(p_i, v_i, p_j, v_j, r_c3bf_m, d)
    return _rule(t, omega_ref_i, omega_j, omega_j_known, omega_max_j, gamma, sigma_i, lg_guard)


def _rule(t: PairTerms, omega_ref_i, omega_j, omega_j_known, omega_max_j, gamma, sigma_i,
          lg_guard, omega_j_spread=None) -> Constraints:
    spread = np.nan if omega_j_spread is None else omega_j_spread
    psi, u_ij, in_ni, active, guarded = kernels.overtaking_rule(
        t.lf, t.lg_i, t.lg_j, t.h, omega_ref_i, omega_j, omega_j_known, spread, omega_max_j, gamma, sigma_i,
        lg_guard)
    return Constraints(terms=t, psi=psi, u_ij=u_ij, in_ni=in_ni, active=active, guarded=guarded)


def combine(n: int, pair_i: np.ndarray, c: Constraints, sigma: np.ndarray) -> np.ndarray:
    """u_safe^i = sigma_i max_j (sigma_i u_safe^ij) over active constraints; (n,) array."""
    best = np.zeros(n)
    sel = np.flatnonzero(c.active)
    if sel.size:
        ii = pair_i[sel]
        np.maximum.at(best, ii, np.asarray(sigma, dtype=float)[ii] * c.u_ij[sel])
    return np.asarray(sigma, dtype=float) * best


class SwarmStep:
    """Result of the swarm law for N robots: (N,) omega, u_safe and active-constraint count,
    plus the per-pair :class:`Constraints` for diagnostics.

    The compiled pass (:func:`swarm_law`, ``kernels.decide_all``) fills two blocks, ``terms``
    (N_TERMS, P), rows :class:`guidance.kernels.Term` (rho, q, h, Lf h, Lg h^i, Lg h^j, |p|, Psi,
    u_safe^ij), and ``flags`` (N_FLAGS, P), rows :class:`guidance.kernels.Flag` (inside, in N_i,
    active, guarded); :attr:`constraints` views them on first use (the
    batch log reads the blocks themselves). :attr:`blocks` stacks them from
    ``constraints`` when the step was built from separate arrays."""

    __slots__ = ("omega", "u_safe", "n_active", "_constraints", "_blocks")

    def __init__(self, omega: np.ndarray, u_safe: np.ndarray, n_active: np.ndarray,
                 constraints: Constraints | None = None, blocks: tuple | None = None) -> None:
        if constraints is None and blocks is None:
            raise ValueError("a SwarmStep needs its constraints or their blocks")
        self.omega, self.u_safe, self.n_active = omega, u_safe, n_active
        self._constraints, self._blocks = constraints, blocks

    @property
    def constraints(self) -> Constraints:
        if self._constraints is None:
            terms, flags = self._blocks
            t = PairTerms(rho=terms[Term.RHO], q=terms[Term.Q], h=terms[Term.H], lf=terms[Term.LF],
                          lg_i=terms[Term.LG_I], lg_j=terms[Term.LG_J], dist=terms[Term.DIST],
                          inside=flags[Flag.INSIDE])
            self._constraints = Constraints(terms=t, psi=terms[Term.PSI], u_ij=terms[Term.U_IJ],
                                            in_ni=flags[Flag.IN_NI], active=flags[Flag.ACTIVE],
                                            guarded=flags[Flag.GUARDED])
        return self._constraints

    @property
    def blocks(self) -> tuple[np.ndarray, np.ndarray]:
        """(terms (N_TERMS, P), flags (N_FLAGS, P)) as described above."""
        if self._blocks is None:
            c = self._constraints
            t = c.terms
            terms = np.empty((N_TERMS, len(c.psi)))
            flags = np.empty((N_FLAGS, len(c.psi)), dtype=bool)
            for row, value in ((Term.RHO, t.rho), (Term.Q, t.q), (Term.H, t.h), (Term.LF, t.lf),
                               (Term.LG_I, t.lg_i), (Term.LG_J, t.lg_j), (Term.DIST, t.dist), (Term.PSI, c.psi),
                               (Term.U_IJ, c.u_ij)):
                terms[row] = value
            for row, value in ((Flag.INSIDE, t.inside), (Flag.IN_NI, c.in_ni), (Flag.ACTIVE, c.active),
                               (Flag.GUARDED, c.guarded)):
                flags[row] = value
            self._blocks = (terms, flags)
        return self._blocks


def swarm_law(pos: np.ndarray, vel: np.ndarray, omega_ref: np.ndarray,
              pair_i: np.ndarray, pair_j: np.ndarray, *, omega_last: np.ndarray,
              omega_known: np.ndarray, omega_max: np.ndarray, r_c3bf_m: np.ndarray, d: np.ndarray,
              gamma: np.ndarray, sigma: np.ndarray, lg_guard: float,
              static_pair: np.ndarray | None = None,
              unknown_rate_pair: np.ndarray | None = None, wind=(0.0, 0.0)) -> SwarmStep:
    """Safe turn rates for N robots from true states (the batch, perfect-comms case).

    Parameters
    ----------
    pos, vel : (N, 2) positions and ground velocities.
    omega_ref : (N,) GVF turn rates.
    pair_i, pair_j : (P,) directed candidate pairs (i considers j).
    omega_last : (N,) each robot's last applied turn rate; omega_known : (N,) bool,
        whether the others may use it (False: worst case).
    omega_max, r_c3bf_m, d, gamma, sigma : (N,) per-robot limits and C3BF parameters
        (r_c3bf_m: the C3BF's working radius, m).
    lg_guard : singularity guard on |Lg h^i|.
    static_pair : optional (P,) bool, pairs where j is treated as a static obstacle.
    unknown_rate_pair : optional (P,) bool, pairs where j's turn rate is never trusted
        (a non-cooperating obstacle: worst case -|Lg h^j| omega_max_j).
    wind : constant wind (east, north); with wind, every turn rate (omega_ref, omega_last,
        omega_max and the result) is the air-relative heading rate (guidance.wind).
    """
    n = len(pos)
    p = len(pair_i)
    terms = np.empty((N_TERMS, p))
    flags = np.empty((N_FLAGS, p), dtype=bool)
    u_safe, omega = np.empty(n), np.empty(n)
    n_active = np.empty(n, dtype=np.int64)
    f8 = lambda x: np.ascontiguousarray(x, dtype=float)  # noqa: E731
    kernels.swarm_pairs(f8(pos), f8(vel), f8(omega_ref), np.asarray(pair_i, dtype=np.int64),
                        np.asarray(pair_j, dtype=np.int64), f8(omega_last), np.asarray(omega_known, dtype=bool),
                        _NONE if static_pair is None else np.asarray(static_pair, dtype=bool),
                        _NONE if unknown_rate_pair is None else np.asarray(unknown_rate_pair, dtype=bool),
                        _per_robot(omega_max, n), _per_robot(r_c3bf_m, n), _per_robot(d, n), _per_robot(gamma, n),
                        _per_robot(sigma, n), float(lg_guard), float(wind[0]), float(wind[1]), terms, flags,
                        u_safe, omega, n_active)
    return SwarmStep(omega, u_safe, n_active, blocks=(terms, flags))


_NONE = np.zeros(0, dtype=bool)


def _per_robot(x, n: int) -> np.ndarray:
    """(n,) float64 contiguous from a scalar or an (n,) array."""
    x = np.asarray(x, dtype=float)
    return np.full(n, float(x)) if x.ndim == 0 else np.ascontiguousarray(x)


def swarm_law_pairs(pos: np.ndarray, vel: np.ndarray, omega_ref: np.ndarray, pair_i: np.ndarray,
                    pj_pos: np.ndarray, pj_vel: np.ndarray, pj_omega: np.ndarray,
                    pj_known: np.ndarray, pj_omega_max: np.ndarray, r_c3bf_m: np.ndarray, *,
                    omega_max: np.ndarray, d: np.ndarray, gamma: np.ndarray, sigma: np.ndarray,
                    lg_guard: float, pj_spread: np.ndarray | None = None, wind=(0.0, 0.0)) -> SwarmStep:
    """The swarm law from each robot's own view of its neighbours (received, maybe stale).

    Same law as :func:`swarm_law`, but neighbour j's state is given per pair (P, 2) /
    (P,), as robot i holds it, and so is the C3BF's working radius ``r_c3bf_m`` (m, i's
    towards j, widened for stale states, guidance.stale). Static obstacles: pass v_j = 0, omega_j = 0, known True.
    """
    n = len(pos)
    px = pj_pos[:, 0] - pos[:, 0][pair_i]
    py = pj_pos[:, 1] - pos[:, 1][pair_i]
    t = terms_xy(px, py, vel[:, 0][pair_i], vel[:, 1][pair_i], pj_vel[:, 0], pj_vel[:, 1],
                 r_c3bf_m, _gather(d, pair_i), wind)
    c = _rule(t, omega_ref[pair_i], pj_omega, pj_known, pj_omega_max, _gather(gamma, pair_i),
              _gather(sigma, pair_i), lg_guard, pj_spread)
    u_safe = combine(n, pair_i, c, sigma)
    omega = np.minimum(np.maximum(omega_ref + u_safe, -omega_max), omega_max)
    n_active = np.bincount(pair_i[c.active], minlength=n)
    return SwarmStep(omega=omega, u_safe=u_safe, n_active=n_active, constraints=c)


def infeasible(omega_ref: np.ndarray, u_safe: np.ndarray, n_active: np.ndarray, sigma: np.ndarray,
               omega_max: np.ndarray) -> np.ndarray:
    """(...,) bool: robots whose combined constraint cannot be met within their turn-rate limit.

    Every constraint j in N_i has sigma_i Lg h^i > 0, so each Psi_ij grows with
    sigma_i omega_i, and u_safe^i is the smallest outward turn that makes every Psi_ij >= 0.
    The combined constraint is feasible iff sigma_i (omega_ref_i + u_safe^i) <= omega_max_i.
    Where it is not, the clipped command omega_i = sigma_i omega_max_i is the admissible turn
    rate that maximises every Psi_ij at once (no other |omega| <= omega_max does better for
    any of them): the law's handling of the infeasible case, by design. The barrier's
    guarantee is then void for those ticks and safety rests on the radius margin; runs count
    these robot-ticks (shoal.analysis). Works on (N,) arrays or logged (T, N) grids.
    """
    need = np.asarray(sigma, dtype=float) * (np.asarray(omega_ref) + np.asarray(u_safe))
    om = np.asarray(omega_max, dtype=float)
    return (np.asarray(n_active) > 0) & (need > om * (1.0 + 1e-12))


def outward_guard(u_safe: np.ndarray, course_rad: np.ndarray, field_dir: np.ndarray, sigma: np.ndarray,
                  max_outward_rad: float) -> np.ndarray:
    """U-turn guard: drop the outward push of robots already flying far outward.

    The overtaking rule passes on the outside, and u_safe^i has the sign of sigma_i: it
    turns robot i outward. Held long enough (a crowd to pass, a widened radius) it
    turns i right round, into the traffic behind it. Where i's course is more than
    ``max_outward_rad`` outward of the field direction m_d (sigma_i * angle(m_d ->
    course) > limit), u_safe^i = 0: the GVF turns i back. pi disables the guard.
    field_dir : (N, 2) m_d (any length).
    """
    if max_outward_rad >= np.pi:
        return u_safe
    dev = np.angle(np.exp(1j * (course_rad - np.arctan2(field_dir[:, 1], field_dir[:, 0]))))
    # outward is the sense of sigma_i u_safe > 0: counter-clockwise for a clockwise orbit
    out = sigma * dev > max_outward_rad
    return np.where(out & (sigma * u_safe > 0), 0.0, u_safe)


def assumption_margin(p_i: np.ndarray, p_j: np.ndarray, v_i: np.ndarray) -> np.ndarray:
    """p_hat_ij . E v_hat_i, the seed's Assumption 1 quantity (> 0 assumed while overtaking)."""
    p = p_j - p_i
    pn = np.linalg.norm(p, axis=-1, keepdims=True)
    vn = np.linalg.norm(v_i, axis=-1, keepdims=True)
    return np.sum(p / np.maximum(pn, 1e-12) * rot_e(v_i / np.maximum(vn, 1e-12)), axis=-1)


def stage_indicator(v_i: np.ndarray, v_j: np.ndarray) -> np.ndarray:
    """v_hat_j . E v_hat_i: >= 0 in overtaking Stage 1, < 0 in Stage 2."""
    ni = np.linalg.norm(v_i, axis=-1, keepdims=True)
    nj = np.linalg.norm(v_j, axis=-1, keepdims=True)
    return np.sum(v_j / np.maximum(nj, 1e-12) * rot_e(v_i / np.maximum(ni, 1e-12)), axis=-1)


def _gather(values: np.ndarray, index: np.ndarray) -> np.ndarray:
    """values[index], but a scalar when every value is the same (cheaper broadcasting)."""
    values = np.asarray(values, dtype=float)
    if values.ndim == 0:
        return values
    if values.size and values.min() == values.max():
        return np.asarray(values.flat[0])
    return values[index]
