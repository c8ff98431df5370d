"""The command line and the on-disk contract (trajectory.parquet, summary.json, plots)."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from shoal import batch, cli, scenario
from shoal.log import TRAJECTORY_SCHEMA


def test_run_writes_the_contract(tmp_path, capsys):
    out = tmp_path / "pair"
    rc = cli.main(["run", "scenarios/pair_overtaking.toml", "--out", str(out), "--duration", "12",
                   "--plots", "--quiet"])
    assert rc == 0
    table = pq.read_table(out / "trajectory.parquet")
    for f in TRAJECTORY_SCHEMA:
        assert f.name in table.column_names
    assert table.num_rows == 2 * (int(round(12 / 0.01)) + 1)
    s = json.loads((out / "summary.json").read_text())
    for k in ("scenario", "min_separation", "separation_violations", "max_abs_path_error",
              "max_abs_omega", "wall_time_s", "real_time_factor", "parameters"):
        assert k in s
    assert s["scenario"] == "pair-overtaking" and s["n_robots"] == 2
    for png in ("trajectories.png", "panels.png"):
        data = (out / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    assert "min_separation" in capsys.readouterr().out


def test_gvf_law_override_changes_the_flight(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    for out, law in ((a, "correct"), (b, "published")):
        assert cli.main(["run", "scenarios/pair_overtaking.toml", "--out", str(out), "--duration", "5",
                         "--gvf-law", law, "--quiet"]) == 0
    ja, jb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    assert ja["parameters"]["gvf_law"] == "correct" and jb["parameters"]["gvf_law"] == "published"
    xa = pq.read_table(a / "trajectory.parquet").column("x").to_numpy()
    xb = pq.read_table(b / "trajectory.parquet").column("x").to_numpy()
    assert not np.allclose(xa, xb)


def test_bad_scenario_is_a_clear_error_not_a_traceback(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(open("scenarios/pair_overtaking.toml").read().replace("ke = 3.0", "ke = -3.0"))
    rc = cli.main(["run", str(bad), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert rc == 2 and "[guidance.ke]" in err and str(bad) in err
    assert not (tmp_path / "o").exists(), "nothing runs on a bad file"


def test_run_swarm_and_sweep_refuse_in_one_shape(tmp_path, capsys):
    """`shoal run`, `shoal swarm` and `shoal sweep` report a refusal as 'shoal: error: FILE: [key] ...'
    on stderr with exit status 2, nothing started and nothing written."""
    bad = tmp_path / "bad.toml"
    bad.write_text("[scenario]\nname = 1\n")
    sweep = tmp_path / "sweep.toml"
    sweep.write_text("[sweep]\nscenario = 3\n")
    errs = {}
    for cmd in (["run", str(bad)], ["swarm", str(bad), "--vehicles", "shoal", "--insecure"], ["sweep", str(sweep)]):
        out = tmp_path / f"out_{cmd[0]}"
        assert cli.main(cmd + ["--out", str(out), "--quiet"]) == 2, cmd
        err = capsys.readouterr().err
        errs[cmd[0]] = err.splitlines()[-1]
        assert "Traceback" not in err and not out.exists(), err
    assert errs["run"] == errs["swarm"] == f"shoal: error: {bad}: [path] missing section"
    assert errs["sweep"] == f"shoal: error: {sweep}: [sweep.scenario] expected the path of a scenario file, got 3"


def test_check_command(capsys):
    assert cli.main(["check", "scenarios/mother_ship.toml"]) == 0
    assert "50 robots" in capsys.readouterr().out


def test_runs_are_deterministic(tmp_path):
    sc = scenario.load("scenarios/mother_ship.toml").with_duration(8.0)
    a = batch.run(sc, tmp_path / "a")
    b = batch.run(sc, tmp_path / "b")
    ta = pq.read_table(tmp_path / "a" / "trajectory.parquet")
    tb = pq.read_table(tmp_path / "b" / "trajectory.parquet")
    assert ta.equals(tb)
    assert a.summary["min_separation"] == b.summary["min_separation"]


def test_a_run_that_fails_midway_keeps_its_log(tmp_path, monkeypatch):
    """Rows flushed before a failure survive it (row groups are written as the run goes)."""
    sc = scenario.load("scenarios/pair_overtaking.toml").with_duration(20.0)
    import guidance.core as sw

    real = sw.GuidanceCore.decide
    calls = {"n": 0}

    def flaky(self, *a, **k):
        calls["n"] += 1
        if calls["n"] > 1500:
            raise RuntimeError("injected failure")
        return real(self, *a, **k)

    monkeypatch.setattr(sw.GuidanceCore, "decide", flaky)
    monkeypatch.setattr(batch, "TableWriter", _small_flush_writer())
    with pytest.raises(RuntimeError, match="injected"):
        batch.run(sc, tmp_path)
    t = pq.read_table(tmp_path / "trajectory.parquet")
    assert t.num_rows == 2 * 1500  # ticks 0..1499 were decided and logged before the failure
    assert np.all(np.diff(np.unique(t.column("t").to_numpy())) > 0)


def _small_flush_writer():
    from shoal.log import TableWriter

    class Small(TableWriter):
        def __init__(self, path, schema, flush_rows=200_000, derive=None):
            super().__init__(path, schema, flush_rows=100, derive=derive)

    return Small


ROOT = __import__("pathlib").Path(__file__).resolve().parent.parent


def _shoal(args, **kw):
    """``python -m shoal.cli ARGS`` in a subprocess with this checkout first on the path."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "shoal.cli", *args], cwd=ROOT, env=env, text=True,
                          capture_output=True, timeout=600, **kw)


