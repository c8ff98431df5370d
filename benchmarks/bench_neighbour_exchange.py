"""Zenoh neighbour exchange: deliveries per second and latency, all-to-all versus
spatially keyed, with real Zenoh sessions on loopback (one per companion).

N companions (10, 25, 50) sit on the fixed-wing mother-ship ellipse (900 m x 560 m,
evenly spaced) and each publishes its 48-byte state at ``--rate`` Hz for ``--seconds``
of wall time. All-to-all: every companion subscribes to every state. Spatially keyed:
200 m cells (the sensing range), each companion subscribes to the 3 x 3 cells around it.
Reported per design: deliveries/s (states accepted into tables), deliveries per
published message, and publish-to-table latency (median, p99).

This measures the transport alone, in one process; ``benchmarks/bench_sitl.py``
measures the same inside lockstep SITL (separate host processes). Run on demand:
``.venv/bin/python benchmarks/bench_neighbour_exchange.py [--seconds 5]``.
"""

from __future__ import annotations

import argparse
import socket
import time

import numpy as np

from comms.neighbour_msg import NeighbourState
from comms.neighbour_table import NeighbourTable
from comms.zenoh_link import NeighbourLink, ZenohConfig
from guidance.paths import Ellipse


class TimedTable(NeighbourTable):
    """A table that also records receive time minus the state's (monotonic) time."""

    def __init__(self, own_id: int) -> None:
        super().__init__(own_id)
        self.latency: list[float] = []

    def put(self, s, recv_s):
        ok = super().put(s, recv_s)
        if ok:
            self.latency.append(recv_s - s.t_s)
        return ok


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run(n: int, cell_m: float | None, seconds: float, rate_hz: float) -> dict:
    path = Ellipse(450.0, 280.0, rotation=-np.pi / 4)
    pos = path.point_at(np.linspace(0, 2 * np.pi, n, endpoint=False))
    port = _port()
    prefix = f"shoal/bench{n}{'c' if cell_m else 'a'}"
    tables = [TimedTable(i) for i in range(n)]
    links = []
    try:
        for i in range(n):
            cfg = ZenohConfig(prefix=prefix, mode="router" if i == 0 else "client",
                              listen=(f"tcp/127.0.0.1:{port}",) if i == 0 else (),
                              connect=() if i == 0 else (f"tcp/127.0.0.1:{port}",))
            links.append(NeighbourLink(cfg, i, tables[i], cell_m=cell_m))
        time.sleep(1.0)  # let the sessions and subscriptions settle before measuring
        for t in tables:
            t.latency.clear()
        base = [t.accepted for t in tables]
        seq = 0
        t0 = time.monotonic()
        next_t = t0
        published = 0
        while time.monotonic() - t0 < seconds:
            seq += 1
            now = time.monotonic()
            for i, link in enumerate(links):
                link.publish(NeighbourState(i, 0, seq, now, float(pos[i, 0]), float(pos[i, 1]), 100.0,
                                            0.0, 20.0, 0.0, 20.0))
            published += n
            next_t += 1.0 / rate_hz
            time.sleep(max(0.0, next_t - time.monotonic()))
        time.sleep(0.5)  # drain
        wall = time.monotonic() - t0 - 0.5
        got = sum(t.accepted - b for t, b in zip(tables, base))
        lat = np.concatenate([np.asarray(t.latency) for t in tables]) if got else np.array([np.nan])
        return {"n": n, "design": "spatial" if cell_m else "all-to-all", "deliveries_per_s": got / wall,
                "per_message": got / max(published, 1), "latency_median_ms": 1e3 * float(np.median(lat)),
                "latency_p99_ms": 1e3 * float(np.percentile(lat, 99))}
    finally:
        for link in links:
            link.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 25, 50])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--rate", type=float, default=10.0)
    args = ap.parse_args()
    print(f"{'N':>4} {'design':>11} {'deliveries/s':>13} {'per message':>12} {'latency median':>15} {'p99':>9}")
    for n in args.sizes:
        for cell in (None, 200.0):
            r = run(n, cell, args.seconds, args.rate)
            print(f"{r['n']:4d} {r['design']:>11} {r['deliveries_per_s']:13.0f} {r['per_message']:12.1f} "
                  f"{r['latency_median_ms']:12.2f} ms {r['latency_p99_ms']:6.2f} ms", flush=True)


if __name__ == "__main__":
    main()
