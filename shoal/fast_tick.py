"""The batch runner's usual fixed-wing tick in one compiled call.

With JSBSim aircraft in still air, every aircraft in the swarm and the guidance on its
fused path (``GuidanceCore.fused``: an ellipse, a finite range, every pair overtaking, no
outward guard), a guidance tick of :func:`shoal.batch.run` is: decide (``decide_all``),
turn the turn rates into bank commands (``JsbsimAdapter.bank_for``), log the tick into
trajectory.parquet and constraints.parquet, and command the fleet. Done through those
layers, each step is a handful of Python calls and numpy operations on ten-element
arrays, and at ten aircraft their dispatch, paid right after JSBSim's stepping has pushed
the interpreter's working set out of the caches, is a fifth of the run
(benchmarks/bench_jsbsim.py). :class:`FastTick` does the same tick as one compiled call
that decides and writes the log rows straight into the log writers' buffers, then
numpy's arctangent and limits for the bank (numpy's, as ``bank_for`` uses: its
vectorised arctangent and libm's differ in the last bit for a few inputs in a hundred)
and the fleet's bank setters.

The arithmetic is the general path's, in its order: the logs of a run are bit for bit
those of the same run with ``fast_tick=False`` (tests/test_fast_tick.py). Every other
case (wind, mother ships still holding aircraft, MAVLink in the loop, the modelled
exchange, relations, the outward guard) takes the general path.
"""

from __future__ import annotations

import numpy as np
from guidance.jit import njit

from fdm.kernels import COURSE, GS, LAT, LON, PHI, UP, VT
from guidance.fixedwing import clip_bank, tan_bank_cmd
from guidance.kernels import decide_all
from shoal.log import CONSTRAINT_ROW, constraint_rows

# the trajectory block's columns the kernel writes, in _TrajectoryLog's order (checked when
# a FastTick is built: a schema change that moves them turns the fast tick off, not wrong)
TRAJECTORY_BLOCK = ("course", "speed", "omega", "omega_ref", "u_safe", "active", "n_constraints",
                    "z", "airspeed", "bank", "bank_cmd", "lat_deg", "lon_deg")
_BANK_CMD = TRAJECTORY_BLOCK.index("bank_cmd")


@njit(cache=True)
def bank_tangents(neg_va, omega, x):
    """x = -V_a omega / g per aircraft, the bank's tangent before numpy's arctangent
    (guidance.fixedwing.tan_bank_cmd; :func:`fixed_wing_tick` and the workers' early commands)."""
    for a in range(omega.shape[0]):
        x[a] = tan_bank_cmd(neg_va[a], omega[a])


