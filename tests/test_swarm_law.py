"""Overtaking rule and swarm law: hand cases, invariants and the mirrored rule."""

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from guidance.c3bf import pair_terms
from guidance.swarm_law import combine, pair_constraints, swarm_law

M = np.diag([-1.0, 1.0])  # mirror x -> -x


def _random_swarm(seed, n=6):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-6, 6, size=(n, 2))
    heading = rng.uniform(-np.pi, np.pi, n)
    speed = rng.uniform(0.5, 8.0, n)
    vel = speed[:, None] * np.stack((np.cos(heading), np.sin(heading)), -1)
    w_ref = rng.uniform(-1, 1, n)
    w_last = rng.uniform(-1, 1, n)
    i, j = np.nonzero(~np.eye(n, dtype=bool))
    return pos, vel, w_ref, w_last, i, j


def _law(pos, vel, w_ref, w_last, i, j, sigma, known=True, guard=0.1, wmax=np.inf):
    n = len(pos)
    ones = np.ones(n)
    return swarm_law(pos, vel, w_ref, i, j, omega_last=w_last, omega_known=np.full(n, known),
                     omega_max=wmax * ones, r_c3bf_m=0.6 * ones, d=0.6 * ones, gamma=ones,
                     sigma=sigma * ones, lg_guard=guard)


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 10_000), st.booleans())
def test_mirrored_swarm_mirrors_its_decisions(seed, known):
    """Reflecting the world (x -> -x) and the orbit direction gives the mirrored decision:
    the same N_i and active constraints, u_safe and omega negated."""
    pos, vel, w_ref, w_last, i, j = _random_swarm(seed)
    a = _law(pos, vel, w_ref, w_last, i, j, +1, known)
    b = _law(pos @ M, vel @ M, -w_ref, -w_last, i, j, -1, known)
    assert np.array_equal(a.constraints.in_ni, b.constraints.in_ni)
    assert np.array_equal(a.constraints.active, b.constraints.active)
    assert np.allclose(b.u_safe, -a.u_safe, rtol=1e-9, atol=1e-12)
    assert np.allclose(b.omega, -a.omega, rtol=1e-9, atol=1e-12)


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from([1, -1]))
def test_overtaking_is_always_on_the_outside(seed, sigma):
    """Every active constraint pushes towards sigma (clockwise orbit: u_safe >= 0), and the
    applied correction satisfies every active constraint of the robot: Psi + Lg h^i u_safe >= 0."""
    pos, vel, w_ref, w_last, i, j = _random_swarm(seed)
    out = _law(pos, vel, w_ref, w_last, i, j, sigma)
    c = out.constraints
    assert np.all(sigma * out.u_safe >= 0)
    assert np.all(sigma * c.u_ij[c.active] > 0)
    act = np.flatnonzero(c.active)
    # the max over j satisfies each constraint: Psi_ij + Lg h^i (u_safe^i) >= 0
    margin = c.psi[act] + c.terms.lg_i[act] * out.u_safe[i[act]]
    assert np.all(margin >= -1e-9 * np.maximum(1.0, np.abs(c.psi[act])))


def test_single_constraint_solves_the_qp_exactly():
    """One active pair: u_safe = -Psi / Lg h^i and the corrected Psi is zero."""
    p_i, p_j = np.array([0.0, 0.0]), np.array([3.0, -0.3])
    v_i, v_j = np.array([4.0, 0.0]), np.array([1.0, 0.0])
    c = pair_constraints(p_i[None], v_i[None], np.array([0.0]), p_j[None], v_j[None],
                         np.array([0.0]), np.array([True]), np.array([1.0]), 0.6, 0.6, 1.0,
                         np.array([1.0]), 0.1)
    assert bool(c.in_ni[0]) and bool(c.active[0])
    assert c.u_ij[0] == pytest.approx(-c.psi[0] / c.terms.lg_i[0])
    t = c.terms
    assert t.lf[0] + t.lg_i[0] * c.u_ij[0] + t.lg_j[0] * 0.0 + t.h[0] ** 3 == pytest.approx(0.0, abs=1e-9)


