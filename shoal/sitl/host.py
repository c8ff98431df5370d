"""A SITL host process (``python -m shoal.sitl HOSTSPEC``, :func:`host_main`): flies its
aircraft on the lockstep clock, waits for each tick's neighbour states, decides, logs, steps,
reports; ends with its launcher.

Part of :mod:`shoal.sitl` (its package docstring describes the protocol).
"""

from __future__ import annotations

import ctypes
import json
import os
import resource
import signal
import sys
import threading
import time
from dataclasses import fields, replace
from pathlib import Path

import numpy as np

from comms.lockstep import STOP_TICK, LockstepParticipant
from comms.neighbour_table import Plausibility
from comms.zenoh_link import LAT_BINS, TlsIdentity, ZenohConfig, latency_bin
from guidance import GvfLaw
from shoal import exchange as ex
from shoal import scenario
from shoal.errors import ShoalError
from shoal.exchange import Exchange
from shoal.log import T_DECIMALS, trajectory_schema
from shoal.sitl.decision import decide_companion, decide_from_pairs
from shoal.sitl.host_aircraft import DELIVER, Arrivals, HostAircraft, airframe_heading
from shoal.sitl.plan import check_scenario, decode_plan
from shoal.sitl.streamlog import StreamLog
from shoal.swarm import initial_states, spec_from_scenario

#: a companion fetches a tick-k state it has not been delivered after this long (s)
FETCH_AFTER_S = 0.2
#: and asks again this often while it is still missing (s)
REFETCH_S = 0.5
#: spatially keyed: a state whose sender or receiver changed cells at this tick rides on
#: a publisher / subscriptions declared just now, which Zenoh may not have routed yet:
#: fetched after this long instead
FETCH_AFTER_MOVE_S = 0.02


def _wait_for_states(k: int, want: list, arrivals: Arrivals, wait_s: float,
                     moved: set[int] = frozenset(), links=()) -> tuple[bool, int]:
    """Block until every (aircraft, expected ids) pair has tick k's states (or the ids
    are lost); fetch the missing ones from their senders' queryables after
    FETCH_AFTER_S (FETCH_AFTER_MOVE_S for pairs with an aircraft in ``moved``), again
    every REFETCH_S. ``links`` (deliver="poll"): all drained on the first look, then those
    of the aircraft still waiting, then all again as the wait ends. Returns (complete, fetch
    requests made)."""
    t0 = time.monotonic()
    deadline = t0 + wait_s
    fetches = 0
    due: dict[tuple[int, int], float] = {}  # (receiver, sender) -> when to fetch

    def when(a, j) -> float:
        key = (a.aid, j)
        if key not in due:
            fast = a.aid in moved or j in moved
            due[key] = t0 + (FETCH_AFTER_MOVE_S if fast else FETCH_AFTER_S)
        return due[key]

    def short(pairs) -> list:
        """(aircraft, ids it still has no tick-k state of), for those still short of one."""
        return [(a, miss) for a, ids in pairs if (miss := a.table.missing(k, ids))]

    pending = list(want)
    polling = links
    while True:
        seen = arrivals.count
        for link in polling:
            link.poll()
        pending = short(pending)
        now = time.monotonic()
        if not pending or now >= deadline:
            if polling is not links:  # one more look at every link as the wait ends: what came
                for link in links:  # meanwhile is taken in (and its latency stamped) now
                    link.poll()
                pending = short(pending)
            return not pending, fetches
        if links:  # after one look at every link, only the links still short of a state until
            # the wait ends (25 links x up to 10 subscriptions polled every 0.3 ms took CPU the
            # other host could use)
            polling = [a.link for a, _ in pending]
        soonest = deadline
        for a, miss in pending:
            for j in miss:
                t = when(a, j)
                if now >= t:
                    a.link.fetch(j, k)
                    fetches += 1
                    t = due[(a.aid, j)] = now + REFETCH_S
                soonest = min(soonest, t)
        if links:
            time.sleep(0.0003)  # samples wait in Zenoh's queues; look again shortly
            continue
        with arrivals:
            arrivals.wait_for(lambda: arrivals.count != seen, timeout=min(0.05, max(1e-3, soonest - now)))


#: exit status of a host that found the clock ahead of its aircraft (dropped, then back)
OUT_OF_STEP = 4
#: a host whose launcher is gone stops its aircraft within this long (s) of noticing
PARENT_GRACE_S = 2.0


