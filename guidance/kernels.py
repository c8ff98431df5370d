"""The swarm law's per-robot and per-pair arithmetic, compiled with numba.

These are the only implementation of the GVF field and turn rate, the C3BF terms and
the overtaking rule: :mod:`guidance.gvf`, :mod:`guidance.c3bf`, :mod:`guidance.swarm_law`
and :mod:`guidance.neighbours` call them and document the formulas. The maths is
written once, as scalar functions inlined into two kinds of driver: element-wise
generalized ufuncs (``gvf_field``, ``gvf_omega``, ``c3bf_terms``, ``overtaking_rule``,
``ellipse_terms``), whose arguments broadcast like numpy's, and loops over a whole
fleet or pair list for the guidance tick (``swarm_pairs``, ``gvf_omega_ellipse``, the
neighbour filters, ``decide_all``), and the kinematic tick that needs no pair list at all
(``decide_cells``: cell-sorted arrays, the cell search fused with the pair terms). One
call does in a single pass what took some forty numpy operations and as many
temporaries; for a fleet of ten that is the difference between guidance costing
about as much as JSBSim's stepping and a fraction of it (benchmarks/bench_jsbsim.py).

Compiled once and cached next to this file (``cache=True``): the first use on a machine
takes a few seconds, later ones load the cache. Each generalized ufunc is built when first
used (module ``__getattr__``), not when this module is imported.
"""

from __future__ import annotations

import enum
import math

import numpy as np
from guidance.jit import guvectorize, njit

_EPS = 1e-12
_F8 = "float64"


class Term(enum.IntEnum):
    """Rows of the (N_TERMS, P) float block the swarm law's compiled pass fills, column k
    for pair k (:func:`swarm_pairs`, :func:`decide_all`; read by guidance.swarm_law.SwarmStep
    and shoal.log.constraint_rows)."""

    RHO = 0  # the adaptive radius rho = r_c3bf (|p| / r_c3bf)^d, m
    Q = 1  # sqrt(|p|^2 - rho^2), m
    H = 2  # the barrier h, m^2/s
    LF = 3  # Lf h
    LG_I = 4  # Lg h^i
    LG_J = 5  # Lg h^j
    DIST = 6  # |p|, m
    PSI = 7  # Psi
    U_IJ = 8  # u_safe^ij, rad/s


class Flag(enum.IntEnum):
    """Rows of the (N_FLAGS, P) bool block beside :class:`Term`'s."""

    INSIDE = 0  # |p| <= r_c3bf (so |p| <= rho): already a collision, q clipped at 0
    IN_NI = 1  # sigma_i Lg h^i > 0: j is in N_i
    ACTIVE = 2  # in N_i, Psi < 0 and not guarded
    GUARDED = 3  # in N_i with Psi < 0 but |Lg h^i| below the guard: ignored


N_TERMS = len(Term)
N_FLAGS = len(Flag)
# the rows as plain ints for the compiled code (numba freezes module-level ints as constants)
_RHO, _Q, _H, _LF, _LG_I = Term.RHO.value, Term.Q.value, Term.H.value, Term.LF.value, Term.LG_I.value
_LG_J, _DIST, _PSI, _U_IJ = Term.LG_J.value, Term.DIST.value, Term.PSI.value, Term.U_IJ.value
_INSIDE, _IN_NI, _ACTIVE, _GUARDED = Flag.INSIDE.value, Flag.IN_NI.value, Flag.ACTIVE.value, Flag.GUARDED.value

# The generalized ufuncs are compiled (or loaded from numba's cache) on first use, not on
# import: each eager signature costs ~0.1 s at import, paid by every command that imports a
# guidance module without evaluating these (shoal check, a fixed-wing run's tick loop).
# ``kernels.gvf_field`` etc. resolve through the module's ``__getattr__`` below, once.
_GUFUNCS: dict = {}


def _gufunc(name: str, signatures: list, layout: str):
    """Register the decorated function as the generalized ufunc ``name`` (numba's
    ``guvectorize(signatures, layout, nopython=True, cache=True)``), built on first access."""
    def register(fn):
        fn.__name__ = fn.__qualname__ = name  # the ufunc's name in numpy's messages
        _GUFUNCS[name] = (fn, signatures, layout)
        return fn
    return register


def __getattr__(name: str):
    try:
        fn, signatures, layout = _GUFUNCS[name]
    except KeyError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    built = guvectorize(signatures, layout, nopython=True, cache=True)(fn)
    globals()[name] = built
    return built


@njit(cache=True, inline="always")
def _md(e, nx, ny, sigma, k):
    """m_d = sigma E n - k e n (E n = (n_y, -n_x))."""
    ke = k * e
    return sigma * ny - ke * nx, -sigma * nx - ke * ny


