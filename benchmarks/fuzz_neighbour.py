"""Fuzz the neighbour table: hostile payloads must be dropped and counted, never raised.

1,000,000 payloads (``--count``) each fed to three tables configured as ``shoal fly``
(UTC window, roster, parked on the ground), a SITL host (2 s window, no parked speed
check) and the default (no roster, no window), with the sender id a Zenoh key would give (mostly the payload's
own, sometimes another). The payloads, in equal thirds:

* random bytes: random lengths 0..100, and 48-byte ones starting with the magic and
  version (so they reach the field checks);
* mutated valid payloads: 1-4 random bytes replaced, a bit flipped, truncated or
  extended, two payloads spliced;
* hostile values: NaN, +-inf, +-1e30, the f32/f64 extremes in every field; ids outside
  the roster; times far in the future and past; parked states with speed; sequence
  numbers that jump by up to 2^32; positions that jump kilometres.

Meanwhile a genuine aircraft (id 1) sends its steady 20 Hz track, one state in every
100 payloads. Reported: unexpected exceptions (must be 0), rejects by reason, accepted
states, how many of the genuine states each table took, whether any table ever held a
non-finite or out-of-roster state or grew past its bound, and the rate. Run on demand::

    .venv/bin/python benchmarks/fuzz_neighbour.py [--count 1000000] [--seed 1] [--doc FILE]
"""

from __future__ import annotations

import argparse
import math
import random
import sys
import time
import traceback
from collections import Counter
from pathlib import Path


sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks._doc import load, write_doc  # noqa: E402
from comms.neighbour_msg import _FMT, NeighbourState, to_wire  # noqa: E402
from comms.neighbour_table import NeighbourTable, Plausibility  # noqa: E402

N_ROSTER = 10
T0 = 1.8e9  # UTC-like time base of the fly table, s
HOSTILE = [math.nan, math.inf, -math.inf, 1e30, -1e30, 3.4028235e38, -3.4028235e38, 1.7976931348623157e308,
           -0.0, 5e-324, 1e6 + 1.0, 250.0, -1.0, 1e5]


def _tables() -> dict[str, NeighbourTable]:
    roster = frozenset(range(N_ROSTER))
    return {
        "fly": NeighbourTable(0, plausibility=Plausibility(roster=roster, time_window_s=10.0,
                                                           parked_max_speed_m_s=3.0, max_seq_rate_hz=100.0)),
        "sitl": NeighbourTable(0, plausibility=Plausibility(roster=roster, time_window_s=2.0, max_seq_rate_hz=100.0)),
        "default": NeighbourTable(0),
    }


def _genuine(k: int, base_t: float) -> bytes:
    t = base_t + 0.05 * k
    a = (0.05 * k * 20.0 / 300.0) % (2 * math.pi)  # a circle of 300 m at 20 m/s
    return to_wire(NeighbourState(1, 0, k, t, 300.0 * math.cos(a), 300.0 * math.sin(a), 100.0, (a + math.pi / 2) % (2 * math.pi),
                                  20.0, 20.0 / 300.0, 20.0))


def _hostile(rng: random.Random, now: float) -> bytes:
    vals = [b"SH", 1, rng.randrange(4), rng.randrange(0, N_ROSTER + 3), 0,
            rng.randrange(0, 2**32), now + float(rng.gauss(0, 1)), float(rng.gauss(0, 300)),
            float(rng.gauss(0, 300)), 100.0, float(rng.uniform(-3, 3)), 20.0, 0.0, 20.0]
    kind = rng.randrange(0, 6)
    if kind == 0:  # a non-finite / extreme value in one float field
        vals[rng.randrange(6, 14)] = HOSTILE[rng.randrange(0, len(HOSTILE))]
    elif kind == 1:  # far from now
        vals[6] = now + rng.choice((-1.0, 1.0)) * 10.0 ** float(rng.uniform(0.5, 9))
    elif kind == 2:  # parked and moving
        vals[2] |= 2
        vals[11] = vals[13] = float(rng.uniform(0, 60))
    elif kind == 3:  # a forged aircraft 1 with a jump in seq or position
        vals[3] = 1
        vals[5] = rng.randrange(0, 2**32)
        vals[7] = float(rng.uniform(-5e5, 5e5))
    elif kind == 4:  # an id the roster does not know
        vals[3] = rng.randrange(N_ROSTER, 65536)
    else:  # flag bits
        vals[2] = rng.randrange(0, 256)
    vals[7:] = [_f32(v) for v in vals[7:]]
    return _FMT.pack(*vals)


def _f32(v: float) -> float:
    """An f64 extreme in an f32 field goes on the wire as infinity (as a cast would)."""
    return math.copysign(math.inf, v) if math.isfinite(v) and abs(v) > 3.4028235e38 else v