def test_progress_into_a_file_is_plain_lines(tmp_path):
    """stderr to a file (not a terminal): whole lines, no carriage return, no terminal codes."""
    err_file = tmp_path / "err.txt"
    with open(err_file, "w") as err:
        import os
        import subprocess
        import sys

        env = dict(os.environ, PYTHONPATH=str(ROOT))
        rc = subprocess.run([sys.executable, "-m", "shoal.cli", "run", "scenarios/mother_ship.toml",
                             "--out", str(tmp_path / "o"), "--duration", "40"], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=err, timeout=600).returncode
    assert rc == 0
    text = err_file.read_text()
    assert "\r" not in text and "\x1b" not in text
    lines = text.split("\n")
    assert lines[-1] == "", "the last line is ended"
    reports = [ln for ln in lines[:-1] if ln.startswith("  t = ")]
    assert reports, f"no progress line in {text!r}"
    assert len(reports) == len(lines) - 1, f"only progress lines, none empty: {lines!r}"
    import re

    pat = re.compile(r"^  t = +(\d+\.\d\d) / 40\.00 s \( *(\d+\.\d) %\)  wall +\d+\.\d s  x\d+\.\d real time$")
    times = []
    for ln in reports:
        m = pat.match(ln)
        assert m, f"malformed progress line {ln!r}"
        times.append(float(m.group(1)))
        assert abs(float(m.group(2)) - 100 * float(m.group(1)) / 40) < 0.06
    assert times == sorted(times) and 0 < times[0] <= 40
    assert times[-1] == 40.0, "the last line says where the run ended"


def test_progress_on_a_terminal_redraws_one_line_with_a_bar():
    import io

    class Tty(io.StringIO):
        def isatty(self):
            return True

    out = Tty()
    p = cli.Progress(out)
    p(2.5, 10.0, 1.0)
    p(10.0, 10.0, 2.0)
    p.finish()
    text = out.getvalue()
    assert text.count("\r") == 2 and text.endswith("\n") and text.count("\n") == 1
    first, second = text[1:-1].split("\r")
    assert first.startswith("  [" + "#" * 6 + "." * 18 + "] t =    2.50 / 10.00 s ( 25.0 %)")
    assert second.startswith("  [" + "#" * 24 + "] t =   10.00 / 10.00 s (100.0 %)")
    assert "x2.5 real time" in first and "x5.0 real time" in second
    quiet = Tty()
    cli.Progress(quiet).finish()  # nothing drawn: no stray newline
    assert quiet.getvalue() == ""