@njit(cache=True, inline="always")
def _md_dot(e, nx, ny, hxx, hxy, hyx, hyy, sigma, k, pdx, pdy):
    """m_d_dot = (sigma E - k e I) H p_dot - k (n . p_dot) n."""
    hpx = hxx * pdx + hxy * pdy
    hpy = hyx * pdx + hyy * pdy
    ke = k * e
    kn = k * (nx * pdx + ny * pdy)
    return sigma * hpy - ke * hpx - kn * nx, -sigma * hpx - ke * hpy - kn * ny


@_gufunc("gvf_field", [f"void({', '.join([_F8] * 11)}, {', '.join([_F8 + '[:]'] * 4)})"],
         "(),(),(),(),(),(),(),(),(),(),()->(),(),(),()")
def _gvf_field_elementwise(e, nx, ny, hxx, hxy, hyx, hyy, sigma, k, pdx, pdy, mdx, mdy, ddx, ddy):
    """m_d and its rate along p_dot = (pdx, pdy), from the path's terms."""
    mdx[0], mdy[0] = _md(e, nx, ny, sigma, k)
    ddx[0], ddy[0] = _md_dot(e, nx, ny, hxx, hxy, hyx, hyy, sigma, k, pdx, pdy)


@njit(cache=True, inline="always")
def _omega(e, nx, ny, hxx, hxy, hyx, hyy, sigma, k, kd, course, ground_speed, published):
    """omega_ref = (m_d x m_d_dot) / |m_d|^2 + k_d (m x m_d / |m_d|), m = (cos, sin) course;
    p_dot is ground_speed * m, or m_d itself when ``published`` (the seed's simulator)."""
    mdx, mdy = _md(e, nx, ny, sigma, k)
    c = math.cos(course)
    s = math.sin(course)
    if published:
        pdx, pdy = mdx, mdy
    else:
        pdx, pdy = ground_speed * c, ground_speed * s
    ddx, ddy = _md_dot(e, nx, ny, hxx, hxy, hyx, hyy, sigma, k, pdx, pdy)
    norm2 = max(mdx * mdx + mdy * mdy, 1e-300)
    return (mdx * ddy - mdy * ddx) / norm2 + kd * (c * mdy - s * mdx) / math.sqrt(norm2)


@_gufunc("gvf_omega", [f"void({', '.join([_F8] * 12)}, boolean, {_F8}[:])"],
         "(),(),(),(),(),(),(),(),(),(),(),(),()->()")
def _gvf_omega_elementwise(e, nx, ny, hxx, hxy, hyx, hyy, sigma, k, kd, course, ground_speed, published, out):
    """:func:`_omega` element-wise (broadcasting), from the path's terms."""
    out[0] = _omega(e, nx, ny, hxx, hxy, hyx, hyy, sigma, k, kd, course, ground_speed, published)


@njit(cache=True, inline="always")
def _terms(px, py, vix, viy, vjx, vjy, r_c3bf_m, d, wx, wy):
    """(rho, q, h, Lf h, Lg h^i, Lg h^j, |p|, inside) of a pair from p = p_j - p_i, the two
    ground velocities and the wind (wx, wy) (guidance.c3bf; 0, 0 in still air)."""
    vx = vjx - vix
    vy = vjy - viy
    dist2 = px * px + py * py
    dn = math.sqrt(dist2)
    vnorm = math.sqrt(vx * vx + vy * vy)
    pv = px * vx + py * vy
    ratio = dn / r_c3bf_m
    ratio_dm1 = ratio ** (d - 1.0)
    rho = r_c3bf_m * ratio_dm1 * ratio  # the adaptive radius r_c3bf (|p|/r_c3bf)^d
    q2 = dist2 - rho * rho
    qq = math.sqrt(max(q2, 0.0))
    rho_dot = d * ratio_dm1 * pv / max(dn, _EPS)
    lf = vnorm * vnorm + vnorm * (pv - rho * rho_dot) / max(qq, _EPS)
    scale = qq / max(vnorm, _EPS) if vnorm > _EPS else 0.0
    cx = px + vx * scale
    cy = py + vy * scale
    # Lg h^i = c . E (v_i - w), Lg h^j = -c . E (v_j - w) with E v = (v_y, -v_x): the bank turns
    # the air velocity (in still air w = 0 and these are the seed's c . E v_i, -c . E v_j)
    lg_i = cx * (viy - wy) - cy * (vix - wx)
    lg_j = cy * (vjx - wx) - cx * (vjy - wy)
    return rho, qq, pv + vnorm * qq, lf, lg_i, lg_j, dn, q2 <= 0.0


