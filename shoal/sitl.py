"""Software in the loop: the swarm as separate processes, MAVLink inside each aircraft,
Zenoh between aircraft, a lockstep simulated clock.

Process layout (``shoal run SCENARIO --mode sitl [--hosts K]``):

* the launcher (this module's :func:`run_sitl`) opens a Zenoh router with the lockstep
  coordinator, spawns K host processes (``python -m shoal.sitl HOSTSPEC``: spawned,
  never forked), drives the clock, runs the mother ships, watches the hosts and merges
  their logs;
* a host process flies a subset of the aircraft. Each aircraft has its own JSBSim
  fleet (one aircraft: nothing it computes depends on which host it is on), its own
  MAVLink endpoint (a :class:`aircraft.vehicle.Vehicle` on its own UDP port, from its
  launch on), its own companion (:class:`aircraft.companion.Companion`, following
  telemetry, streaming bank targets) and its own Zenoh identity
  (:class:`comms.zenoh_link.NeighbourLink`). Guidance for an aircraft uses only its own
  telemetry and the neighbour states of the current tick in its table
  (:func:`decide_companion`).

Lockstep, deterministic by construction:

1. start: every host declares its links (subscriptions, queryables, then liveliness
   tokens), waits until each link has seen every other aircraft's token (so every
   subscription exists), publishes its tick-0 states and only then announces itself
   ready with those states; the coordinator sends tick 0 when every host is ready;
2. tick k: the tick message carries the launches of tick k (the launcher runs the
   mother ships on the states the hosts reported) and the roster of tick k: which
   aircraft have a tick-k state (all-to-all), or in which cell each one is (spatially
   keyed). Each companion waits for exactly the tick-k states of the roster's aircraft
   it must hear (all others, or those in its 3 x 3 cells); a state not delivered by the
   subscription within ``FETCH_AFTER_S`` (``FETCH_AFTER_MOVE_S`` when sender or receiver
   just changed cells, i.e. declared a new publisher or subscriptions) is fetched from
   the sender's queryable (``session.get``), so a sample lost to a not-yet-routed
   declaration costs time, not determinism. The decision takes those states sorted by
   id: arrival order and timing play no part;
3. the host steps its aircraft, publishes their tick-(k + 1) states and reports the
   tick done with those states (the launcher's input for tick k + 1).

Hence: two runs give identical logs, and any split of the swarm over hosts gives the
same trajectories bit for bit (tests/test_sitl.py). A host that dies is reported
(``lost_hosts``) and dropped from the roster; the others fly on.
"""

from __future__ import annotations

import json
import math
import os
import socket
import struct
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from comms.zenoh_link import ZenohConfig
from shoal.errors import ShoalError
from shoal.outdir import write_json
from shoal.scenario import Backend, Scenario

#: a companion fetches a tick-k state it has not been delivered after this long (s)
FETCH_AFTER_S = 0.2
#: and asks again this often while it is still missing (s)
REFETCH_S = 0.5
#: spatially keyed: a state whose sender or receiver changed cells at this tick rides on
#: a publisher / subscriptions declared just now, which Zenoh may not have routed yet:
#: fetched after this long instead
FETCH_AFTER_MOVE_S = 0.02

EXCHANGES = ("all", "spatial")

#: how a host's links hand samples over: "poll" (the host's loop drains Zenoh's queues:
#: no Python on Zenoh's threads, no interpreter-lock contention with 25+ links in one
#: process) or "callback"
DELIVER = os.environ.get("SHOAL_SITL_DELIVER", "poll")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _check(sc: Scenario) -> None:
    if sc.backend is not Backend.JSBSIM:
        raise ShoalError(f"{sc.source}: --mode sitl needs backend = 'jsbsim'")
    if sc.faults is not None and sc.faults.mavlink_cuts:
        raise ShoalError(f"{sc.source}: [faults.mavlink_cut] is applied with MAVLink in the loop in batch "
                         f"runs (--mavlink); SITL does not apply it yet")


# ---------------------------------------------------------------------- tick body

# the body of a tick message (after comms.lockstep's <Qd header), little-endian:
#   u8 version (1), u8 flags (bit 0: spatially keyed), u16 n_launch, u16 n_roster,
#   n_launch x u16 aircraft launched at this tick,
#   n_roster x (i16 cx, i16 cy): per aircraft id 0..n-1, its cell at this tick
#   (0, 0 when all-to-all), or (ABSENT, ABSENT) when it has no state of this tick
_BODY = struct.Struct("<BBHH")
_BODY_VERSION = 1
ABSENT = -32768


@dataclass(frozen=True)
class TickPlan:
    """What the launcher tells every host at tick k."""

    launches: tuple[int, ...]
    present: np.ndarray  # (n,) bool: has a tick-k state
    cells: np.ndarray  # (n, 2) int: cell at tick k (spatial), 0 otherwise
    spatial: bool

    def expected(self, aid: int) -> list[int]:
        """The aircraft whose tick-k state companion ``aid`` must have before deciding."""
        ids = np.flatnonzero(self.present)
        if self.spatial:
            c = self.cells[aid]
            near = np.all(np.abs(self.cells[ids] - c) <= 1, axis=1)
            ids = ids[near]
        return [int(j) for j in ids if j != aid]


def encode_plan(plan: TickPlan) -> bytes:
    n = len(plan.present)
    cells = np.where(plan.present[:, None], plan.cells, ABSENT).astype("<i2")
    return (_BODY.pack(_BODY_VERSION, 1 if plan.spatial else 0, len(plan.launches), n)
            + np.asarray(plan.launches, dtype="<u2").tobytes() + cells.tobytes())


