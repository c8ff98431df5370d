"""Metrics computed from a run's logs on disk, never from the runner's own counters.

All separation figures come from trajectory.parquet: every pair of active robots at
every logged tick (an all-pairs distance check, chunked over ticks).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from fdm.unicycle import arc_step
from guidance.gvf import omega_ref
from guidance.paths import Path as GPath
from guidance.swarm_law import infeasible
from shoal.guarantee import age_bound_s
from shoal.log import read_table
from shoal.scenario import Scenario
from guidance.core import SwarmSpec
from shoal.swarm import level_set_start, spec_from_scenario


@dataclass(frozen=True)
class Grid:
    """A trajectory log reshaped to (T, N) arrays (ticks x robots)."""

    t: np.ndarray  # (T,)
    cols: dict[str, np.ndarray]  # name -> (T, N)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.cols[name]


# time (s, or the kinematic scenarios' T) a robot must have been free of constraints before
# the final window to count as "free" there. Chosen, not derived: with the one-step margin a
# mother-ship robot left its last overtake 0.1 T before the final window at |phi| = 1.5
# (band 0.6), and a robot's return to the path takes a few T
FREE_RECOVERY = 3.0


def load_grid(path: str | Path, n: int | None = None, pad: bool = False) -> Grid:
    """Read trajectory.parquet into (T, N) arrays, checking every tick holds all robots.

    ``pad``: a log some of whose robots stop early (a lost SITL host) is accepted: every
    tick any robot logged becomes a row of the grid, a robot without a row at a tick is
    inactive there (``active`` false, numbers NaN, counts 0), so metrics over active
    robots cover exactly the rows logged. ``n``: the number of robots (default the
    largest id + 1)."""
    tab = read_table(path)
    ids = tab["id"]
    if not len(ids):
        raise ValueError(f"{path}: no rows")
    n = int(ids.max()) + 1 if n is None else int(n)
    if pad:
        tab = _padded(tab, n)
        ids = tab["id"]
    order = np.lexsort((ids, tab["t"]))
    rows = len(order)
    if rows % n:
        raise ValueError(f"{path}: {rows} rows is not a whole number of ticks of {n} robots")
    cols = {k: v[order].reshape(rows // n, n) for k, v in tab.items()}
    if not np.all(cols["id"] == np.arange(n)):
        raise ValueError(f"{path}: some tick does not hold every robot id exactly once")
    return Grid(t=cols["t"][:, 0], cols=cols)


def _padded(tab: dict, n: int) -> dict:
    """``tab`` with a row for every (logged tick, robot id < n) pair (see load_grid)."""
    t_all, t_idx = np.unique(tab["t"], return_inverse=True)
    ids = tab["id"].astype(np.int64)
    keep = (ids >= 0) & (ids < n)
    T = len(t_all)
    have = np.zeros((T, n), dtype=bool)
    have[t_idx[keep], ids[keep]] = True
    if have.all() and keep.all():
        return tab
    miss_t, miss_id = np.nonzero(~have)
    out = {}
    for k, v in tab.items():
        v = v[keep]
        if k == "t":
            fill = t_all[miss_t]
        elif k == "id":
            fill = miss_id.astype(v.dtype)
        elif v.dtype == bool:
            fill = np.zeros(len(miss_t), dtype=bool)
        elif np.issubdtype(v.dtype, np.integer):
            fill = np.zeros(len(miss_t), dtype=v.dtype)
        elif np.issubdtype(v.dtype, np.floating):
            fill = np.full(len(miss_t), np.nan, dtype=v.dtype)
        else:
            fill = np.full(len(miss_t), None, dtype=object)
        out[k] = np.concatenate([v, fill])
    return out


def pair_separation(x: np.ndarray, y: np.ndarray, active: np.ndarray, r_safety_pair_m: np.ndarray,
                    chunk: int = 256, z: np.ndarray | None = None) -> tuple[np.ndarray, int]:
    """Minimum distance between active robots per tick (inf with < 2 active) and the number
    of pair-ticks closer than r_safety_pair_m (N, N), the declared safety radii. x, y, active (and z for 3D distance): (T, N)."""
    T, n = x.shape
    # a chunk of ticks holds at most ~4e6 pairs per array (a large swarm: fewer ticks at once)
    chunk = max(1, min(chunk, int(8e6 // max(1, n * n))))
    iu = np.triu_indices(n, 1)
    rmin = r_safety_pair_m[iu]
    min_d = np.full(T, np.inf)
    violations = 0
    for s in range(0, T, chunk):
        xs, ys, a = x[s:s + chunk], y[s:s + chunk], active[s:s + chunk]
        dx = xs[:, :, None] - xs[:, None, :]
        dy = ys[:, :, None] - ys[:, None, :]
        d2 = dx * dx + dy * dy
        if z is not None:
            zs = z[s:s + chunk]
            dz = zs[:, :, None] - zs[:, None, :]
            d2 = d2 + dz * dz
        d = np.sqrt(d2)[:, iu[0], iu[1]]
        both = a[:, iu[0]] & a[:, iu[1]]
        d = np.where(both, d, np.inf)
        min_d[s:s + chunk] = d.min(axis=1) if d.shape[1] else np.inf
        violations += int(np.sum(d < rmin))
    return min_d, violations


#: the lone-orbit band is flown in at most this many steps
LONE_ORBIT_MAX_STEPS = 50_000


def lone_orbit_band(sc: Scenario, spec: SwarmSpec, path: GPath, laps: float = 3.0
                    ) -> tuple[np.ndarray, np.ndarray]:
    """phi range [lo, hi] (N,) of each robot's own orbit when it flies alone.

    Each robot starts on the path and flies ``laps`` laps with the scenario's GVF law,
    gains and turn-rate limit and no neighbours; the band is phi over its last lap.
    With the correct law it is ~[0, 0]; with the published one it sits outside the path
    by an amount that grows with speed. The steps are the run's dt_s, but at most
    :data:`LONE_ORBIT_MAX_STEPS` of them (a longer step beyond that: a slow robot or a
    tiny dt_s cannot make the summary take hours; every shipped scenario is far below).
    """
    n = spec.n
    p, h = level_set_start(path, n, 0.0, 0.0, 1)
    # each robot alone: start them all at the same point, they never interact here
    p[:] = p[0]
    sig = spec.sigma
    h = np.where(sig > 0, h[0], h[0] + np.pi)
    perim = path.perimeter() if hasattr(path, "perimeter") else 2 * np.pi * np.max(np.abs(p[0]))
    dt = sc.dt_s
    lap_s = perim / spec.airspeed_m_s
    total = laps * lap_s.max()
    steps = int(min(np.ceil(total / dt), LONE_ORBIT_MAX_STEPS))
    dt = max(dt, total / steps)
    lo = np.full(n, np.inf)
    hi = np.full(n, -np.inf)
    g = sc.guidance
    for k in range(steps):
        w = omega_ref(path, p, h, spec.airspeed_m_s, g.ke, g.kd, sig, g.gvf_law)
        w = np.clip(w, -spec.omega_max_rad_s, spec.omega_max_rad_s)
        p, h = arc_step(p, h, spec.airspeed_m_s, w, dt)
        t = (k + 1) * dt
        last = t >= laps * lap_s - lap_s  # robot's final lap
        if last.any():
            e = path.phi(p)
            lo = np.where(last, np.minimum(lo, e), lo)
            hi = np.where(last, np.maximum(hi, e), hi)
    return lo, hi


#: what the lone-orbit band depends on besides its arguments (shoal.cache)
LONE_ORBIT_FILES = ("guidance/*.py", "fdm/unicycle.py", "shoal/analysis.py", "shoal/swarm.py")
LONE_ORBIT_DISTS = ("numpy", "numba")


def remembered_lone_orbit_band(sc: Scenario, spec: SwarmSpec, path: GPath) -> tuple[np.ndarray, np.ndarray]:
    """:func:`lone_orbit_band`, remembered between runs (shoal.cache): a short run's summary
    does not fly three laps of every robot again for a path, speeds and gains already flown.
    Computed every time for a path that is not one of guidance.paths' shapes."""
    from guidance.paths import Circle, Ellipse, Superellipse
    from shoal.cache import exact, remember

    def fly() -> dict:
        lo, hi = lone_orbit_band(sc, spec, path)
        return {"lo": lo.tolist(), "hi": hi.tolist()}

    if type(path) not in (Ellipse, Circle, Superellipse):
        got = fly()
    else:
        g = sc.guidance
        question = {"path": repr(path), "dt_s": exact(sc.dt_s), "ke": exact(g.ke), "kd": exact(g.kd),
                    "gvf_law": g.gvf_law.value, "max_steps": LONE_ORBIT_MAX_STEPS,
                    **{k: [exact(v) for v in getattr(spec, a)] for k, a in
                       (("speed", "airspeed_m_s"), ("sigma", "sigma"), ("omega_max", "omega_max_rad_s"))}}
        got = remember("lone_orbit", question, LONE_ORBIT_FILES, LONE_ORBIT_DISTS, fly)
    return np.asarray(got["lo"], dtype=float), np.asarray(got["hi"], dtype=float)