@njit(cache=True, inline="always")
def _rule(lf, lg_i, lg_j, h, omega_ref_i, omega_j, known, spread, omega_max_j, gamma, sigma_i, lg_guard):
    """(Psi, u_safe^ij, in N_i, active, guarded) of a pair (guidance.swarm_law).

    The Lg h^j omega_j term: with the rate known, Lg h^j omega_j, or with ``spread``
    (not NaN) its worst case over [omega_j - spread, omega_j + spread] within
    +/- omega_max_j; unknown, the worst case -|Lg h^j| omega_max_j."""
    if not known:
        lgj_w = -abs(lg_j) * omega_max_j
    elif math.isnan(spread):
        lgj_w = lg_j * omega_j
    elif lg_j > 0.0:
        lgj_w = lg_j * max(omega_j - spread, -omega_max_j)
    else:
        lgj_w = lg_j * min(omega_j + spread, omega_max_j)
    psi = lf + lg_i * omega_ref_i + lgj_w + gamma * (h * h * h)
    s_lg = sigma_i * lg_i
    in_ni = s_lg > 0.0
    want = in_ni and psi < 0.0
    guarded = want and s_lg < lg_guard
    active = want and not guarded
    return psi, (-psi / lg_i if active else 0.0), in_ni, active, guarded


@_gufunc("c3bf_terms", [f"void({', '.join([_F8] * 10)}, {', '.join([_F8 + '[:]'] * 7)}, boolean[:])"],
         "(),(),(),(),(),(),(),(),(),()->(),(),(),(),(),(),(),()")
def _c3bf_terms_elementwise(px, py, vix, viy, vjx, vjy, r_c3bf_m, d, wx, wy, rho, q, h, lf, lg_i, lg_j, dist,
                            inside):
    """:func:`_terms` element-wise (broadcasting)."""
    rho[0], q[0], h[0], lf[0], lg_i[0], lg_j[0], dist[0], inside[0] = _terms(px, py, vix, viy, vjx, vjy, r_c3bf_m,
                                                                             d, wx, wy)


@_gufunc("overtaking_rule", [f"void({', '.join([_F8] * 5)}, {_F8}, boolean, {', '.join([_F8] * 5)}, "
                             f"{_F8}[:], {_F8}[:], boolean[:], boolean[:], boolean[:])"],
         "(),(),(),(),(),(),(),(),(),(),(),()->(),(),(),(),()")
def _overtaking_rule_elementwise(lf, lg_i, lg_j, h, omega_ref_i, omega_j, known, spread, omega_max_j, gamma,
                                 sigma_i, lg_guard, psi, u_ij, in_ni, active, guarded):
    """:func:`_rule` element-wise (broadcasting)."""
    psi[0], u_ij[0], in_ni[0], active[0], guarded[0] = _rule(
        lf, lg_i, lg_j, h, omega_ref_i, omega_j, known, spread, omega_max_j, gamma, sigma_i, lg_guard)


@njit(cache=True)
def swarm_pairs(pos, vel, omega_ref, pair_i, pair_j, omega_last, omega_known, static_pair, unknown_pair,
                omega_max, r_c3bf_m, d, gamma, sigma, lg_guard, wx, wy, terms, flags, u_safe, omega, n_active):
    """The swarm law from true states in one pass over the pairs (guidance.swarm_law.swarm_law).

    Per pair k (i = pair_i[k] considers j = pair_j[k]): a static j (static_pair[k]) has
    v_j = 0 and a known rate 0; an unknown_pair j's rate is never trusted. Writes
    the pair's column of ``terms`` (rows :class:`Term`) and of
    ``flags`` (rows :class:`Flag`), with the wind (wx, wy) in the Lg terms
    (omega, omega_ref, omega_last are then air-relative heading rates); per robot u_safe = sigma_i
    max_j (sigma_i u_safe^ij) over active pairs, omega = omega_ref + u_safe within
    +/- omega_max, and the active-constraint count. ``static_pair`` / ``unknown_pair``
    may be empty (none)."""
    n = pos.shape[0]
    for a in range(n):
        u_safe[a] = 0.0
        n_active[a] = 0
    has_static = static_pair.shape[0] > 0
    has_unknown = unknown_pair.shape[0] > 0
    for k in range(pair_i.shape[0]):
        i = pair_i[k]
        j = pair_j[k]
        vjx = vel[j, 0]
        vjy = vel[j, 1]
        wj = omega_last[j]
        known = omega_known[j]
        if has_static and static_pair[k]:
            vjx = 0.0
            vjy = 0.0
            wj = 0.0
            known = True
        if has_unknown and unknown_pair[k]:
            known = False
        rho, qq, h, lf, lg_i, lg_j, dn, inside = _terms(pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1],
                                                       vel[i, 0], vel[i, 1], vjx, vjy, r_c3bf_m[i], d[i], wx, wy)
        psi, u_ij, in_ni, active, guarded = _rule(lf, lg_i, lg_j, h, omega_ref[i], wj, known, math.nan,
                                                  omega_max[j], gamma[i], sigma[i], lg_guard)
        terms[_RHO, k], terms[_Q, k], terms[_H, k], terms[_LF, k], terms[_LG_I, k] = rho, qq, h, lf, lg_i
        terms[_LG_J, k], terms[_DIST, k], terms[_PSI, k], terms[_U_IJ, k] = lg_j, dn, psi, u_ij
        flags[_INSIDE, k], flags[_IN_NI, k], flags[_ACTIVE, k], flags[_GUARDED, k] = inside, in_ni, active, guarded
        if active:
            n_active[i] += 1
            su = sigma[i] * u_ij
            if su > u_safe[i]:  # u_safe holds max_j sigma_i u_safe^ij (>= 0) for now
                u_safe[i] = su
    for a in range(n):
        u_safe[a] *= sigma[a]
        omega[a] = min(max(omega_ref[a] + u_safe[a], -omega_max[a]), omega_max[a])


