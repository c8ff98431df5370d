"""Real-time neighbour exchange of N companions (``shoal fly``'s path) on this machine:
end-to-end latency from one aircraft's autopilot telemetry to the bank target of a
neighbour's decision that first uses it, p50 / p99.

What is real and what is driven:

* real: one Zenoh client session per companion (:class:`comms.zenoh_link.NeighbourLink`,
  callback delivery as in ``shoal fly``), or with ``--sessions process`` one per process
  shared by its companions, subscriptions included (:class:`comms.zenoh_link.SessionHub`:
  what a host of several companions can do when unsecured), through a Zenoh router (a router-mode session in
  this process, loopback TCP, not secured: the TLS + ACL path is tested in tests/, not
  timed here), ``shoal fly``'s neighbour table and plausibility checks, the per-aircraft
  guidance decision (:func:`shoal.sitl.decide_companion`: GVF + C3BF over the neighbours
  in sensing range) and the turn-rate-to-bank conversion, in ``--procs`` processes;
* driven: the autopilots. 50 MAVLink vehicle processes plus 50 companion processes do
  not run on 2 cores in real time, so each companion's telemetry is a synthetic position
  report at ``--rate`` Hz (``shoal fly`` asks for GLOBAL_POSITION_INT at 20 Hz), each
  aircraft with its own phase, flying the mother-ship ellipse at its scenario airspeed.
  The state is published the moment its report is due (as ``shoal fly`` publishes on the
  arrival of a position report), stamped with that time (``time.time_ns``, carried in the
  Zenoh attachment); all processes share one clock.

Decisions (``--trigger``): ``own`` decides on each own position report only (``shoal fly
--decide-on own``: a neighbour's state waits for the receiver's next report, up to
1 / rate); ``arrival`` (``shoal fly``'s default) also decides as soon as a neighbour state
within sensing range arrives, with shoal fly's own rule (:class:`comms.arrivals.ArrivalTrigger`:
a state no decision has considered, at most ``--max-hz`` decisions a second per companion).
The process's decision loop waits on a condition the Zenoh callbacks notify, with the next
report or the cap's deadline as its timeout (no polling).

Exchange (``--exchanges``): ``all`` is ``shoal fly``'s default all-to-all subscription;
``spatial`` is ``shoal fly --exchange spatial``, the spatially keyed layout of
:mod:`comms.zenoh_link` (cells of the sensing range, 200 m in this scenario, the 3 x 3
cells around): it shows what the number of deliveries costs.

Reported: deliveries per second, publish-to-table latency (Zenoh), end to end (telemetry
-> first decision using that state -> its bank target, counted once per state and
receiver, neighbours within sensing range only), decisions per second, report lateness
(a report handled this long after it was due: a saturated machine), CPU per companion.

Each configuration runs ``--repeats`` times, the configurations interleaved within each
repeat so that they share the machine's conditions; the table gives every run and, per
configuration, the median and the worst e2e p99.

Run: ``.venv/bin/python benchmarks/bench_fly_exchange.py [--n 25 50] [--seconds 15] [--repeats 1] [--doc]``
(the default, 16 runs, takes about 8 minutes; ``--doc`` writes docs/bench_fly_exchange.md: run it
on an otherwise idle machine).
"""

from __future__ import annotations

import argparse
import itertools
import math
import multiprocessing as mp
import resource
import socket
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _doc  # noqa: E402
from bench_sitl import _toml  # noqa: E402