@njit(cache=True)
def fixed_wing_tick(pos, course, ground_speed, pos_c, vel_c, omega_last, ref, ci, cj, omega_known, members,
                    half_skin2, radius2, sigma, k, kd, published, c, omega_max, r_c3bf_m, d, gamma, lg_guard,
                    neg_va, block, t, omega, x,
                    traj_f, traj_pos, traj_t, traj_row, cons_rows, cons_t, cons_row, overtaking_only):
    """One guidance tick: ``decide_all`` (its arguments first), then

    omega (N,) out: the turn rates; x (N,) out: -V_a omega / g, the bank's tangent before
    the arctangent (guidance.fixedwing.tan_bank_cmd, ``JsbsimAdapter.bank_for``'s still-air
    arithmetic); block: the fleet state's (9, N) block (altitude, airspeed, bank, lat, lon
    for the log).
    traj_f, traj_pos, traj_t: the trajectory writer's buffers, filled from row
    ``traj_row`` (N rows; the bank_cmd column is left to the caller), or skipped when
    ``traj_row`` < 0; cons_rows, cons_t: the constraint writer's, from ``cons_row`` (< 0:
    skipped; room for every candidate pair).

    Returns (fresh, constraint rows written); nothing is computed or written when not
    fresh (the Verlet candidates must be rebuilt first, as in ``decide_all``)."""
    fresh, omega_ref, pi, pj, terms, flags, u_safe, om, n_active = decide_all(
        pos, course, ground_speed, pos_c, vel_c, omega_last, ref, ci, cj, omega_known, members, half_skin2,
        radius2, sigma, k, kd, published, c, omega_max, r_c3bf_m, d, gamma, lg_guard)
    if not fresh:
        return False, 0
    n = pos.shape[0]
    omega[:] = om
    bank_tangents(neg_va, om, x)
    # the buffers' sizes are the caller's promise; compiled code does not check its indices
    if traj_row >= 0 and (traj_row + n > traj_f.shape[0] or traj_row + n > traj_pos.shape[0]
                          or traj_row + n > traj_t.shape[0] or traj_f.shape[1] != len(TRAJECTORY_BLOCK)):
        raise ValueError("fixed_wing_tick: the trajectory buffers have no room for the tick's rows")
    if traj_row >= 0:
        for a in range(n):
            row = traj_f[traj_row + a]
            row[0], row[1], row[2], row[3], row[4] = course[a], ground_speed[a], om[a], omega_ref[a], u_safe[a]
            row[5], row[6] = 1.0, n_active[a]
            row[7], row[8], row[9] = block[UP, a], block[VT, a], block[PHI, a]
            row[11], row[12] = block[LAT, a], block[LON, a]
            traj_pos[traj_row + a, 0] = pos[a, 0]
            traj_pos[traj_row + a, 1] = pos[a, 1]
            traj_t[traj_row + a] = t
    written = 0
    if cons_row >= 0:
        rows = constraint_rows(pi, pj, terms, flags, course, pos, overtaking_only)
        written = rows.shape[0]
        if cons_row + written > cons_rows.shape[0] or cons_row + written > cons_t.shape[0]:
            raise ValueError("fixed_wing_tick: the constraint buffers have no room for the tick's rows")
        for w in range(written):
            cons_rows[cons_row + w] = rows[w]
            cons_t[cons_row + w] = t
    return True, written


@njit(cache=True)
def limit_bank(x, lim, traj_f, traj_row):
    """``bank_for``'s limits on x (N,) in place (guidance.fixedwing.clip_bank: as np.maximum
    then np.minimum do them, a NaN stays NaN), and x into the trajectory buffer's bank_cmd
    column from ``traj_row`` (< 0: no log this tick)."""
    if traj_row >= 0 and traj_row + x.shape[0] > traj_f.shape[0]:
        raise ValueError("limit_bank: the trajectory buffer has no room for the tick's rows")
    for a in range(x.shape[0]):
        b = clip_bank(x[a], lim)
        x[a] = b
        if traj_row >= 0:
            traj_f[traj_row + a, _BANK_CMD] = b