@njit(cache=True, inline="always")
def _ellipse(px, py, cx, cy, r00, r01, r10, r11, ia2, ib2):
    """phi and grad phi of the ellipse (x'/a)^2 + (y'/b)^2 - 1 at (px, py), with
    (x', y') = (p - c) R, R = [[r00, r01], [r10, r11]], ia2 = 1/a^2, ib2 = 1/b^2."""
    dx = px - cx
    dy = py - cy
    qx = dx * r00 + dy * r10
    qy = dx * r01 + dy * r11
    lx = 2.0 * ia2 * qx
    ly = 2.0 * ib2 * qy
    # grad = R grad'
    return qx * qx * ia2 + qy * qy * ib2 - 1.0, r00 * lx + r01 * ly, r10 * lx + r11 * ly


@_gufunc("ellipse_terms", [f"void({', '.join([_F8] * 10)}, {_F8}[:], {_F8}[:], {_F8}[:])"],
         "(),(),(),(),(),(),(),(),(),()->(),(),()")
def _ellipse_terms_elementwise(px, py, cx, cy, r00, r01, r10, r11, ia2, ib2, e, gx, gy):
    """:func:`_ellipse` element-wise (broadcasting)."""
    e[0], gx[0], gy[0] = _ellipse(px, py, cx, cy, r00, r01, r10, r11, ia2, ib2)


@njit(cache=True)
def gvf_omega_ellipse(pos, course, ground_speed, sigma, k, kd, published, c, out):
    """:func:`gvf_omega` for a fleet on an ellipse, in one pass: pos (N, 2), course (rad),
    ground_speed, sigma (N,); gains k, kd scalars; c = (cx, cy, r00, r01, r10, r11, 1/a^2, 1/b^2,
    H_xx, H_xy, H_yx, H_yy), the ellipse's frame and its constant Hessian."""
    for a in range(pos.shape[0]):
        e, nx, ny = _ellipse(pos[a, 0], pos[a, 1], c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7])
        out[a] = _omega(e, nx, ny, c[8], c[9], c[10], c[11], sigma[a], k, kd, course[a], ground_speed[a],
                        published)


@njit(cache=True)
def max_displacement2(pos, ref, members):
    """max over ``members`` of |pos - ref|^2 (0 for none)."""
    best = 0.0
    for a in range(members.shape[0]):
        m = members[a]
        dx = pos[m, 0] - ref[m, 0]
        dy = pos[m, 1] - ref[m, 1]
        d2 = dx * dx + dy * dy
        if d2 > best:
            best = d2
    return best


@njit(cache=True)
def pairs_closer(pos, ci, cj, radius2):
    """The pairs (ci[k], cj[k]) with |pos_j - pos_i|^2 <= radius2, in their order."""
    keep = np.empty(ci.shape[0], dtype=np.bool_)
    count = 0
    for k in range(ci.shape[0]):
        dx = pos[cj[k], 0] - pos[ci[k], 0]
        dy = pos[cj[k], 1] - pos[ci[k], 1]
        keep[k] = dx * dx + dy * dy <= radius2
        count += keep[k]
    oi = np.empty(count, dtype=ci.dtype)
    oj = np.empty(count, dtype=cj.dtype)
    w = 0
    for k in range(ci.shape[0]):
        if keep[k]:
            oi[w] = ci[k]
            oj[w] = cj[k]
            w += 1
    return oi, oj