def _exit_after(delay_s: float, status: int) -> None:
    time.sleep(delay_s)
    sys.stderr.flush()
    os._exit(status)


class _Releasing:
    """The window from a tick's done report to its rows in the log, in which SIGTERM waits.

    The launcher counts tick k flown once the host reports it done, and the host writes
    tick k's rows after that report (the log is off the lockstep's critical path). A
    SIGTERM raised between the two would end the host with tick k counted but not logged;
    one raised inside the write could leave it half written. Inside this window the
    signal is held and raised as the window closes, so the rows in the log and the ticks
    reported done always agree. The grace timer still runs: a host stuck in the window
    ends PARENT_GRACE_S later all the same."""

    def __init__(self) -> None:
        self.depth = 0
        self.pending: int | None = None

    def __enter__(self) -> "_Releasing":
        self.depth += 1
        return self

    def __exit__(self, *exc) -> None:
        self.depth -= 1
        if self.depth == 0 and self.pending is not None:
            status, self.pending = self.pending, None
            raise SystemExit(status) from exc[1]  # ended by the signal, whatever else went wrong


_RELEASING = _Releasing()


def _end_with_launcher(launcher_pid: int | None) -> None:
    """Make this host end with its launcher (no orphan process holding sockets and
    hundreds of MB): SIGTERM when the parent dies (Linux prctl PR_SET_PDEATHSIG, through
    ctypes), and, everywhere, a thread that watches the parent's pid: when it changes
    (the launcher died; the host was re-parented) it sends SIGTERM to this process and,
    if the host has not ended PARENT_GRACE_S later (stuck in native code), exits at once.
    SIGTERM ends the host through its ``finally`` (log closed); SIGINT is ignored: the
    launcher stops the hosts (a terminal's Ctrl-C reaches the whole process group)."""
    ending: list[int] = []
    # the grace timer's thread waits from the start: a handler that started a thread would
    # take threading's own lock wherever the main thread stands (comms/signals.py)
    grace_r, grace_w = os.pipe()

    def grace() -> None:  # the write end stays open: the read returns the signal's number
        _exit_after(PARENT_GRACE_S, 128 + os.read(grace_r, 1)[0])

    threading.Thread(target=grace, name="shoal-grace", daemon=True).start()

    def _terminate(signum, frame):
        # once: a launcher killed outright sends a burst of death signals (comms/signals.py),
        # and a second SystemExit would cut the finally clauses that close the log short
        if ending:
            return
        ending.append(signum)
        # the finally clauses close the log first; closing Zenoh sessions whose router is
        # gone can block, so the process ends PARENT_GRACE_S later in any case
        os.write(grace_w, bytes((signum,)))
        if _RELEASING.depth:  # a tick reported done but not yet logged: log it, then end
            _RELEASING.pending = 128 + signum
            return
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, _terminate)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
            libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the pid watch below still ends the host
    parent = os.getppid() if launcher_pid is None else int(launcher_pid)
    if os.getppid() != parent:  # started under a prefix (ssh, ...): watch whoever started us
        parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.2)
        os.kill(os.getpid(), signal.SIGTERM)
        _exit_after(PARENT_GRACE_S, 128 + int(signal.SIGTERM))

    threading.Thread(target=watch, name="shoal-parent-watch", daemon=True).start()


