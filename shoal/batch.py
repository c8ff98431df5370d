"""The batch runner: one process, fixed step, every robot stepped together.

Tick order (t = k dt):
  1. read the fleet state; robots still on a mother ship ride it; at most one launches;
  2. guidance decides omega for every active robot from the states it knows
     (here the true ones, neighbours' last applied turn rates);
  3. log the tick (every ``log_every`` ticks);
  4. command the fleet and step it by dt.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import pyarrow as pa

from guidance.core import Decision
from guidance.gvf import unit
from guidance.swarm_law import assumption_margin, stage_indicator
from shoal import analysis
from shoal.log import (CONSTRAINT_ROW, CONSTRAINT_SCHEMA, TableWriter, constraint_rows, inactive_nulls, tick_columns,
                       trajectory_schema)
from shoal.errors import ShoalError
from shoal.outdir import write_json
from shoal.fast_tick import FastTick
from shoal.fleets import make_fleet
from shoal.scenario import ConstraintLog, Scenario
from shoal.swarm import core_from_scenario, initial_states, spec_from_scenario

ProgressFn = Callable[[float, float, float], None]  # (t_sim_s, duration_s, wall_s)


@dataclass
class RunResult:
    summary: dict
    out_dir: Path | None
    ticks: int
    wall_time_s: float
    extras: dict = field(default_factory=dict)


def run(sc: Scenario, out_dir: str | Path | None, *, progress: ProgressFn | None = None,
        progress_every_s: float = 1.0, write_summary: bool = True,
        mavlink=None, metrics: bool = True, fast_tick: bool = True, stop=None, workers: int = 1) -> RunResult:
    """Run a scenario in batch mode; write logs and summary to ``out_dir`` (None: no files).

    ``mavlink``: a :class:`shoal.mavlink_loop.MavlinkOptions` to fly every aircraft
    through its own MAVLink endpoint (JSBSim backend only).
    Returns the summary (metrics computed from the written log when there is one and
    ``metrics`` is true). ``fast_tick``: take :class:`shoal.fast_tick.FastTick` on the
    ticks it covers (the same logs, bit for bit; False: the general path throughout).
    ``stop``: a :class:`shoal.interrupt.StopOnSignal` the caller holds: when it has seen a
    signal the run ends after the tick it is on, closes its logs (every finished tick in
    them) and its summary says ``interrupted`` (the signal's name) and ``ticks_done``.
    ``workers`` > 1: the JSBSim aircraft fly in that many worker processes, guidance in
    this one in lockstep (fdm.fleet_workers): the same logs, bit for bit, whatever the
    number; MAVLink in the loop stays in one process.
    """
    from shoal import resources

    resources.check(sc)  # ticks, robots, memory: refused before anything is built
    spec = spec_from_scenario(sc)
    core = core_from_scenario(sc, spec)
    pos0, course0, active, ships = initial_states(sc, spec, core.path)
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
    if workers > 1 and mavlink is not None:
        raise ShoalError(f"{sc.source}: MAVLink in the loop runs in one process: --workers {workers} "
                         f"cannot be used with --mavlink (drop one of them)")
    fleet = make_fleet(sc, spec, pos0, course0, parked=~active, workers=workers)
    workers_used = getattr(getattr(fleet, "fleet", None), "workers", 1)  # at most one per aircraft
    if mavlink is not None:
        if not fleet.fixed_wing:
            fleet.close()
            raise ShoalError(f"{sc.source}: MAVLink in the loop needs backend = 'jsbsim'")
        from shoal.mavlink_loop import MavlinkAdapter

        try:
            fleet = MavlinkAdapter(fleet, sc, out, mavlink)
        except Exception:
            fleet.close()
            raise
    exchange = None
    if sc.exchange:
        if sc.faults is not None and sc.faults.mavlink_cuts and mavlink is None:
            fleet.close()
            raise ShoalError(f"{sc.source}: [faults.mavlink_cut] cuts the companion-autopilot MAVLink "
                             f"link: run with MAVLink in the loop (--mavlink) or in SITL")
        from shoal.exchange import Exchange

        exchange = Exchange(sc.faults, sc.stale, spec.n, np.arange(spec.n), sc.dt_s)
    if mavlink is not None and sc.faults is not None and sc.faults.mavlink_cuts:
        fleet.schedule_cuts(sc.faults.mavlink_cuts)
    vertical = None
    if sc.aircraft is not None and sc.aircraft.vertical is not None:
        if mavlink is not None:
            fleet.close()
            raise ShoalError(f"{sc.source}: [aircraft.vertical] is not flown over MAVLink yet (batch without "
                             f"--mavlink only): the altitude commands have no MAVLink path in shoal")
        from guidance.vertical import VerticalLayers

        vertical = VerticalLayers(spec.n, sc.aircraft.vertical, spec.r_c3bf_m, spec.wind_m_s)
        offsets = np.zeros(spec.n)
    n_ticks = int(round(sc.duration_s / sc.dt_s))
    group_name = np.asarray(spec.group_names, dtype=object)[spec.group]
    omega_last = np.zeros(spec.n)
    interrupted = None
    ticks_done = 0
    traj = cons = fast = None
    fdm_wall = None
    wall0 = time.perf_counter()
    last_report = wall0
    try:
        if out is not None:
            traj = _TrajectoryLog(out / "trajectory.parquet",
                                  trajectory_schema(fleet.fixed_wing, mavlink is not None, exchange is not None),
                                  core.path, group_name, sc.dt_s)
            if sc.constraint_log is not ConstraintLog.NONE:
                cons = TableWriter(out / "constraints.parquet", CONSTRAINT_SCHEMA,
                                   derive={**_CONSTRAINT_DERIVED, "t": tick_columns(sc.dt_s)["t"]})
        fast = (FastTick.build(core, fleet, traj, cons, sc.constraint_log is ConstraintLog.OVERTAKING, exchange)
                if fast_tick and vertical is None else None)
        everyone = bool(active.all())  # every robot in the swarm (changes with launches only)
        # a fleet that can fly the next step while this process logs the tick (JSBSim worker
        # processes) is woken once the tick's commands are out, before the log is written
        begin_step = getattr(fleet, "begin_step", None)
        overlapped = bool(getattr(fleet, "overlaps_step", False))  # the step runs in worker processes
        for k in range(n_ticks + 1):
            t = k * sc.dt_s
            # decided before the tick, so that its step can begin before its log is written:
            # a signal during this tick ends the run after the next, whole and logged
            stepping = k < n_ticks and (stop is None or stop.signal is None)
            begin = functools.partial(begin_step, sc.dt_s) if stepping and begin_step is not None else None
            if ships:
                for ship in ships:
                    waiting = ship.waiting()
                    if waiting.size:
                        fleet.place(waiting, ship.position(t), ship.course_rad)
                st = fleet.state()
                for ship in ships:
                    rid = ship.try_launch(t, st.pos_m, st.vel_m_s, active, spec)
                    if rid is not None:
                        active[rid] = True
                        fleet.launch(np.array([rid]))
                        everyone = bool(active.all())
            if fast is not None and everyone:  # the usual fixed-wing tick, compiled (shoal.fast_tick)
                omega = fast(t, omega_last, traj is not None and k % sc.log_every == 0, begin)
            else:
                st = fleet.state()
                vel = st.vel_m_s
                log_now = traj is not None and k % sc.log_every == 0
                # worker processes wait for the commands: on the fused path the pairs the constraint
                # log needs are computed once the step has begun (the per-robot results are the
                # same bit for bit either way, tests/test_cell_kernel.py), so only the turn rates
                # are on the critical path
                later = (overlapped and begin is not None and exchange is None and vertical is None
                         and cons is not None and core.fused and everyone)
                if exchange is None:
                    dec = core.decide(st.pos_m, vel, st.course_rad, st.ground_speed_m_s, active, omega_last,
                                      pair_blocks=(cons is not None or vertical is not None) and not later)
                else:
                    coop = getattr(fleet, "cooperating", None)
                    coop = np.ones(spec.n, bool) if coop is None else coop()
                    states = np.column_stack((st.pos_m[:, 0], st.pos_m[:, 1], st.course_rad, st.ground_speed_m_s,
                                              omega_last, np.ones(spec.n), coop.astype(float)))
                    exchange.publish(k, t, states, active)
                    exchange.deliver(t)
                    pairs = exchange.pairs(t, st.pos_m, active, spec.omega_max_rad_s, spec.r_c3bf_m,
                                           sc.guidance.sensing_range)
                    dec = core.decide_pairs(st.pos_m, vel, st.course_rad, st.ground_speed_m_s, active, pairs,
                                            omega_own_rad_s=omega_last)
                cmd = fleet.command_turn_rate(dec.omega, st)
                if vertical is not None:
                    new = vertical.update(t, st.pos_m, vel, active, dec.pair_i, dec.pair_j, omega_last)
                    if not np.array_equal(new, offsets):
                        offsets = new
                        fleet.command_altitude(offsets)
                if log_now:
                    extra = fleet.extra_columns(st, cmd)  # reads the fleet: before its next step begins
                    if exchange is not None:
                        extra["nbr_age_max"] = exchange.max_age(t)
                        extra["nbr_lost"] = np.bincount(pairs.i[pairs.lost], minlength=spec.n).astype(np.int32)
                        extra["cooperating"] = coop.copy()
                if begin is not None:
                    begin()
                if later and not log_now:  # the list's rebuilds on the ticks one process has them
                    core.refresh_list(st.pos_m)
                if log_now:
                    traj.append(t, st, dec, active, extra)
                    if later:  # the same tick with its pairs, while the workers fly the next step
                        _log_constraints(cons, sc, t, st, core.decide(st.pos_m, vel, st.course_rad,
                                                                      st.ground_speed_m_s, active, omega_last))
                    else:
                        _log_constraints(cons, sc, t, st, dec)
                omega = dec.omega
            ticks_done = k
            if not stepping:
                if k < n_ticks:
                    interrupted = stop.signal  # after a whole tick: it is logged, the next is not begun
                break
            fleet.step(sc.dt_s)
            omega_last = fleet.applied_turn_rate(omega)
            if progress is not None:
                now = time.perf_counter()
                if now - last_report >= progress_every_s:
                    progress(t + sc.dt_s, sc.duration_s, now - wall0)
                    last_report = now
    finally:
        for w in (traj, cons):
            if w is not None:
                w.close()
        fdm_wall = getattr(fleet.fleet, "wall_time_in_step_s", None)  # JSBSim: time inside step()
        link = fleet.counters() if hasattr(fleet, "counters") else None
        fleet.close()
    wall = time.perf_counter() - wall0
    if progress is not None:  # the last word, however short the run: where it ended
        progress(ticks_done * sc.dt_s, sc.duration_s, wall)
    summary = {
        "scenario": sc.name, "source": sc.source, "mode": "batch", "backend": sc.backend.value,
        "n": spec.n, "ticks": n_ticks, "wall_time_s": wall,
        "interrupted": interrupted, "ticks_done": ticks_done,
        "real_time_factor": sc.duration_s / wall if wall > 0 else float("inf"),
        "agent_steps_per_s": spec.n * n_ticks / wall if wall > 0 else float("inf"),
        "neighbour_list_builds": core.neighbours.builds,
        "fast_ticks": fast.ticks if fast is not None else 0,
        "workers": workers_used,  # JSBSim worker processes (1: this one); the logs are the same whatever
    }
    if fdm_wall is not None:
        summary["fdm_step_wall_s"] = fdm_wall
    if vertical is not None:
        summary["vertical_triggers"] = vertical.triggers
        summary["vertical_resolutions"] = vertical.resolutions
    summary["mavlink_in_the_loop"] = mavlink is not None
    if exchange is not None:
        summary["exchange"] = exchange.channel.counters.as_dict()
    if link is not None:
        summary["mavlink"] = link
    if out is not None and metrics:
        summary.update(analysis.summarize(out, sc))
        if write_summary:
            write_json(out / "summary.json", summary)
    return RunResult(summary=summary, out_dir=out, ticks=n_ticks, wall_time_s=wall)


def _from_block(key: str, k: int, typ: pa.DataType):
    """A derive function: column ``k`` of the float64 block buffered under ``key``, cast
    back to the schema's ``typ`` (flags were stored as 0/1, counts and ids as whole numbers)."""
    if pa.types.is_boolean(typ):
        return lambda c: c[key][:, k] != 0.0
    if pa.types.is_integer(typ):  # int64: the cast to the schema's width at flush checks the range
        return lambda c: c[key][:, k].astype(np.int64)
    return lambda c: c[key][:, k]


class _TrajectoryLog:
    """trajectory.parquet for the batch runner: every tick logs every robot, in id order.

    Per tick the numeric columns go into the writer as one float64 block (robots x
    columns: the base ones, then the fleet's and the exchange's in schema order), x and y
    as the positions, the airframe headings apart (``_heading``: the fleet's, which the
    compiled fast tick does not compute); tick, id and group are filled in at flush, with
    the path error and the block's columns, and the positions of robots not active made
    null (shoal.log). An append is a few copies rather than twenty: the tick's arrays are
    copied while they are still in the caches."""

    _BASE = ("course", "speed", "omega", "omega_ref", "u_safe", "active", "n_constraints")

    def __init__(self, path, schema, guide_path, group_name: np.ndarray, dt_s: float) -> None:
        n = len(group_name)
        ids = np.arange(n, dtype=np.int32)
        derive = {"x": lambda c: c["_pos"][:, 0], "y": lambda c: c["_pos"][:, 1],
                  "path_error": lambda c: guide_path.phi(c["_pos"]),
                  "heading": lambda c: c["_heading"],
                  "id": lambda c: np.tile(ids, len(c["t"]) // n),
                  "group": lambda c: np.tile(group_name, len(c["t"]) // n),
                  **tick_columns(dt_s)}
        packed = [f for f in schema if f.name not in derive]
        # the columns the fleet and the exchange give (extra_columns), in schema order
        self._extra = [f.name for f in packed if f.name not in self._BASE]
        self._extra_set = set(self._extra) | {"heading"}
        order = [*self._BASE, *self._extra]
        self.columns = tuple(order)  # the block's columns, in order
        for f in packed:
            derive[f.name] = _from_block("_f", order.index(f.name), f.type)
        # "active" is derived from the block before the masks are taken (dict order)
        self.writer = TableWriter(path, schema, derive=derive)
        self.writer.set_nulls(inactive_nulls())

    def append(self, t: float, st, dec: Decision, active: np.ndarray, extra: dict) -> None:
        if extra.keys() != self._extra_set:
            raise ValueError(f"trajectory.parquet: the tick gives the extra columns {sorted(extra)}, "
                             f"the schema wants {sorted(self._extra_set)}")
        vals = [st.course_rad, st.ground_speed_m_s, dec.omega, dec.omega_ref, dec.u_safe, active, dec.n_active]
        vals.extend(map(extra.__getitem__, self._extra))
        # the block first: the writer counts an append's rows from its first column
        self.writer.append({"_f": np.array(vals, dtype=float).T, "_pos": st.pos_m, "_heading": extra["heading"],
                            "t": t})

    def close(self) -> None:
        self.writer.close()


def _log_constraints(cons: TableWriter | None, sc: Scenario, t: float, st, dec: Decision) -> None:
    if cons is None or dec.step is None:
        return
    terms, flags = dec.step.blocks
    rows = constraint_rows(dec.pair_i, dec.pair_j, terms, flags, st.course_rad, st.pos_m,
                           sc.constraint_log is ConstraintLog.OVERTAKING)
    if rows.shape[0]:
        cons.append({"_rows": rows, "t": t})


def _constraint_derived() -> dict:
    """constraints.parquet's columns from the blocks constraint_rows gives; stage and
    assumption from the ground velocities' directions (the course), at flush time."""
    col = {name: k for k, name in enumerate(CONSTRAINT_ROW)}
    derive = {f.name: _from_block("_rows", col[f.name], f.type) for f in CONSTRAINT_SCHEMA if f.name in col}
    course_i = lambda c: c["_rows"][:, col["course_i"]]  # noqa: E731
    derive["stage"] = lambda c: stage_indicator(unit(course_i(c)), unit(c["_rows"][:, col["course_j"]]))
    derive["assumption"] = lambda c: assumption_margin(c["_rows"][:, col["xi"]:col["yi"] + 1],
                                                       c["_rows"][:, col["xj"]:col["yj"] + 1], unit(course_i(c)))
    return derive


_CONSTRAINT_DERIVED = _constraint_derived()