def summarize(out_dir: str | Path, sc: Scenario) -> dict:
    """Safety, path-following and effort metrics of a run, from its logs."""
    out = Path(out_dir)
    spec = spec_from_scenario(sc)
    grid = load_grid(out / "trajectory.parquet", n=spec.n, pad=True)
    rows_logged = pq.ParquetFile(out / "trajectory.parquet").metadata.num_rows
    path = sc.path.build()
    r_safety_pair_m = np.maximum(spec.r_safety_m[:, None], spec.r_safety_m[None, :])  # judged on the declared r
    active = grid["active"].astype(bool)
    vertical = sc.aircraft is not None and sc.aircraft.vertical is not None
    # with the vertical layer, safety is judged on the 3D distance (guidance.vertical)
    min_d, violations = pair_separation(grid["x"], grid["y"], active, r_safety_pair_m,
                                        z=grid["z"] if vertical else None)
    settled = grid.t >= sc.settle_s
    final = grid.t >= grid.t[-1] - sc.final_window_s
    ea = np.where(active, np.abs(grid["path_error"]), 0.0)  # null (NaN) for robots not yet active
    lo, hi = remembered_lone_orbit_band(sc, spec, path)
    phi = grid["path_error"]
    orbit_err = np.maximum(0.0, np.maximum(phi - hi, lo - phi))
    orbit_err = np.where(active, orbit_err, 0.0)
    omega = np.where(active, np.abs(grid["omega"]), 0.0)
    res = {
        "n_robots": spec.n,
        "n_launched": int(active[-1].sum()),
        "log_ticks": int(len(grid.t)),
        # the metrics cover every row of the log; rows_missing: (tick, robot) pairs with no row
        # (a lost SITL host's aircraft after it was lost), counted as not active
        "rows_logged": int(rows_logged),
        "rows_missing": int(len(grid.t) * spec.n - rows_logged),
        "r": (float(spec.r_safety_m.min()) if np.all(spec.r_safety_m == spec.r_safety_m[0])
              else spec.r_safety_m.tolist()),
        "min_separation": float(min_d.min()),
        "separation_violations": violations,
        "max_abs_path_error": float(ea[settled].max()) if settled.any() else None,
        "final_max_abs_path_error": float(ea[final].max()),
        "max_abs_orbit_error": float(orbit_err[settled].max()) if settled.any() else None,
        "final_max_abs_orbit_error": float(orbit_err[final].max()),
        "lone_orbit_band_max": float(np.max(np.maximum(np.abs(lo), np.abs(hi)))),
        "max_abs_omega": float(omega.max()),
        "omega_limit": float(spec.omega_max_rad_s.max()),
        "omega_within_limit": bool(np.all(omega <= spec.omega_max_rad_s[None, :] + 1e-9)),
        "settle_s": sc.settle_s,
        "parameters": _parameters(sc),
    }
    if vertical:
        min_h, viol_h = pair_separation(grid["x"], grid["y"], active, r_safety_pair_m)
        res["separation_3d"] = True
        res["min_horizontal_separation"] = float(min_h.min())
        res["horizontal_separation_violations"] = viol_h
        res["max_abs_layer_offset_m"] = float(np.max(np.abs(np.where(active, grid["z"] - sc.aircraft.altitude_m,
                                                                          0.0))))
    # the barrier's assumption of a feasible combined constraint (guidance.swarm_law.infeasible)
    inf = infeasible(grid["omega_ref"], grid["u_safe"], np.where(active, grid["n_constraints"], 0),
                     spec.sigma[None, :], spec.omega_max_rad_s[None, :])
    constrained = int(np.sum(active & (grid["n_constraints"] > 0)))
    res["infeasible_robot_ticks"] = int(inf.sum())
    res["infeasible_fraction_of_constrained"] = float(inf.sum() / constrained) if constrained else 0.0
    bound = age_bound_s(sc)
    if "nbr_age_max" in grid.cols and bound is not None:
        res["stale_age_bound_s"] = bound
        res["stale_beyond_bound_robot_ticks"] = int(np.sum(active & (grid["nbr_age_max"] > bound)))
    # robots engaged in no C3BF constraint during the final window nor the FREE_RECOVERY
    # before it ("free": one whose overtake ended a moment ago is still on its way back)
    recent = grid.t >= grid.t[-1] - sc.final_window_s - FREE_RECOVERY
    free = (grid["n_constraints"][recent].max(axis=0) == 0) & active[-1]
    res["n_free_at_end"] = int(free.sum())
    res["final_max_abs_path_error_free"] = float(ea[final][:, free].max()) if free.any() else 0.0
    res["final_max_abs_orbit_error_free"] = float(orbit_err[final][:, free].max()) if free.any() else 0.0
    if sc.max_path_error_free is not None:
        res["path_error_free_within_band"] = bool(res["final_max_abs_path_error_free"] <= sc.max_path_error_free)
    if sc.max_orbit_error_free is not None:
        res["orbit_error_free_within_band"] = bool(res["final_max_abs_orbit_error_free"] <= sc.max_orbit_error_free)
    if sc.max_path_error is not None:
        res["max_path_error_band"] = sc.max_path_error
        res["path_error_within_band"] = bool(res["final_max_abs_path_error"] <= sc.max_path_error)
    if sc.max_orbit_error is not None:
        res["max_orbit_error_band"] = sc.max_orbit_error
        res["orbit_error_within_band"] = bool(res["final_max_abs_orbit_error"] <= sc.max_orbit_error)
    if "bank" in grid.cols:
        res.update(fixed_wing_metrics(grid, sc, spec, active))
    cons_path = out / "constraints.parquet"
    if cons_path.exists():
        res.update(_constraint_metrics(read_table(cons_path), spec))
    return res