def test_tlog_without_mavlink_is_refused_naming_both_flags(tmp_path, capsys):
    out = tmp_path / "o"
    rc = cli.main(["run", "scenarios/fw_mother_ship.toml", "--out", str(out), "--duration", "1", "--tlog"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "--tlog" in err and "--mavlink" in err and "error" in err
    assert not out.exists(), "nothing runs"
    rc = cli.main(["run", "scenarios/fw_mother_ship.toml", "--out", str(out), "--duration", "1",
                   "--tlog-start", "2026-05-01T12:00:00Z"])
    err = capsys.readouterr().err
    assert rc == 2 and "--tlog-start needs --mavlink" in err
    assert not out.exists(), "nothing runs"


def test_help_and_check_import_no_compiled_kernels(tmp_path):
    """`shoal --help` imports neither numpy nor numba; `shoal check` of a fixed-wing scenario
    whose roll response is known imports no numba, JSBSim, pyarrow or matplotlib (speed:
    benchmarks/bench_cli.py)."""
    probe = ("import sys, runpy; sys.argv = ['shoal'] + sys.argv[1:]\n"
             "try:\n    runpy.run_module('shoal.cli', run_name='__main__')\n"
             "except SystemExit as e:\n    code = e.code\n"
             "heavy = sorted(m for m in ('numpy', 'numba', 'jsbsim', 'pyarrow', 'matplotlib', 'zenoh', "
             "'pymavlink', 'guidance.kernels') if m in sys.modules)\n"
             "print('HEAVY', ','.join(heavy), 'CODE', code, file=sys.stderr)\n")
    import os
    import subprocess
    import sys

    env = dict(os.environ, PYTHONPATH=str(ROOT), SHOAL_CACHE_DIR=str(tmp_path / "cache"))

    def heavy(args):
        r = subprocess.run([sys.executable, "-c", probe, *args], cwd=ROOT, env=env, text=True,
                           capture_output=True, timeout=300)
        line = [ln for ln in r.stderr.splitlines() if ln.startswith("HEAVY")][-1]
        _, mods, _, code = line.split(" ")
        return mods, code, r.stdout

    mods, code, out = heavy(["--help"])
    assert code == "0" and mods == "" and "check" in out
    heavy(["check", "scenarios/fw_mother_ship.toml"])  # measures the roll response once, if not known
    mods, code, out = heavy(["check", "scenarios/fw_mother_ship.toml"])
    assert code == "0" and "reversal margin" in out
    assert set(mods.split(",")) <= {"numpy"}, mods


@pytest.mark.parametrize("name, length", [("fw_mother_ship.toml", "m"), ("pair_overtaking.toml", "L")])
def test_plots_of_a_short_run_carry_units_and_the_whole_path(tmp_path, name, length):
    """A run far shorter than a lap: every axis label has a unit in parentheses (metres for
    JSBSim aircraft, the seed's L for the kinematic backend), and the path drawn is the
    whole closed path, not the part flown (its points on phi = 0, around every angle)."""
    import re

    from shoal.analysis import load_grid
    from shoal.log import read_table
    from shoal.plots import panels_figure, plot_run, trajectories_figure

    sc = scenario.load(f"scenarios/{name}").with_duration(2.0)
    out = tmp_path / "o"
    batch.run(sc, out)
    grid = load_grid(out / "trajectory.parquet")
    cons = read_table(out / "constraints.parquet") if (out / "constraints.parquet").exists() else None
    figs = [trajectories_figure(sc, grid), panels_figure(sc, grid, cons)]
    unit = re.compile(r"\((m|L|s|rad/s|m\^2/s|L\^2/s|dimensionless)\)$")
    labels = []
    for fig in figs:
        for ax in fig.axes:
            ys = ax.get_ylabel()
            assert ys, f"an axis without a y label: {ax.get_title()!r}"
            labels.append(ys)
            if ax.get_xlabel() or ax is fig.axes[-1]:
                labels.append(ax.get_xlabel())
    assert len(labels) == 2 + 4 + 1
    for lab in labels:
        assert unit.search(lab), f"no unit in the axis label {lab!r}"
    assert f"({length})" in figs[0].axes[0].get_xlabel() and figs[1].axes[-1].get_xlabel() == "t (s)"
    # the path: one line around the whole of phi = 0, wider than anything flown in 2 s
    ax = figs[0].axes[0]
    (line,) = [ln for ln in ax.get_lines() if ln.get_gid() == "path"]
    xy = line.get_xydata()
    path = sc.path.build()
    assert np.max(np.abs(path.phi(xy))) < 1e-9
    assert np.array_equal(xy[0], xy[-1]), "closed"
    c = np.asarray(path.center)
    ang = np.sort(np.arctan2(xy[:, 1] - c[1], xy[:, 0] - c[0]))
    assert np.max(np.diff(np.concatenate((ang, [ang[0] + 2 * np.pi])))) < np.radians(1.0), "all the way round"
    act = grid["active"].astype(bool)
    flown = np.ptp(grid["x"][act]) * np.ptp(grid["y"][act])
    assert np.ptp(xy[:, 0]) * np.ptp(xy[:, 1]) > 2 * flown, "the run flew a small part of the path"
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    assert x0 < xy[:, 0].min() and xy[:, 0].max() < x1 and y0 < xy[:, 1].min() and xy[:, 1].max() < y1
    import matplotlib.pyplot as plt

    for fig in figs:
        plt.close(fig)
    files = plot_run(out, sc)
    assert [f.name for f in files] == ["trajectories.png", "panels.png"]
    assert all(f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for f in files)