def host_main(spec: dict) -> int:
    """One SITL host: fly ``spec['ids']`` on the lockstep clock until told to stop.

    Returns 0 at the end of the run, :data:`OUT_OF_STEP` when the clock's next tick is not
    the one after the tick its aircraft flew (the launcher dropped this host while it was
    stopped or stalled): it then logs nothing more."""
    _end_with_launcher(spec.get("launcher_pid"))
    sc = scenario.load(spec["scenario"]).with_gvf_law(GvfLaw(spec["gvf_law"]))
    sc = sc.with_duration(spec["duration_s"])
    check_scenario(sc)
    ids = [int(a) for a in spec["ids"]]
    sspec = spec_from_scenario(sc)
    n = sspec.n
    pos0, head0, active0, ships = initial_states(sc, sspec, sc.path.build())
    ship_of = {int(m): ship for ship in ships for m in ship.members}
    for ship in ships:  # aircraft on a ship start at the ship's position of t = 0
        pos0[ship.members] = ship.position(0.0)
    client = ZenohConfig(prefix=spec["prefix"], mode="client", connect=(spec["router"],))
    tls = spec.get("tls")
    signing = spec.get("signing") or {}

    def client_of(aid: int) -> ZenohConfig:  # secured: aircraft aid's own identity
        if not tls:
            return client
        return client.with_identity(TlsIdentity(*(Path(p) for p in tls[str(aid)])))

    # neighbour plausibility on the simulated clock (comms/neighbour_table.py): the roster,
    # state times within the window of this host's tick, sequence = tick; parked aircraft
    # ride their mother ship at its speed, so parked states may move
    sim_now = [0.0]
    plaus = Plausibility(roster=frozenset(range(n)), time_window_s=max(2.0, 20.0 * sc.dt_s),
                         max_seq_rate_hz=2.0 / sc.dt_s)
    cell_m = spec.get("cell_m") if spec.get("exchange") == "spatial" else None
    wait_s = float(spec.get("wait_s", 48.0))
    arrivals = Arrivals()
    acs: list[HostAircraft] = []
    writer = part = None
    late_ticks = fetches = published = 0
    prof = dict.fromkeys(("wait_s", "decide_s", "rows_s", "log_s", "step_s", "publish_s"), 0.0)
    e2e_hist = [0] * LAT_BINS  # a neighbour's telemetry -> the bank target of the decision using it
    group_name = np.asarray(sspec.group_names, dtype=object)[sspec.group]
    try:
        for aid in ids:
            acs.append(HostAircraft(aid, sc, sspec, pos0[aid], head0[aid], not bool(active0[aid]), ship_of.get(aid),
                                 client_of(aid), cell_m, arrivals, clock=lambda: sim_now[0], plausibility=plaus,
                                 signing_file=signing.get(str(aid))))
        writer = StreamLog(spec["out"], trajectory_schema(True, exchange=sc.exchange))
        exch = None
        if sc.exchange:  # comms faults / stale-state measures: the batch runner's Exchange
            exch = Exchange(sc.faults, sc.stale, n, np.asarray(ids), sc.dt_s)
        # ready = every peer's token seen by every link: their subscriptions are declared
        everyone = set(range(n))
        deadline = time.monotonic() + 240.0
        for a in acs:
            missing = a.link.wait_for_peers(everyone, max(0.0, deadline - time.monotonic()))
            if missing:
                raise ShoalError(f"{spec['name']}: aircraft {a.aid} never saw aircraft {sorted(missing)[:10]}")
        own = [a.own_state() for a in acs]
        report = b"".join(a.publish(0, 0.0, o) for a, o in zip(acs, own))
        published += len(acs)
        part = LockstepParticipant(client_of(ids[0]), spec["name"])
        got = part.announce_ready(report, timeout_s=600.0)
        poll_links = [a.link for a in acs] if DELIVER == "poll" else []
        dt = sc.dt_s
        last_tick = int(round(sc.duration_s / dt))
        tick_wait_s = float(spec.get("tick_wait_s", 600.0))
        prev_plan = None
        expect = 0  # the tick this host's aircraft are at
        while got is not None and got.tick != STOP_TICK:
            k, t_s = got.tick, got.t_s
            if k != expect or not abs(t_s - k * dt) <= 1e-9 * max(1.0, k * dt):
                # the clock went on without us (we were dropped): our aircraft are at tick
                # `expect`; flying them on under tick k would mislabel every row from here
                sys.stderr.write(f"shoal sitl {spec['name']}: out of step: the clock is at tick {k}, "
                                 f"this host's aircraft at tick {expect}; stopping, nothing more logged\n")
                return OUT_OF_STEP
            sim_now[0] = t_s
            plan = decode_plan(got.body, n)
            for j, a in enumerate(acs):
                if a.aid in plan.launches:
                    a.launch(t_s)
                    own[j] = a.own_state()  # the trimmed aircraft at the ship, as its telemetry says
            t0 = time.perf_counter()
            want = [(a, plan.expected(a.aid)) for a in acs if not a.parked]
            moved = set()
            if plan.spatial and prev_plan is not None:
                moved = set(np.flatnonzero(np.any(plan.cells != prev_plan.cells, axis=1)).tolist())
            prev_plan = plan
            complete, nf = _wait_for_states(k, want, arrivals, wait_s, moved, poll_links)
            t1 = time.perf_counter()
            prof["wait_s"] += t1 - t0
            fetches += nf
            late_ticks += 0 if complete else 1
            rows = []
            if exch is None:
                for a, o in zip(acs, own):
                    nb = a.table.states_at(k, plan.expected(a.aid)) if not a.parked else []
                    d = decide_companion(a.core, a.aid, o, nb, plan.launches)
                    rows.append((o, d, a.bank_for(d.omega, o)))
                    now_ns = time.time_ns()  # the bank target exists
                    for s_j in nb:
                        tel_ns = a.link.telemetry_ns(s_j.aircraft_id, k)
                        if tel_ns is not None:
                            e2e_hist[latency_bin((now_ns - tel_ns) * 1e-9)] += 1
            else:
                pairs = _exchange_pairs(exch, acs, own, plan, k, t_s, sspec, sc)
                for a, o in zip(acs, own):
                    sel = pairs.i == a.aid
                    d = decide_from_pairs(a.core, a.aid, o, _subset(pairs, sel))
                    rows.append((o, d, a.bank_for(d.omega, o)))
            t2 = time.perf_counter()
            prof["decide_s"] += t2 - t1
            m = len(acs)
            col = lambda f: np.array([f(r) for r in rows], dtype=float)  # noqa: E731
            log_rows = ({"tick": np.full(m, k, dtype=np.int64), "t": np.full(m, round(k * dt, T_DECIMALS)),
                           "id": np.array(ids, dtype=np.int32),
                           "group": group_name[ids], "x": col(lambda r: r[0].x), "y": col(lambda r: r[0].y),
                           "course": col(lambda r: r[0].course),
                           "heading": np.array([airframe_heading(a, o) for a, o in zip(acs, own)]),
                           "speed": col(lambda r: r[0].speed),
                           "omega": col(lambda r: r[1].omega), "omega_ref": col(lambda r: r[1].omega_ref),
                           "u_safe": col(lambda r: r[1].u_safe),
                           "path_error": np.array([float(a.core.path.phi(np.array([[o.x, o.y]]))[0])
                                                   for a, o in zip(acs, own)]),
                           "active": np.array([not r[0].parked for r in rows]),
                           "n_constraints": np.array([r[1].n_constraints for r in rows], dtype=np.int32),
                           "z": col(lambda r: r[0].z), "airspeed": col(lambda r: r[0].airspeed),
                           "bank": col(lambda r: r[0].bank), "bank_cmd": col(lambda r: r[2]),
                           "lat_deg": col(lambda r: r[0].lat), "lon_deg": col(lambda r: r[0].lon)}
                          | ({} if exch is None else {
                              "nbr_age_max": exch.max_age(t_s),
                              "nbr_lost": np.array([int(np.sum(pairs.lost[pairs.i == a.aid])) for a in acs],
                                                   dtype=np.int32),
                              "cooperating": np.ones(m, dtype=bool)}))
            prof["rows_s"] += time.perf_counter() - t2
            # tick k + 1: every aircraft steps, then the states go out together (each one's
            # telemetry time, stamped as its vehicle sent it, rides along), the tick is reported
            # done, and only then is tick k logged (off the critical path). Publishing each state
            # right after its own step was measured: no gain in lockstep (every decision of tick
            # k + 1 waits for the last state of the tick anyway) and +45 % CPU per aircraft
            # (25 small Zenoh writes per tick instead of one batch, on every link and the router)
            t3 = time.perf_counter()
            if k < last_tick:
                for a, r in zip(acs, rows):
                    a.step(t_s, dt, r[2])
                tel = [a.own_state() for a in acs]
                t4 = time.perf_counter()
                prof["step_s"] += t4 - t3
                report = b"".join(a.publish(k + 1, t_s + dt, o) for a, o in zip(acs, tel))
                published += len(acs)
            with _RELEASING:  # done reported <=> rows logged, whatever signal comes between
                if k >= last_tick:
                    part.done(k)
                else:
                    part.done(k, report)
                    prof["publish_s"] += time.perf_counter() - t4
                t6 = time.perf_counter()
                writer.append(log_rows)  # after the tick is released: the log is off the critical path
                prof["log_s"] += time.perf_counter() - t6
            if k < last_tick:
                own = tel
            expect = k + 1
            got = part.wait(k, timeout_s=tick_wait_s)
        if got is None:
            sys.stderr.write(f"shoal sitl {spec['name']}: no tick from the launcher in {tick_wait_s:g} s: "
                             f"stopping\n")
            return 1
        if late_ticks:
            sys.stderr.write(f"shoal sitl {spec['name']}: {late_ticks} ticks decided without every "
                             f"neighbour's state (waited {wait_s:g} s)\n")
        return 0
    finally:
        if spec.get("stats"):
            _write_stats(spec["stats"], acs, late_ticks, fetches, published, prof, e2e_hist)
        if writer is not None:
            writer.close()
        for a in acs:
            a.close()
        if part is not None:
            part.close()


