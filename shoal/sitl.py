"""Software in the loop: the swarm as separate processes, MAVLink inside each aircraft,
Zenoh between aircraft, a lockstep simulated clock.

Process layout (``shoal run SCENARIO --mode sitl [--hosts K]``):

* the launcher (this module's :func:`run_sitl`) opens a Zenoh router with the lockstep
  coordinator, spawns K host processes (``python -m shoal.sitl HOSTSPEC``: spawned,
  never forked), drives the clock, watches the hosts and merges their logs;
* a host process flies a subset of the aircraft. Each of its aircraft keeps its own
  MAVLink endpoint (a :class:`aircraft.vehicle.Vehicle` on its own UDP port), its own
  companion (:class:`aircraft.companion.Companion`, following telemetry, streaming
  bank targets) and its own Zenoh identity (:class:`comms.zenoh_link.NeighbourLink`,
  all-to-all neighbour states). Guidance for an aircraft uses only its own telemetry
  and the neighbour states in its table.

Lockstep: at tick k every companion first waits until its table holds every
neighbour's state of tick k (sequence number k), then decides; the host reports the
tick done once its aircraft have stepped and published tick k + 1. So the same scenario
gives the same trajectories on every run.

Limits of this first version (documented in README): all-to-all exchange only; no
mother-ship launches (initial states must be explicit, level_set or band); every
aircraft's neighbour set is every other aircraft within the sensing range.
"""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from comms.zenoh_link import ZenohConfig
from shoal.errors import ShoalError
from shoal.scenario import Backend, InitKind, Scenario


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _check(sc: Scenario) -> None:
    if sc.backend is not Backend.JSBSIM:
        raise ShoalError(f"{sc.source}: --mode sitl needs backend = 'jsbsim'")
    for g in sc.groups:
        if g.init.kind is InitKind.MOTHER_SHIP:
            raise ShoalError(f"{sc.source}: group {g.name!r}: mother-ship launches are not "
                             f"supported in SITL yet (use batch mode)")