def test_worst_case_neighbour_rate_is_never_less_conservative():
    pos, vel, w_ref, w_last, i, j = _random_swarm(7, n=8)
    known = _law(pos, vel, w_ref, w_last, i, j, 1, known=True, wmax=1.5)
    worst = _law(pos, vel, w_ref, np.zeros(8), i, j, 1, known=False, wmax=1.5)
    # with |omega_j| <= omega_max, replacing Lg h^j omega_j by -|Lg h^j| omega_max lowers Psi
    assert np.all(worst.constraints.psi <= known.constraints.psi + 1e-12)
    assert np.all(worst.u_safe >= known.u_safe - 1e-12)


def test_guard_ignores_near_singular_constraints():
    pos, vel, w_ref, w_last, i, j = _random_swarm(11, n=8)
    tight = _law(pos, vel, w_ref, w_last, i, j, 1, guard=0.0)
    loose = _law(pos, vel, w_ref, w_last, i, j, 1, guard=1e9)
    assert not loose.constraints.active.any() and np.all(loose.u_safe == 0)
    assert np.array_equal(loose.constraints.guarded, tight.constraints.in_ni & (tight.constraints.psi < 0))


def test_static_obstacle_has_no_lg_j_and_no_rate():
    pos = np.array([[0.0, 0.0], [3.0, 0.1]])
    vel = np.array([[3.0, 0.0], [-3.0, 0.0]])
    i, j = np.array([0, 1]), np.array([1, 0])
    ones = np.ones(2)
    out = swarm_law(pos, vel, np.zeros(2), i, j, omega_last=np.array([5.0, 5.0]),
                    omega_known=np.array([True, True]), omega_max=ones, r_c3bf_m=0.6 * ones,
                    d=0.6 * ones, gamma=ones, sigma=ones, lg_guard=0.1,
                    static_pair=np.array([True, False]))
    t0 = pair_terms(pos[0], vel[0], pos[1], np.zeros(2), 0.6, 0.6)
    assert out.constraints.terms.lg_j[0] == 0.0
    assert out.constraints.terms.h[0] == pytest.approx(t0.h)


def test_turn_rate_is_limited():
    pos, vel, w_ref, w_last, i, j = _random_swarm(3, n=8)
    out = _law(pos, vel, 10 * w_ref, w_last, i, j, 1, wmax=0.5)
    assert np.all(np.abs(out.omega) <= 0.5)


def test_combine_takes_the_largest_push_per_robot():
    class C:  # minimal stand-in for Constraints: only fields combine() reads
        active = np.array([True, True, True, False])
        u_ij = np.array([0.2, 0.7, -0.4, 9.0])
    pair_i = np.array([0, 0, 1, 1])
    u = combine(3, pair_i, C, np.array([1.0, -1.0, 1.0]))
    assert u.tolist() == [0.7, -0.4, 0.0]


def test_outward_guard_drops_only_the_outward_push_of_robots_heading_far_outward():
    from guidance.swarm_law import outward_guard

    field_dir = np.array([[1.0, 0.0]] * 4)  # m_d points east for all
    sigma = np.array([1.0, 1.0, -1.0, 1.0])  # clockwise: outward is counter-clockwise
    heading = np.radians([100.0, 60.0, -100.0, 100.0])
    u = np.array([0.5, 0.5, -0.5, -0.5])
    g = outward_guard(u, heading, field_dir, sigma, np.radians(90.0))
    # 0: 100 deg outward, pushed further out -> dropped; 1: 60 deg, kept;
    # 2: counter-clockwise orbit mirrored -> dropped; 3: push inwards -> kept
    assert np.array_equal(g, [0.0, 0.5, 0.0, -0.5])
    assert np.array_equal(outward_guard(u, heading, field_dir, sigma, np.pi), u)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 10_000))