def _exchange_pairs(exch, acs, own, plan, k: int, t_s: float, sspec, sc):
    """Feed the tick-k states this host's companions received (and its own) to the
    fault channel, exactly as the batch runner feeds the true states: the channel's
    decisions depend only on (seed, link, tick), so the same messages are dropped and
    delayed as in a batch run of the scenario."""
    n = sspec.n
    states = np.zeros((n, ex.N_FIELDS))
    offered = np.zeros((len(acs), n), dtype=bool)
    launched = set(plan.launches)
    for r, (a, o) in enumerate(zip(acs, own)):
        if not a.parked:
            for s in a.table.states_at(k, plan.expected(a.aid)):
                j = s.aircraft_id
                if 0 <= j < n and j != a.aid and (not s.parked or j in launched):
                    states[j] = (s.x_m, s.y_m, s.course_rad, s.ground_speed_m_s, s.omega_rad_s, 1.0, 1.0)
                    offered[r, j] = True
    for a, o in zip(acs, own):
        states[a.aid] = (o.x, o.y, o.course, o.speed, o.omega_last, 1.0, 1.0)
    for r, a in enumerate(acs):  # the host's own aircraft hear each other directly
        for b in acs:
            if b.aid != a.aid and not a.parked and (not b.parked or b.aid in launched):
                offered[r, b.aid] = True
    exch.publish(k, t_s, states, offered)
    exch.deliver(t_s)
    own_pos = np.array([(o.x, o.y) for o in own]).reshape(-1, 2)
    active = np.array([not a.parked for a in acs])
    return exch.pairs(t_s, own_pos, active, sspec.omega_max_rad_s, sspec.r_c3bf_m[np.asarray([a.aid for a in acs])],
                      sc.guidance.sensing_range)