def run_sitl(sc: Scenario, out_dir: str | Path, *, hosts: int = 2, tick_timeout_s: float = 30.0,
             progress=None, on_tick=None, router_endpoint: str | None = None,
             host_prefixes: list[list[str]] | None = None, realtime: bool = False) -> dict:
    """Run ``sc`` as K host processes in lockstep; returns the summary (also written).

    ``on_tick(k, processes)`` is called before each tick (tests use it to kill a host).
    ``router_endpoint``: where the launcher's Zenoh router listens (default a free port
    on 127.0.0.1); give an address the other machines reach to spread the hosts.
    ``realtime``: pace the ticks by the wall clock (tick k is released no earlier than
    k dt after the start; the barrier still holds, so a slow host slows the swarm down
    rather than being skipped). Default: lockstep as fast as the machine allows.
    ``host_prefixes``: per host, a command prefix to start it with (e.g. ``["ip",
    "netns", "exec", "ns_b"]`` or an ``ssh`` line); hosts then connect to the router.
    A host that dies is reported in ``summary['lost_hosts']``; the others fly on and
    every tick any host finished stays in the merged log.
    """
    from comms.lockstep import LockstepCoordinator
    from shoal import analysis
    from shoal.log import TableWriter, trajectory_schema

    _check(sc)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n = sc.n
    hosts = max(1, min(int(hosts), n))
    prefix = f"shoal/sitl{os.getpid()}"
    router = router_endpoint or f"tcp/127.0.0.1:{_free_port()}"
    names = [f"host{h}" for h in range(hosts)]
    groups = np.array_split(np.arange(n), hosts)
    n_ticks = int(round(sc.duration_s / sc.dt_s))
    procs: list[subprocess.Popen] = []
    lost_hosts: set[str] = set()
    wall0 = time.perf_counter()
    hub_cfg = ZenohConfig(prefix=prefix, mode="router", listen=(router,))
    with LockstepCoordinator(hub_cfg, names) as coord:
        try:
            for h, ids in enumerate(groups):
                spec = {"scenario": str(Path(sc.source).resolve()), "duration_s": sc.duration_s,
                        "gvf_law": sc.guidance.gvf_law.value, "ids": ids.tolist(), "name": names[h],
                        "router": router, "prefix": prefix, "out": str(out / f"host_{names[h]}.arrows")}
                pre = list(host_prefixes[h]) if host_prefixes and h < len(host_prefixes) else []
                procs.append(subprocess.Popen(pre + [sys.executable, "-m", "shoal.sitl", json.dumps(spec)],
                                              env=dict(os.environ, PYTHONPATH=os.getcwd())))
            missing = coord.wait_for_participants(120.0)
            if missing:
                raise ShoalError(f"SITL hosts did not come up: {sorted(missing)}")
            last_report = time.perf_counter()
            t_start = time.perf_counter()
            for k in range(n_ticks + 1):
                if realtime:
                    wait = t_start + k * sc.dt_s - time.perf_counter()
                    if wait > 0:
                        time.sleep(wait)  # the shell paces real time; nothing below it sleeps
                if on_tick is not None:
                    on_tick(k, procs)
                for p, name in zip(procs, names):
                    if p.poll() not in (None, 0) and name not in lost_hosts:
                        lost_hosts.add(name)
                res = coord.advance(k, k * sc.dt_s, timeout_s=tick_timeout_s)
                lost_hosts |= res.lost
                if res.late:
                    raise ShoalError(f"tick {k}: hosts {sorted(res.late)} did not answer in "
                                     f"{tick_timeout_s:g} s")
                if len(lost_hosts) == hosts:
                    raise ShoalError("every SITL host is gone")
                now = time.perf_counter()
                if progress is not None and now - last_report > 1.0:
                    progress(k * sc.dt_s, sc.duration_s, now - wall0)
                    last_report = now
            coord.stop()
            for p in procs:
                try:
                    p.wait(timeout=60)
                except subprocess.TimeoutExpired:
                    p.kill()
        finally:
            for p in procs:
                if p.poll() is None:
                    p.kill()
                    p.wait(timeout=10)
    wall = time.perf_counter() - wall0
    # merge the hosts' logs (every host logged every tick of its own aircraft)
    parts = [p for p in (read_stream_log(out / f"host_{nm}.arrows") for nm in names) if p is not None]
    if not parts:
        raise ShoalError("no SITL host wrote a log")
    cols = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    order = np.lexsort((cols["id"], cols["t"]))
    with TableWriter(out / "trajectory.parquet", trajectory_schema(True)) as w:
        w.append({k: v[order] for k, v in cols.items()})
    summary = {"scenario": sc.name, "source": sc.source, "mode": "sitl", "backend": sc.backend.value,
               "clock": "realtime" if realtime else "lockstep",
               "n": n, "hosts": hosts, "ticks": n_ticks, "wall_time_s": wall,
               "real_time_factor": sc.duration_s / wall, "lost_hosts": sorted(lost_hosts)}
    summary["rows"] = int(len(cols["t"]))
    if not lost_hosts:
        summary.update(analysis.summarize(out, sc))
    else:
        sys.stderr.write(f"shoal sitl: hosts lost during the run: {sorted(lost_hosts)}; "
                         f"their aircraft's log ends where they died\n")
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
    return summary


# ---------------------------------------------------------------------- host logs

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

