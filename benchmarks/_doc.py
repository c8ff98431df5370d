"""Write measured figures into docs/ (the benchmarks, sweeps/seed_report.py): the table, with the
date, the machine, its load and the command. A page docs/results.md collects is collected
again (benchmarks/results.py)."""

from __future__ import annotations

import os
import platform
import shlex
import sys
import time
from datetime import datetime, timezone
from pathlib import Path


def machine() -> str:
    """'host: CPU model, N cores, Python x.y.z'."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{platform.node() or 'this machine'}: {cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"


def load() -> str:
    try:
        return "load average " + " / ".join(f"{x:.1f}" for x in os.getloadavg()) + " (1 / 5 / 15 min)"
    except OSError:
        return "load average unknown"


def _spin(n: int) -> None:
    x = 0
    for i in range(n):
        x += i * i


def _timed_spins(n: int, procs: int) -> float:
    """Wall seconds for ``procs`` processes each running ``_spin(n)`` at once."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    ps = [ctx.Process(target=_spin, args=(n,)) for _ in range(procs)]
    t0 = time.perf_counter()
    for p in ps:
        p.start()
    for p in ps:
        p.join()
    return time.perf_counter() - t0


def cores_now(n: int = 2_000_000) -> str:
    """How many cores the machine gives a CPU-bound loop now: one process's time over that
    of one process per core at once, times the core count (best of 3 each, about 1 s in all).
    On a shared or virtual machine it can be well below the core count (a neighbour on the
    same physical cores), and then every multi-process figure beside it is capped by it.

    Also how fast one core runs that loop (millions of iterations per second, the process's
    start included): a virtual machine's cores can run a third slower at one hour than at
    another, and this is the figure to compare two pages by."""
    k = os.cpu_count() or 1
    if sys.platform != "linux":
        return f"{k} cores (not measured)"
    one = min(_timed_spins(n, 1) for _ in range(3))
    many = min(_timed_spins(n, k) for _ in range(3))
    return (f"{k * one / many:.2f} of {k} cores given to a CPU-bound loop in {k} processes, "
            f"one process alone at {n / one / 1e6:.1f} M loop iterations/s")


def write_doc(path: Path, title: str, body: list[str], load_at_start: str) -> None:
    """``path``: '# title', who wrote it and when, then ``body`` (markdown lines)."""
    cmd = " ".join(shlex.quote(a) for a in [Path(sys.argv[0]).as_posix(), *sys.argv[1:]])
    now = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    text = [f"# {title}", "",
            f"Written by `{cmd}` on {now}, on {machine()}; {load_at_start} at the start, {load()} at "
            f"the end; at the end, {cores_now()}. Do not edit by hand: rerun the command.", "", *body, ""]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(text))
    print(f"wrote {path}")
    _update_results(path)


def _update_results(path: Path) -> None:
    """After a page docs/results.md is assembled from (benchmarks/results.py), rewrite it too."""
    try:
        from benchmarks import results
    except ImportError:  # a script run as benchmarks/x.py has benchmarks/, not the root, on sys.path
        import results
    if path.resolve().parent == results.DOCS and path.name in dict(results.SOURCES):
        print(f"wrote {results.write()}")
