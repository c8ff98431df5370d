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
    import shoal.swarm as sw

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
