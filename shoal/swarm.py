"""Per-robot parameters and the guidance decision shared by every runner mode.

:class:`SwarmSpec` turns a scenario into flat (N,) arrays; :class:`GuidanceCore`
takes the states a robot knows (true states in batch, received ones elsewhere) and
returns the swarm law's turn rates. Neither does I/O or reads a clock.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from guidance import GvfLaw, NeighbourRate, Relation, kernels
from guidance.gvf import omega_ref_fleet as gvf_omega_ref
from guidance.c3bf import barrier
from guidance.fixedwing import max_turn_rate
from guidance.margins import step_margin
from guidance.neighbours import VerletPairs
from guidance.stale import predict as stale_predict
from guidance.paths import Path
from guidance.gvf import field as gvf_field
from guidance.swarm import SwarmStep, outward_guard, swarm_law, swarm_law_pairs
from guidance import wind as windlaw
from shoal.errors import ScenarioError
from shoal.scenario import InitKind, Scenario

_REL_CODE = {Relation.OVERTAKE: 0, Relation.STATIC: 1, Relation.IGNORE: 2, Relation.OBSTACLE: 3}


@dataclass(frozen=True)
class SwarmSpec:
    """Flat per-robot arrays, robot ids 0..N-1 in group order."""

    group_names: tuple[str, ...]
    group: np.ndarray  # (N,) int index into group_names
    sigma: np.ndarray  # (N,) +1 clockwise, -1 counter-clockwise
    r: np.ndarray
    d: np.ndarray
    gamma: np.ndarray
    omega_max: np.ndarray
    speed: np.ndarray
    relation: np.ndarray  # (G, G) int: how group a treats group b (0 overtake, 1 static, 2 ignore)
    r_cbf: np.ndarray | None = None  # (N,) radius the C3BF uses when not r (fixed wing: r + margin)
    wind_m_s: tuple[float, float] = (0.0, 0.0)  # mean wind (east, north) the guidance knows (fixed wing)

    @property
    def windy(self) -> bool:
        """A mean wind: the law's turn rates are air-relative heading rates (guidance.wind)."""
        return self.wind_m_s != (0.0, 0.0)

    @property
    def n(self) -> int:
        return len(self.group)

    @property
    def c3bf_r(self) -> np.ndarray:
        """(N,) the radius the C3BF works with; safety is still judged against ``r``."""
        return self.r if self.r_cbf is None else self.r_cbf

    @classmethod
    def from_scenario(cls, sc: Scenario) -> "SwarmSpec":
        names = tuple(g.name for g in sc.groups)
        rep = lambda f: np.concatenate([np.full(g.count, float(f(g))) for g in sc.groups])  # noqa: E731
        rel = np.array([[_REL_CODE[g.avoid[o]] for o in names] for g in sc.groups], dtype=np.int8)
        speed = np.concatenate([np.asarray(g.speeds, dtype=float) for g in sc.groups])
        omega_max = rep(lambda g: g.omega_max_rad_s)
        r_cbf = None
        wind = (0.0, 0.0)
        if sc.aircraft is not None:
            wind = (float(sc.aircraft.wind_enu_m_s[0]), float(sc.aircraft.wind_enu_m_s[1]))
            # fixed wing: the turn rate the bank command limit allows at each airspeed, g tan(bank) / V,
            # and the C3BF radius widened by the margin for the roll response (docs/fixed_wing.md)
            w_bank = max_turn_rate(sc.aircraft.bank_cmd_limit_rad, speed)
            if sc.aircraft.turn_gain != 1.0:  # an autopilot that turns less than coordinated
                w_bank = w_bank * sc.aircraft.turn_gain
            omega_max = np.minimum(omega_max, w_bank)
            r_cbf = rep(lambda g: g.r + sc.aircraft.margin_for(g.name))
        elif sc.guidance.step_margin:
            # kinematic: one held step's departure from straight-line motion (guidance.margins)
            r_cbf = rep(lambda g: g.r) + step_margin(float(speed.max()), float(omega_max.max()), sc.dt_s)
        return cls(
            group_names=names,
            group=np.concatenate([np.full(g.count, k) for k, g in enumerate(sc.groups)]),
            sigma=rep(lambda g: int(g.direction)),
            r=rep(lambda g: g.r), d=rep(lambda g: g.d), gamma=rep(lambda g: g.gamma),
            omega_max=omega_max, speed=speed, relation=rel, r_cbf=r_cbf, wind_m_s=wind,
        )