class FastTick:
    """The usual fixed-wing batch tick (see the module's text); :meth:`build` says when."""

    def __init__(self, core, adapter, traj, cons, overtaking_only: bool) -> None:
        self.core, self.adapter = core, adapter
        self.fleet = adapter.fleet
        self.traj = traj.writer if traj is not None else None
        self.cons = cons
        self.overtaking_only = bool(overtaking_only)
        n = core.spec.n
        self.n = n
        self._neg_va = -np.ascontiguousarray(adapter.airspeed_m_s, dtype=float)  # as bank_for has it
        self._lim = adapter.bank_cmd_limit_rad
        # the writers' first appends fix their buffers' shapes: these say what they are
        self._traj_like = {"_f": np.empty((1, len(TRAJECTORY_BLOCK))), "_pos": np.empty((1, 2)),
                           "_heading": np.empty(1), "t": 0.0}
        self._cons_like = {"_rows": np.empty((1, len(CONSTRAINT_ROW))), "t": 0.0}
        self._none_f, self._none_1 = np.empty((0, 1)), np.empty(0)
        self.ticks = 0  # ticks taken through here (the run's summary reports it)

    @classmethod
    def build(cls, core, fleet, traj, cons, overtaking_only: bool, exchange) -> "FastTick | None":
        """A FastTick for this run, or None where the general path must run: not JSBSim in
        still air through the plain adapter (MAVLink in the loop has its own), the
        modelled exchange, guidance off its fused path, the outward guard on, or a
        trajectory log whose block is laid out otherwise."""
        from shoal.fleets import JsbsimAdapter

        if type(fleet) is not JsbsimAdapter or not fleet.still_air or exchange is not None:
            return None
        if not core.fused or core.max_outward_rad < np.pi:
            return None
        if traj is not None and tuple(traj.columns) != TRAJECTORY_BLOCK:
            return None
        return cls(core, fleet, traj, cons, overtaking_only)

    def __call__(self, t: float, omega_last: np.ndarray, log: bool, begin=None) -> np.ndarray:
        """Decide, log (when ``log``) and command one tick at the fleet's present state
        (every aircraft in the swarm); returns the turn rates. ``begin``: called once the
        commands are out and the fleet is read, before the log rows are taken in (which
        may write a row group): the fleet's ``begin_step``, so that worker processes fly
        the next step meanwhile."""
        core, n = self.core, self.n
        nb = core.neighbours
        block, pos, vel = self.fleet.arrays()
        course, ground_speed = block[COURSE], block[GS]
        pos_c, vel_c = core.lead(pos, course, ground_speed, omega_last, vel)
        omega, x = np.empty(n), np.empty(n)
        traj = self.traj if log else None
        cons = self.cons if log else None

        def attempt():
            # the writers' room is asked for again after a rebuild: the candidates changed
            if traj is not None:
                tb, t_row = traj.reserve(n, self._traj_like)
                tf, tp, tt = tb["_f"], tb["_pos"], tb["t"]
            else:
                tf, tp, tt, t_row = self._none_f, self._none_f, self._none_1, -1
            if cons is not None:
                cb, c_row = cons.reserve(len(nb.ci), self._cons_like)
                cf, ct = cb["_rows"], cb["t"]
            else:
                cf, ct, c_row = self._none_f, self._none_1, -1
            fresh, written = fixed_wing_tick(pos, course, ground_speed, pos_c, vel_c, omega_last, nb.ref, nb.ci, nb.cj,
                                             *core.fused_args, self._neg_va, block, float(t), omega, x,
                                             tf, tp, tt, t_row, cf, ct, c_row, self.overtaking_only)
            return fresh, written, tf, t_row

        early = begin is not None and self.fleet.overlaps_step  # a one-process fleet steps in step()
        if early:
            # worker processes wait for the commands: the turn rates alone first (decide_cells:
            # decide_all's per-robot results bit for bit), the banks, the commands, the step
            # begun; then, on a logged tick, the whole tick again below for the log, while the
            # workers fly
            w = core.cell_results(pos, course, ground_speed, pos_c, vel_c, omega_last)[2].copy()
            xc = np.empty(n)
            bank_tangents(self._neg_va, w, xc)
            np.arctan(xc, out=xc)
            limit_bank(xc, self._lim, self._none_f, -1)
            self.fleet.command(xc)
            begin()
            if traj is None and cons is None:  # the list's rebuilds on the ticks one process has them
                core.refresh_list(pos)
                self.ticks += 1
                return w
        _, written, tf, t_row = core.with_fresh_list(pos, attempt)
        # bank_for's still-air path from here on: numpy's arctangent, then the limits
        np.arctan(x, out=x)
        limit_bank(x, self._lim, tf, t_row)
        if traj is not None:
            # the airframe headings: read from JSBSim here, not in the kernel (the buffers
            # are taken again: a rebuild in with_fresh_list may have replaced them); a fleet
            # of workers whose step has begun gives the headings of the state decided on
            traj.reserve(n, self._traj_like)[0]["_heading"][t_row:t_row + n] = self.fleet.heading_rad()
        if not early:
            self.fleet.command(x)
            if begin is not None:
                begin()
        if traj is not None:
            traj.commit(n)
        if cons is not None:
            cons.commit(written)
        self.ticks += 1
        return omega