def decode_plan(data: bytes, n: int) -> TickPlan:
    version, flags, n_launch, n_roster = _BODY.unpack_from(data)
    if version != _BODY_VERSION or n_roster != n:
        raise ShoalError(f"tick body version {version} / roster {n_roster}: expected "
                         f"{_BODY_VERSION} / {n}")
    off = _BODY.size
    launches = tuple(int(x) for x in np.frombuffer(data, "<u2", n_launch, off))
    off += 2 * n_launch
    cells = np.frombuffer(data, "<i2", 2 * n, off).reshape(n, 2).astype(np.int64)
    present = cells[:, 0] != ABSENT
    return TickPlan(launches, present, np.where(present[:, None], cells, 0), bool(flags & 1))


def _decode_states(report: bytes) -> list:
    from comms.neighbour_msg import SIZE, WireError, from_wire

    out = []
    for off in range(0, len(report) - SIZE + 1, SIZE):
        try:
            out.append(from_wire(report[off:off + SIZE]))
        except WireError:
            pass
    return out


# ---------------------------------------------------------------------- decision

@dataclass(frozen=True)
class OwnState:
    """What a companion knows of its own aircraft at tick k (its telemetry; ENU, SI)."""

    x: float
    y: float
    z: float
    course: float
    speed: float  # ground speed
    airspeed: float
    bank: float
    lat: float
    lon: float
    omega_last: float  # course rate flown over the last step
    parked: bool = False


@dataclass(frozen=True)
class CompanionDecision:
    omega: float
    omega_ref: float
    u_safe: float
    n_constraints: int


def decide_companion(core, aid: int, own: OwnState, neighbours, launched_now=()) -> CompanionDecision:
    """One companion's guidance decision at tick k, from its own state and the
    neighbour states it holds.

    ``neighbours``: the neighbour states (:class:`comms.neighbour_msg.NeighbourState`)
    the companion holds for tick k, in any order (they are taken sorted by id); parked
    ones are not neighbours unless launched at this tick (``launched_now``). ``core``:
    the scenario's :class:`guidance.core.GuidanceCore`, used read-only.

    The law is ``GuidanceCore.decide_pairs`` (the batch runner's law from each robot's
    own view of its neighbours: GVF, C3BF over the pairs (aid, j) with j within the
    sensing range, group relations, U-turn guard) with aid the only active robot, so
    everything is computed on arrays whose shape and contents depend only on the
    arguments: never on which host the aircraft is on, on the process's other aircraft,
    or on arrival order or timing. A comms-fault model can sit between the neighbour
    table and this function by filtering or altering ``neighbours``.
    """
    from shoal.exchange import PairSet

    if own.parked:
        return CompanionDecision(0.0, 0.0, 0.0, 0)
    sp = core.spec
    n = sp.n
    launched = set(launched_now)
    nb = sorted((s for s in neighbours if s.aircraft_id != aid and 0 <= s.aircraft_id < n
                 and (not s.parked or s.aircraft_id in launched)), key=lambda s: s.aircraft_id)
    jid = np.array([s.aircraft_id for s in nb], dtype=np.int64)
    pj = np.array([(s.x_m, s.y_m) for s in nb], dtype=float).reshape(-1, 2)
    crs = np.array([s.course_rad for s in nb], dtype=float)
    spd = np.array([s.ground_speed_m_s for s in nb], dtype=float)
    wj = np.array([s.omega_rad_s for s in nb], dtype=float)
    rng = core.neighbours.radius
    if math.isfinite(rng) and jid.size:
        dx, dy = pj[:, 0] - own.x, pj[:, 1] - own.y
        keep = dx * dx + dy * dy <= rng * rng
        jid, pj, crs, spd, wj = jid[keep], pj[keep], crs[keep], spd[keep], wj[keep]
    m = jid.size
    vj = (spd[:, None] * np.stack((np.cos(crs), np.sin(crs)), -1)).reshape(m, 2)
    pairs = PairSet(i=np.full(m, aid, dtype=np.int64), j=jid, pos=pj, vel=vj, omega=wj,
                    known=np.ones(m, dtype=bool), r_c3bf_m=np.full(m, sp.r_c3bf_m[aid]), age=np.zeros(m),
                    lost=np.zeros(m, dtype=bool))
    return decide_from_pairs(core, aid, own, pairs)


def decide_from_pairs(core, aid: int, own: OwnState, pairs) -> CompanionDecision:
    """The decision of :func:`decide_companion` from an already built
    :class:`shoal.exchange.PairSet` whose pairs all have i = aid (the comms-fault path:
    the pairs come from :class:`shoal.exchange.Exchange`, as in a batch run)."""
    if own.parked:
        return CompanionDecision(0.0, 0.0, 0.0, 0)
    dec = core.decide_one(aid, own.x, own.y, own.course, own.speed, own.omega_last, pairs)
    return CompanionDecision(float(dec.omega[aid]), float(dec.omega_ref[aid]), float(dec.u_safe[aid]),
                             int(dec.n_active[aid]))


# ---------------------------------------------------------------------- launcher

def _sitl_keys(out: Path, n: int, keys: Path | None, router_endpoint: str | None):
    """The key store of a secured SITL run: ``keys`` (checked), else OUT/keys (made now, or
    the one an earlier run into ``out`` made, if it holds every identity needed). The
    router's host goes into the certificates' names when it is not loopback."""
    from shoal.keys import KeyMaterialError, aircraft_name, create_keys, open_keys

    def complete(ks) -> bool:
        return all(ks.zenoh_cert(nm).is_file() for nm in ["launcher", *(aircraft_name(i) for i in range(n))])

    if keys is not None:
        ks = open_keys(keys)
        if not complete(ks):
            raise KeyMaterialError(f"{keys}: no Zenoh identity for some of aircraft 0..{n - 1} "
                                   f"(make them with `shoal keys {keys} --aircraft {n} --force`)")
        return ks
    root = out / "keys"
    if (root / "zenoh" / "ca.pem").is_file():
        ks = open_keys(root)
        if complete(ks):
            return ks
    host = ()
    if router_endpoint:
        h = router_endpoint.split("/", 1)[-1].rsplit(":", 1)[0].strip("[]")
        host = () if h in ("127.0.0.1", "localhost") else (h,)
    return create_keys(root, range(n), hosts=host, force=root.exists())