@njit(cache=True)
def pairs_all(pos, idx, radius2):
    """Directed pairs (idx[a], idx[b]), a != b, with |pos_b - pos_a|^2 <= radius2 (inf: all),
    a-major: the all-pairs search for small fleets."""
    m = idx.shape[0]
    oi = np.empty(m * (m - 1), dtype=np.int64)
    oj = np.empty(m * (m - 1), dtype=np.int64)
    w = 0
    for a in range(m):
        ia = idx[a]
        for b in range(m):
            if a == b:
                continue
            ib = idx[b]
            dx = pos[ib, 0] - pos[ia, 0]
            dy = pos[ib, 1] - pos[ia, 1]
            if dx * dx + dy * dy <= radius2:
                oi[w] = ia
                oj[w] = ib
                w += 1
    return oi[:w], oj[:w]


@njit(cache=True)
def decide_all(pos, course, ground_speed, pos_c, vel_c, omega_last, ref, ci, cj, omega_known, members,
               half_skin2, radius2, sigma, k, kd, published, c, omega_max, r_c3bf_m, d, gamma, lg_guard):
    """One guidance tick of a fleet whose robots are all active, on an ellipse, every pair
    overtaking, in still air (guidance.core.GuidanceCore.decide's usual case), in one call: the Verlet
    check, the GVF turn rates (:func:`gvf_omega_ellipse`, at the true states pos, course,
    ground_speed), the pairs within range (:func:`pairs_closer` of the candidates ci, cj built
    at positions ``ref``) and the swarm law (:func:`swarm_pairs`, at the states pos_c,
    vel_c the C3BF looks at).

    Returns (fresh, omega_ref, pair_i, pair_j, terms, flags, u_safe, omega, n_active);
    ``fresh`` is False, and nothing else computed, when some robot has moved more than
    the half skin since ``ref``: the candidates must be rebuilt first.
    """
    n = pos.shape[0]
    if max_displacement2(pos, ref, members) > half_skin2:
        e = np.empty(0, dtype=np.int64)
        return (False, np.empty(0), e, e, np.empty((N_TERMS, 0)), np.empty((N_FLAGS, 0), dtype=np.bool_), np.empty(0),
                np.empty(0), e)
    omega_ref = np.empty(n)
    gvf_omega_ellipse(pos, course, ground_speed, sigma, k, kd, published, c, omega_ref)
    pi, pj = pairs_closer(pos, ci, cj, radius2)
    p = pi.shape[0]
    terms = np.empty((N_TERMS, p))
    flags = np.empty((N_FLAGS, p), dtype=np.bool_)
    u_safe = np.empty(n)
    omega = np.empty(n)
    n_active = np.empty(n, dtype=np.int64)
    none = np.empty(0, dtype=np.bool_)
    swarm_pairs(pos_c, vel_c, omega_ref, pi, pj, omega_last, omega_known, none, none, omega_max, r_c3bf_m, d, gamma,
                sigma, lg_guard, 0.0, 0.0, terms, flags, u_safe, omega, n_active)
    return True, omega_ref, pi, pj, terms, flags, u_safe, omega, n_active


# --- the kinematic fused tick: cell-sorted structure of arrays, search fused with the pair terms ---

_SORT_SHIFTS_PER_ROBOT = 8  # an insertion sort doing more shifts than this per robot gives way to a merge sort


@njit(cache=True)
def _sort_by_cell(keys, order, first):
    """``order`` permuted so that keys[order] ascends: the last tick's order insertion-sorted
    (robots change cells rarely, so nearly no shifts), or merge-sorted from scratch on the
    ``first`` call or when the insertion sort would shift too much."""
    n = keys.shape[0]
    if not first:
        budget = _SORT_SHIFTS_PER_ROBOT * n
        for s in range(1, n):
            o = order[s]
            kk = keys[o]
            t = s - 1
            while t >= 0 and keys[order[t]] > kk:
                order[t + 1] = order[t]
                t -= 1
                budget -= 1
            order[t + 1] = o
            if budget < 0:
                first = True
                break
    if first:
        order[:] = np.argsort(keys, kind="mergesort")