LAT_BINS_MS = 20.0  # the target: p99 below this


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(ids, n, endpoint, prefix, rate_hz, seconds, trigger, cell_m, max_hz, session, go, start_box, ready,
            out_q) -> None:
    from comms.arrivals import ArrivalTrigger
    from comms.neighbour_msg import NeighbourState
    from comms.neighbour_table import NeighbourTable, Plausibility
    from comms.zenoh_link import NeighbourLink, SessionHub, ZenohConfig, cell_of
    from guidance.fixedwing import bank_for_turn_rate
    from shoal import scenario
    from shoal.sitl import OwnState, decide_companion
    from shoal.sitl.host_aircraft import Arrivals
    from shoal.swarm import core_from_scenario, spec_from_scenario

    tmp = Path(tempfile.mkdtemp())
    _toml(n, seconds, tmp / "s.toml")
    sc = scenario.load(tmp / "s.toml")
    spec = spec_from_scenario(sc)
    core = core_from_scenario(sc, spec)
    rng_m = float(core.neighbours.radius)
    a_m, b_m, rot = 450.0, 280.0, -math.pi / 4  # the mother-ship ellipse of bench_sitl
    arrivals = Arrivals()
    cfg = ZenohConfig(prefix=prefix, mode="client", connect=(endpoint,))
    plaus = Plausibility(roster=frozenset(range(n)), time_window_s=10.0, parked_max_speed_m_s=3.0,
                         max_seq_rate_hz=5.0 * rate_hz)
    tables = {i: NeighbourTable(i, notify=arrivals, plausibility=plaus) for i in ids}
    speed = {i: float(spec.airspeed_m_s[i]) for i in ids}
    theta0 = {i: 2 * math.pi * i / n for i in ids}
    r_mean = 0.5 * (a_m + b_m)
    start_at = 0.0

    def state_of(i: int, t: float) -> OwnState:
        th = theta0[i] + speed[i] * (t - start_at) / r_mean
        ex, ey = a_m * math.cos(th), b_m * math.sin(th)
        vx, vy = -a_m * math.sin(th), b_m * math.cos(th)
        c, s = math.cos(rot), math.sin(rot)
        x, y = c * ex - s * ey, s * ex + c * ey
        crs = math.atan2(s * vx + c * vy, c * vx - s * vy)
        return OwnState(x, y, 100.0, crs, speed[i], speed[i], 0.0, 0.0, 0.0, 0.0)

    def cell0(i: int):
        if cell_m is None:
            return None
        o = state_of(i, start_at)
        return cell_of(float(np.float32(o.x)), float(np.float32(o.y)), cell_m)

    shared = SessionHub(cfg) if session == "process" else None  # the process's links share it
    links = {i: NeighbourLink(cfg, i, tables[i], clock=time.time, cell_m=cell_m, initial_cell=cell0(i), session=shared)
             for i in ids}
    for i in ids:
        missing = links[i].wait_for_peers(set(range(n)), 120.0)
        if missing:
            raise SystemExit(f"companion {i} never saw {sorted(missing)[:5]}")
    # compile the guidance kernels here (numba), not in the first timed decision
    warm = [NeighbourState(j, 0, 1, 0.0, 10.0 * j, 5.0, 100.0, 0.3, 20.0, 0.0, 20.0) for j in range(min(n, 4))]
    for j in range(min(n, 4)):
        decide_companion(core, j, OwnState(10.0 * j + 3.0, 0.0, 100.0, 0.2, 20.0, 20.0, 0.0, 0.0, 0.0, 0.0), warm)
    ready.put(len(ids))
    go.wait(300.0)
    start_at = start_box.value  # the same for every process (state_of's time origin)
    time.sleep(max(0.0, start_at - time.time()))
    period = 1.0 / rate_hz
    phase = {i: period * ((i * 0.618034) % 1.0) for i in ids}  # spread report times
    nxt = {i: start_at + phase[i] for i in ids}
    seq = dict.fromkeys(ids, 0)
    own_now: dict[int, OwnState] = {}
    used: dict[int, dict[int, int]] = {i: {} for i in ids}  # receiver -> sender -> last seq used
    trig = {i: ArrivalTrigger(rng_m, max_hz) for i in ids}  # shoal fly's rule, one per companion
    e2e_ns: list[int] = []
    late_s: list[float] = []
    decisions = 0

    def decide(i: int) -> None:
        nonlocal decisions
        own = own_now.get(i)
        if own is None:
            return
        tab = tables[i]
        version = tab.version
        nb = tab.latest()
        d = decide_companion(core, i, own, nb)
        bank_for_turn_rate(d.omega, max(own.speed, 1.0), float(sc.aircraft.bank_cmd_limit_rad),
                           float(sc.aircraft.turn_gain))
        t_bank = time.time_ns()  # the bank target exists
        trig[i].decided(time.monotonic(), version, nb)
        decisions += 1
        u = used[i]
        for s in nb:
            j = s.aircraft_id
            if u.get(j) == s.seq or (s.x_m - own.x) ** 2 + (s.y_m - own.y) ** 2 > rng_m * rng_m:
                continue
            u[j] = s.seq
            tel = links[i].telemetry_ns(j, s.seq)
            if tel is not None:
                e2e_ns.append(t_bank - tel)

    ru0 = resource.getrusage(resource.RUSAGE_SELF)
    end = start_at + seconds
    seen = arrivals.count
    cap_at = math.inf  # the earliest time (time.time) a capped arrival decision may be made
    while True:
        now = time.time()
        if now >= end:
            break
        due = min(min(nxt.values()), cap_at)
        if due > now:
            with arrivals:
                if trigger == "arrival":  # wake on a neighbour state, or at the next report
                    arrivals.wait_for(lambda: arrivals.count != seen, timeout=due - now)
                else:
                    arrivals.wait_for(lambda: False, timeout=due - now)  # the next report's time
                seen = arrivals.count
        now = time.time()
        for i in ids:
            if nxt[i] <= now:  # the autopilot's position report is in: publish at once, decide
                tel_ns = time.time_ns()
                late_s.append(now - nxt[i])
                o = own_now[i] = state_of(i, nxt[i])
                links[i].publish(NeighbourState(i, int(spec.group[i]), seq[i], tel_ns * 1e-9, o.x, o.y, o.z,
                                                o.course % (2 * math.pi), o.speed, 0.0, o.airspeed),
                                 telemetry_ns=tel_ns)
                seq[i] += 1
                nxt[i] += period
                decide(i)
        if trigger == "arrival":
            cap_at = math.inf
            for i in ids:
                o = own_now.get(i)
                if o is None or not trig[i].news(tables[i], o.x, o.y):
                    continue
                left = trig[i].wait_s(time.monotonic())
                if left <= 0.0:
                    decide(i)
                else:
                    cap_at = min(cap_at, time.time() + left)
    ru1 = resource.getrusage(resource.RUSAGE_SELF)
    hist = np.zeros(len(links[ids[0]].latency_hist), dtype=np.int64)
    for lk in links.values():
        hist += np.asarray(lk.latency_hist)
    out_q.put({"e2e_ns": e2e_ns, "late_s": late_s, "decisions": decisions, "hist": hist.tolist(),
               "deliveries": sum(lk.received for lk in links.values()),
               "published": sum(seq.values()),
               "dropped": sum(sum(t.dropped.values()) for t in tables.values()),
               "cpu_s": (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)})
    for lk in links.values():
        lk.close()
    if shared is not None:
        shared.close()