def _host_tls(keystore, ids: list[int]) -> dict:
    """Per aircraft of a host: its TLS identity's files (CA, certificate, key), so a host on
    another machine needs only its own aircraft's."""
    from shoal.keys import aircraft_name

    return {str(a): [str(keystore.zenoh_ca()), str(keystore.zenoh_cert(aircraft_name(a))),
                     str(keystore.zenoh_key(aircraft_name(a)))] for a in ids}


def run_sitl(sc: Scenario, out_dir: str | Path, *, hosts: int = 2, tick_timeout_s: float = 60.0,
             progress=None, on_tick=None, router_endpoint: str | None = None,
             host_prefixes: list[list[str]] | None = None, realtime: bool = False,
             exchange: str = "all", cell_m: float | None = None, keys: Path | None = None,
             insecure: bool = False, stop=None) -> dict:
    """Run ``sc`` as K host processes in lockstep; returns the summary (also written).

    ``on_tick(k, processes)`` is called before each tick (tests use it to kill a host).
    ``router_endpoint``: where the launcher's Zenoh router listens (default a free port
    on 127.0.0.1); give an address the other machines reach to spread the hosts.
    ``realtime``: pace the ticks by the wall clock (tick k is released no earlier than
    k dt after tick 0 was; the barrier still holds, so a slow host slows the swarm down
    rather than being skipped). Default: lockstep as fast as the machine allows.
    ``host_prefixes``: per host, a command prefix to start it with (e.g. ``["ip",
    "netns", "exec", "ns_b"]`` or an ``ssh`` line); hosts then connect to the router.
    ``exchange``: ``"all"`` (every companion subscribes to every state) or
    ``"spatial"`` (cells of ``cell_m``, default the sensing range; each companion
    subscribes to its 3 x 3 cells and waits only for the aircraft in them).
    A host that dies, or does not finish a tick within ``tick_timeout_s`` (stopped,
    say), is reported in ``summary['lost_hosts']`` and dropped from the roster; the others
    fly on and every tick any host finished stays in the merged log. A dropped host is sent
    SIGTERM (a stopped one ends when continued, closing its log); one that comes back all
    the same (a remote host the signal does not reach) finds the clock ahead of its
    aircraft and stops without logging another row (:func:`host_main`); the launcher also
    ignores a lost host's reports and keeps no row of it past the tick after the last one
    it finished, so no row is ever labelled with a tick its aircraft did not fly. ``stop``: a :class:`shoal.interrupt.StopOnSignal`; on its signal the run ends
    after the current tick: hosts told to stop, logs merged, summary ``interrupted``.
    The hosts end with the launcher: each asks the kernel for SIGTERM when its parent
    dies (Linux ``PR_SET_PDEATHSIG``) and watches its parent's pid as well.
    """
    from comms.lockstep import LockstepCoordinator, LockstepError
    from shoal import analysis
    from shoal.log import TableWriter, inactive_nulls, trajectory_schema
    from shoal.swarm import initial_states, spec_from_scenario

    if sc.aircraft is not None and sc.aircraft.vertical is not None:
        raise ShoalError(f"{sc.source}: [aircraft.vertical] is flown in batch mode only for now (the SITL "
                         f"companions have no altitude command path yet)")

    _check(sc)
    if not (isinstance(tick_timeout_s, (int, float)) and 0.1 <= tick_timeout_s <= 3600.0):
        raise ShoalError(f"tick timeout must be 0.1..3600 s, got {tick_timeout_s!r}")
    from shoal import resources

    resources.check(sc, hosts=hosts)  # ticks, aircraft, memory: refused before a host starts
    if exchange not in EXCHANGES:
        raise ShoalError(f"SITL exchange must be one of {EXCHANGES}, got {exchange!r}")
    spatial = exchange == "spatial"
    if spatial:
        cell_m = float(cell_m if cell_m is not None else sc.guidance.sensing_range)
        if not (math.isfinite(cell_m) and cell_m >= sc.guidance.sensing_range):
            raise ShoalError(f"spatially keyed exchange needs a finite cell >= the sensing range "
                             f"({sc.guidance.sensing_range:g} m), got {cell_m:g}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    spec = spec_from_scenario(sc)
    n = spec.n
    _, _, active, ships = initial_states(sc, spec, sc.path.build())
    hosts = max(1, min(int(hosts), n))
    prefix = f"shoal/sitl{os.getpid()}_{int(time.time() * 1000) % 1_000_000}"
    keystore = None if insecure else _sitl_keys(out, n, keys, router_endpoint)
    router = router_endpoint or f"{'tcp' if keystore is None else 'tls'}/127.0.0.1:{_free_port()}"
    names = [f"host{h}" for h in range(hosts)]
    groups = np.array_split(np.arange(n), hosts)
    n_ticks = int(round(sc.duration_s / sc.dt_s))
    procs: list[subprocess.Popen] = []
    lost_hosts: set[str] = set()
    last_done = {nm: -1 for nm in names}  # the last tick each host finished
    terminated: set[str] = set()
    owner = {int(a): nm for nm, ids in zip(names, groups) for a in ids}
    interrupted = error = None
    ticks_done = -1
    t_start = t_end = None
    setup_s = 0.0
    launches: list[tuple[float, int]] = []
    pos = np.zeros((n, 2))
    vel = np.zeros((n, 2))
    wall0 = time.perf_counter()
    if keystore is None:
        hub_cfg = ZenohConfig(prefix=prefix, mode="router", listen=(router,))
    else:
        from comms.zenoh_acl import secured_router
        from shoal.keys import aircraft_name

        if not router.startswith("tls/"):
            raise ShoalError(f"router endpoint {router!r}: a secured SITL router listens on tls/HOST:PORT "
                             f"(or pass insecure=True / --insecure for plain tcp)")
        # host h's clock participant speaks with the identity of its first aircraft
        hub_cfg = secured_router(prefix, router, keystore, range(n),
                                 participants={names[h]: aircraft_name(int(g[0])) for h, g in enumerate(groups)})
    for nm in names:  # a stale file from an earlier run must not be merged
        for suffix in (".arrows", ".stats.json"):
            (out / f"host_{nm}{suffix}").unlink(missing_ok=True)
    with LockstepCoordinator(hub_cfg, names, require_ready=True) as coord:
        try:
            for h, ids in enumerate(groups):
                hspec = {"scenario": str(Path(sc.source).resolve()), "duration_s": sc.duration_s,
                         "gvf_law": sc.guidance.gvf_law.value, "ids": ids.tolist(), "name": names[h],
                         "router": router, "prefix": prefix, "out": str(out / f"host_{names[h]}.arrows"),
                         "stats": str(out / f"host_{names[h]}.stats.json"), "exchange": exchange,
                         "cell_m": cell_m, "wait_s": 0.8 * tick_timeout_s, "launcher_pid": os.getpid(),
                         "tick_wait_s": max(120.0, 4.0 * tick_timeout_s),
                         "tls": None if keystore is None else _host_tls(keystore, ids.tolist()),
                         "signing": None if keystore is None else {
                             str(a): str(keystore.passphrase_file(a)) for a in ids.tolist()}}
                pre = list(host_prefixes[h]) if host_prefixes and h < len(host_prefixes) else []
                procs.append(subprocess.Popen(pre + [sys.executable, "-m", "shoal.sitl", json.dumps(hspec)],
                                              env=dict(os.environ, PYTHONPATH=os.getcwd())))
            up_by = time.monotonic() + 300.0
            while missing := coord.wait_for_participants(0.5):
                dead = [nm for p, nm in zip(procs, names) if p.poll() is not None]
                if dead or time.monotonic() > up_by:
                    raise ShoalError(f"SITL hosts did not come up: {sorted(missing)}"
                                     + (f" ({', '.join(dead)} exited)" if dead else ""))
            reports = dict(coord.ready)
            last_report = time.perf_counter()
            t_start = time.perf_counter()
            setup_s = t_start - wall0
            for k in range(n_ticks + 1):
                if stop is not None and stop.signal is not None:
                    interrupted = stop.signal  # between ticks: every tick released so far is done
                    break
                t_s = k * sc.dt_s
                # tick-k states, as the hosts reported them (what their neighbours receive):
                # only a live host's, only its own aircraft's and only of tick k
                present = np.zeros(n, dtype=bool)
                for hname, rep in reports.items():
                    if hname in lost_hosts:
                        continue
                    for s in _decode_states(rep):
                        if 0 <= s.aircraft_id < n and s.seq == k and owner.get(s.aircraft_id) == hname:
                            present[s.aircraft_id] = True
                            pos[s.aircraft_id] = (s.x_m, s.y_m)
                            vel[s.aircraft_id] = s.ground_speed_m_s * np.array(
                                (math.cos(s.course_rad), math.sin(s.course_rad)))
                now_launched = []
                for ship in ships:
                    rid = ship.try_launch(t_s, pos, vel, active, spec)
                    if rid is not None:
                        active[rid] = True
                        now_launched.append(rid)
                        launches.append((t_s, rid))
                cells = (np.floor(pos / cell_m).astype(np.int64) if spatial
                         else np.zeros((n, 2), dtype=np.int64))
                plan = TickPlan(tuple(now_launched), present, cells, spatial)
                if realtime and k > 0:
                    wait = t_release0 + k * sc.dt_s - time.perf_counter()
                    if wait > 0:
                        time.sleep(wait)  # the shell paces real time; nothing below it sleeps
                if on_tick is not None:
                    on_tick(k, procs)
                if k == 0:
                    # the pace is anchored at tick 0's release, not at the loop's start: tick
                    # 0's decoding and launches would otherwise eat into tick 1's interval
                    t_release0 = time.perf_counter()
                for p, name in zip(procs, names):
                    if p.poll() not in (None, 0) and name not in lost_hosts:
                        lost_hosts.add(name)
                try:
                    res = coord.advance(k, t_s, timeout_s=tick_timeout_s, body=encode_plan(plan))
                except LockstepError as exc:  # no host answered the tick at all: the run ends here
                    lost_hosts |= set(names)  # every host still in the run was silent
                    raise ShoalError(f"tick {k}: {exc}") from None
                lost_hosts |= res.lost
                if res.late:
                    # alive but silent for tick_timeout_s (stopped, overloaded): dropped like a
                    # dead host, so the swarm flies on; the coordinator stops waiting for it
                    # (LockstepCoordinator.lost is the set advance() leaves out)
                    sys.stderr.write(f"shoal sitl: tick {k}: hosts {sorted(res.late)} did not answer in "
                                     f"{tick_timeout_s:g} s: dropped\n")
                    lost_hosts |= res.late
                    coord.lost |= res.late
                for p, nm in zip(procs, names):  # a lost host is out of the run: ended (a stopped one
                    if nm in lost_hosts and p.poll() is None and nm not in terminated:  # when continued)
                        p.terminate()
                        terminated.add(nm)
                for hname in res.done:
                    if hname not in lost_hosts:
                        last_done[hname] = k
                ticks_done = k
                if len(lost_hosts) == hosts:
                    raise ShoalError("every SITL host is gone")
                reports = {h: r for h, r in res.reports.items() if h not in lost_hosts}
                now = time.perf_counter()
                if progress is not None and now - last_report > 1.0:
                    progress(k * sc.dt_s, sc.duration_s, now - wall0)
                    last_report = now
            t_end = time.perf_counter()
        except ShoalError as exc:
            if t_start is None:
                raise
            error = exc  # the logs so far are still merged and summarised below
            t_end = time.perf_counter()
        finally:
            coord.stop()
            for p, nm in zip(procs, names):  # a host told to stop closes its log; one that does not is killed
                try:
                    p.wait(timeout=2.0 if nm in lost_hosts else 30.0)
                except subprocess.TimeoutExpired:
                    p.kill()
            for p in procs:
                if p.poll() is None:
                    p.kill()
                    p.wait(timeout=10)
    wall = time.perf_counter() - wall0
    # merge the hosts' logs (every host logged every tick of its own aircraft). A host's
    # rows are kept up to the tick after the last it finished (the row of the tick it was
    # lost in is its state at that tick) and for its own aircraft only: a host that came
    # back out of step cannot add a row under a tick its aircraft did not fly.
    parts, dropped_rows = [], 0
    for nm in names:
        p = read_stream_log(out / f"host_{nm}.arrows")
        if p is None:
            continue
        last = n_ticks if nm not in lost_hosts else last_done[nm] + 1
        ok = (p["t"] <= last * sc.dt_s + 1e-9 * max(1.0, sc.duration_s)) & np.array(
            [owner.get(int(a)) == nm for a in p["id"]], dtype=bool)
        dropped_rows += int(np.sum(~ok))
        parts.append({k: v[ok] for k, v in p.items()})
    if not parts or not sum(len(p["t"]) for p in parts):
        if error is not None:
            raise error
        raise ShoalError("no SITL host wrote a log")
    cols = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    order = np.lexsort((cols["id"], cols["t"]))
    with TableWriter(out / "trajectory.parquet", trajectory_schema(True, exchange=sc.exchange),
                     nulls=inactive_nulls()) as w:
        w.append({k: v[order] for k, v in cols.items()})
    flight_s = (t_end - t_start) if t_start is not None and t_end is not None else math.nan
    summary = {"scenario": sc.name, "source": sc.source, "mode": "sitl", "backend": sc.backend.value,
               "clock": "realtime" if realtime else "lockstep",
               "n": n, "hosts": hosts, "ticks": n_ticks, "wall_time_s": wall,
               "interrupted": interrupted, "ticks_done": ticks_done,
               "error": None if error is None else str(error),
               "real_time_factor": sc.duration_s / wall, "setup_s": setup_s,
               "flight_real_time_factor": sc.duration_s / max(flight_s, 1e-9),
               "lost_hosts": sorted(lost_hosts),
               "zenoh_security": "insecure" if keystore is None else "mtls+acl",
               "mavlink_signing": "unsigned" if keystore is None else "signed",
               "last_tick_done": {nm: last_done[nm] for nm in names},
               "rows_dropped_out_of_step": dropped_rows,
               "launches": [[t, rid] for t, rid in launches]}
    summary["rows"] = int(len(cols["t"]))
    summary["sitl"] = _merge_stats([out / f"host_{nm}.stats.json" for nm in names], wall, exchange, cell_m)
    # the metrics cover every row logged: a lost host's aircraft count until they were lost
    summary.update(analysis.summarize(out, sc))
    if lost_hosts:
        sys.stderr.write(f"shoal sitl: hosts lost during the run: {sorted(lost_hosts)}; "
                         f"their aircraft's log ends where they were lost\n")
    write_json(out / "summary.json", summary)
    if error is not None:
        raise error
    return summary


def _merge_stats(paths, wall_s: float, exchange: str, cell_m) -> dict:
    """The hosts' link counters and latency histograms, summed."""
    from comms.zenoh_link import LAT_BINS, latency_quantile

    tot = {"exchange": exchange, "cell_m": cell_m, "hosts_reporting": 0, "deliveries": 0,
           "fetch_requests": 0, "fetched_states": 0, "late_ticks": 0, "stale_telemetry": 0,
           "published": 0, "dropped": {}, "mavlink_signed_rx": 0, "mavlink_unsigned_refused": 0}
    hist = [0] * LAT_BINS
    tot["hosts"] = []
    for p in paths:
        try:
            st = json.loads(Path(p).read_text())
        except (OSError, ValueError):
            continue
        tot["hosts_reporting"] += 1
        tot["hosts"].append({k: st.get(k) for k in ("aircraft", "cpu_s", "max_rss_mb", "time_in")})
        for k in ("deliveries", "fetch_requests", "fetched_states", "late_ticks", "stale_telemetry",
                  "published", "mavlink_signed_rx", "mavlink_unsigned_refused"):
            tot[k] += int(st.get(k, 0))
        for k, v in st.get("dropped", {}).items():
            tot["dropped"][k] = tot["dropped"].get(k, 0) + int(v)
        for b, c in st.get("latency_hist", {}).items():
            hist[int(b)] += int(c)
    tot["deliveries_per_s"] = tot["deliveries"] / wall_s if wall_s > 0 else math.nan
    tot["deliveries_per_message"] = tot["deliveries"] / tot["published"] if tot["published"] else math.nan
    tot["latency_samples"] = int(sum(hist))
    tot["latency_median_ms"] = 1e3 * latency_quantile(hist, 0.5)
    tot["latency_p99_ms"] = 1e3 * latency_quantile(hist, 0.99)
    return tot


# ---------------------------------------------------------------------- host logs

def _airframe_heading(a, own: OwnState) -> float:
    """The trajectory's ``heading`` of one aircraft: its ATTITUDE yaw (NED, clockwise from
    north) as ENU, counter-clockwise from east; the course while parked or before any ATTITUDE."""
    h = a.companion.view.heading_ned_rad if not a.parked and a.companion is not None else math.nan
    if not math.isfinite(h):
        return float(own.course)
    return math.atan2(math.cos(h), math.sin(h))  # pi/2 - h, wrapped to (-pi, pi]


class _StreamLog:
    """A host's log as an Arrow IPC stream, one record batch per tick, flushed at once:
    a host killed mid-run leaves every tick it finished readable (Parquet would not)."""

    def __init__(self, path: str, schema) -> None:
        import pyarrow as pa

        self._pa = pa
        self.schema = schema
        self._f = open(path, "wb")
        self._w = pa.ipc.new_stream(self._f, schema)

    def append(self, columns: dict) -> None:
        pa = self._pa
        arrays = [pa.array(np.asarray(columns[f.name], dtype=object) if pa.types.is_string(f.type)
                           else columns[f.name], type=f.type) for f in self.schema]
        self._w.write_batch(pa.record_batch(arrays, schema=self.schema))
        self._f.flush()

    def close(self) -> None:
        if self._w is not None:
            self._w.close()
            self._f.close()
            self._w = None


def read_stream_log(path: str | Path) -> dict[str, np.ndarray] | None:
    """Every complete batch of a host log (a truncated tail is ignored)."""
    import pyarrow as pa

    batches = []
    try:
        with open(path, "rb") as f:
            reader = pa.ipc.open_stream(f)
            while True:
                try:
                    batches.append(reader.read_next_batch())
                except StopIteration:
                    break
    except (pa.ArrowInvalid, OSError):
        pass  # the stream ended mid-batch (host killed): keep what was complete
    if not batches:
        return None
    t = pa.Table.from_batches(batches)
    return {n: t.column(n).to_numpy(zero_copy_only=False) for n in t.column_names}


# ---------------------------------------------------------------------- host process

class _Signal(threading.Condition):
    """A condition that counts notifications, so a waiter misses none."""

    def __init__(self) -> None:
        super().__init__()
        self.count = 0

    def notify_all(self) -> None:
        self.count += 1
        super().notify_all()


class _Aircraft:
    """One aircraft of a host: its one-aircraft JSBSim fleet, MAVLink vehicle and
    companion (from launch on), Zenoh link and table, and its own guidance core."""

    def __init__(self, aid: int, sc: Scenario, sspec, pos0, head0, parked: bool, ship, client: ZenohConfig,
                 cell_m: float | None, signal: _Signal, clock=time.monotonic, plausibility=None,
                 signing_file: str | None = None) -> None:
        from comms.neighbour_table import NeighbourTable
        from comms.zenoh_link import NeighbourLink, cell_of
        from fdm.jsbsim_fleet import JsbsimFleet, Turbulence
        from shoal.fleets import JsbsimAdapter
        from shoal.mavlink_loop import telemetry_rates
        from shoal.swarm import core_from_scenario

        ac = sc.aircraft
        self.aid, self.sc, self.ac = aid, sc, ac
        self.group = int(sspec.group[aid])
        self.speed_sp = float(sspec.airspeed_m_s[aid])
        self.ship = ship
        self.parked = parked
        turb = None
        if ac.turbulence is not None:  # the seed batch gives aircraft i: seed + i
            turb = Turbulence(ac.turbulence.windspeed_20ft_m_s, ac.turbulence.severity,
                              ac.turbulence.seed + aid)
        self.fleet = JsbsimFleet(ac.origin_lat_deg, ac.origin_lon_deg, np.asarray(pos0, float).reshape(1, 2),
                                 [float(head0)], [self.speed_sp], ac.altitude_m,
                                 bank_limit_rad=ac.bank_limit_rad, fdm_rate_hz=ac.fdm_rate_hz,
                                 wind_enu_m_s=ac.wind_enu_m_s, turbulence=turb, origin_h_m=ac.origin_h_m,
                                 controller_rate_hz=ac.controller_rate_hz, parked=[parked])
        self.adapter = JsbsimAdapter(self.fleet, np.array([self.speed_sp]), ac.bank_cmd_limit_rad,
                                     ac.wind_enu_m_s, sc.source)
        self.core = core_from_scenario(sc, sspec)  # read only (decide_companion)
        self.rates = telemetry_rates(min(50.0, 1.0 / sc.dt_s))
        self.fresh_every_tick = 1.0 / sc.dt_s <= 50.0 + 1e-9  # telemetry at least once per tick
        self.table = NeighbourTable(aid, notify=signal, plausibility=plausibility)
        cell0 = None if cell_m is None else cell_of(float(np.float32(pos0[0])), float(np.float32(pos0[1])), cell_m)
        self.link = NeighbourLink(client, aid, self.table, cell_m=cell_m, initial_cell=cell0,
                                  deliver=DELIVER, clock=clock)
        self.vehicle = self.companion = None
        self.signing_file = signing_file  # MAVLink signing passphrase of this aircraft (None: unsigned)
        self.omega_last = 0.0
        self.stale_telemetry = 0
        self._gpi = 0
        self._fresh = False
        if not parked:
            self._attach(0.0)

    def _attach(self, t_s: float) -> None:
        from aircraft.companion import Companion
        from aircraft.vehicle import Vehicle
        from shoal.mavlink_loop import attach_guided, companion_config, vehicle_config

        sysid = self.aid + 1
        if sysid > 255:
            raise ShoalError(f"MAVLink system ids run to 255: aircraft {self.aid} has none")
        vcfg = vehicle_config(self.ac, sysid, self.speed_sp, self.rates)
        key = None
        if self.signing_file is not None:  # vehicle and companion sign, and accept only signed frames
            from dataclasses import replace

            from comms.mavlink_signing import key_from_file

            vcfg = replace(vcfg, signing_key_file=Path(self.signing_file))
            key = key_from_file(self.signing_file)
        self.vehicle = Vehicle(vcfg, fleet=self.fleet, index=0)
        ccfg = companion_config(self.ac, self.vehicle.address, sysid, self.rates)
        if key is not None:
            from dataclasses import replace

            ccfg = replace(ccfg, signing_key=key)
        self.companion = Companion(ccfg)
        attach_guided(self.companion, self.vehicle, t_s, 50, f"aircraft {self.aid}")
        self._gpi = self.companion.counters.rx_by_type.get("GlobalPositionInt", 0)
        self._fresh = True  # the handshake just brought the launch state in

    def launch(self, t_s: float) -> None:
        """Leave the ship at tick time ``t_s``: JSBSim instance trimmed at the ship, MAVLink up."""
        try:
            self.fleet.launch([0])
        except (RuntimeError, ValueError) as exc:
            raise ShoalError(f"JSBSim could not launch aircraft {self.aid}: {exc}") from None
        self.parked = False
        self._attach(t_s)

    def own_state(self) -> OwnState:
        if self.parked:
            st = self.fleet.state()
            return OwnState(float(st.pos_m[0, 0]), float(st.pos_m[0, 1]), float(st.alt_m[0]),
                            float(st.course_rad[0]), float(st.ground_speed_m_s[0]), float(st.airspeed_m_s[0]),
                            float(st.bank_rad[0]), float(st.lat_deg[0]), float(st.lon_deg[0]), 0.0, True)
        c = self.companion
        c.pump()
        if self.fresh_every_tick and not self._fresh:
            # the vehicle sent this tick's telemetry over loopback UDP: make sure it is in
            deadline = time.monotonic() + 2.0
            while c.counters.rx_by_type.get("GlobalPositionInt", 0) == self._gpi:
                if time.monotonic() > deadline:
                    self.stale_telemetry += 1
                    break
                time.sleep(0.0002)
                c.pump()
        self._gpi = c.counters.rx_by_type.get("GlobalPositionInt", 0)
        self._fresh = False
        v = c.view
        ve, vn = v.vel_enu_m_s[:2]
        return OwnState(v.pos_enu_m[0], v.pos_enu_m[1], v.pos_enu_m[2], math.atan2(vn, ve), math.hypot(ve, vn),
                        v.airspeed_m_s, v.bank_rad, v.lat_deg, v.lon_deg, self.omega_last, False)

    def publish(self, seq: int, t_s: float, own: OwnState) -> bytes:
        from comms.neighbour_msg import NeighbourState

        tas = own.airspeed if math.isfinite(own.airspeed) else own.speed
        return self.link.publish(NeighbourState(self.aid, self.group, seq, t_s, own.x, own.y, own.z, own.course,
                                                own.speed, self.omega_last, tas, parked=own.parked))

    def bank_for(self, omega: float, own: OwnState) -> float:
        from fdm.base import FleetState

        if own.parked:
            return 0.0
        fs = FleetState(pos_m=np.array([[own.x, own.y]]), course_rad=np.array([own.course]),
                        ground_speed_m_s=np.array([own.speed]), turn_rate_rad_s=np.array([own.omega_last]),
                        airspeed_m_s=np.array([own.airspeed]))
        return float(self.adapter.bank_for(np.array([omega]), fs)[0])

    def step(self, t_s: float, dt_s: float, bank: float) -> None:
        """Send the bank target, fly one tick, read the aircraft's telemetry of t + dt."""
        if self.parked:
            self.fleet.step(dt_s)  # keeps the fleet's clock with the swarm's
            self.fleet.park([0], self.ship.position(t_s + dt_s), self.ship.course_rad)
            self.omega_last = 0.0
            return
        c, v = self.companion, self.vehicle
        c.set_bank(bank)
        c.step(t_s - c.time_s)
        v.service(t_s)
        self.fleet.step(dt_s)
        v.publish(t_s + dt_s)
        self.omega_last = float(self.fleet.turn_rate_rad_s[0])

    def close(self) -> None:
        for obj in (self.companion, self.vehicle, self.link):
            if obj is not None:
                obj.close()
        self.fleet.close()


def _wait_for_states(k: int, want: list, signal: _Signal, wait_s: float,
                     moved: set[int] = frozenset(), links=()) -> tuple[bool, int]:
    """Block until every (aircraft, expected ids) pair has tick k's states (or the ids
    are lost); fetch the missing ones from their senders' queryables after
    FETCH_AFTER_S (FETCH_AFTER_MOVE_S for pairs with an aircraft in ``moved``), again
    every REFETCH_S. ``links`` (deliver="poll"): drained on every look. Returns
    (complete, fetch requests made)."""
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

    pending = list(want)
    while True:
        seen = signal.count
        for link in links:
            link.poll()
        pending = [(a, miss) for a, ids in pending if (miss := a.table.missing(k, ids))]
        if not pending:
            return True, fetches
        now = time.monotonic()
        if now >= deadline:
            return False, fetches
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
        with signal:
            signal.wait_for(lambda: signal.count != seen, timeout=min(0.05, max(1e-3, soonest - now)))


#: exit status of a host that found the clock ahead of its aircraft (dropped, then back)
OUT_OF_STEP = 4
#: a host whose launcher is gone stops its aircraft within this long (s) of noticing
PARENT_GRACE_S = 2.0


def _exit_after(delay_s: float, status: int) -> None:
    time.sleep(delay_s)
    sys.stderr.flush()
    os._exit(status)


def _end_with_launcher(launcher_pid: int | None) -> None:
    """Make this host end with its launcher (no orphan process holding sockets and
    hundreds of MB): SIGTERM when the parent dies (Linux prctl PR_SET_PDEATHSIG, through
    ctypes), and, everywhere, a thread that watches the parent's pid: when it changes
    (the launcher died; the host was re-parented) it sends SIGTERM to this process and,
    if the host has not ended PARENT_GRACE_S later (stuck in native code), exits at once.
    SIGTERM ends the host through its ``finally`` (log closed); SIGINT is ignored: the
    launcher stops the hosts (a terminal's Ctrl-C reaches the whole process group)."""
    import signal as sig

    def _terminate(signum, frame):
        # the finally clauses close the log first; closing Zenoh sessions whose router is
        # gone can block, so the process ends PARENT_GRACE_S later in any case
        threading.Thread(target=_exit_after, args=(PARENT_GRACE_S, 128 + signum), daemon=True).start()
        raise SystemExit(128 + signum)

    sig.signal(sig.SIGTERM, _terminate)
    sig.signal(sig.SIGINT, sig.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
            libc.prctl(PR_SET_PDEATHSIG, int(sig.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the pid watch below still ends the host
    parent = os.getppid() if launcher_pid is None else int(launcher_pid)
    if os.getppid() != parent:  # started under a prefix (ssh, ...): watch whoever started us
        parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.2)
        os.kill(os.getpid(), sig.SIGTERM)
        _exit_after(PARENT_GRACE_S, 128 + int(sig.SIGTERM))

    threading.Thread(target=watch, name="shoal-parent-watch", daemon=True).start()


def host_main(spec: dict) -> int:
    """One SITL host: fly ``spec['ids']`` on the lockstep clock until told to stop.

    Returns 0 at the end of the run, :data:`OUT_OF_STEP` when the clock's next tick is not
    the one after the tick its aircraft flew (the launcher dropped this host while it was
    stopped or stalled): it then logs nothing more."""
    from comms.lockstep import STOP_TICK, LockstepParticipant
    from guidance import GvfLaw
    from shoal import scenario
    from shoal.log import T_DECIMALS, trajectory_schema
    from shoal.swarm import initial_states, spec_from_scenario

    _end_with_launcher(spec.get("launcher_pid"))
    sc = scenario.load(spec["scenario"]).with_gvf_law(GvfLaw(spec["gvf_law"]))
    sc = sc.with_duration(spec["duration_s"])
    _check(sc)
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
        from comms.zenoh_link import TlsIdentity

        return client.with_identity(TlsIdentity(*(Path(p) for p in tls[str(aid)])))

    # neighbour plausibility on the simulated clock (comms/neighbour_table.py): the roster,
    # state times within the window of this host's tick, sequence = tick; parked aircraft
    # ride their mother ship at its speed, so parked states may move
    from comms.neighbour_table import Plausibility

    sim_now = [0.0]
    plaus = Plausibility(roster=frozenset(range(n)), time_window_s=max(2.0, 20.0 * sc.dt_s),
                         max_seq_rate_hz=2.0 / sc.dt_s)
    cell_m = spec.get("cell_m") if spec.get("exchange") == "spatial" else None
    wait_s = float(spec.get("wait_s", 48.0))
    signal = _Signal()
    acs: list[_Aircraft] = []
    writer = part = None
    late_ticks = fetches = published = 0
    prof = dict.fromkeys(("wait_s", "decide_s", "log_s", "step_s", "publish_s"), 0.0)
    group_name = np.asarray(sspec.group_names, dtype=object)[sspec.group]
    try:
        for aid in ids:
            acs.append(_Aircraft(aid, sc, sspec, pos0[aid], head0[aid], not bool(active0[aid]), ship_of.get(aid),
                                 client_of(aid), cell_m, signal, clock=lambda: sim_now[0], plausibility=plaus,
                                 signing_file=signing.get(str(aid))))
        writer = _StreamLog(spec["out"], trajectory_schema(True, exchange=sc.exchange))
        exch = None
        if sc.exchange:  # comms faults / stale-state measures: the batch runner's Exchange
            from shoal.exchange import Exchange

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
            complete, nf = _wait_for_states(k, want, signal, wait_s, moved,
                                            [a.link for a in acs] if DELIVER == "poll" else ())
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
            writer.append({"tick": np.full(m, k, dtype=np.int64), "t": np.full(m, round(k * dt, T_DECIMALS)),
                           "id": np.array(ids, dtype=np.int32),
                           "group": group_name[ids], "x": col(lambda r: r[0].x), "y": col(lambda r: r[0].y),
                           "course": col(lambda r: r[0].course),
                           "heading": np.array([_airframe_heading(a, o) for a, o in zip(acs, own)]),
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
            t3 = time.perf_counter()
            prof["log_s"] += t3 - t2
            if k >= last_tick:
                part.done(k)
            else:
                for a, r in zip(acs, rows):
                    a.step(t_s, dt, r[2])
                own = [a.own_state() for a in acs]
                t4 = time.perf_counter()
                prof["step_s"] += t4 - t3
                report = b"".join(a.publish(k + 1, t_s + dt, o) for a, o in zip(acs, own))
                prof["publish_s"] += time.perf_counter() - t4
                published += len(acs)
                part.done(k, report)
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
            _write_stats(spec["stats"], acs, late_ticks, fetches, published, prof)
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
    from shoal import exchange as ex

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
    from dataclasses import fields, replace

    return replace(pairs, **{f.name: (None if getattr(pairs, f.name) is None else getattr(pairs, f.name)[sel])
                             for f in fields(pairs)})


def _write_stats(path: str, acs, late_ticks: int, fetches: int, published: int, prof: dict) -> None:
    import resource

    from comms.zenoh_link import LAT_BINS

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


if __name__ == "__main__":
    sys.exit(host_main(json.loads(sys.argv[1])))