def _subset(pairs, sel):
    return replace(pairs, **{f.name: (None if getattr(pairs, f.name) is None else getattr(pairs, f.name)[sel])
                             for f in fields(pairs)})


def _write_stats(path: str, acs, late_ticks: int, fetches: int, published: int, prof: dict,
                 e2e_hist: list[int]) -> None:

    hist = [0] * LAT_BINS
    dropped: dict[str, int] = {}
    for a in acs:
        for b, c in enumerate(a.link.latency_hist):
            hist[b] += c
        for k, v in a.table.dropped.items():
            dropped[k] = dropped.get(k, 0) + int(v)
    st = {"deliveries": sum(a.link.received for a in acs), "fetch_requests": fetches,
          "fetched_states": sum(a.link.fetched for a in acs), "late_ticks": late_ticks,
          "stale_telemetry": sum(a.stale_telemetry for a in acs), "published": published,
          "dropped": dropped, "latency_hist": {str(b): c for b, c in enumerate(hist) if c},
          "e2e_hist": {str(b): c for b, c in enumerate(e2e_hist) if c},
          "aircraft": len(acs), "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
          # MAVLink signing, as the vehicles counted it (a vehicle's counters outlive nothing: read here)
          "mavlink_signed_rx": sum(a.vehicle.counters.signed_rx for a in acs if a.vehicle is not None),
          "mavlink_unsigned_refused": sum(a.vehicle.counters.unsigned_refused for a in acs if a.vehicle is not None)}
    ru = resource.getrusage(resource.RUSAGE_SELF)
    st["cpu_s"] = ru.ru_utime + ru.ru_stime
    st["time_in"] = {k: round(v, 3) for k, v in prof.items()}
    try:
        Path(path).write_text(json.dumps(st))
    except OSError:
        pass