def _mutated(rng: random.Random, now: float) -> bytes:
    st = NeighbourState(rng.randrange(1, N_ROSTER), 0, rng.randrange(0, 1000), now, float(rng.gauss(0, 300)),
                        float(rng.gauss(0, 300)), 100.0, 0.5, 20.0, 0.01, 20.0)
    b = bytearray(to_wire(st))
    kind = rng.randrange(0, 5)
    if kind == 0:
        for _ in range(rng.randrange(1, 5)):
            b[rng.randrange(0, len(b))] = rng.randrange(0, 256)
    elif kind == 1:
        i = rng.randrange(0, len(b) * 8)
        b[i // 8] ^= 1 << (i % 8)
    elif kind == 2:
        b = b[:rng.randrange(0, len(b))]
    elif kind == 3:
        b += rng.randbytes(rng.randrange(1, 20))
    else:
        c = to_wire(NeighbourState(2, 0, 7, now, 1.0, 2.0, 3.0, 0.0, 20.0, 0.0, 20.0))
        cut = rng.randrange(1, len(b))
        b = b[:cut] + c[cut:]
    return bytes(b)


def _random(rng: random.Random) -> bytes:
    if rng.random() < 0.5:
        return rng.randbytes(rng.randrange(0, 101))
    return b"SH\x01" + rng.randbytes(45)


def run(count: int, seed: int) -> dict:
    rng = random.Random(seed)
    tables = _tables()
    unexpected: Counter[str] = Counter()
    first_tb: str | None = None
    genuine_sent = 0
    genuine_taken = Counter()
    bound_broken = Counter()
    bad_held = Counter()
    t_start, cpu_start = time.perf_counter(), time.process_time()
    gk = 0
    for i in range(count):
        now = T0 + 0.05 * (i // 100)  # time advances 0.05 s per 100 payloads (the genuine track's rate)
        genuine = i % 100 == 0
        if genuine:
            payload, sender = _genuine(gk, T0), 1
        else:
            third = i % 3
            payload = (_random(rng) if third == 0 else _mutated(rng, now) if third == 1 else _hostile(rng, now))
            # the id a Zenoh key would name: mostly the payload's own, sometimes another
            sender = (payload[4] | payload[5] << 8) if len(payload) >= 6 and rng.random() < 0.9 \
                else rng.randrange(0, N_ROSTER + 2)
        for name, tab in tables.items():
            try:
                took = tab.feed(payload, now, sender=sender)
                if genuine and took:
                    genuine_taken[name] += 1
            except Exception:  # the measure: there must be none
                unexpected[name] += 1
                if first_tb is None:
                    first_tb = traceback.format_exc()
        if genuine:
            genuine_sent += 1
            gk += 1
        if i % 50_000 == 0:
            for name, tab in tables.items():
                held = [tab.get(a) for a in tab.known_ids()]
                if len(held) > tab.plausibility.capacity:
                    bound_broken[name] += 1
                for s in held:
                    fin = all(math.isfinite(v) for v in (s.t_s, s.x_m, s.y_m, s.z_m, s.course_rad,
                                                         s.ground_speed_m_s, s.omega_rad_s, s.airspeed_m_s))
                    roster = tab.plausibility.roster
                    if not fin or (roster is not None and s.aircraft_id not in roster):
                        bad_held[name] += 1
    wall, cpu = time.perf_counter() - t_start, time.process_time() - cpu_start
    return {"count": count, "seed": seed, "wall_s": wall, "cpu_s": cpu, "rate_per_cpu_s": count * len(tables) / cpu,
            "unexpected": dict(unexpected), "traceback": first_tb, "genuine_sent": genuine_sent,
            "genuine_taken": dict(genuine_taken), "bound_broken": dict(bound_broken), "bad_held": dict(bad_held),
            "tables": {n: {"accepted": t.accepted, "resyncs": t.resyncs, "held": len(t.known_ids()),
                           "dropped": dict(sorted(t.dropped.items()))} for n, t in tables.items()}}


def report(r: dict) -> list[str]:
    lines = [f"{r['count']:,} payloads (seed {r['seed']}) into each of {len(r['tables'])} tables: "
             f"{sum(r['unexpected'].values())} unexpected exceptions, "
             f"{r['rate_per_cpu_s']:,.0f} feeds per CPU second ({r['cpu_s']:.1f} s CPU, {r['wall_s']:.1f} s wall, "
             f"generating the payloads included).", "",
             "| table | accepted | genuine taken | resyncs | held | non-finite / off-roster held | rejects by reason |",
             "|---|---|---|---|---|---|---|"]
    for name, t in r["tables"].items():
        why = ", ".join(f"{k} {v:,}" for k, v in sorted(t["dropped"].items(), key=lambda kv: -kv[1]))
        lines.append(f"| {name} | {t['accepted']:,} | {r['genuine_taken'].get(name, 0):,} / {r['genuine_sent']:,} "
                     f"| {t['resyncs']} | {t['held']} | {r['bad_held'].get(name, 0)} | {why} |")
    lines += ["", f"Bound exceeded: {sum(r['bound_broken'].values())} times (checked every 50,000 payloads); "
              f"unexpected exceptions by table: {r['unexpected'] or 'none'}. The genuine aircraft 1 sends one "
              f"state per 100 payloads; \"genuine taken\" counts those its table accepted as newest (the "
              f"default table has no time window, so forged states far in the future take its slot until "
              f"resync_s passes)."]
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--count", type=int, default=1_000_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--doc", type=Path, default=None, help="write the result as a markdown page")
    args = ap.parse_args(argv)
    at_start = load()
    r = run(args.count, args.seed)
    lines = report(r)
    print("\n".join(lines))
    if r["traceback"]:
        print("first unexpected exception:\n" + r["traceback"], file=sys.stderr)
    if args.doc is not None:
        write_doc(args.doc, "Neighbour payload fuzz", lines, at_start)
    return 1 if r["unexpected"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
