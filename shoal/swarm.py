"""The guidance decision built from a scenario, and the scenario's starting states.

:func:`spec_from_scenario` turns a scenario into a :class:`guidance.core.SwarmSpec` (flat
(N,) arrays) and :func:`core_from_scenario` into a :class:`guidance.core.GuidanceCore`, the
per-tick decision every runner mode uses. The rest places the robots at the start:
explicit, level-set and band deployments, mother ships.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from guidance.c3bf import barrier
from guidance.core import GuidanceCore, SwarmSpec
from guidance.fixedwing import max_turn_rate
from guidance.margins import step_margin
from guidance.paths import Path
from guidance.types import RelationCode
from shoal.errors import ScenarioError
from shoal.scenario import InitKind, Scenario


def spec_from_scenario(sc: Scenario) -> SwarmSpec:
    """The scenario's robots as flat per-robot arrays, ids 0..N-1 in group order.

    The declared safety radius is each group's ``r``; the C3BF's working radius is ``r``
    widened, for a fixed wing, by the margin for the roll response (docs/fixed_wing.md) or,
    kinematic with ``guidance.step_margin``, by one held step's departure from a straight
    line (guidance.margins), and ``r`` itself otherwise.
    """
    names = tuple(g.name for g in sc.groups)
    rep = lambda f: np.concatenate([np.full(g.count, float(f(g))) for g in sc.groups])  # noqa: E731
    rel = np.array([[g.avoid[o].code for o in names] for g in sc.groups], dtype=np.int8)
    airspeed_m_s = np.concatenate([np.asarray(g.speeds, dtype=float) for g in sc.groups])
    omega_max_rad_s = rep(lambda g: g.omega_max_rad_s)
    r_safety_m = rep(lambda g: g.r)
    r_c3bf_m = r_safety_m
    wind = (0.0, 0.0)
    if sc.aircraft is not None:
        wind = (float(sc.aircraft.wind_enu_m_s[0]), float(sc.aircraft.wind_enu_m_s[1]))
        # fixed wing: the turn rate the bank command limit allows at each airspeed, g tan(bank) / V,
        # and the C3BF radius widened by the margin for the roll response (docs/fixed_wing.md)
        # (times the turn gain for an autopilot that turns less than coordinated)
        w_bank = max_turn_rate(sc.aircraft.bank_cmd_limit_rad, airspeed_m_s, sc.aircraft.turn_gain)
        omega_max_rad_s = np.minimum(omega_max_rad_s, w_bank)
        r_c3bf_m = rep(lambda g: g.r + sc.aircraft.margin_for(g.name))
    elif sc.guidance.step_margin:
        # kinematic: one held step's departure from straight-line motion (guidance.margins)
        r_c3bf_m = rep(lambda g: g.r) + step_margin(float(airspeed_m_s.max()), float(omega_max_rad_s.max()),
                                                    sc.dt_s)
    return SwarmSpec(
        group_names=names,
        group=np.concatenate([np.full(g.count, k) for k, g in enumerate(sc.groups)]),
        sigma=rep(lambda g: int(g.direction)),
        r_safety_m=r_safety_m, d=rep(lambda g: g.d), gamma=rep(lambda g: g.gamma),
        omega_max_rad_s=omega_max_rad_s, airspeed_m_s=airspeed_m_s, relation=rel, r_c3bf_m=r_c3bf_m,
        wind_m_s=wind,
    )


def core_from_scenario(sc: Scenario, spec: SwarmSpec | None = None) -> GuidanceCore:
    """The scenario's guidance decision (``spec``: its :func:`spec_from_scenario`, built if None)."""
    g = sc.guidance
    return GuidanceCore(spec or spec_from_scenario(sc), sc.path.build(), g.ke, g.kd, g.gvf_law,
                        g.sensing_range, g.lg_guard, g.neighbour_rate, g.verlet_skin, g.max_outward_deg, g.lead_s)


@dataclass
class MotherShip:
    """A ship moving in a straight line that releases its robots one at a time.

    A robot leaves once the ship is more than ``clearance_r`` x r from every launched
    robot (2 r by default, the seed's caption says 2.5 r), in id order, at most one per tick.
    """

    members: np.ndarray  # robot ids carried, in launch order
    start: np.ndarray  # (2,)
    course_rad: float  # the ship's course (the TOML's ship_heading), ENU
    speed_m_s: float  # the ship's ground speed
    clearance: np.ndarray  # (M,) clearance distance per member
    require_safe_set: bool = True
    next_index: int = 0

    def position(self, t_s: float) -> np.ndarray:
        return self.start + self.speed_m_s * t_s * np.array([np.cos(self.course_rad), np.sin(self.course_rad)])

    def waiting(self) -> np.ndarray:
        return self.members[self.next_index:]

    def try_launch(self, t_s: float, pos: np.ndarray, vel: np.ndarray, active: np.ndarray,
                   spec: SwarmSpec) -> int | None:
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
                v_k = spec.airspeed_m_s[rid] * np.array([np.cos(self.course_rad), np.sin(self.course_rad)])
                h_kj = barrier(ship, v_k, pos[flying], vel[flying], spec.r_c3bf_m[rid], spec.d[rid])
                h_jk = barrier(pos[flying], vel[flying], ship, v_k, spec.r_c3bf_m[flying], spec.d[flying])
                if min(h_kj.min(), h_jk.min()) < 0.0:
                    return None
        self.next_index += 1
        return rid


