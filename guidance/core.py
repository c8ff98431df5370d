"""The per-tick guidance decision of a fleet, or of one companion: arrays in, arrays out.

    omega_i = clip(omega_ref_i + u_safe^i, -omega_max_i, omega_max_i)

omega_ref from the guiding vector field (guidance.gvf), u_safe^i from the C3BF pairs
and the overtaking rule (guidance.swarm_law), both evaluated at the states the robot
knows: true states in a batch run (:meth:`GuidanceCore.decide`), or each robot's own
view of its neighbours, received and maybe stale (:meth:`GuidanceCore.decide_pairs`,
what a companion flies). A mean wind makes the law's turn rates air-relative heading
rates (guidance.wind).

:class:`SwarmSpec` holds the per-robot parameters as flat (N,) arrays; building one from a
scenario is the shell's business (shoal.swarm.spec_from_scenario). Nothing here does I/O
or reads a clock.

Two radii (m) per robot: ``r_safety_m``, the declared safety radius (the scenario's
``[[group]] r``), which separation is judged against; and ``r_c3bf_m``, the C3BF's
working radius, the declared one widened by a margin (the fixed wing's roll response,
one held step's departure from a straight line), which the barrier and the launch and
deployment checks use. The C3BF's adaptive radius rho = r_c3bf (|p| / r_c3bf)^d is a
third quantity, per pair (guidance.c3bf).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np

from guidance import kernels
from guidance import wind as windlaw
from guidance.gvf import field as gvf_field
from guidance.gvf import omega_ref_fleet as gvf_omega_ref
from guidance.neighbours import CellSorted, VerletPairs
from guidance.paths import Path
from guidance.stale import predict as stale_predict
from guidance.swarm_law import SwarmStep, outward_guard, swarm_law, swarm_law_pairs
from guidance.types import GvfLaw, NeighbourRate, RelationCode


@dataclass(frozen=True)
class SwarmSpec:
    """Flat per-robot arrays, robot ids 0..N-1 in group order."""

    group_names: tuple[str, ...]
    group: np.ndarray  # (N,) int index into group_names
    sigma: np.ndarray  # (N,) +1 clockwise, -1 counter-clockwise
    r_safety_m: np.ndarray  # (N,) the declared safety radius, m: separation is judged against it
    d: np.ndarray  # (N,) the adaptive-radius exponent
    gamma: np.ndarray  # (N,) the class-K gain of Psi's gamma h^3
    omega_max_rad_s: np.ndarray  # (N,) turn-rate limit (fixed wing: the bank command limit's)
    airspeed_m_s: np.ndarray  # (N,) speed through the air (a unicycle's speed: it flies in still air)
    relation: np.ndarray  # (G, G) int8 RelationCode: how group a treats group b
    r_c3bf_m: np.ndarray  # (N,) the C3BF's working radius, m: r_safety_m widened by its margin (or equal)
    wind_m_s: tuple[float, float] = (0.0, 0.0)  # mean wind (east, north) the guidance knows (fixed wing)

    @property
    def windy(self) -> bool:
        """A mean wind: the law's turn rates are air-relative heading rates (guidance.wind)."""
        return self.wind_m_s != (0.0, 0.0)

    @property
    def n(self) -> int:
        return len(self.group)


@dataclass(slots=True)
class Decision:
    """One guidance tick for the whole fleet: (N,) arrays (rad/s) plus the pairs considered."""

    omega: np.ndarray
    omega_ref: np.ndarray
    u_safe: np.ndarray
    n_active: np.ndarray
    pair_i: np.ndarray
    pair_j: np.ndarray
    step: SwarmStep | None


class FusedArgs(NamedTuple):
    """``kernels.decide_all``'s arguments after the states and the Verlet list, in its order
    (``decide_all(..., *core.fused_args)``)."""

    omega_known: np.ndarray  # (N,) bool
    members: np.ndarray  # (N,) every robot id
    half_skin2: float
    radius2: float
    sigma: np.ndarray
    ke: float
    kd: float
    published: bool
    ellipse: np.ndarray  # the ellipse's constants (guidance.paths kernel_consts)
    omega_max_rad_s: np.ndarray
    r_c3bf_m: np.ndarray
    d: np.ndarray
    gamma: np.ndarray
    lg_guard: float


