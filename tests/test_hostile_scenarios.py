"""Hostile input (issue #14, item 5): any scenario file gives a clean error or a bounded
run, never a traceback, a hang or a memory blow-up; summary.json is always valid JSON;
``--out`` refuses a previous run unless --force and never writes through a symbolic link.

The files come from benchmarks/fuzz_scenarios.py's generator (the benchmark puts 500+
of them through subprocesses with a memory limit; here a sample goes through the command
line in this process, a few of the nastiest through a real subprocess)."""

from __future__ import annotations

import contextlib
import io
import json
import os
import resource
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.fuzz_scenarios import hostile_files
from shoal import cli, outdir
from shoal.errors import MAX_MESSAGE
from shoal.sweep import SweepError, load_sweep

ROOT = Path(__file__).resolve().parent.parent
#: the longest error output a refused file may give (the message is bounded; with the prefix)
MAX_OUTPUT = MAX_MESSAGE + 200


def _cli(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = cli.main(argv)
        except SystemExit as exc:  # argparse's own usage errors
            rc = exc.code
    return rc, out.getvalue(), err.getvalue()


def _strict_json(text: str):
    def no(c):
        raise ValueError(f"not JSON: {c}")

    return json.loads(text, parse_constant=no)


FILES = hostile_files(200, seed=7)
#: runs in the test: the first this many unicycle files check accepts, each over at most RUN_S
RUNS, RUN_S = 12, 2.0


def test_the_generator_makes_a_varied_hostile_set():
    names = [n for n, _ in FILES]
    assert len(set(names)) == len(names) == 200
    for tag in ("dt_tiny", "count_fw_5000", "binary", "deep_array", "huge_string", "utf16"):
        assert tag in names
    assert any("=nan" in n for n in names) and any("=inf" in n for n in names)
    assert any("unknown" in n for n in names) and any(":no_" in n for n in names)


def test_no_hostile_file_gives_a_traceback_from_check_and_every_error_is_bounded(tmp_path):
    rcs = {}
    for i, (name, data) in enumerate(FILES):
        p = tmp_path / f"f{i}.toml"
        p.write_bytes(data)
        rc, out, err = _cli(["check", str(p)])  # an exception would fail the test here
        assert rc in (0, 2), (name, rc, err[-500:])
        assert len(err) <= MAX_OUTPUT, (name, len(err))
        if rc == 2:
            assert err.startswith("shoal: error: ") and "Traceback" not in err, name
        rcs[name] = rc
    assert sum(1 for v in rcs.values() if v == 2) > 150  # most are refused ...
    assert sum(1 for v in rcs.values() if v == 0) > 10  # ... some are valid scenarios still


def test_hostile_files_that_pass_check_run_bounded_or_are_refused(tmp_path):
    """A file `shoal check` accepts either runs to its end within its CPU estimate or is
    refused before it starts (here: estimates over 3 s of CPU); never a traceback. The
    test shortens each run to RUN_S (the benchmark runs them whole)."""
    ran = refused = 0
    for i, (name, data) in enumerate(FILES):
        if ran + refused >= RUNS:
            break
        p = tmp_path / f"f{i}.toml"
        p.write_bytes(data)
        if "fw_" in name or "arduplane" in name or "groups" in name or _cli(["check", str(p)])[0] != 0:
            continue  # fixed-wing runs are the benchmark's (seconds each)
        rc, out, err = _cli(["run", str(p), "--out", str(tmp_path / f"o{i}"), "--quiet", "--max-cpu-s", "3",
                             "--duration", str(RUN_S)])
        assert rc in (0, 1, 2), (name, rc, err[-500:])
        assert "Traceback" not in err and len(err) <= MAX_OUTPUT
        if rc == 2:
            refused += 1
            continue
        ran += 1
        _strict_json((tmp_path / f"o{i}" / "summary.json").read_text())
    assert ran >= 3


@pytest.mark.parametrize("name", ["binary", "deep_array", "deep_table", "huge_string", "dt_tiny", "count_huge",
                                  "duration_huge"])
def test_the_command_itself_prints_one_bounded_error_line(tmp_path, name):
    data = dict(FILES)[name]
    p = tmp_path / "f.toml"
    p.write_bytes(data)
    r = subprocess.run([sys.executable, "-m", "shoal.cli", "check", str(p)], cwd=ROOT, capture_output=True,
                       text=True, timeout=60, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert r.stderr.startswith("shoal: error: ") and len(r.stderr) <= MAX_OUTPUT


def test_a_tiny_step_and_a_huge_swarm_are_refused_naming_the_keys(tmp_path):
    files = dict(FILES)
    p = tmp_path / "dt.toml"
    p.write_bytes(files["dt_tiny"])
    rc, _, err = _cli(["check", str(p)])
    assert rc == 2 and "[scenario.dt_s]" in err
    # 5000 fixed-wing aircraft for 300 s: refused for memory under a 4 GB address-space limit
    p = tmp_path / "fw5000.toml"
    p.write_bytes(files["count_fw_5000"])
    lim = 4 * 2**30
    r = subprocess.run([sys.executable, "-m", "shoal.cli", "check", str(p)], cwd=ROOT, capture_output=True,
                       text=True, timeout=60, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                       preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_AS, (lim, lim)))
    assert r.returncode == 2 and "[group.count]" in r.stderr and "MB" in r.stderr, r.stderr
    # and over the CPU budget when one is given: 10^7 ticks (logged every 1000th)
    src = (ROOT / "scenarios" / "pair_overtaking.toml").read_text()
    p = tmp_path / "long.toml"
    p.write_text(src.replace("duration_s = 50.0", "duration_s = 100000.0\nlog_every = 1000"))
    rc, _, err = _cli(["check", str(p), "--max-cpu-s", "60"])
    assert rc == 2 and "--max-cpu-s" in err and "[scenario.duration_s]" in err


def test_summary_json_is_valid_json_with_non_finite_numbers_as_null(tmp_path):
    src = (ROOT / "scenarios" / "pair_overtaking.toml").read_text()
    src = (src.replace("count = 2", "count = 1").replace("speeds = [2.2, 0.6]", "speeds = [2.2]")
           .replace("positions = [[0.0, -7.1], [0.0, 7.1]], headings_rad = [3.141592653589793, 6.283185307179586]",
                    "positions = [[0.0, -7.1]], headings_rad = [3.141592653589793]"))
    p = tmp_path / "one.toml"
    p.write_text(src)
    rc, _, err = _cli(["run", str(p), "--out", str(tmp_path / "o"), "--quiet", "--duration", "2"])
    assert rc == 0, err
    s = _strict_json((tmp_path / "o" / "summary.json").read_text())
    assert s["min_separation"] is None  # one robot: no pair, the minimum is inf -> null
    assert s["interrupted"] is None and s["rows_logged"] == 201
    assert outdir.dumps({"a": float("nan"), "b": [float("-inf"), 1.5]}, indent=None) == '{"a": null, "b": [null, 1.5]}'


def _pair_run(out: Path, *extra: str) -> tuple[int, str]:
    rc, _, err = _cli(["run", "scenarios/pair_overtaking.toml", "--out", str(out), "--quiet", "--duration", "1",
                       *extra])
    return rc, err


def test_out_refuses_a_previous_run_unless_forced(tmp_path):
    out = tmp_path / "o"
    assert _pair_run(out)[0] == 0
    first = (out / "summary.json").read_text()
    rc, err = _pair_run(out)
    assert rc == 2 and "already holds a run" in err and "--force" in err
    assert (out / "summary.json").read_text() == first  # untouched
    rc, err = _pair_run(out, "--force")
    assert rc == 0, err
    (tmp_path / "f").write_text("x")
    rc, err = _pair_run(tmp_path / "f")
    assert rc == 2 and "not a directory" in err


@pytest.mark.parametrize("name", ["summary.json", "trajectory.parquet", "constraints.parquet"])
def test_out_never_writes_through_a_symlink_planted_in_it(tmp_path, name):
    out = tmp_path / "o"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    (out / name).symlink_to(victim)
    for extra in ((), ("--force",)):
        rc, err = _pair_run(out, *extra)
        assert rc == 2 and "symbolic link" in err, err
    assert victim.read_text() == "precious"


def test_outputs_replace_a_link_rather_than_follow_it(tmp_path):
    """Below the --out check: every output is written to a new file and renamed over its
    name, so a link that appears there mid-run is replaced, its target untouched."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from shoal.log import TableWriter

    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    (tmp_path / "t.parquet").symlink_to(victim)
    (tmp_path / "s.json").symlink_to(victim)
    with TableWriter(tmp_path / "t.parquet", pa.schema([("x", pa.float64())])) as w:
        w.append({"x": [1.0, 2.0]})
    outdir.write_json(tmp_path / "s.json", {"x": float("inf")})
    assert victim.read_text() == "precious"
    assert not (tmp_path / "t.parquet").is_symlink() and pq.read_table(tmp_path / "t.parquet").num_rows == 2
    assert _strict_json((tmp_path / "s.json").read_text()) == {"x": None}


def test_sweep_out_resumes_its_own_results_but_refuses_a_single_run(tmp_path):
    (tmp_path / "results.csv").write_text("run_id\n")
    assert outdir.prepare(tmp_path, resume=("results.csv",)) == tmp_path
    (tmp_path / "trajectory.parquet").write_bytes(b"PAR1")
    with pytest.raises(outdir.OutDirError, match="already holds a run"):
        outdir.prepare(tmp_path, resume=("results.csv",))


def test_the_sweep_validator_bounds_the_number_of_runs(tmp_path):
    base = ROOT / "scenarios" / "pair_overtaking.toml"
    cases = {
        "seeds = 1000000000": "sweep.seeds",
        "seeds = { first = 0, count = 1000000000 }": "sweep.seeds",
    }
    for line, key in cases.items():
        p = tmp_path / "s.toml"
        p.write_text(f'[sweep]\nscenario = "{base}"\nseed_key = "group.0.init.seed"\n{line}\n')
        with pytest.raises(SweepError, match=key.replace(".", r"\.")):
            load_sweep(p, validate=False)
    vals = ", ".join(str(0.1 + i) for i in range(400))
    p.write_text(f'[sweep]\nscenario = "{base}"\n[grid]\n"guidance.ke" = [{vals}]\n"guidance.kd" = [{vals}]\n')
    with pytest.raises(SweepError, match=r"\[grid\].*160,000 runs"):
        load_sweep(p, validate=False)
    p.write_text(f'[sweep]\nscenario = "{base}"\nduration_s = 1e300\n')
    with pytest.raises(SweepError, match=r"sweep\.duration_s"):
        load_sweep(p, validate=False)