def fixed_wing_metrics(grid: Grid, sc: Scenario, spec: SwarmSpec, active: np.ndarray) -> dict:
    """Bank, altitude and airspeed figures of a JSBSim run, over active aircraft, from the log.

    ``bank_within_limit`` compares the flown bank with the limit plus 1 deg: the autopilot
    clips the command to the limit, and the roll loop overshoots a step by under 1 deg
    (aircraft/models/README.md); ``bank_cmd_within_limit`` checks the commands exactly.
    """
    ac = sc.aircraft
    lim = ac.bank_limit_rad if ac is not None else float("nan")
    cmd_lim = ac.bank_cmd_limit_rad if ac is not None else float("nan")
    bank = np.where(active, np.abs(grid["bank"]), 0.0)
    cmd = np.where(active, np.abs(grid["bank_cmd"]), 0.0)
    alt_err = np.where(active, np.abs(grid["z"] - (ac.altitude_m if ac is not None else 0.0)), 0.0)
    v_err = np.where(active, np.abs(grid["airspeed"] - spec.airspeed_m_s[None, :]), 0.0)
    return {
        "max_abs_bank_rad": float(bank.max()),
        "max_abs_bank_deg": float(np.degrees(bank.max())),
        "bank_limit_deg": float(np.degrees(lim)),
        "bank_within_limit": bool(bank.max() <= lim + np.radians(1.0)),
        "max_abs_bank_cmd_deg": float(np.degrees(cmd.max())),
        "bank_cmd_within_limit": bool(cmd.max() <= cmd_lim + 1e-9),
        "bank_cmd_limit_deg": float(np.degrees(cmd_lim)),
        "bank_saturated_fraction": float(np.mean(cmd[active] >= cmd_lim - 1e-6)) if active.any() else 0.0,
        "max_abs_altitude_error_m": float(alt_err.max()),
        "max_abs_airspeed_error_m_s": float(v_err.max()),
    }


