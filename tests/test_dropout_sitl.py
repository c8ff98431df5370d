"""Comms faults in SITL: the same fault channel as batch, fed by what each host's
companions received over Zenoh, so the same messages are dropped and delayed.

Judged from the merged trajectory.parquet: the age of the oldest neighbour state each
aircraft holds (``nbr_age_max``) is, tick by tick, the batch run's, and its distribution
is what the configured loss and delay say.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from shoal import batch, scenario
from shoal.analysis import load_grid
from shoal.errors import ShoalError
from shoal.sitl import run_sitl

ROOT = Path(__file__).resolve().parents[1]
DURATION_S = 8.0
LOSS, DELAY_S = 0.3, 0.2


def build(tmp: Path, extra: str) -> scenario.Scenario:
    """fw_counter_rotating cut to DURATION_S with ``extra`` TOML appended, as a file (SITL
    hosts load the scenario from its file)."""
    text = (ROOT / "scenarios" / "fw_counter_rotating.toml").read_text()
    text = re.sub(r"(?m)^duration_s = .*$", f"duration_s = {DURATION_S}", text)
    text = re.sub(r"(?m)^settle_s = .*$", f"settle_s = {DURATION_S}", text)
    path = tmp / "fw_counter_rotating_faults.toml"
    path.write_text(text + "\n" + extra)
    return scenario.load(path)


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    sc = build(tmp_path_factory.mktemp("dscen"),
               f"[faults]\nseed = 3\nloss = {{ p = {LOSS} }}\ndelay = {{ delay_s = {DELAY_S} }}\n\n[stale]\n")
    sitl_out, batch_out = tmp_path_factory.mktemp("dsitl"), tmp_path_factory.mktemp("dbatch")
    s = run_sitl(sc, sitl_out, hosts=2)
    b = batch.run(sc, batch_out)
    return sc, s, load_grid(sitl_out / "trajectory.parquet"), b.summary, load_grid(batch_out / "trajectory.parquet")


def test_sitl_applies_the_same_faults_as_batch(flown):
    sc, s, g, _, gb = flown
    assert s["lost_hosts"] == []
    # the channel's decisions depend only on (seed, link, tick): the held ages match exactly
    assert np.array_equal(g["nbr_age_max"], gb["nbr_age_max"])
    assert g["nbr_age_max"].max() > DELAY_S  # losses on top of the delay did happen


def test_sitl_ages_follow_the_configured_loss_and_delay(flown):
    sc, _, g, _, _ = flown
    dt = sc.dt_s
    age = g["nbr_age_max"][g.t > DELAY_S + 1.0]
    assert np.all(age >= DELAY_S - 1e-9)  # nothing fresher than the delay
    # the oldest of ~k neighbours: P(max age <= DELAY + m dt) = (1 - p^(m+1))^k, k = n - 1
    k = g["x"].shape[1] - 1
    for m in (0, 1, 2):
        expect = (1 - LOSS ** (m + 1)) ** k
        got = np.mean(age <= DELAY_S + m * dt + 1e-9)
        assert abs(got - expect) < 0.08, (m, got, expect)


def test_sitl_flight_with_faults_stays_safe(flown):
    sc, s, _, _, _ = flown
    assert s["separation_violations"] == 0


def test_sitl_refuses_a_mavlink_cut_it_does_not_apply(tmp_path):
    sc = build(tmp_path, "[faults]\nmavlink_cut = { aircraft = [1], at_s = 2.0 }\n")
    with pytest.raises(ShoalError, match="mavlink_cut"):
        run_sitl(sc, tmp_path / "never", hosts=1)
