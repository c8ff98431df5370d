"""Lockstep SITL cost for 10, 25 and 50 aircraft, all-to-all versus spatially keyed
neighbour exchange: real-time factor, CPU and memory per aircraft, neighbour-message
latency and deliveries per second, beside direct batch flight of the same swarm.

Scenario: the fw-mother-ship parameters with every aircraft flying from t = 0 (the
swarm of ``benchmarks/bench_jsbsim.py``), written to a temporary TOML so that the host
processes can load it.

What is measured (from ``summary.json['sitl']``, which the hosts fill):

* x real time: simulated seconds per wall second from tick 0 to the last tick (set-up,
  i.e. spawning the hosts, trimming JSBSim and the Zenoh handshakes, is reported apart);
* CPU: user + system seconds of every host process (``getrusage`` in each host) plus the
  launcher's (router, lockstep coordinator, mother ships), per aircraft per simulated
  second; memory: each host's peak RSS divided by its aircraft;
* latency: every neighbour state carries the sender's ``time.time_ns()`` at publish as a
  Zenoh attachment; the receiving link histograms delivery-callback time minus that
  (log bins, 1 % wide); median and p99 over every delivery of the run (all on one
  machine, so one clock);
* end to end (e2e): a neighbour's telemetry (its vehicle's position report, stamped as
  sent; loopback UDP) -> the bank target of the decision that uses that state, carried in
  the same attachment; in lockstep every decision of tick k + 1 waits for the last state
  of the tick, so this is bounded below by the hosts' step loop, not by the transport;
* deliveries: states handed to companions by their subscriptions, per wall second of
  the whole run and per published state (all-to-all: N - 1).

The load average is printed (and written with ``--doc``) beside the figures.

Run on demand: ``.venv/bin/python benchmarks/bench_sitl.py [--duration 20] [--hosts 2] [--doc]``
(``--doc`` writes docs/bench_sitl.md: run it on an otherwise idle machine).
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _doc  # noqa: E402

from shoal import batch  # noqa: E402
from shoal.sitl import run_sitl  # noqa: E402


def _toml(sc_doc_n: int, duration: float, path: Path) -> None:
    import numpy as np

    path.write_text(f"""