@njit(cache=True, inline="always")
def _pair_both(a, b, cpx, cpy, vx, vy, wl, wr, kn, sg, om, rc, dd, gm, lg_guard, us, na):
    """Both directed pairs of the unordered pair (a, b) of the sorted arrays, in range: the
    terms once when both robots have the same C3BF radius and exponent (the pair's (rho, q,
    h, Lf h, |p|) are then the same both ways, c flips sign and Lg h^i, Lg h^j swap, bit for
    bit), then the overtaking rule each way and each robot's running max of sigma u_safe^ij."""
    px = cpx[b] - cpx[a]
    py = cpy[b] - cpy[a]
    rho, qq, h, lf, lg_i, lg_j, dn, inside = _terms(px, py, vx[a], vy[a], vx[b], vy[b], rc[a], dd[a], 0.0, 0.0)
    if rc[a] == rc[b] and dd[a] == dd[b]:
        lf_b, h_b, lgi_b, lgj_b = lf, h, lg_j, lg_i
    else:
        _, _, h_b, lf_b, lgi_b, lgj_b, _, _ = _terms(-px, -py, vx[b], vy[b], vx[a], vy[a], rc[b], dd[b], 0.0, 0.0)
    _, u_ab, _, act_ab, _ = _rule(lf, lg_i, lg_j, h, wr[a], wl[b], kn[b], math.nan, om[b], gm[a], sg[a], lg_guard)
    _, u_ba, _, act_ba, _ = _rule(lf_b, lgi_b, lgj_b, h_b, wr[b], wl[a], kn[a], math.nan, om[a], gm[b], sg[b],
                                  lg_guard)
    if act_ab:
        na[a] += 1
        su = sg[a] * u_ab
        if su > us[a]:
            us[a] = su
    if act_ba:
        na[b] += 1
        su = sg[b] * u_ba
        if su > us[b]:
            us[b] = su


@njit(cache=True)
def decide_cells(pos, course, ground_speed, pos_c, vel_c, omega_last, omega_known, sigma, k, kd, published, c,
                 omega_max, r_c3bf_m, d, gamma, lg_guard, radius, first, order, keys, soa, kn, cells,
                 omega_ref, u_safe, omega, n_active):
    """:func:`decide_all`'s per-robot results (omega_ref, u_safe, omega, n_active, written into
    the given arrays) without its per-pair blocks or any candidate list: the robots binned in
    cells of side ``radius`` (the sensing range) at ``pos``, sorted by cell (``order``, kept
    from the last call: pass ``first`` on the first), their states gathered cell-sorted into
    the (14, N) work block ``soa`` (and ``kn``), then per cell the pairs with itself and its
    four forward neighbours (each unordered pair once), the range check and the pair terms
    in the same loop. The per-robot reductions are a max and a count, so the results are
    decide_all's bit for bit whatever the order. ``keys`` (N,) and ``cells`` (2, N + 1)
    int64 are work arrays too. Returns the number of pairs within range (directed)."""
    n = pos.shape[0]
    gvf_omega_ellipse(pos, course, ground_speed, sigma, k, kd, published, c, omega_ref)
    if n == 0:
        return 0
    # cells a hair wider than the range: a pair within range is never two cells apart after
    # rounding; wider still (x 2 until the keys fit an int64) for a range tiny against the spread
    x0 = x1 = pos[0, 0]
    y0 = y1 = pos[0, 1]
    for a in range(n):
        x0, x1 = min(x0, pos[a, 0]), max(x1, pos[a, 0])
        y0, y1 = min(y0, pos[a, 1]), max(y1, pos[a, 1])
    side = radius * (1.0 + 1e-9)
    while ((x1 - x0) / side + 4.0) * ((y1 - y0) / side + 4.0) > 1e18:
        side *= 2.0
    inv = 1.0 / side
    ix0 = math.floor(x0 * inv)
    iy0 = math.floor(y0 * inv)
    ny = math.floor(y1 * inv) - iy0 + 3
    for a in range(n):
        keys[a] = (math.floor(pos[a, 0] * inv) - ix0 + 1) * ny + (math.floor(pos[a, 1] * inv) - iy0 + 1)
    _sort_by_cell(keys, order, first)
    sx, sy, cpx, cpy, vx, vy, wl, wr, sg, om, rc, dd, gm, us = (soa[0], soa[1], soa[2], soa[3], soa[4], soa[5],
                                                               soa[6], soa[7], soa[8], soa[9], soa[10], soa[11],
                                                               soa[12], soa[13])
    na = n_active  # counted in sorted order, put back in id order at the end (via keys as scratch)
    ckey, cstart = cells[0], cells[1]
    nc = 0
    for s in range(n):
        o = order[s]
        sx[s], sy[s], cpx[s], cpy[s] = pos[o, 0], pos[o, 1], pos_c[o, 0], pos_c[o, 1]
        vx[s], vy[s], wl[s], wr[s] = vel_c[o, 0], vel_c[o, 1], omega_last[o], omega_ref[o]
        kn[s], sg[s], om[s], rc[s], dd[s], gm[s] = omega_known[o], sigma[o], omega_max[o], r_c3bf_m[o], d[o], gamma[o]
        us[s] = 0.0
        na[s] = 0
        kk = keys[o]
        if nc == 0 or ckey[nc - 1] != kk:
            ckey[nc] = kk
            cstart[nc] = s
            nc += 1
    cstart[nc] = n
    r2 = radius * radius
    pairs = 0
    fwd = 0  # the first cell at or past the next column's (cy - 1) neighbour: moves forward only
    for ci in range(nc):
        kc = ckey[ci]
        lo, hi = cstart[ci], cstart[ci + 1]
        for a in range(lo, hi):  # within the cell
            for b in range(a + 1, hi):
                dx = sx[b] - sx[a]
                dy = sy[b] - sy[a]
                if dx * dx + dy * dy <= r2:
                    _pair_both(a, b, cpx, cpy, vx, vy, wl, wr, kn, sg, om, rc, dd, gm, lg_guard, us, na)
                    pairs += 2
        # the forward neighbours: (cx, cy + 1) is the next key, (cx + 1, cy - 1 .. cy + 1) three consecutive ones
        while fwd < nc and ckey[fwd] < kc + ny - 1:
            fwd += 1
        for nb in range(4):
            if nb == 0:
                if ci + 1 >= nc or ckey[ci + 1] != kc + 1:
                    continue
                blo, bhi = cstart[ci + 1], cstart[ci + 2]
            else:
                q = fwd
                target = kc + ny - 2 + nb
                while q < nc and ckey[q] < target:
                    q += 1
                if q >= nc or ckey[q] != target:
                    continue
                blo, bhi = cstart[q], cstart[q + 1]
            for a in range(lo, hi):
                for b in range(blo, bhi):
                    dx = sx[b] - sx[a]
                    dy = sy[b] - sy[a]
                    if dx * dx + dy * dy <= r2:
                        _pair_both(a, b, cpx, cpy, vx, vy, wl, wr, kn, sg, om, rc, dd, gm, lg_guard, us, na)
                        pairs += 2
    for s in range(n):
        keys[s] = na[s]
    for s in range(n):
        o = order[s]
        n_active[o] = keys[s]
        u = us[s] * sigma[o]
        u_safe[o] = u
        omega[o] = min(max(omega_ref[o] + u, -omega_max[o]), omega_max[o])
    return pairs