class GuidanceCore:
    """GVF + C3BF swarm law for a fleet, with a reusable neighbour list.

    spec : the robots' parameters; path : the path to orbit; ke, kd : the GVF's gains; law :
    which velocity the feed-forward differentiates along; sensing_range_m, verlet_skin_m :
    the neighbour list's; lg_guard : the singularity guard on |Lg h^i|; max_outward_deg : the
    U-turn guard (180: off); lead_s : how far ahead the C3BF looks.
    """

    def __init__(self, spec: SwarmSpec, path: Path, ke: float, kd: float, law: GvfLaw,
                 sensing_range_m: float, lg_guard: float, neighbour_rate: NeighbourRate,
                 verlet_skin_m: float, max_outward_deg: float = 180.0, lead_s: float = 0.0) -> None:
        self.spec, self.path = spec, path
        self.max_outward_rad = float(np.radians(max_outward_deg))
        self.lead_s = float(lead_s)
        self.ke, self.kd, self.law = ke, kd, law
        self.lg_guard = lg_guard
        self.neighbour_rate = neighbour_rate
        self.neighbours = VerletPairs(sensing_range_m, verlet_skin_m)
        self._any_static = bool(np.any(spec.relation == RelationCode.STATIC))
        self._any_ignore = bool(np.any(spec.relation == RelationCode.IGNORE))
        self._any_obstacle = bool(np.any(spec.relation == RelationCode.OBSTACLE))
        self._all = np.arange(spec.n)
        self._all.flags.writeable = False
        self._known = np.full(spec.n, neighbour_rate is NeighbourRate.KNOWN)
        # the usual tick in one compiled call (kernels.decide_all): an ellipse (or circle), a
        # finite sensing range, every pair overtaking; each robot's constants as float64 arrays
        self._ellipse = getattr(path, "kernel_consts", None)
        self.wind = np.array(spec.wind_m_s, dtype=float)
        self.windy = spec.windy
        self.fused = (self._ellipse is not None and np.isfinite(sensing_range_m) and not self.windy
                      and not (self._any_static or self._any_ignore or self._any_obstacle))
        f8 = lambda x: np.ascontiguousarray(x, dtype=float)  # noqa: E731
        sigma, omega_max, r_c3bf_m, d, gamma = (f8(x) for x in (spec.sigma, spec.omega_max_rad_s, spec.r_c3bf_m,
                                                                spec.d, spec.gamma))
        self._cells: CellSorted | None = None  # decide(pair_blocks=False)'s work arrays, made on first use
        # one companion's decision in one compiled call (kernels.decide_single): the fused
        # tick's conditions but for the sensing range (the companion's pairs are given), and
        # the U-turn guard off
        self.single_fast = (self._ellipse is not None and not self.windy and self.max_outward_rad >= np.pi
                            and not (self._any_static or self._any_ignore or self._any_obstacle))
        self.fused_args = FusedArgs(self._known, self._all, self.neighbours.half_skin2, self.neighbours.radius2,
                                    sigma, float(ke), float(kd), law is GvfLaw.PUBLISHED, self._ellipse, omega_max,
                                    r_c3bf_m, d, gamma, float(lg_guard))

    def _reference(self, pos_m, course_rad, ground_speed_m_s, active):
        """(active ids, (N,) GVF turn rates; 0 for inactive) or (ids, None) if none is active."""
        if active.all():  # the usual case: no gathers
            return self._all, gvf_omega_ref(self.path, pos_m, course_rad, ground_speed_m_s, self.ke, self.kd,
                                            self.spec.sigma, self.law)
        members = np.flatnonzero(active)
        if members.size == 0:
            return members, None
        w_ref = np.zeros(self.spec.n)
        w_ref[members] = gvf_omega_ref(self.path, pos_m[members], course_rad[members], ground_speed_m_s[members],
                                       self.ke, self.kd, self.spec.sigma[members], self.law)
        return members, w_ref

    def decide(self, pos_m: np.ndarray, vel_m_s: np.ndarray, course_rad: np.ndarray,
               ground_speed_m_s: np.ndarray, active: np.ndarray, omega_last_rad_s: np.ndarray,
               pair_blocks: bool = True) -> Decision:
        """Turn rates for the active robots (inactive ones get 0), from true states.

        pos_m, vel_m_s : (N, 2) positions and ground velocities (ENU); course_rad,
        ground_speed_m_s : (N,) the ground velocity's course and speed; active : (N,) bool;
        omega_last_rad_s : (N,) last applied rates (course rates, as measured). In a mean
        wind (``spec.windy``) the decision's turn rates (omega, omega_ref, u_safe) are
        air-relative heading rates (guidance.wind). ``pair_blocks`` False: the caller reads
        only the per-robot arrays, so the fused path may leave the pairs out (``pair_i``,
        ``pair_j`` empty, ``step`` None; kernels.decide_cells); the per-robot arrays are the
        same bit for bit. Their arrays are then reused two calls later: copy what you keep.
        """
        sp = self.spec
        if self.fused and active.all():
            if not pair_blocks:
                return self._decide_cells(pos_m, vel_m_s, course_rad, ground_speed_m_s, active, omega_last_rad_s)
            return self._decide_fused(pos_m, vel_m_s, course_rad, ground_speed_m_s, active, omega_last_rad_s)
        members, w_ref = self._reference(pos_m, course_rad, ground_speed_m_s, active)
        if w_ref is None:
            return _idle(sp.n)
        pi, pj = self.neighbours.pairs(pos_m, members)
        static = obstacle = None
        omega_last = omega_last_rad_s
        if self._any_static or self._any_ignore or self._any_obstacle:
            rel = sp.relation[sp.group[pi], sp.group[pj]]
            if self._any_ignore:
                keep = rel != RelationCode.IGNORE
                pi, pj, rel = pi[keep], pj[keep], rel[keep]
            static = rel == RelationCode.STATIC
            obstacle = rel == RelationCode.OBSTACLE
        if self.windy:  # the law's control is the heading rate: convert the GVF's and the measured course rates
            w_ref = windlaw.heading_rate(w_ref, vel_m_s, self.wind)
            omega_last = windlaw.heading_rate(omega_last, vel_m_s, self.wind)
        pos_c, vel_c = self.lead(pos_m, course_rad, ground_speed_m_s, omega_last, vel_m_s)
        step = swarm_law(pos_c, vel_c, w_ref, pi, pj, omega_last=omega_last, omega_known=self._known,
                         omega_max=sp.omega_max_rad_s, r_c3bf_m=sp.r_c3bf_m, d=sp.d, gamma=sp.gamma,
                         sigma=sp.sigma, lg_guard=self.lg_guard, static_pair=static, unknown_rate_pair=obstacle,
                         wind=self.wind)
        return self._finish(pos_m, course_rad, active, members, w_ref, step, pi, pj)

    def _decide_fused(self, pos, vel, course, ground_speed, active, omega_last) -> Decision:
        """:meth:`decide` with every robot active, on an ellipse, every pair overtaking, in one
        compiled call (the same arithmetic in the same order: bit-identical results)."""
        nb, mem = self.neighbours, self._all
        pos, vel, course, ground_speed, omega_last, pos_c, vel_c = self._fused_inputs(
            pos, vel, course, ground_speed, omega_last)
        _, w_ref, pi, pj, terms, flags, u_safe, omega, n_active = self.with_fresh_list(pos, lambda: kernels.decide_all(
            pos, course, ground_speed, pos_c, vel_c, omega_last, nb.ref, nb.ci, nb.cj, *self.fused_args))
        step = SwarmStep(omega, u_safe, n_active, blocks=(terms, flags))
        return self._finish(pos, course, active, mem, w_ref, step, pi, pj)

    def _fused_inputs(self, pos, vel, course, ground_speed, omega_last) -> tuple:
        """The fused kernels' inputs as float64 arrays (the fleets' pass through without a
        copy), then the C3BF's states (:meth:`lead`): (pos, vel, course, ground_speed,
        omega_last, pos_c, vel_c)."""
        f8 = np.asarray
        pos, vel, course, ground_speed = f8(pos, dtype=float), f8(vel, dtype=float), f8(course, dtype=float), \
            f8(ground_speed, dtype=float)
        omega_last = f8(omega_last, dtype=float)
        pos_c, vel_c = self.lead(pos, course, ground_speed, omega_last, vel)
        return pos, vel, course, ground_speed, omega_last, pos_c, vel_c

    def _decide_cells(self, pos, vel, course, ground_speed, active, omega_last) -> Decision:
        """:meth:`_decide_fused`'s per-robot results without the pairs: one compiled call on
        the cell-sorted work arrays (guidance.neighbours.CellSorted), nothing allocated."""
        pos, vel, course, ground_speed, omega_last, pos_c, vel_c = self._fused_inputs(
            pos, vel, course, ground_speed, omega_last)
        w_ref, u_safe, omega, n_active = self.cell_results(pos, course, ground_speed, pos_c, vel_c, omega_last)
        return self._finish(pos, course, active, self._all, w_ref, _PerRobot(omega, u_safe, n_active, None), _NONE,
                            _NONE)

    def cell_results(self, pos, course, ground_speed, pos_c, vel_c, omega_last) -> tuple:
        """(omega_ref, u_safe, omega, n_active) of the fused tick from float64 inputs, the
        C3BF's states (pos_c, vel_c, :meth:`lead`) given: one compiled call on the
        cell-sorted work arrays (kernels.decide_cells; decide_all's per-robot results bit
        for bit). The arrays are reused two calls later: copy what you keep."""
        cw = self._cells
        if cw is None:
            cw = self._cells = CellSorted(self.spec.n, self.neighbours.radius)
        a = self.fused_args
        w_ref, u_safe, omega, n_active = cw.outputs()
        cw.pairs = kernels.decide_cells(pos, course, ground_speed, pos_c, vel_c, omega_last, a.omega_known, a.sigma,
                                        a.ke, a.kd, a.published, a.ellipse, a.omega_max_rad_s, a.r_c3bf_m, a.d,
                                        a.gamma, a.lg_guard, cw.radius, cw.first, cw.order, cw.keys, cw.soa,
                                        cw.known, cw.cells, w_ref, u_safe, omega, n_active)
        cw.first = False
        return w_ref, u_safe, omega, n_active

    def refresh_list(self, pos_m: np.ndarray) -> None:
        """The Verlet list made fresh at ``pos_m`` exactly when :meth:`with_fresh_list` would
        rebuild it (not built for every robot, or some robot more than the half skin from
        where it was built), without a decision: a tick that decides from
        :meth:`cell_results` alone keeps the list's rebuilds on the ticks a decide_all tick
        has them, so the pairs of later ticks come in the same order."""
        self.neighbours.refresh(pos_m, self._all)

    def with_fresh_list(self, pos_m: np.ndarray, attempt: Callable[[], tuple]) -> tuple:
        """``attempt()``'s result with the Verlet list fresh for every robot at ``pos_m``.

        ``attempt`` calls a fused kernel (``kernels.decide_all`` or one built on it) on the
        list as it is then (``neighbours.ref``, ``ci``, ``cj``) and returns a tuple whose
        first item says whether the kernel found the list fresh; if not, the list is
        rebuilt at ``pos_m`` and ``attempt`` called once more. (The kernel checks the
        displacement itself: one compiled call a tick rather than two.)"""
        nb, mem = self.neighbours, self._all
        if not nb.built_for(pos_m, mem):
            nb.build(pos_m, mem)
        out = attempt()
        if not out[0]:
            nb.build(pos_m, mem)
            out = attempt()
            if not out[0]:  # a list built at these very positions is fresh: this cannot happen
                raise RuntimeError("guidance: the Verlet list is stale right after its rebuild")
        return out

    def lead(self, pos_m, course_rad, ground_speed_m_s, omega_rad_s, vel_m_s):
        """Positions and ground velocities ``lead_s`` ahead along each robot's turn at
        ``omega_rad_s`` (exact arcs), where the C3BF looks; (pos_m, vel_m_s) themselves when
        lead_s = 0.

        In :meth:`decide` one prediction per robot serves as its own and as every
        neighbour's view of it, so a neighbour whose rate the law otherwise distrusts
        (``neighbour_rate = "worst_case"``, ``obstacle`` relations) is still flown along its
        measured turn; :meth:`decide_pairs` flies such neighbours straight. No shipped
        scenario combines a lead with distrusted rates."""
        if self.lead_s <= 0.0:
            return pos_m, vel_m_s
        if self.windy:  # omega is the heading rate: the air-relative arc plus the drift
            return windlaw.predict(pos_m, vel_m_s, omega_rad_s, self.wind, self.lead_s)
        x, y, c = stale_predict(pos_m[:, 0], pos_m[:, 1], course_rad, ground_speed_m_s, omega_rad_s, self.lead_s,
                                True)
        return np.column_stack((x, y)), ground_speed_m_s[:, None] * np.column_stack((np.cos(c), np.sin(c)))

    def _finish(self, pos, course, active, members, w_ref, step: SwarmStep, pi, pj) -> Decision:
        sp = self.spec
        u_safe = step.u_safe
        omega = step.omega
        if self.max_outward_rad < np.pi and members.size:
            md = np.zeros((sp.n, 2))
            md[members] = gvf_field(self.path, pos[members], self.ke, sp.sigma[members])[0]
            md[~active] = 1.0
            guarded = outward_guard(u_safe, course, md, sp.sigma, self.max_outward_rad)
            if not np.array_equal(guarded, u_safe):
                u_safe = guarded
                omega = np.clip(w_ref + u_safe, -sp.omega_max_rad_s, sp.omega_max_rad_s)
        if members.size < sp.n:
            omega = np.where(active, omega, 0.0)
            u_safe = np.where(active, u_safe, 0.0)
        return Decision(omega, w_ref, u_safe, step.n_active, pi, pj, step if isinstance(step, SwarmStep) else None)

    def decide_pairs(self, pos_m: np.ndarray, vel_m_s: np.ndarray, course_rad: np.ndarray,
                     ground_speed_m_s: np.ndarray, active: np.ndarray, pairs,
                     omega_own_rad_s: np.ndarray | None = None) -> Decision:
        """Turn rates from each robot's own view of its neighbours: what a companion flies.

        pos_m, vel_m_s, course_rad, ground_speed_m_s : (N,) the robots' own states, as in
        :meth:`decide` (only the active ones' own states are used; neighbours come from
        ``pairs``). pairs : per directed pair (receiver i, sender j), j's state as i holds
        it (received, predicted): attributes ``i``, ``j`` (P,) ids, ``pos`` (P, 2) m, ``vel``
        (P, 2) m/s, ``omega`` (P,) rad/s, ``known`` (P,) bool, ``r_c3bf_m`` (P,) i's C3BF
        working radius towards j (widened for stale states, guidance.stale) and optionally
        ``spread`` (P,) rad/s (shoal.exchange.PairSet is one). omega_own_rad_s : (N,) the
        robots' own measured turn rates, needed when ``lead_s`` > 0 (None: 0).
        """
        sp = self.spec
        members, w_ref = self._reference(pos_m, course_rad, ground_speed_m_s, active)
        if w_ref is None:
            return _idle(sp.n)
        pi, pj = pairs.i, pairs.j
        pj_pos, pj_vel, pj_w, known, r_c3bf_m = pairs.pos, pairs.vel, pairs.omega, pairs.known, pairs.r_c3bf_m
        spread = getattr(pairs, "spread", None)
        if self.neighbour_rate is not NeighbourRate.KNOWN:
            known = np.zeros_like(known)
        if self._any_static or self._any_ignore or self._any_obstacle:
            rel = sp.relation[sp.group[pi], sp.group[pj]]
            keep = rel != RelationCode.IGNORE
            if not keep.all():
                pi, pj, rel = pi[keep], pj[keep], rel[keep]
                pj_pos, pj_vel, pj_w, known, r_c3bf_m = (pj_pos[keep], pj_vel[keep], pj_w[keep],
                                                         known[keep], r_c3bf_m[keep])
                spread = None if spread is None else spread[keep]
            static = rel == RelationCode.STATIC
            if static.any():
                pj_vel = np.where(static[:, None], 0.0, pj_vel)
                pj_w = np.where(static, 0.0, pj_w)
                known = known | static
                if spread is not None:  # a static obstacle does not turn: no rate band (in wind Lg h^j != 0)
                    spread = np.where(static, np.nan, spread)
            known = known & (rel != RelationCode.OBSTACLE)
        omega_own = np.zeros(sp.n) if omega_own_rad_s is None else omega_own_rad_s
        if self.windy:  # heading rates (guidance.wind): the GVF's, the own and the neighbours' measured rates
            w_ref = windlaw.heading_rate(w_ref, vel_m_s, self.wind)
            omega_own = windlaw.heading_rate(omega_own, vel_m_s, self.wind)
            pj_w = windlaw.heading_rate(pj_w, pj_vel, self.wind)
        pos_c, vel_c = pos_m, vel_m_s  # where the C3BF looks; the U-turn guard (_finish) judges the present
        if self.lead_s > 0.0:
            pos_c, vel_c = self.lead(pos_m, course_rad, ground_speed_m_s, omega_own, vel_m_s)
            pj_pos, pj_vel = self.lead(pj_pos, np.arctan2(pj_vel[:, 1], pj_vel[:, 0]),
                                       np.hypot(pj_vel[:, 0], pj_vel[:, 1]), np.where(known, pj_w, 0.0), pj_vel)
        step = swarm_law_pairs(pos_c, vel_c, w_ref, pi, pj_pos, pj_vel, pj_w, known, sp.omega_max_rad_s[pj], r_c3bf_m,
                               omega_max=sp.omega_max_rad_s, d=sp.d, gamma=sp.gamma, sigma=sp.sigma,
                               lg_guard=self.lg_guard, pj_spread=spread, wind=self.wind)
        return self._finish(pos_m, course_rad, active, members, w_ref, step, pi, pj)

    def decide_single(self, aid: int, x_m: float, y_m: float, course_rad: float, ground_speed_m_s: float,
                      omega_own_rad_s: float, pairs) -> tuple[float, float, float, int]:
        """One companion's decision, as :meth:`decide_one` (same arguments) gives it for
        robot ``aid``: (omega, omega_ref, u_safe, n_active) as Python numbers. In the usual
        case (``single_fast``: an ellipse, still air, every pair overtaking, no U-turn guard)
        one compiled call (kernels.decide_single), some ten times cheaper than
        :meth:`decide_one`'s arrays; otherwise :meth:`decide_one` itself."""
        if not self.single_fast:
            dec = self.decide_one(aid, x_m, y_m, course_rad, ground_speed_m_s, omega_own_rad_s, pairs)
            return float(dec.omega[aid]), float(dec.omega_ref[aid]), float(dec.u_safe[aid]), int(dec.n_active[aid])
        spread = getattr(pairs, "spread", None)
        f8 = np.asarray
        m = len(pairs.j)
        return kernels.decide_single(
            *self._single_args(aid, x_m, y_m, course_rad, ground_speed_m_s, omega_own_rad_s),
            f8(pairs.pos, dtype=float).reshape(m, 2), f8(pairs.vel, dtype=float).reshape(m, 2),
            f8(pairs.omega, dtype=float), f8(pairs.known, dtype=bool),
            self.fused_args.omega_max_rad_s[f8(pairs.j, dtype=np.int64)], f8(pairs.r_c3bf_m, dtype=float),
            np.full(m, np.nan) if spread is None else f8(spread, dtype=float))

    def _single_args(self, aid: int, x_m, y_m, course_rad, ground_speed_m_s, omega_own_rad_s) -> tuple:
        """The arguments kernels.decide_single and decide_states share, in their order: the own
        state, robot ``aid``'s constants, the law's (from :attr:`fused_args`)."""
        a = self.fused_args
        return (float(x_m), float(y_m), float(course_rad), float(ground_speed_m_s), float(omega_own_rad_s),
                a.sigma[aid], a.ke, a.kd, a.published, a.ellipse, a.omega_max_rad_s[aid], a.d[aid], a.gamma[aid],
                a.lg_guard, self.lead_s, self.neighbour_rate is NeighbourRate.KNOWN)

    def decide_states(self, aid: int, x_m: float, y_m: float, course_rad: float, ground_speed_m_s: float,
                      omega_own_rad_s: float, states: np.ndarray) -> tuple[float, float, float, int]:
        """:meth:`decide_single` (``single_fast`` only) from neighbour states as received:
        ``states`` (M, 6) float rows (id, x, y, course, ground speed, turn rate), each rate
        trusted (as ``neighbour_rate`` allows), robot ``aid``'s own working radius towards
        each; those beyond the sensing range (at the states held) are left out
        (kernels.decide_states). Returns (omega, omega_ref, u_safe, n_active)."""
        if not self.single_fast:
            raise ValueError("decide_states: this guidance needs decide_one (a path other than an ellipse, wind, "
                             "group relations or the U-turn guard)")
        states = np.asarray(states, dtype=float)
        if states.ndim != 2 or states.shape[1] != 6:
            raise ValueError(f"decide_states: states must be (M, 6) rows (id, x, y, course, speed, rate), "
                             f"got shape {states.shape}")
        out = kernels.decide_states(*self._single_args(aid, x_m, y_m, course_rad, ground_speed_m_s, omega_own_rad_s),
                                    float(self.spec.r_c3bf_m[aid]), self.neighbours.radius2,
                                    self.fused_args.omega_max_rad_s, states)
        if out[3] < 0:  # the kernel checks the ids (a numpy check here cost as much as the decision)
            raise ValueError(f"decide_states: neighbour ids must be whole numbers 0..{self.spec.n - 1}")
        return out

    def decide_one(self, aid: int, x_m: float, y_m: float, course_rad: float, ground_speed_m_s: float,
                   omega_own_rad_s: float, pairs) -> Decision:
        """One companion's decision: :meth:`decide_pairs` with robot ``aid`` the only active
        one, at its own state (ENU position, course, ground speed, measured turn rate), and
        ``pairs`` its view of its neighbours (every pair's i = aid). The arrays' shapes and
        contents depend only on the arguments (not on which host flies which aircraft), so
        every companion decides as the batch runner would for it. Read ``[aid]`` of the
        result's arrays."""
        n = self.spec.n
        pos = np.zeros((n, 2))
        course = np.zeros(n)
        ground_speed = np.ones(n)
        active = np.zeros(n, dtype=bool)
        pos[aid] = (x_m, y_m)
        course[aid], ground_speed[aid], active[aid] = course_rad, ground_speed_m_s, True
        vel = ground_speed[:, None] * np.stack((np.cos(course), np.sin(course)), -1)
        omega_own = np.zeros(n)
        omega_own[aid] = omega_own_rad_s
        return self.decide_pairs(pos, vel, course, ground_speed, active, pairs, omega_own_rad_s=omega_own)


def _idle(n: int) -> Decision:
    z = np.zeros(n)
    e = np.empty(0, dtype=np.int64)
    return Decision(z, z, z, np.zeros(n, dtype=np.int64), e, e, None)


class _PerRobot(NamedTuple):
    """What :meth:`GuidanceCore._finish` reads of a SwarmStep, when there are no pairs to keep."""

    omega: np.ndarray
    u_safe: np.ndarray
    n_active: np.ndarray
    blocks: None


_NONE = np.empty(0, dtype=np.int64)
_NONE.flags.writeable = False