@dataclass(slots=True)
class Decision:
    """One guidance tick for the whole fleet: (N,) arrays plus the pairs considered."""

    omega: np.ndarray
    omega_ref: np.ndarray
    u_safe: np.ndarray
    n_active: np.ndarray
    pair_i: np.ndarray
    pair_j: np.ndarray
    step: SwarmStep | None


class GuidanceCore:
    """GVF + C3BF swarm law for a fleet, with a reusable neighbour list."""

    def __init__(self, spec: SwarmSpec, path: Path, ke: float, kd: float, law: GvfLaw,
                 sensing_range: float, lg_guard: float, neighbour_rate: NeighbourRate,
                 verlet_skin: float, max_outward_deg: float = 180.0, lead_s: float = 0.0) -> None:
        self.spec, self.path = spec, path
        self.max_outward_rad = float(np.radians(max_outward_deg))
        self.lead_s = float(lead_s)
        self.ke, self.kd, self.law = ke, kd, law
        self.lg_guard = lg_guard
        self.neighbour_rate = neighbour_rate
        self.neighbours = VerletPairs(sensing_range, verlet_skin)
        self._any_static = bool(np.any(spec.relation == 1))
        self._any_ignore = bool(np.any(spec.relation == 2))
        self._any_obstacle = bool(np.any(spec.relation == 3))
        self._all = np.arange(spec.n)
        self._all.flags.writeable = False
        self._known = np.full(spec.n, neighbour_rate is NeighbourRate.KNOWN)
        # the usual tick in one compiled call (kernels.decide_all): an ellipse (or circle), a
        # finite sensing range, every pair overtaking; each robot's constants as float64 arrays
        self._ellipse = getattr(path, "kernel_consts", None)
        self.wind = np.array(spec.wind_m_s, dtype=float)
        self.windy = spec.windy
        self.fused = (self._ellipse is not None and np.isfinite(sensing_range) and not self.windy
                      and not (self._any_static or self._any_ignore or self._any_obstacle))
        f8 = lambda x: np.ascontiguousarray(x, dtype=float)  # noqa: E731
        sigma, omega_max, r, d, gamma = (f8(x) for x in (spec.sigma, spec.omega_max, spec.c3bf_r, spec.d, spec.gamma))
        # decide_all's arguments after the states and the Verlet list, in its order
        self._fused_consts = (self._known, self._all, self.neighbours.half_skin2, self.neighbours.radius2, sigma,
                              float(ke), float(kd), law is GvfLaw.PUBLISHED, self._ellipse, omega_max, r, d, gamma,
                              float(lg_guard))

    @classmethod
    def from_scenario(cls, sc: Scenario, spec: SwarmSpec | None = None) -> "GuidanceCore":
        g = sc.guidance
        return cls(spec or SwarmSpec.from_scenario(sc), sc.path.build(), g.ke, g.kd, g.gvf_law,
                   g.sensing_range, g.lg_guard, g.neighbour_rate, g.verlet_skin, g.max_outward_deg, g.lead_s)

    def _reference(self, pos, heading, speed, active):
        """(active ids, (N,) GVF turn rates; 0 for inactive) or (ids, None) if none is active."""
        if active.all():  # the usual case: no gathers
            return self._all, gvf_omega_ref(self.path, pos, heading, speed, self.ke, self.kd,
                                            self.spec.sigma, self.law)
        members = np.flatnonzero(active)
        if members.size == 0:
            return members, None
        w_ref = np.zeros(self.spec.n)
        w_ref[members] = gvf_omega_ref(self.path, pos[members], heading[members], speed[members],
                                       self.ke, self.kd, self.spec.sigma[members], self.law)
        return members, w_ref

    def decide(self, pos: np.ndarray, vel: np.ndarray, heading: np.ndarray, speed: np.ndarray,
               active: np.ndarray, omega_last: np.ndarray) -> Decision:
        """Turn rates for the active robots (inactive ones get 0).

        pos, vel : (N, 2) positions and ground velocities; heading, speed : (N,) course
        (rad) and ground speed; active : (N,) bool; omega_last : (N,) last applied rates
        (course rates, as measured). In a mean wind (``spec.windy``) the decision's turn
        rates (omega, omega_ref, u_safe) are air-relative heading rates (guidance.wind).
        """
        sp = self.spec
        if self.fused and active.all():
            return self._decide_fused(pos, vel, heading, speed, active, omega_last)
        members, w_ref = self._reference(pos, heading, speed, active)
        if w_ref is None:
            return _idle(sp.n)
        pi, pj = self.neighbours.pairs(pos, members)
        static = obstacle = None
        if self._any_static or self._any_ignore or self._any_obstacle:
            rel = sp.relation[sp.group[pi], sp.group[pj]]
            if self._any_ignore:
                keep = rel != 2
                pi, pj, rel = pi[keep], pj[keep], rel[keep]
            static = rel == 1
            obstacle = rel == 3
        if self.windy:  # the law's control is the heading rate: convert the GVF's and the measured course rates
            w_ref = windlaw.heading_rate(w_ref, vel, self.wind)
            omega_last = windlaw.heading_rate(omega_last, vel, self.wind)
        pos_c, vel_c = self._lead(pos, heading, speed, omega_last, vel)
        step = swarm_law(pos_c, vel_c, w_ref, pi, pj, omega_last=omega_last, omega_known=self._known,
                         omega_max=sp.omega_max, r=sp.c3bf_r, d=sp.d, gamma=sp.gamma, sigma=sp.sigma,
                         lg_guard=self.lg_guard, static_pair=static, unknown_rate_pair=obstacle, wind=self.wind)
        return self._finish(pos, heading, active, members, w_ref, step, pi, pj)

    def _decide_fused(self, pos, vel, heading, speed, active, omega_last) -> Decision:
        """:meth:`decide` with every robot active, on an ellipse, every pair overtaking, in one
        compiled call (the same arithmetic in the same order: bit-identical results)."""
        nb, mem = self.neighbours, self._all
        f8 = np.asarray  # float64 arrays as given (the fleets' are) pass through without a copy
        pos, vel, heading, speed = f8(pos, dtype=float), f8(vel, dtype=float), f8(heading, dtype=float), \
            f8(speed, dtype=float)
        omega_last = f8(omega_last, dtype=float)
        pos_c, vel_c = self._lead(pos, heading, speed, omega_last, vel)
        _, w_ref, pi, pj, terms, flags, u_safe, omega, n_active = self.with_fresh_list(pos, lambda: kernels.decide_all(
            pos, heading, speed, pos_c, vel_c, omega_last, nb.ref, nb.ci, nb.cj, *self._fused_consts))
        step = SwarmStep(omega, u_safe, n_active, blocks=(terms, flags))
        return self._finish(pos, heading, active, mem, w_ref, step, pi, pj)

    def with_fresh_list(self, pos: np.ndarray, attempt):
        """``attempt()``'s result with the Verlet list fresh for every robot at ``pos``.

        ``attempt`` calls a fused kernel (``kernels.decide_all`` or one built on it) on the
        list as it is then (``neighbours.ref``, ``ci``, ``cj``) and returns a tuple whose
        first item says whether the kernel found the list fresh; if not, the list is
        rebuilt at ``pos`` and ``attempt`` called once more. (The kernel checks the
        displacement itself: one compiled call a tick rather than two.)"""
        nb, mem = self.neighbours, self._all
        if not nb.built_for(pos, mem):
            nb.build(pos, mem)
        out = attempt()
        if not out[0]:
            nb.build(pos, mem)
            out = attempt()
            if not out[0]:  # a list built at these very positions is fresh: this cannot happen
                raise RuntimeError("guidance: the Verlet list is stale right after its rebuild")
        return out

    def _lead(self, pos, heading, speed, omega, vel):
        """Positions and velocities ``lead_s`` ahead along each robot's turn at ``omega``
        (exact arcs), where the C3BF looks; (pos, vel) themselves when lead_s = 0.

        In :meth:`decide` one prediction per robot serves as its own and as every
        neighbour's view of it, so a neighbour whose rate the law otherwise distrusts
        (``neighbour_rate = "worst_case"``, ``obstacle`` relations) is still flown along its
        measured turn; :meth:`decide_pairs` flies such neighbours straight. No shipped
        scenario combines a lead with distrusted rates."""
        if self.lead_s <= 0.0:
            return pos, vel
        if self.windy:  # omega is the heading rate: the air-relative arc plus the drift
            return windlaw.predict(pos, vel, omega, self.wind, self.lead_s)
        x, y, c = stale_predict(pos[:, 0], pos[:, 1], heading, speed, omega, self.lead_s, True)
        return np.column_stack((x, y)), speed[:, None] * np.column_stack((np.cos(c), np.sin(c)))

    def _finish(self, pos, heading, active, members, w_ref, step: SwarmStep, pi, pj) -> Decision:
        sp = self.spec
        u_safe = step.u_safe
        omega = step.omega
        if self.max_outward_rad < np.pi and members.size:
            md = np.zeros((sp.n, 2))
            md[members] = gvf_field(self.path, pos[members], self.ke, sp.sigma[members])[0]
            md[~active] = 1.0
            guarded = outward_guard(u_safe, heading, md, sp.sigma, self.max_outward_rad)
            if not np.array_equal(guarded, u_safe):
                u_safe = guarded
                omega = np.clip(w_ref + u_safe, -sp.omega_max, sp.omega_max)
        if members.size < sp.n:
            omega = np.where(active, omega, 0.0)
            u_safe = np.where(active, u_safe, 0.0)
        return Decision(omega, w_ref, u_safe, step.n_active, pi, pj, step)


    def decide_pairs(self, pos: np.ndarray, vel: np.ndarray, heading: np.ndarray, speed: np.ndarray,
                     active: np.ndarray, pairs, omega_own: np.ndarray | None = None) -> Decision:
        """Turn rates from each robot's own view of its neighbours (a
        :class:`shoal.exchange.PairSet`: received states, predicted, with per-pair radius).

        pos, vel, heading, speed : (N,) the robots' own states (only the active ones'
        own states are used; neighbours come from ``pairs``). omega_own : (N,) the robots'
        own measured turn rates, needed when ``lead_s`` > 0 (None: 0).
        """
        sp = self.spec
        members, w_ref = self._reference(pos, heading, speed, active)
        if w_ref is None:
            return _idle(sp.n)
        pi, pj = pairs.i, pairs.j
        pj_pos, pj_vel, pj_w, known, r_pair = pairs.pos, pairs.vel, pairs.omega, pairs.known, pairs.r
        spread = getattr(pairs, "spread", None)
        if self.neighbour_rate is not NeighbourRate.KNOWN:
            known = np.zeros_like(known)
        if self._any_static or self._any_ignore or self._any_obstacle:
            rel = sp.relation[sp.group[pi], sp.group[pj]]
            keep = rel != 2
            if not keep.all():
                pi, pj, rel = pi[keep], pj[keep], rel[keep]
                pj_pos, pj_vel, pj_w, known, r_pair = (pj_pos[keep], pj_vel[keep], pj_w[keep],
                                                       known[keep], r_pair[keep])
                spread = None if spread is None else spread[keep]
            static = rel == 1
            if static.any():
                pj_vel = np.where(static[:, None], 0.0, pj_vel)
                pj_w = np.where(static, 0.0, pj_w)
                known = known | static
                if spread is not None:  # a static obstacle does not turn: no rate band (in wind Lg h^j != 0)
                    spread = np.where(static, np.nan, spread)
            known = known & (rel != 3)
        omega_own = np.zeros(sp.n) if omega_own is None else omega_own
        if self.windy:  # heading rates (guidance.wind): the GVF's, the own and the neighbours' measured rates
            w_ref = windlaw.heading_rate(w_ref, vel, self.wind)
            omega_own = windlaw.heading_rate(omega_own, vel, self.wind)
            pj_w = windlaw.heading_rate(pj_w, pj_vel, self.wind)
        pos_c, vel_c = pos, vel  # where the C3BF looks; the U-turn guard (_finish) judges the present
        if self.lead_s > 0.0:
            pos_c, vel_c = self._lead(pos, heading, speed, omega_own, vel)
            pj_pos, pj_vel = self._lead(pj_pos, np.arctan2(pj_vel[:, 1], pj_vel[:, 0]), np.hypot(pj_vel[:, 0], pj_vel[:, 1]),
                                        np.where(known, pj_w, 0.0), pj_vel)
        step = swarm_law_pairs(pos_c, vel_c, w_ref, pi, pj_pos, pj_vel, pj_w, known, sp.omega_max[pj], r_pair,
                               omega_max=sp.omega_max, d=sp.d, gamma=sp.gamma, sigma=sp.sigma,
                               lg_guard=self.lg_guard, pj_spread=spread, wind=self.wind)
        return self._finish(pos, heading, active, members, w_ref, step, pi, pj)