def test_fused_swarm_law_is_the_per_pair_rule_combined(seed):
    """swarm_law's one compiled pass over the pairs gives what the per-pair rule
    (pair_constraints on gathered states) and combine give: per pair and per robot,
    with static obstacles, distrusted rates, mixed orbit directions and a binding limit."""
    pos, vel, w_ref, w_last, i, j = _random_swarm(seed, n=8)
    rng = np.random.default_rng(seed + 1)
    n = len(pos)
    sigma = rng.choice([-1.0, 1.0], n)
    known = rng.random(n) < 0.7
    static = rng.random(len(i)) < 0.2
    unknown = rng.random(len(i)) < 0.2
    wmax, r, d, gamma = rng.uniform(0.5, 3.0, n), rng.uniform(0.3, 0.9, n), rng.uniform(0.3, 1.0, n), rng.uniform(0.5, 2.0, n)
    got = swarm_law(pos, vel, w_ref, i, j, omega_last=w_last, omega_known=known, omega_max=wmax, r_c3bf_m=r, d=d,
                    gamma=gamma, sigma=sigma, lg_guard=0.1, static_pair=static, unknown_rate_pair=unknown)
    vj = np.where(static[:, None], 0.0, vel[j])
    c = pair_constraints(pos[i], vel[i], w_ref[i], pos[j], vj, np.where(static, 0.0, w_last[j]),
                         (known[j] | static) & ~unknown, wmax[j], r[i], d[i], gamma[i], sigma[i], 0.1)
    for name in ("psi", "u_ij", "in_ni", "active", "guarded"):
        np.testing.assert_array_equal(getattr(got.constraints, name), getattr(c, name), err_msg=name)
    for name in ("rho", "q", "h", "lf", "lg_i", "lg_j", "dist", "inside"):
        np.testing.assert_array_equal(getattr(got.constraints.terms, name), getattr(c.terms, name), err_msg=name)
    u = combine(n, i, c, sigma)
    np.testing.assert_array_equal(got.u_safe, u)
    np.testing.assert_array_equal(got.omega, np.clip(w_ref + u, -wmax, wmax))
    np.testing.assert_array_equal(got.n_active, np.bincount(i[c.active], minlength=n))


def test_rule_psi_is_the_c3bf_psi():
    """The overtaking rule's Psi (compiled, guidance.kernels) is PairTerms.psi, the Psi
    that tests/test_c3bf.py checks against dh/dt + gamma h^3: with a known rate the
    Lg h^j omega_j term, unknown the worst case -|Lg h^j| omega_max_j."""
    pos, vel, w_ref, w_last, i, j = _random_swarm(5, n=7)
    wmax, gamma = 2.5, 0.7
    t = pair_terms(pos[i], vel[i], pos[j], vel[j], 0.6, 0.6)
    for known in (True, False):
        c = pair_constraints(pos[i], vel[i], w_ref[i], pos[j], vel[j], w_last[j], np.full(len(i), known),
                             np.full(len(i), wmax), 0.6, 0.6, gamma, 1.0, 0.1)
        lgj_w = t.lg_j * w_last[j] if known else -np.abs(t.lg_j) * wmax
        np.testing.assert_allclose(c.psi, t.psi(w_ref[i], lgj_w, gamma), rtol=1e-12, atol=1e-12)


def _closing_pair(wmax):
    """Aircraft 0 (clockwise, 30 m/s) 25 m behind and 4 m inside aircraft 1 (14 m/s), both
    flying east: 0 closes at 16 m/s and must turn outward (left, for clockwise orbits) far
    harder than ``wmax`` allows."""
    pos = np.array([[0.0, 0.0], [25.0, -4.0]])
    vel = np.array([[30.0, 0.0], [14.0, 0.0]])
    i, j = np.array([0]), np.array([1])
    ones = np.ones(2)
    return swarm_law(pos, vel, np.zeros(2), i, j, omega_last=np.zeros(2), omega_known=np.ones(2, bool),
                     omega_max=wmax * ones, r_c3bf_m=18.0 * ones, d=0.6 * ones, gamma=7e-5 * ones, sigma=ones,
                     lg_guard=5.0), pos, vel


