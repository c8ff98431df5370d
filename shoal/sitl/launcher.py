"""The SITL launcher (:func:`run_sitl`): the Zenoh router and lockstep coordinator, the host
processes, the mother ships, the merged log and summary; and the key store of a secured run.

Part of :mod:`shoal.sitl` (its package docstring describes the processes and the protocol).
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

from comms.lockstep import LockstepCoordinator, LockstepError
from comms.zenoh_acl import secured_router
from comms.zenoh_link import LAT_BINS, ZenohConfig, latency_quantile
from shoal import analysis, resources
from shoal.errors import ShoalError
from shoal.keys import KeyMaterialError, aircraft_name, create_keys, open_keys
from shoal.log import TableWriter, inactive_nulls, trajectory_schema
from shoal.outdir import write_json
from shoal.scenario import Scenario
from shoal.sitl.plan import TickPlan, check_scenario, decode_states, encode_plan
from shoal.sitl.streamlog import read_stream_log
from shoal.swarm import initial_states, spec_from_scenario

EXCHANGES = ("all", "spatial")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]



# ---------------------------------------------------------------------- launcher

def _sitl_keys(out: Path, n: int, keys: Path | None, router_endpoint: str | None):
    """The key store of a secured SITL run: ``keys`` (checked), else OUT/keys (made now, or
    the one an earlier run into ``out`` made, if it holds every identity needed). The
    router's host goes into the certificates' names when it is not loopback."""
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
    if sc.aircraft is not None and sc.aircraft.vertical is not None:
        raise ShoalError(f"{sc.source}: [aircraft.vertical] is flown in batch mode only for now (the SITL "
                         f"companions have no altitude command path yet)")

    check_scenario(sc)
    if not (isinstance(tick_timeout_s, (int, float)) and 0.1 <= tick_timeout_s <= 3600.0):
        raise ShoalError(f"tick timeout must be 0.1..3600 s, got {tick_timeout_s!r}")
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
                    for s in decode_states(rep):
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
    tot = {"exchange": exchange, "cell_m": cell_m, "hosts_reporting": 0, "deliveries": 0,
           "fetch_requests": 0, "fetched_states": 0, "late_ticks": 0, "stale_telemetry": 0,
           "published": 0, "dropped": {}, "mavlink_signed_rx": 0, "mavlink_unsigned_refused": 0}
    hist = [0] * LAT_BINS
    e2e = [0] * LAT_BINS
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
        for b, c in st.get("e2e_hist", {}).items():
            e2e[int(b)] += int(c)
    tot["deliveries_per_s"] = tot["deliveries"] / wall_s if wall_s > 0 else math.nan
    tot["deliveries_per_message"] = tot["deliveries"] / tot["published"] if tot["published"] else math.nan
    tot["latency_samples"] = int(sum(hist))
    tot["latency_median_ms"] = 1e3 * latency_quantile(hist, 0.5)
    tot["latency_p99_ms"] = 1e3 * latency_quantile(hist, 0.99)
    # end to end: a neighbour's telemetry in -> the bank target of the decision that used it
    tot["e2e_samples"] = int(sum(e2e))
    tot["e2e_median_ms"] = 1e3 * latency_quantile(e2e, 0.5)
    tot["e2e_p99_ms"] = 1e3 * latency_quantile(e2e, 0.99)
    return tot

