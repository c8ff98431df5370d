"""Fuzz shoal's scenario input: hundreds of hostile scenario files through ``shoal check``
and a bounded ``shoal run``, counting every way the command line could fail badly.

Run it from the repository root (docs/fuzz.md, "Hostile scenario files", has a run: 520 files in
46 s on 2 cores)::

    python benchmarks/fuzz_scenarios.py [--files 520] [--seed 0] [--timeout 60] [--memory-gb 4]
                                        [--max-cpu-s 5] [--doc FILE]

What it does. :func:`hostile_files` makes ``--files`` files from the shipped scenarios
(:data:`BASES`), the same files for the same ``--seed``: first a fixed part (the run's cost
pushed up: counts, steps, durations; sections and keys removed and added; files that are
not TOML at all: binary junk, truncations, NUL bytes, other encodings), then random
mutations of one leaf key each (wrong types, NaN and infinities, huge and tiny numbers,
huge arrays, deep nesting, long strings: :data:`HOSTILE_VALUES`). Each file goes through
``shoal check FILE`` and, if that accepts it, ``shoal run FILE --max-cpu-s S`` (the CPU
estimate refuses what would run long), both called in one worker process whose address
space is limited to ``--memory-gb`` (``resource.setrlimit(RLIMIT_AS)``), with ``--timeout``
seconds per file; a worker that hangs or dies is replaced. Each command's outcome is:

* traceback: an exception that is not one of shoal's own errors left ``shoal.cli.main``
  (the command line would print a Python traceback), or the worker died of a signal;
* hang: the file's check or run did not end within the timeout (the worker is killed);
* blow-up: MemoryError, or the worker was killed for its memory (SIGKILL);
* clean: anything else, tallied by exit status (2: refused with a ``shoal: error:`` line;
  0: ran to its end).

What it asserts: the exit status is 0 only when tracebacks, hangs and blow-ups are all 0
(1 otherwise, with the first 20 bad files and their tracebacks printed). It prints the
table of outcomes, the longest error output and the slowest file; ``--doc FILE`` writes
them as a markdown section with the date, machine and command. tests/test_hostile_scenarios.py
puts a sample of the same :func:`hostile_files` through the command line on every test run
(and bounds the error output's length there).
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import multiprocessing as mp
import os
import random
import sys
import tempfile
import time
import tomllib
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

#: the shipped scenarios the mutations start from, smallest first
BASES = ("pair_overtaking.toml", "mother_ship.toml", "counter_rotating.toml", "fw_counter_rotating.toml",
         "fw_mother_ship.toml", "fw_link_cut.toml", "arduplane_ellipse.toml")

HOSTILE_VALUES = [
    "nan", "inf", "-inf", 0, -1, 0.0, -0.0, 1e-300, 1e-9, 1e300, 2**63, -(2**63), 10**30,
    True, "a string", "", [1, 2], [], {"x": 1}, "x" * 100_000, [0.5] * 50_000,
    "deep", "\u202e\u0000\ud7ff",
]


# ----------------------------------------------------------------- a small TOML writer

def _value(v, depth: int = 0) -> str:
    if isinstance(v, _Raw):
        return v.text
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string is JSON's, for the characters used here
    if isinstance(v, list):
        return "[" + ", ".join(_value(x, depth + 1) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x, depth + 1)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


class _Raw:
    """TOML text inserted as it is (nan, inf, a deep array)."""

    def __init__(self, text: str) -> None:
        self.text = text


def _key(k: str) -> str:
    return k if k and all(c.isalnum() or c in "_-" for c in k) else json.dumps(k)


def to_toml(doc: dict) -> str:
    out = []
    for sec, body in doc.items():
        if isinstance(body, list) and body and all(isinstance(b, dict) for b in body):
            for b in body:
                out.append(f"[[{_key(sec)}]]")
                out += [f"{_key(k)} = {_value(v)}" for k, v in b.items()]
        elif isinstance(body, dict):
            out.append(f"[{_key(sec)}]")
            out += [f"{_key(k)} = {_value(v)}" for k, v in body.items()]
        else:
            out.insert(0, f"{_key(sec)} = {_value(body)}")
    return "\n".join(out) + "\n"


# ----------------------------------------------------------------- the hostile files

def _leaves(node, path=()):
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _leaves(v, path + (k,))
    elif isinstance(node, list) and node and all(isinstance(x, dict) for x in node):
        for i, v in enumerate(node):
            yield from _leaves(v, path + (i,))
    else:
        yield path


def _set(doc, path, value):
    node = doc
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value


def _delete(doc, path):
    node = doc
    for p in path[:-1]:
        node = node[p]
    del node[path[-1]]


def _hostile(v):
    if v == "nan":
        return _Raw("nan")
    if v == "inf":
        return _Raw("inf")
    if v == "-inf":
        return _Raw("-inf")
    if v == "deep":
        return _Raw("[" * 3000 + "]" * 3000)
    return copy.deepcopy(v)


def hostile_files(count: int = 520, seed: int = 0) -> list[tuple[str, bytes]]:
    """``count`` hostile scenario files (name, content), the same for the same seed.

    The fixed part (costs, structure, non-TOML) comes first; the rest are random leaf
    mutations of the shipped scenarios."""
    rng = random.Random(seed)
    bases = {b: tomllib.loads((ROOT / "scenarios" / b).read_text()) for b in BASES}
    files: list[tuple[str, bytes]] = []

    seen: Counter[str] = Counter()

    def add(name: str, doc_or_text) -> None:
        seen[name] += 1
        if seen[name] > 1:
            name = f"{name}#{seen[name]}"
        text = doc_or_text if isinstance(doc_or_text, (bytes, str)) else to_toml(doc_or_text)
        files.append((name, text.encode("utf-8", "surrogatepass") if isinstance(text, str) else text))

    pair = bases["pair_overtaking.toml"]
    fw = bases["fw_counter_rotating.toml"]
    # the run's cost pushed up: each must be refused before it starts, or run bounded
    for name, base, path, v in [
        ("dt_tiny", pair, ("scenario", "dt_s"), 1e-9), ("dt_subnormal", pair, ("scenario", "dt_s"), 5e-324),
        ("dt_small", pair, ("scenario", "dt_s"), 1e-4), ("dt_huge", pair, ("scenario", "dt_s"), 1e9),
        ("duration_huge", pair, ("scenario", "duration_s"), 1e12),
        ("duration_year", pair, ("scenario", "duration_s"), 3.2e7),
        ("duration_tiny", pair, ("scenario", "duration_s"), 1e-300),
        ("count_fw_5000", fw, ("group", 0, "count"), 5000), ("count_fw_1e6", fw, ("group", 0, "count"), 10**6),
        ("count_1e6", pair, ("group", 0, "count"), 10**6), ("count_huge", pair, ("group", 0, "count"), 10**18),
        ("log_every_huge", pair, ("scenario", "log_every"), 10**18),
        ("fdm_rate_huge", fw, ("aircraft", "fdm_rate_hz"), 1e9),
        ("sensing_tiny", pair, ("guidance", "sensing_range"), 1e-300),
    ]:
        d = copy.deepcopy(base)
        _set(d, path, v)
        if name.startswith("count_") and base is pair:
            d["group"][0].pop("speeds", None)
            d["group"][0]["init"] = {"kind": "level_set"}
            d["speeds"] = {"linspace": [0.5, 2.0]}
        add(name, d)
    for name, base in (("big_unicycle", bases["counter_rotating.toml"]), ("big_fw", fw)):
        d = copy.deepcopy(base)
        d["scenario"]["duration_s"] = 1e6
        d["scenario"]["dt_s"] = 0.1
        add(name, d)
    # structure
    for b, doc in bases.items():
        for sec in list(doc):
            d = copy.deepcopy(doc)
            del d[sec]
            add(f"{b}:no_{sec}", d)
        d = copy.deepcopy(doc)
        d["bogus_section"] = {"x": 1}
        add(f"{b}:unknown_section", d)
        d = copy.deepcopy(doc)
        d["scenario"]["bogus_key" * 1000] = 1
        add(f"{b}:unknown_long_key", d)
        d = copy.deepcopy(doc)
        d["group"] = [copy.deepcopy(doc["group"][0]) for _ in range(3000)]
        add(f"{b}:3000_groups", d)
        d = copy.deepcopy(doc)
        d["group"] = {"name": "x"}
        add(f"{b}:group_not_array", d)
    # not TOML, or not text
    junk = [("empty", b""), ("nul", b"\x00" * 1000), ("binary", bytes(rng.randrange(256) for _ in range(4096))),
            ("utf16", "[scenario]\nname = 'x'\n".encode("utf-16")), ("latin1", "name = 'caf\xe9'".encode("latin-1")),
            ("bom", b"\xef\xbb\xbf" + (ROOT / "scenarios" / "pair_overtaking.toml").read_bytes()),
            ("deep_table", ("a = " + "{b = " * 3000 + "1" + "}" * 3000).encode()),
            ("deep_array", ("[scenario]\nname = " + "[" * 100_000 + "]" * 100_000).encode()),
            ("long_line", b"# " + b"x" * 5_000_000),
            ("huge_array", ("[scenario]\nname = [" + "1," * 1_000_000 + "]").encode()),
            ("huge_string", ("[scenario]\nname = \"" + "y" * 5_000_000 + "\"").encode())]
    for name, data in junk:
        add(name, data)
    for b in BASES:
        text = (ROOT / "scenarios" / b).read_bytes()
        for cut in (0.3, 0.6, 0.9):
            add(f"{b}:truncated_{cut}", text[:int(len(text) * cut)])
        flipped = bytearray(text)
        for _ in range(20):
            flipped[rng.randrange(len(flipped))] = rng.randrange(256)
        add(f"{b}:bitflips", bytes(flipped))
    # non-finite numbers where a finite one is due
    for path in (("scenario", "dt_s"), ("path", "a"), ("guidance", "ke"), ("group", 0, "r"), ("group", 0, "gamma")):
        for v in ("nan", "inf", "-inf"):
            d = copy.deepcopy(pair)
            _set(d, path, _hostile(v))
            add(f"pair_overtaking.toml:{'.'.join(map(str, path))}={v}", d)
    # random leaf mutations
    names = list(bases)
    while len(files) < count:
        b = rng.choice(names)
        d = copy.deepcopy(bases[b])
        leaves = list(_leaves(d))
        path = rng.choice(leaves)
        action = rng.random()
        if action < 0.1:
            _delete(d, path)
            tag = "del"
        else:
            v = rng.choice(HOSTILE_VALUES)
            _set(d, path, _hostile(v))
            tag = (v if isinstance(v, str) and len(v) < 8 else type(v).__name__)
        add(f"{b}:{'.'.join(map(str, path))}={tag}", d)
    return files[:max(count, len(files))]


# ----------------------------------------------------------------- running them

def _classify(fn, argv: list[str]) -> dict:
    """Run ``shoal`` with ``argv`` in this process; what happened."""
    import contextlib
    import io
    import traceback

    from shoal import cli

    err, out = io.StringIO(), io.StringIO()
    t0 = time.perf_counter()
    res = {"status": None, "kind": "clean"}
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            res["status"] = cli.main(argv)
    except MemoryError:
        res["kind"] = "blowup"
    except SystemExit as exc:  # argparse
        res["status"] = exc.code
    except BaseException as exc:  # noqa: BLE001 - this is what is counted
        res["kind"] = "traceback"
        res["error"] = "".join(traceback.format_exception(exc))[-3000:]
    res["wall_s"] = time.perf_counter() - t0
    res["stderr_chars"] = len(err.getvalue())
    return res


def _worker(conn, memory_bytes: int) -> None:
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    while True:
        job = conn.recv()
        if job is None:
            return
        path, out_dir, max_cpu_s = job
        check = _classify(None, ["check", path])
        run = None
        if check["kind"] == "clean" and check["status"] == 0:
            run = _classify(None, ["run", path, "--out", out_dir, "--quiet", "--max-cpu-s", str(max_cpu_s)])
        conn.send({"check": check, "run": run})


class _Pool:
    def __init__(self, memory_bytes: int) -> None:
        self.memory_bytes = memory_bytes
        self._start()

    def _start(self) -> None:
        ctx = mp.get_context("spawn")
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker, args=(child, self.memory_bytes), daemon=True)
        self.proc.start()

    def run(self, path: str, out_dir: str, max_cpu_s: float, timeout_s: float) -> dict:
        self.conn.send((path, out_dir, max_cpu_s))
        if self.conn.poll(timeout_s):
            try:
                return self.conn.recv()
            except EOFError:
                pass
        else:
            self.proc.kill()
            self.proc.join()
            self._start()
            return {"check": {"kind": "hang"}, "run": None}
        self.proc.join()
        code = self.proc.exitcode
        self._start()
        # killed by the kernel (SIGKILL: out of memory) or died of a signal
        return {"check": {"kind": "blowup" if code == -9 else "traceback", "error": f"worker exit {code}"},
                "run": None}

    def close(self) -> None:
        try:
            self.conn.send(None)
        except OSError:
            pass
        self.proc.join(timeout=5)
        if self.proc.is_alive():
            self.proc.kill()


def fuzz(count: int, seed: int, timeout_s: float, memory_bytes: int, max_cpu_s: float,
         progress=None) -> dict:
    files = hostile_files(count, seed)
    tally: Counter[str] = Counter()
    outcomes: Counter[str] = Counter()
    bad: list[dict] = []
    longest_msg = 0
    slowest = (0.0, "")
    t0 = time.perf_counter()
    pool = _Pool(memory_bytes)
    try:
        with tempfile.TemporaryDirectory(prefix="shoal_fuzz_") as tmp:
            for i, (name, data) in enumerate(files):
                p = Path(tmp) / f"f{i:04d}.toml"
                p.write_bytes(data)
                res = pool.run(str(p), str(Path(tmp) / f"out{i:04d}"), max_cpu_s, timeout_s)
                for phase in ("check", "run"):
                    r = res.get(phase)
                    if r is None:
                        continue
                    tally[f"{phase}_{r['kind']}"] += 1
                    if r["kind"] != "clean":
                        bad.append({"file": name, "phase": phase, **r})
                    else:
                        outcomes[f"{phase} exit {r['status']}"] += 1
                        longest_msg = max(longest_msg, r.get("stderr_chars", 0))
                        if r.get("wall_s", 0) > slowest[0]:
                            slowest = (r["wall_s"], f"{phase} {name}")
                p.unlink()
                if progress is not None:
                    progress(i + 1, len(files), tally)
    finally:
        pool.close()
    return {"files": len(files), "tally": dict(tally), "outcomes": dict(outcomes), "bad": bad,
            "tracebacks": sum(v for k, v in tally.items() if k.endswith("_traceback")),
            "hangs": sum(v for k, v in tally.items() if k.endswith("_hang")),
            "blowups": sum(v for k, v in tally.items() if k.endswith("_blowup")),
            "longest_error_chars": longest_msg, "slowest": slowest, "wall_s": time.perf_counter() - t0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--files", type=int, default=520)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds per file (check + run)")
    ap.add_argument("--memory-gb", type=float, default=4.0, help="address-space limit of the worker")
    ap.add_argument("--max-cpu-s", type=float, default=5.0, help="shoal run --max-cpu-s")
    ap.add_argument("--doc", type=Path, default=None, help="write a markdown section to this file")
    args = ap.parse_args(argv)
    from benchmarks._doc import load, machine

    load0 = load()

    def progress(i, n, tally):
        if i % 20 == 0 or i == n:
            sys.stderr.write(f"\r  {i} / {n} files  {dict(tally)}")
            sys.stderr.flush()

    res = fuzz(args.files, args.seed, args.timeout, int(args.memory_gb * 2**30), args.max_cpu_s, progress)
    sys.stderr.write("\n")
    for b in res["bad"][:20]:
        print(f"  {b['kind']}: {b['phase']} {b['file'][:120]}\n{b.get('error', '')[-1500:]}")
    lines = [
        f"{res['files']} hostile scenario files (seed {args.seed}) through `shoal check` and `shoal run "
        f"--max-cpu-s {args.max_cpu_s:g}`, in a worker limited to {args.memory_gb:g} GB of address space, "
        f"{args.timeout:g} s per file; {res['wall_s']:.0f} s in all.", "",
        "| outcome | count |", "|---|---|",
        f"| tracebacks | {res['tracebacks']} |", f"| hangs | {res['hangs']} |", f"| blow-ups | {res['blowups']} |",
        *(f"| {k} | {v} |" for k, v in sorted(res["outcomes"].items())), "",
        f"Longest error output: {res['longest_error_chars']:,} characters; slowest file: "
        f"{res['slowest'][0]:.1f} s ({res['slowest'][1][:80]}).",
    ]
    print("\n".join(lines))
    if args.doc is not None:
        from datetime import datetime, timezone
        import shlex

        cmd = " ".join(shlex.quote(a) for a in ["benchmarks/fuzz_scenarios.py", *(argv or sys.argv[1:])])
        now = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
        head = ["## Hostile scenario files", "",
                f"Written by `{cmd}` on {now}, on {machine()}; {load0} at the start, {load()} at the end.", ""]
        args.doc.write_text("\n".join(head + lines) + "\n")
    return 0 if res["tracebacks"] == res["hangs"] == res["blowups"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