def _constraint_metrics(c: dict, spec: SwarmSpec) -> dict:
    if len(c["t"]) == 0:
        return {"constraint_rows": 0}
    sig = spec.sigma[c["i"]]
    neg = c["psi"] < 0
    s_lg = sig * c["lg_i"]
    active = c["active"]
    return {
        "constraint_rows": int(len(c["t"])),
        "active_constraint_rows": int(active.sum()),
        "guarded_rows": int(c["guarded"].sum()),
        "min_sigma_lg_i_when_psi_negative": float(s_lg[neg].min()) if neg.any() else None,
        "assumption_violation_rows": int(np.sum(active & (c["assumption"] <= 0))),
    }


def _parameters(sc: Scenario) -> dict:
    g = sc.guidance
    return {
        "path": {k: v for k, v in vars(sc.path).items() if v is not None},
        "ke": g.ke, "kd": g.kd, "gvf_law": g.gvf_law.value, "sensing_range": g.sensing_range,
        "lg_guard": g.lg_guard, "neighbour_rate": g.neighbour_rate.value,
        "duration_s": sc.duration_s, "dt_s": sc.dt_s,
        "groups": [{"name": gr.name, "count": gr.count, "direction": gr.direction.name.lower(),
                    "r": gr.r, "d": gr.d, "gamma": gr.gamma, "omega_max_rad_s": gr.omega_max_rad_s,
                    "speed_min": min(gr.speeds), "speed_max": max(gr.speeds),
                    "avoid": {k: v.value for k, v in gr.avoid.items()}} for gr in sc.groups],
    }