def _idle(n: int) -> Decision:
    z = np.zeros(n)
    e = np.empty(0, dtype=np.int64)
    return Decision(z, z, z, np.zeros(n, dtype=np.int64), e, e, None)


@dataclass
class MotherShip:
    """A ship moving in a straight line that releases its robots one at a time.

    A robot leaves once the ship is more than ``clearance_r`` x r from every launched
    robot (DESIGN: 2 r, the seed's caption says 2.5 r), in id order, at most one per tick.
    """

    members: np.ndarray  # robot ids carried, in launch order
    start: np.ndarray  # (2,)
    heading_rad: float
    speed: float
    clearance: np.ndarray  # (M,) clearance distance per member
    require_safe_set: bool = True
    next_index: int = 0

    def position(self, t_s: float) -> np.ndarray:
        return self.start + self.speed * t_s * np.array([np.cos(self.heading_rad), np.sin(self.heading_rad)])

    def waiting(self) -> np.ndarray:
        return self.members[self.next_index:]

    def try_launch(self, t_s: float, pos: np.ndarray, vel: np.ndarray, active: np.ndarray,
                   spec: "SwarmSpec") -> int | None:
        """Launch the next robot if clear; returns its id or None.

        Clear means farther than the clearance from every launched robot and, with
        ``require_safe_set``, starting inside every pair's safe set: h >= 0 both ways
        (the seed's theorem assumes q_ij(0) in C_ij; a robot released behind a slower
        one and closing on it starts outside and can be unable to turn away in time).
        """
        if self.next_index >= len(self.members):
            return None
        ship = self.position(t_s)
        rid = int(self.members[self.next_index])
        flying = np.flatnonzero(active)
        if flying.size:
            dist = np.hypot(*(pos[flying] - ship).T)
            if dist.min() <= self.clearance[self.next_index]:
                return None
            if self.require_safe_set:
                v_k = spec.speed[rid] * np.array([np.cos(self.heading_rad), np.sin(self.heading_rad)])
                h_kj = barrier(ship, v_k, pos[flying], vel[flying], spec.c3bf_r[rid], spec.d[rid])
                h_jk = barrier(pos[flying], vel[flying], ship, v_k, spec.c3bf_r[flying], spec.d[flying])
                if min(h_kj.min(), h_jk.min()) < 0.0:
                    return None
        self.next_index += 1
        return rid