# --- one companion's decision from its own view of its neighbours ---

@njit(cache=True, inline="always")
def _arc(x, y, course, speed, w, age):
    """guidance.stale.predict for one state, turning: (x, y, course) flown ``age`` s along an
    exact arc of rate w (a straight line where |w age| < 1e-9), in predict's order of
    operations (its results bit for bit)."""
    dchi = w * age
    if abs(dchi) < 1e-9:
        dx = speed * age * math.cos(course)
        dy = speed * age * math.sin(course)
    else:
        s0 = math.sin(course)
        c0 = math.cos(course)
        s1 = math.sin(course + dchi)
        c1 = math.cos(course + dchi)
        dx = speed * (s1 - s0) / w
        dy = -speed * (c1 - c0) / w
    return x + dx, y + dy, course + dchi


@njit(cache=True, inline="always")
def _one_pair(xi, yi, vix, viy, w_ref, xj, yj, vjx, vjy, omega_j, known, spread, omega_max_j, r_c3bf_m, d_i, gamma_i,
              sigma_i, lg_guard, lead_s):
    """(active, sigma_i u_safe^ij) of the pair (i, j) for :func:`decide_single`: i at (xi, yi)
    with ground velocity (vix, viy) already ``lead_s`` ahead, j as held, flown ``lead_s``
    ahead here (along its rate where ``known``, straight otherwise)."""
    if lead_s > 0.0:
        sj = math.hypot(vjx, vjy)
        xj, yj, cj = _arc(xj, yj, math.atan2(vjy, vjx), sj, omega_j if known else 0.0, lead_s)
        vjx = sj * math.cos(cj)
        vjy = sj * math.sin(cj)
    rho, qq, h, lf, lg_i, lg_j, dn, inside = _terms(xj - xi, yj - yi, vix, viy, vjx, vjy, r_c3bf_m, d_i, 0.0, 0.0)
    psi, u_ij, in_ni, active, guarded = _rule(lf, lg_i, lg_j, h, w_ref, omega_j, known, spread, omega_max_j, gamma_i,
                                              sigma_i, lg_guard)
    return active, sigma_i * u_ij


@njit(cache=True, inline="always")
def _own_single(x, y, course, ground_speed, omega_own, sigma_i, k, kd, published, c, lead_s):
    """(omega_ref, x, y, vx, vy) for :func:`decide_single`: the GVF at the present state, the
    state the C3BF looks at ``lead_s`` ahead along the measured turn."""
    e, nx, ny = _ellipse(x, y, c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7])
    w_ref = _omega(e, nx, ny, c[8], c[9], c[10], c[11], sigma_i, k, kd, course, ground_speed, published)
    xi, yi, ci = x, y, course
    if lead_s > 0.0:
        xi, yi, ci = _arc(x, y, course, ground_speed, omega_own, lead_s)
    return w_ref, xi, yi, ground_speed * math.cos(ci), ground_speed * math.sin(ci)