def initial_states(sc: Scenario, spec: SwarmSpec, path: Path):
    """Initial positions (N, 2), courses (N,), active mask (N,) and mother ships."""
    n = spec.n
    pos = np.zeros((n, 2))
    course = np.zeros(n)
    active = np.ones(n, dtype=bool)
    ships: list[MotherShip] = []
    placed = np.zeros(n, dtype=bool)  # robots already placed, for band deployment checks
    off = 0
    for g in sc.groups:
        ids = np.arange(off, off + g.count)
        init = g.init
        if init.kind is InitKind.EXPLICIT:
            pos[ids] = np.asarray(init.positions)
            course[ids] = np.asarray(init.headings_rad)  # the TOML's headings: courses over the ground
        elif init.kind is InitKind.LEVEL_SET:
            pos[ids], course[ids] = level_set_start(path, g.count, init.level, init.phase_rad,
                                                     int(g.direction))
        elif init.kind is InitKind.BAND:
            band_start(path, spec, ids, init, pos, course, placed)
        else:
            active[ids] = False
            start = np.asarray(init.ship_position, dtype=float)
            pos[ids] = start
            course[ids] = init.ship_heading_rad
            ships.append(MotherShip(ids, start, float(init.ship_heading_rad), float(init.ship_speed),
                                    np.full(g.count, init.clearance_r * g.r),
                                    require_safe_set=init.require_safe_set))
        placed[ids] = True
        off += g.count
    return pos, course, active, ships


def band_start(path: Path, spec: SwarmSpec, ids: np.ndarray, init, pos: np.ndarray,
               course: np.ndarray, placed: np.ndarray, max_tries: int = 20000) -> None:
    """Place robots ``ids`` at random in the band level_min <= phi <= level_max, course
    along their orbit, accepting a spot only if it is farther than clearance_r x r from
    every placed robot and every pair the swarm law will constrain starts in its safe set
    (h >= 0 both ways, with v_j = 0 towards static obstacles). Writes into pos/course."""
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
            if others.size == 0 or _clear(p, hd, rid, others, pos, course, spec, init.clearance_r):
                pos[rid], course[rid] = p, hd
                placed[rid] = True
                break
        else:
            raise ScenarioError(f"band deployment: no safe spot for robot {rid} after {max_tries} "
                                f"tries; widen the band or lower clearance_r")


def _clear(p, hd, k, others, pos, course, spec: SwarmSpec, clearance_r: float) -> bool:
    dist = np.hypot(*(pos[others] - p).T)
    if dist.min() <= clearance_r * max(spec.r_safety_m[k], spec.r_safety_m[others].max()):
        return False
    v_k = spec.airspeed_m_s[k] * np.array([np.cos(hd), np.sin(hd)])
    v_o = spec.airspeed_m_s[others, None] * np.stack((np.cos(course[others]), np.sin(course[others])), -1)
    rel_ko = spec.relation[spec.group[k], spec.group[others]]
    rel_ok = spec.relation[spec.group[others], spec.group[k]]
    # k considers the others (a non-cooperating obstacle is checked as static here)
    rel_ko = np.where(rel_ko == RelationCode.OBSTACLE, RelationCode.STATIC, rel_ko)
    rel_ok = np.where(rel_ok == RelationCode.OBSTACLE, RelationCode.STATIC, rel_ok)
    m = rel_ko != RelationCode.IGNORE
    if m.any():
        vo = np.where((rel_ko[m] == RelationCode.STATIC)[:, None], 0.0, v_o[m])
        if barrier(p, v_k, pos[others[m]], vo, spec.r_c3bf_m[k], spec.d[k]).min() < 0:
            return False
    m = rel_ok != RelationCode.IGNORE
    if m.any():
        vk = np.where((rel_ok[m] == RelationCode.STATIC)[:, None], 0.0, v_k)
        o = others[m]
        if barrier(pos[o], v_o[m], p, vk, spec.r_c3bf_m[o], spec.d[o]).min() < 0:
            return False
    return True


def level_set_start(path: Path, count: int, level: float, phase_rad: float, sigma: int):
    """``count`` points evenly spaced by arc length on phi = level, and their courses along the orbit."""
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