[scenario]
name = "bench-sitl-{sc_doc_n}"
backend = "jsbsim"
duration_s = {duration}
dt_s = 0.1
settle_s = {duration}
[aircraft]
altitude_m = 100.0
bank_limit_deg = 45.0
bank_cmd_margin_deg = 2.0
fdm_rate_hz = 120.0
controller_rate_hz = 40.0
r_margin_m = 6.0
[path]
kind = "ellipse"
a = 450.0
b = 280.0
rotation_rad = {-np.pi / 4}
[guidance]
ke = 1.0
kd = 1.0
sensing_range = 200.0
verlet_skin = 50.0
lg_guard = 5.0
[speeds]
linspace = [14.0, 26.0]
shuffle_seed = 2024
[[group]]
name = "swarm"
count = {sc_doc_n}
r = 12.0
d = 0.6
gamma = 7e-5
init = {{ kind = "band", level_min = -0.3, level_max = 1.5, seed = 3, clearance_r = 2.0 }}
""")


def main() -> None:
    from shoal import scenario

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 25, 50])
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--hosts", type=int, default=2)
    ap.add_argument("--exchanges", nargs="+", default=["all", "spatial"])
    ap.add_argument("--doc", action="store_true", help="write docs/bench_sitl.md")
    ap.add_argument("--skip-batch", action="store_true", help="do not fly the batch baseline")
    ap.add_argument("-v", "--verbose", action="store_true", help="also print where the hosts spent their time")
    args = ap.parse_args()
    load0 = _doc.load()
    print(load0, flush=True)
    rows = []
    print(f"{'N':>4} {'exchange':>8} {'batch xRT':>9} {'SITL xRT':>8} {'setup s':>7} "
          f"{'CPU s/ac/sim s':>14} {'RSS MB/ac':>9} {'deliv/s':>8} {'per msg':>7} "
          f"{'lat med ms':>10} {'p99 ms':>7} {'fetches':>7} {'late':>4} {'e2e med':>7} {'e2e p99':>7}", flush=True)
    if not args.skip_batch:  # compile the guidance kernels here, not in the first size's timed batch run
        with tempfile.TemporaryDirectory() as tmp:
            _toml(args.sizes[0], 1.0, Path(tmp) / "s.toml")
            batch.run(scenario.load(Path(tmp) / "s.toml"), Path(tmp) / "warm")
    for n in args.sizes:
        with tempfile.TemporaryDirectory() as tmp:
            p = Path(tmp) / "s.toml"
            _toml(n, args.duration, p)
            sc = scenario.load(p)
            t0 = time.perf_counter()
            if args.skip_batch:
                rt_batch = float("nan")
            else:
                batch.run(sc, Path(tmp) / "batch")
                rt_batch = args.duration / (time.perf_counter() - t0)
            for ex in args.exchanges:
                me0 = resource.getrusage(resource.RUSAGE_SELF)
                s = run_sitl(sc, Path(tmp) / f"sitl_{ex}", hosts=args.hosts, exchange=ex)
                me1 = resource.getrusage(resource.RUSAGE_SELF)
                st = s["sitl"]
                cpu = sum(h["cpu_s"] for h in st["hosts"]) + (me1.ru_utime - me0.ru_utime) + (
                    me1.ru_stime - me0.ru_stime)
                rss = max(h["max_rss_mb"] / max(h["aircraft"], 1) for h in st["hosts"])
                print(f"{n:4d} {ex:>8} {rt_batch:9.1f} {s['flight_real_time_factor']:8.2f} {s['setup_s']:7.1f} "
                      f"{cpu / n / args.duration:14.4f} {rss:9.1f} {st['deliveries_per_s']:8.0f} "
                      f"{st['deliveries_per_message']:7.1f} {st['latency_median_ms']:10.2f} "
                      f"{st['latency_p99_ms']:7.1f} {st['fetch_requests']:7d} {st['late_ticks']:4d} "
                      f"{st['e2e_median_ms']:7.1f} {st['e2e_p99_ms']:7.1f}", flush=True)
                rows.append((n, ex, rt_batch, s, st, cpu, rss, _doc.load()))
                if args.verbose:
                    print("     time in (s):", [h["time_in"] for h in st["hosts"]], flush=True)
                print("     " + rows[-1][-1], flush=True)
    if args.doc:
        body = [f"Lockstep SITL, {args.hosts} host processes, {args.duration:g} s simulated, the fw-mother-ship "
                "parameters with every aircraft flying from t = 0; batch = the same swarm in the batch runner. "
                "Zenoh = publish -> the receiving table; e2e = a neighbour's telemetry -> the bank target of the "
                "decision using it (wall clock, one machine). Target (issue 18): 50 aircraft at >= 2x real time "
                "on an otherwise idle machine.", "",
                "| N | exchange | batch x real time | SITL x real time | set-up s | CPU s/aircraft/sim s | "
                "RSS MB/aircraft | deliveries/s | per message | Zenoh p50 ms | Zenoh p99 ms | e2e p50 ms | "
                "e2e p99 ms | fetches | late ticks | load |",
                "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for n, ex, rtb, s, st, cpu, rss, ld in rows:
            body.append(f"| {n} | {ex} | {rtb:.1f} | {s['flight_real_time_factor']:.2f} | {s['setup_s']:.1f} | "
                        f"{cpu / n / args.duration:.4f} | {rss:.1f} | {st['deliveries_per_s']:.0f} | "
                        f"{st['deliveries_per_message']:.1f} | {st['latency_median_ms']:.2f} | "
                        f"{st['latency_p99_ms']:.1f} | {st['e2e_median_ms']:.1f} | {st['e2e_p99_ms']:.1f} | "
                        f"{st['fetch_requests']} | {st['late_ticks']} | {ld} |")
        _doc.write_doc(Path(__file__).resolve().parent.parent / "docs" / "bench_sitl.md",
                       "Lockstep SITL: real-time factor and neighbour latency", body, load0)


if __name__ == "__main__":
    main()