def run(n: int, procs: int, seconds: float, rate_hz: float, trigger: str, exchange: str = "all",
        max_hz: float = 100.0, session: str = "companion") -> dict:
    import zenoh

    from comms.zenoh_link import ZenohConfig, latency_quantile

    prefix = f"benchfly{_free_port()}"
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    router = zenoh.open(ZenohConfig(prefix=prefix, mode="router", listen=(endpoint,)).to_zenoh())
    ru0 = resource.getrusage(resource.RUSAGE_SELF)
    ctx = mp.get_context("spawn")
    ready, out_q = ctx.Queue(), ctx.Queue()
    groups = [list(g) for g in np.array_split(np.arange(n), procs) if len(g)]
    start_box = ctx.Value("d", 0.0)
    go = ctx.Event()
    ws = []
    try:
        for g in groups:
            p = ctx.Process(target=_worker, args=([int(i) for i in g], n, endpoint, prefix, rate_hz, seconds,
                                                  trigger, None if exchange == "all" else 200.0, max_hz, session, go,
                                                  start_box, ready, out_q), daemon=True)
            p.start()
            ws.append(p)
        for _ in groups:  # every companion has seen every other's token
            ready.get(timeout=240.0)
        start_box.value = time.time() + 1.0
        go.set()
        res = [out_q.get(timeout=seconds + 120.0) for _ in groups]
    finally:
        for p in ws:
            p.join(timeout=30.0)
            if p.is_alive():
                p.kill()
        ru1 = resource.getrusage(resource.RUSAGE_SELF)
        router.close()
    e2e = np.concatenate([np.asarray(r["e2e_ns"], dtype=float) for r in res]) * 1e-6
    late = np.concatenate([np.asarray(r["late_s"], dtype=float) for r in res]) * 1e3
    hist = np.sum([r["hist"] for r in res], axis=0)
    cpu = sum(r["cpu_s"] for r in res) + (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    return {"n": n, "procs": len(groups), "session": session, "trigger": trigger, "exchange": exchange,
            "rate_hz": rate_hz, "seconds": seconds,
            "deliveries_per_s": sum(r["deliveries"] for r in res) / seconds,
            "per_msg": sum(r["deliveries"] for r in res) / max(1, sum(r["published"] for r in res)),
            "deliv_p50_ms": 1e3 * latency_quantile(hist, 0.5), "deliv_p99_ms": 1e3 * latency_quantile(hist, 0.99),
            "e2e_p50_ms": float(np.percentile(e2e, 50)) if e2e.size else math.nan,
            "e2e_p99_ms": float(np.percentile(e2e, 99)) if e2e.size else math.nan,
            "e2e_samples": int(e2e.size),
            "decisions_per_s": sum(r["decisions"] for r in res) / seconds,
            "late_p99_ms": float(np.percentile(late, 99)) if late.size else math.nan,
            "dropped": sum(r["dropped"] for r in res),
            "cpu_per_companion": cpu / n / seconds}


HEAD = (f"{'N':>4} {'procs':>5} {'session':>9} {'exchange':>8} {'trigger':>8} {'deliv/s':>8} {'per msg':>7} {'deliv p50':>9} {'p99':>6} "
        f"{'e2e p50':>7} {'e2e p99':>7} {'decis/s':>7} {'late p99':>8} {'CPU/comp':>8} {'load 1 min':>10}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, nargs="+", default=[25, 50])
    ap.add_argument("--procs", type=int, nargs="+", default=[5])
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--rate", type=float, default=20.0, help="position reports per second per aircraft")
    ap.add_argument("--trigger", nargs="+", default=["own", "arrival"], choices=["own", "arrival"])
    ap.add_argument("--exchanges", nargs="+", default=["all", "spatial"], choices=["all", "spatial"],
                    help="all-to-all (shoal fly) or spatially keyed (200 m cells, the 3 x 3 around)")
    ap.add_argument("--max-hz", type=float, default=100.0,
                    help="arrival decisions: at most this many a second per companion (shoal fly's "
                         "--max-decision-hz, default 100)")
    ap.add_argument("--sessions", nargs="+", default=["companion", "process"], choices=["companion", "process"],
                    help="a Zenoh session per companion (as each shoal fly has) or one per process, shared "
                         "by its companions with one subscription per key (SessionHub: a sample crosses the "
                         "network and reaches Python once per process and key)")
    ap.add_argument("--repeats", type=int, default=1, help="runs of each configuration (default 1)")
    ap.add_argument("--doc", action="store_true", help="write docs/bench_fly_exchange.md")
    args = ap.parse_args()
    if args.repeats < 1:
        ap.error("--repeats must be at least 1")
    load0 = _doc.load()
    print(load0, flush=True)
    print(HEAD, flush=True)
    rows = []
    configs = list(dict.fromkeys(itertools.product(args.n, args.procs, args.exchanges, args.trigger, args.sessions)))
    for rep, (n, procs, ex, trig, ses) in itertools.product(range(args.repeats), configs):
        r = run(n, procs, args.seconds, args.rate, trig, ex, args.max_hz, ses)
        r["load"] = _doc.load()
        r["repeat"] = rep + 1
        r["config"] = (n, procs, ex, trig, ses)  # as asked (r["procs"] counts the non-empty groups)
        rows.append(r)
        print(f"{r['n']:4d} {r['procs']:5d} {ses:>9} {ex:>8} {trig:>8} {r['deliveries_per_s']:8.0f} {r['per_msg']:7.1f} "
              f"{r['deliv_p50_ms']:9.2f} {r['deliv_p99_ms']:6.1f} {r['e2e_p50_ms']:7.1f} "
              f"{r['e2e_p99_ms']:7.1f} {r['decisions_per_s']:7.0f} {r['late_p99_ms']:8.1f} "
              f"{r['cpu_per_companion']:8.3f} {r['load'].split()[2]:>10}", flush=True)
    if args.doc:
        body = ["N companions, each with its own Zenoh client session or sharing one per process, subscriptions included (SessionHub; the session column), through a router on loopback, "
                f"{args.rate:g} Hz synthetic position reports (driven: no MAVLink vehicles), real tables, "
                "plausibility checks and per-aircraft decisions; see the script's docstring for what is real "
                "and what is driven. e2e = a companion's position report -> the bank target of a neighbour's "
                "first decision using that state (neighbours within sensing range), wall clock, one machine.",
                "", "| N | processes | Zenoh session per | exchange | decides on | deliveries/s | per message | Zenoh p50 ms | Zenoh p99 ms | "
                "e2e p50 ms | e2e p99 ms | decisions/s | report late p99 ms | CPU s/companion/s | load |",
                "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            body.append(f"| {r['n']} | {r['procs']} | {r['session']} | {r['exchange']} | {r['trigger']} | {r['deliveries_per_s']:.0f} | "
                        f"{r['per_msg']:.1f} | {r['deliv_p50_ms']:.2f} | {r['deliv_p99_ms']:.1f} | "
                        f"{r['e2e_p50_ms']:.1f} | {r['e2e_p99_ms']:.1f} | {r['decisions_per_s']:.0f} | "
                        f"{r['late_p99_ms']:.1f} | {r['cpu_per_companion']:.3f} | {r['load']} |")
        body += ["", f"Per configuration, over its {args.repeats} run(s): e2e p99 median / worst (ms).", "",
                 "| N | processes | Zenoh session per | exchange | decides on | runs | e2e p99 median ms | e2e p99 worst ms |",
                 "|---|---|---|---|---|---|---|---|"]
        for cfg in configs:
            runs = [r for r in rows if r["config"] == cfg]
            p99 = [r["e2e_p99_ms"] for r in runs]
            n, _, ex, trig, ses = cfg
            body.append(f"| {n} | {runs[0]['procs']} | {ses} | {ex} | {trig} | {len(p99)} | "
                        f"{float(np.median(p99)):.1f} | {max(p99):.1f} |")
        body += ["", f"Target (issue 18): 50 companions, e2e p99 < {LAT_BINS_MS:g} ms on an otherwise idle machine."]
        _doc.write_doc(Path(__file__).resolve().parent.parent / "docs" / "bench_fly_exchange.md",
                       "Real-time neighbour exchange: telemetry to a neighbour's bank target", body, load0)


if __name__ == "__main__":
    main()