def initial_states(sc: Scenario, spec: SwarmSpec, path: Path):
    """Initial positions (N, 2), headings (N,), active mask (N,) and mother ships."""
    n = spec.n
    pos = np.zeros((n, 2))
    heading = np.zeros(n)
    active = np.ones(n, dtype=bool)
    ships: list[MotherShip] = []
    placed = np.zeros(n, dtype=bool)  # robots already placed, for band deployment checks
    off = 0
    for g in sc.groups:
        ids = np.arange(off, off + g.count)
        init = g.init
        if init.kind is InitKind.EXPLICIT:
            pos[ids] = np.asarray(init.positions)
            heading[ids] = np.asarray(init.headings_rad)
        elif init.kind is InitKind.LEVEL_SET:
            pos[ids], heading[ids] = level_set_start(path, g.count, init.level, init.phase_rad,
                                                     int(g.direction))
        elif init.kind is InitKind.BAND:
            band_start(path, spec, ids, init, pos, heading, placed)
        else:
            active[ids] = False
            start = np.asarray(init.ship_position, dtype=float)
            pos[ids] = start
            heading[ids] = init.ship_heading_rad
            ships.append(MotherShip(ids, start, float(init.ship_heading_rad), float(init.ship_speed),
                                    np.full(g.count, init.clearance_r * g.r),
                                    require_safe_set=init.require_safe_set))
        placed[ids] = True
        off += g.count
    return pos, heading, active, ships


