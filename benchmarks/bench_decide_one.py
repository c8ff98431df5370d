"""One companion's decision: the compiled call against the array path it replaced, in one run.

A SITL host or ``shoal fly`` decides for one aircraft at a time from the neighbour states it
holds. Since session 15 the usual case (an ellipse, still air, every pair overtaking, no
U-turn guard: ``GuidanceCore.single_fast``) is one compiled call; the array path
(``GuidanceCore.decide_one``: N-sized arrays, ``decide_pairs``, ``swarm_law_pairs``) still
serves every other case. Both are timed here on the same inputs, interleaved:

* ``decide_companion`` (SITL hosts, bench_fly_exchange): M neighbour states held
  (:class:`comms.neighbour_msg.NeighbourState`), those within sensing range used;
* ``decide_from_pairs`` (``shoal fly``): a :class:`shoal.exchange.PairSet` of the neighbours
  in range, already brought to the decision's time.

The scenario is fw_mother_ship (50 aircraft, lead 0.3 s); the own aircraft at the path, three
slower neighbours just ahead of it (constraints to solve) and the others spread over the
ellipse's band, some of them within the 200 m sensing range. The array path is the same core with ``single_fast`` off
(the code path every other guidance takes). Both give the same numbers, checked here on
every input before timing (tests/test_decide_single.py checks them on random encounters).

Run: ``.venv/bin/python benchmarks/bench_decide_one.py [--held 10 25 49] [--repeats 2000] [--doc]``
(a few seconds; ``--doc`` writes docs/bench_decide_one.md).
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(ROOT))
import _doc  # noqa: E402


def _inputs(core, sp, held: int, seed: int):
    """Own state at the path and ``held`` neighbour states around the band (f32 as on the wire)."""
    from comms.neighbour_msg import NeighbourState
    from shoal.sitl import OwnState

    rng = np.random.default_rng(seed)
    ang = rng.uniform(0.0, 2.0 * np.pi, held + 1)
    ang[0] = 0.3
    a, b = 300.0, 150.0  # about the fw_mother_ship ellipse's size; a tenth of the band in range
    r = rng.uniform(0.9, 1.1, held + 1)
    x, y = a * r * np.cos(ang), b * r * np.sin(ang)
    crs = ang + np.pi / 2 + rng.normal(0.0, 0.2, held + 1)
    # three of them just ahead, slower, in the own aircraft's way: constraints to solve
    for k, dist in enumerate((25.0, 40.0, 60.0), start=1):
        if k <= held:
            x[k] = x[0] + dist * np.cos(crs[0]) + rng.normal(0.0, 3.0)
            y[k] = y[0] + dist * np.sin(crs[0]) + rng.normal(0.0, 3.0)
            crs[k] = crs[0] + rng.normal(0.0, 0.1)
    f = lambda v: float(np.float32(v))  # noqa: E731
    ids = rng.permutation(np.arange(1, sp.n))[:held]
    speed = lambda k, j: 12.0 if k < 3 else float(sp.airspeed_m_s[j])  # noqa: E731
    nb = [NeighbourState(int(j), int(sp.group[j]), 1, 0.0, f(x[k + 1]), f(y[k + 1]), 100.0, f(crs[k + 1]),
                         f(speed(k, j)), f(rng.uniform(-0.1, 0.1)), f(speed(k, j))) for k, j in enumerate(ids)]
    own = OwnState(float(x[0]), float(y[0]), 100.0, float(crs[0]), 22.0, 22.0, 0.0, 0.0, 0.0, 0.02)
    return own, nb


def _pairs(core, sp, own, nb):
    """The PairSet ``shoal fly`` hands decide_from_pairs: the neighbours within range."""
    from shoal.exchange import PairSet

    keep = [s for s in nb if (s.x_m - own.x) ** 2 + (s.y_m - own.y) ** 2 <= core.neighbours.radius2]
    m = len(keep)
    c = np.array([s.course_rad for s in keep])
    v = np.array([s.ground_speed_m_s for s in keep])
    return PairSet(i=np.zeros(m, np.int64), j=np.array([s.aircraft_id for s in keep], np.int64),
                   pos=np.array([(s.x_m, s.y_m) for s in keep]).reshape(m, 2),
                   vel=(v[:, None] * np.stack((np.cos(c), np.sin(c)), -1)).reshape(m, 2),
                   omega=np.array([s.omega_rad_s for s in keep]), known=np.ones(m, bool),
                   r_c3bf_m=np.full(m, sp.r_c3bf_m[0]), age=np.zeros(m), lost=np.zeros(m, bool))


def _time(fn, repeats: int) -> float:
    """Best of 5 batches, us per call."""
    best = float("inf")
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(repeats):
            fn()
        best = min(best, (time.perf_counter() - t0) / repeats)
    return best * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--held", type=int, nargs="+", default=[10, 25, 49], help="neighbour states held")
    ap.add_argument("--repeats", type=int, default=2000, help="calls per timed batch")
    ap.add_argument("--doc", action="store_true", help="write docs/bench_decide_one.md")
    args = ap.parse_args()
    from shoal import scenario
    from shoal.sitl import decide_companion, decide_from_pairs
    from shoal.swarm import core_from_scenario, spec_from_scenario

    sc = scenario.load(ROOT / "scenarios" / "fw_mother_ship.toml")
    sp = spec_from_scenario(sc)
    fast = core_from_scenario(sc, sp)
    assert fast.single_fast
    slow = copy.copy(fast)
    slow.single_fast = False  # the array path, as every other guidance takes it
    load0 = _doc.load()
    print(load0, flush=True)
    rows = []
    for held in args.held:
        own, nb = _inputs(fast, sp, held, seed=held)
        ps = _pairs(fast, sp, own, nb)
        a, b = decide_companion(fast, 0, own, nb), decide_companion(slow, 0, own, nb)
        if a != b or decide_from_pairs(fast, 0, own, ps) != decide_from_pairs(slow, 0, own, ps):
            raise SystemExit(f"held {held}: the two paths disagree: {a} / {b}")
        t = {name: _time(fn, args.repeats) for name, fn in (
            ("companion_array", lambda: decide_companion(slow, 0, own, nb)),
            ("companion_compiled", lambda: decide_companion(fast, 0, own, nb)),
            ("pairs_array", lambda: decide_from_pairs(slow, 0, own, ps)),
            ("pairs_compiled", lambda: decide_from_pairs(fast, 0, own, ps)))}
        r = {"held": held, "in_range": len(ps.j), "active": a.n_constraints, **{k: round(v, 1) for k, v in t.items()},
             "companion_ratio": round(t["companion_array"] / t["companion_compiled"], 1),
             "pairs_ratio": round(t["pairs_array"] / t["pairs_compiled"], 1)}
        rows.append(r)
        print(json.dumps(r), flush=True)
    lines = ["| states held | in range | active constraints | decide_companion: array / compiled us | ratio | "
             "decide_from_pairs: array / compiled us | ratio |", "|---|---|---|---|---|---|---|"]
    lines += [f"| {r['held']} | {r['in_range']} | {r['active']} | {r['companion_array']} / "
              f"{r['companion_compiled']} | **{r['companion_ratio']}x** | {r['pairs_array']} / "
              f"{r['pairs_compiled']} | **{r['pairs_ratio']}x** |" for r in rows]
    print("\n".join(lines))
    if args.doc:
        body = ["One companion's decision for fw_mother_ship (50 aircraft): the compiled call "
                "(`GuidanceCore.decide_states` / `decide_single`) against the array path "
                "(`GuidanceCore.decide_one`) on the same inputs, interleaved in one run; best of 5 batches of "
                f"{args.repeats} calls, us per decision. Both gave the same numbers on every input before timing. "
                "See the script's docstring for the inputs.", "", *lines]
        _doc.write_doc(ROOT / "docs" / "bench_decide_one.md", "Benchmark: one companion's decision, compiled "
                       "against arrays", body, load0)


if __name__ == "__main__":
    main()