def test_an_encounter_infeasible_under_omega_max_is_detected_and_flown_at_the_outward_limit():
    from guidance.swarm_law import infeasible

    wmax = 0.3
    out, pos, vel = _closing_pair(wmax)
    c = out.constraints
    assert bool(c.active[0])
    assert out.u_safe[0] > wmax  # the barrier asks for more than the airframe can turn
    flags = infeasible(np.zeros(2), out.u_safe, out.n_active, np.ones(2), wmax * np.ones(2))
    assert flags.tolist() == [True, False]
    # handled as designed: the command is the outward limit, which maximises Psi over every
    # admissible turn rate (Psi grows with sigma_i omega_i for every j in N_i)
    assert out.omega[0] == wmax
    t = c.terms
    grid = np.linspace(-wmax, wmax, 401)
    psi = t.lf[0] + t.lg_i[0] * grid + t.lg_j[0] * 0.0 + 7e-5 * t.h[0] ** 3
    assert psi.argmax() == len(grid) - 1 and psi[-1] < 0.0  # still < 0: the guarantee is void here
    # with a limit that covers the ask the same encounter is feasible and flagged so
    out2, _, _ = _closing_pair(10.0 * out.u_safe[0])
    assert not infeasible(np.zeros(2), out2.u_safe, out2.n_active, np.ones(2), 10.0 * out.u_safe[0] * np.ones(2)).any()


def test_infeasible_flags_only_constrained_robots_beyond_their_limit():
    from guidance.swarm_law import infeasible

    sigma = np.array([1.0, -1.0, 1.0, 1.0])
    w_ref = np.array([0.1, -0.1, 0.5, 0.1])
    u = np.array([0.25, -0.25, 0.0, 0.15])
    n_act = np.array([1, 1, 0, 2])
    # 0: 0.35 > 0.3; 1: counter-clockwise, the mirror image: -0.35 < -0.3; 2: no constraint (the GVF alone
    # saturating is not the barrier's business); 3: 0.25 within 0.3
    assert infeasible(w_ref, u, n_act, sigma, np.full(4, 0.3)).tolist() == [True, True, False, False]


def test_the_named_block_rows_are_the_compiled_pass_s_results():
    """The compiled pass's (N_TERMS, P) and (N_FLAGS, P) blocks, read by their named rows, are
    the per-pair results of the numpy path (pair_constraints), and the blocks a step built
    from those results stacks are the compiled ones, row for row."""
    from guidance.kernels import N_FLAGS, N_TERMS, Flag, Term
    from guidance.swarm_law import SwarmStep

    pos, vel, w_ref, w_last, i, j = _random_swarm(2)  # a swarm with active constraints
    n = len(pos)
    ones = np.ones(n)
    sigma = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    terms, flags = _law(pos, vel, w_ref, w_last, i, j, sigma, guard=0.05).blocks
    assert terms.shape == (N_TERMS, len(i)) and flags.shape == (N_FLAGS, len(i))
    c = pair_constraints(pos[i], vel[i], w_ref[i], pos[j], vel[j], w_last[j], np.ones(len(i), bool), ones[j],
                         0.6, 0.6, 1.0, sigma[i], 0.05)
    named = {Term.RHO: c.terms.rho, Term.Q: c.terms.q, Term.H: c.terms.h, Term.LF: c.terms.lf,
             Term.LG_I: c.terms.lg_i, Term.LG_J: c.terms.lg_j, Term.DIST: c.terms.dist, Term.PSI: c.psi,
             Term.U_IJ: c.u_ij}
    assert set(named) == set(Term)
    for row, want in named.items():
        np.testing.assert_allclose(terms[row], want, rtol=1e-12, atol=1e-12, err_msg=row.name)
    for row, want in {Flag.INSIDE: c.terms.inside, Flag.IN_NI: c.in_ni, Flag.ACTIVE: c.active,
                      Flag.GUARDED: c.guarded}.items():
        np.testing.assert_array_equal(flags[row], want, err_msg=row.name)
    assert flags[Flag.ACTIVE].any() and (~flags[Flag.IN_NI]).any()  # both kinds of pair are exercised
    restacked_terms, restacked_flags = SwarmStep(ones, ones, ones, constraints=c).blocks
    np.testing.assert_allclose(restacked_terms, terms, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(restacked_flags, flags)