@njit(cache=True)
def decide_single(x, y, course, ground_speed, omega_own, sigma_i, k, kd, published, c, omega_max_i, d_i, gamma_i,
                  lg_guard, lead_s, rates_known, pj_pos, pj_vel, pj_omega, pj_known, pj_omega_max, pj_r_c3bf_m,
                  pj_spread):
    """One companion's decision (guidance.core.GuidanceCore.decide_one's usual case: an ellipse,
    every neighbour overtaken, still air, no U-turn guard) in one call, from its own state
    (ENU position, course, ground speed, measured turn rate) and its P neighbours as it
    holds them: pj_pos, pj_vel (P, 2), pj_omega, pj_omega_max, pj_r_c3bf_m (its working radius
    towards each), pj_spread (NaN: none) (P,) float, pj_known (P,) bool (``rates_known``
    False: every neighbour's rate is distrusted, ``neighbour_rate`` not "known").

    The GVF at the present state; the C3BF at the states ``lead_s`` ahead along each turn
    (the own one at its measured rate, a neighbour at its rate where trusted, straight
    otherwise), as GuidanceCore.lead does them. Returns (omega, omega_ref, u_safe, n_active).
    Same arithmetic in the same order as decide_one's arrays (tests/test_decide_single.py)."""
    w_ref, xi, yi, vix, viy = _own_single(x, y, course, ground_speed, omega_own, sigma_i, k, kd, published, c, lead_s)
    best = 0.0
    n_active = 0
    for p in range(pj_pos.shape[0]):
        active, su = _one_pair(xi, yi, vix, viy, w_ref, pj_pos[p, 0], pj_pos[p, 1], pj_vel[p, 0], pj_vel[p, 1],
                               pj_omega[p], pj_known[p] and rates_known, pj_spread[p], pj_omega_max[p],
                               pj_r_c3bf_m[p], d_i, gamma_i, sigma_i, lg_guard, lead_s)
        if active:
            n_active += 1
            if su > best:  # max_j sigma_i u_safe^ij (>= 0)
                best = su
    u_safe = sigma_i * best
    return min(max(w_ref + u_safe, -omega_max_i), omega_max_i), w_ref, u_safe, n_active


@njit(cache=True)
def decide_states(x, y, course, ground_speed, omega_own, sigma_i, k, kd, published, c, omega_max_i, d_i, gamma_i,
                  lg_guard, lead_s, rates_known, r_c3bf_i, radius2, omega_max, states):
    """:func:`decide_single` from the neighbour states as received (shoal.sitl.decide_companion):
    ``states`` (M, 6) rows (id, x, y, course, ground speed, turn rate), each rate trusted (as
    ``rates_known`` allows), i's own working radius towards each, no rate band; those
    farther than the sensing range (|p_j - p_i|^2 > radius2, at the states held) are not
    neighbours. ``omega_max`` (N,): every robot's turn-rate limit. Returns (omega,
    omega_ref, u_safe, n_active); n_active = -1 (and nothing else meant) if a row's id is
    not a whole number in 0..N-1, checked for every row before any is used."""
    n = omega_max.shape[0]
    for p in range(states.shape[0]):
        idf = states[p, 0]
        if not (0.0 <= idf < n and idf == math.floor(idf)):  # NaN and inf fail the range first
            return math.nan, math.nan, math.nan, -1
    w_ref, xi, yi, vix, viy = _own_single(x, y, course, ground_speed, omega_own, sigma_i, k, kd, published, c, lead_s)
    best = 0.0
    n_active = 0
    for p in range(states.shape[0]):
        xj, yj = states[p, 1], states[p, 2]
        dx = xj - x
        dy = yj - y
        if not dx * dx + dy * dy <= radius2:
            continue
        cj, sj = states[p, 3], states[p, 4]
        active, su = _one_pair(xi, yi, vix, viy, w_ref, xj, yj, sj * math.cos(cj), sj * math.sin(cj), states[p, 5],
                               rates_known, math.nan, omega_max[int(states[p, 0])], r_c3bf_i, d_i, gamma_i, sigma_i,
                               lg_guard, lead_s)
        if active:
            n_active += 1
            if su > best:
                best = su
    u_safe = sigma_i * best
    return min(max(w_ref + u_safe, -omega_max_i), omega_max_i), w_ref, u_safe, n_active