def band_start(path: Path, spec: SwarmSpec, ids: np.ndarray, init, pos: np.ndarray,
               heading: np.ndarray, placed: np.ndarray, max_tries: int = 20000) -> None:
    """Place robots ``ids`` at random in the band level_min <= phi <= level_max, heading
    along their orbit, accepting a spot only if it is farther than clearance_r x r from
    every placed robot and every pair the swarm law will constrain starts in its safe set
    (h >= 0 both ways, with v_j = 0 towards static obstacles). Writes into pos/heading."""
    from guidance.gvf import rot_e

    rng = np.random.default_rng(init.seed)
    sigma = spec.sigma
    for rid in ids:
        for _ in range(max_tries):
            lvl = rng.uniform(init.level_min, init.level_max)
            ang = rng.uniform(0.0, 2 * np.pi)
            p = path.point_at(np.array([ang]), lvl)[0]
            tan = sigma[rid] * rot_e(path.grad(p))
            hd = float(np.arctan2(tan[1], tan[0]))
            others = np.flatnonzero(placed)
            if others.size == 0 or _clear(p, hd, rid, others, pos, heading, spec, init.clearance_r):
                pos[rid], heading[rid] = p, hd
                placed[rid] = True
                break
        else:
            raise ScenarioError(f"band deployment: no safe spot for robot {rid} after {max_tries} "
                                f"tries; widen the band or lower clearance_r")