def host_main(spec: dict) -> int:
    """One SITL host: fly ``spec['ids']`` on the lockstep clock until told to stop."""
    from aircraft.companion import Companion
    from aircraft.vehicle import Vehicle
    from comms.lockstep import STOP_TICK, LockstepParticipant
    from comms.neighbour_msg import NeighbourState
    from comms.neighbour_table import NeighbourTable
    from comms.zenoh_link import NeighbourLink
    from fdm.jsbsim_fleet import JsbsimFleet
    from guidance import GvfLaw
    from shoal import scenario
    from shoal.fleets import JsbsimAdapter
    from shoal.mavlink_loop import attach_guided, companion_config, telemetry_rates, vehicle_config
    from shoal.log import trajectory_schema
    from shoal.swarm import GuidanceCore, SwarmSpec, initial_states

    sc = scenario.load(spec["scenario"]).with_gvf_law(GvfLaw(spec["gvf_law"]))
    sc = sc.with_duration(spec["duration_s"])
    _check(sc)
    ids = np.asarray(spec["ids"], dtype=int)
    sspec = SwarmSpec.from_scenario(sc)
    core = GuidanceCore.from_scenario(sc, sspec)
    pos0, head0, _, _ = initial_states(sc, sspec, core.path)
    ac = sc.aircraft
    n = sspec.n
    fleet = JsbsimFleet(ac.origin_lat_deg, ac.origin_lon_deg, pos0[ids], head0[ids], sspec.speed[ids],
                        ac.altitude_m, bank_limit_rad=ac.bank_limit_rad, fdm_rate_hz=ac.fdm_rate_hz,
                        wind_enu_m_s=ac.wind_enu_m_s, origin_h_m=ac.origin_h_m,
                        controller_rate_hz=ac.controller_rate_hz)
    adapter = JsbsimAdapter(fleet, sspec.speed[ids], ac.bank_cmd_limit_rad, ac.wind_enu_m_s, sc.source)
    client = ZenohConfig(prefix=spec["prefix"], mode="client", connect=(spec["router"],))
    vehicles, comps, links, tables = [], [], [], []
    rates = telemetry_rates(min(50.0, 1.0 / sc.dt_s))
    writer = None
    part = None
    try:
        for local, aid in enumerate(ids):
            v = Vehicle(vehicle_config(ac, int(aid) + 1, float(sspec.speed[aid]), rates), fleet=fleet, index=local)
            c = Companion(companion_config(ac, v.address, int(aid) + 1, rates))
            vehicles.append(v)
            comps.append(c)
            attach_guided(c, v, 0.0, 50, f"aircraft {aid}")
            tables.append(NeighbourTable(int(aid)))
            links.append(NeighbourLink(client, int(aid), tables[-1]))
        writer = _StreamLog(spec["out"], trajectory_schema(True))
        part = LockstepParticipant(client, spec["name"])
        others = [set(range(n)) - {int(a)} for a in ids]
        omega_own = np.zeros(len(ids))
        group_name = np.asarray(sspec.group_names, dtype=object)[sspec.group]

        def own_states():
            out = []
            for c in comps:
                c.pump()
                v = c.view
                ve, vn = v.vel_enu_m_s[:2]
                out.append((v.pos_enu_m[0], v.pos_enu_m[1], v.pos_enu_m[2], math.atan2(vn, ve),
                            math.hypot(ve, vn), v.airspeed_m_s, v.bank_rad, v.lat_deg, v.lon_deg))
            return np.array(out, dtype=float)

        def publish(seq: int, t_s: float, st: np.ndarray) -> None:
            for j, (link, aid) in enumerate(zip(links, ids)):
                x, y, z, crs, gs, tas = st[j, :6]
                link.publish(NeighbourState(int(aid), int(sspec.group[aid]), seq, t_s, x, y, z, crs, gs,
                                            float(omega_own[j]), tas if math.isfinite(tas) else gs))

        st = own_states()
        publish(0, 0.0, st)
        late_ticks = 0
        last = -1
        dt = sc.dt_s
        while True:
            got = part.wait_tick(last, timeout_s=600.0)
            if got is None or got[0] == STOP_TICK:
                break
            k, t_s = got
            last = k
            # lockstep: every neighbour's state of tick k must be in before deciding. A
            # sample published before a subscriber's declaration reached the publisher is
            # not delivered, so while anyone waits our own tick-k states go out again
            # (receivers drop the duplicates)
            deadline = time.monotonic() + 20.0
            resend = time.monotonic() + 0.1
            while time.monotonic() < deadline:
                if all(all(o in tab.lost or ((s := tab.get(o)) is not None and s.seq >= k) for o in oth)
                       for tab, oth in zip(tables, others)):
                    break
                if time.monotonic() > resend:
                    publish(k, t_s, st)
                    resend = time.monotonic() + 0.1
                time.sleep(0.0005)
            else:
                late_ticks += 1
            omega = np.zeros(len(ids))
            u_safe = np.zeros(len(ids))
            w_ref = np.zeros(len(ids))
            n_con = np.zeros(len(ids), dtype=np.int32)
            for j, (aid, tab) in enumerate(zip(ids, tables)):
                pos = np.zeros((n, 2))
                crs = np.zeros(n)
                spd = np.ones(n)
                wl = np.zeros(n)
                act = np.zeros(n, dtype=bool)
                snap = tab.snapshot(now_s=t_s, at_seq=k)
                pos[snap.ids] = snap.pos_m
                crs[snap.ids] = np.arctan2(snap.vel_m_s[:, 1], snap.vel_m_s[:, 0])
                spd[snap.ids] = np.hypot(snap.vel_m_s[:, 0], snap.vel_m_s[:, 1])
                wl[snap.ids] = snap.omega_rad_s
                act[snap.ids] = True
                pos[aid] = st[j, :2]
                crs[aid], spd[aid] = st[j, 3], st[j, 4]
                wl[aid] = omega_own[j]
                act[aid] = True
                vel = spd[:, None] * np.stack((np.cos(crs), np.sin(crs)), -1)
                dec = core.decide(pos, vel, crs, spd, act, wl)
                omega[j], u_safe[j], w_ref[j] = dec.omega[aid], dec.u_safe[aid], dec.omega_ref[aid]
                n_con[j] = dec.n_active[aid]
            from fdm.base import FleetState

            fs = FleetState(pos_m=st[:, :2], course_rad=st[:, 3], ground_speed_m_s=st[:, 4],
                            turn_rate_rad_s=omega_own, airspeed_m_s=st[:, 5])
            bank = adapter.bank_for(omega, fs)
            writer.append({"t": np.full(len(ids), t_s), "id": ids.astype(np.int32),
                           "group": group_name[ids], "x": st[:, 0], "y": st[:, 1], "heading": st[:, 3],
                           "speed": st[:, 4], "omega": omega, "omega_ref": w_ref, "u_safe": u_safe,
                           "path_error": core.path.phi(st[:, :2]), "active": np.ones(len(ids), bool),
                           "n_constraints": n_con, "z": st[:, 2], "airspeed": st[:, 5], "bank": st[:, 6],
                           "bank_cmd": bank, "lat": st[:, 7], "lon": st[:, 8]})
            if k == int(round(sc.duration_s / dt)):
                part.done(k)
                continue
            for c, b in zip(comps, bank):
                c.set_bank(float(b))
                c.step(t_s - c.time_s)
            for v in vehicles:
                v.service(t_s)
            fleet.step(dt)
            for v in vehicles:
                v.publish(t_s + dt)
            omega_own = fleet.turn_rate_rad_s.copy()
            st = own_states()
            publish(k + 1, t_s + dt, st)
            part.done(k)
        if late_ticks:
            sys.stderr.write(f"shoal sitl {spec['name']}: {late_ticks} ticks decided without every "
                             f"neighbour's state (waited 20 s)\n")
        return 0
    finally:
        if writer is not None:
            writer.close()
        for obj in comps + vehicles + links:
            obj.close()
        if part is not None:
            part.close()
        fleet.close()


if __name__ == "__main__":
    sys.exit(host_main(json.loads(sys.argv[1])))