def _clear(p, hd, k, others, pos, heading, spec: SwarmSpec, clearance_r: float) -> bool:
    dist = np.hypot(*(pos[others] - p).T)
    if dist.min() <= clearance_r * max(spec.r[k], spec.r[others].max()):
        return False
    v_k = spec.speed[k] * np.array([np.cos(hd), np.sin(hd)])
    v_o = spec.speed[others, None] * np.stack((np.cos(heading[others]), np.sin(heading[others])), -1)
    rel_ko = spec.relation[spec.group[k], spec.group[others]]
    rel_ok = spec.relation[spec.group[others], spec.group[k]]
    # k considers the others (a non-cooperating obstacle is checked as static here)
    rel_ko = np.where(rel_ko == 3, 1, rel_ko)
    rel_ok = np.where(rel_ok == 3, 1, rel_ok)
    m = rel_ko != 2
    if m.any():
        vo = np.where((rel_ko[m] == 1)[:, None], 0.0, v_o[m])
        if barrier(p, v_k, pos[others[m]], vo, spec.c3bf_r[k], spec.d[k]).min() < 0:
            return False
    m = rel_ok != 2
    if m.any():
        vk = np.where((rel_ok[m] == 1)[:, None], 0.0, v_k)
        o = others[m]
        if barrier(pos[o], v_o[m], p, vk, spec.c3bf_r[o], spec.d[o]).min() < 0:
            return False
    return True


def level_set_start(path: Path, count: int, level: float, phase_rad: float, sigma: int):
    """``count`` points evenly spaced by arc length on phi = level, heading along the orbit."""
    from guidance.gvf import rot_e  # local: only needed at set-up

    if not hasattr(path, "point_at"):
        raise ScenarioError("level_set initialisation needs a path with point_at (ellipse or circle)")
    fine = np.linspace(0.0, 2 * np.pi, 4097)
    pts = path.point_at(fine, level)
    seg = np.hypot(*np.diff(pts, axis=0).T)
    s = np.concatenate(([0.0], np.cumsum(seg)))
    targets = np.arange(count) / count * s[-1]
    ang = np.interp(targets, s, fine) + phase_rad
    p = path.point_at(ang, level)
    tangent = sigma * rot_e(path.grad(p))
    return p, np.arctan2(tangent[:, 1], tangent[:, 0])
