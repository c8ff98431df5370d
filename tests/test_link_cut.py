"""Cutting one aircraft's companion-autopilot MAVLink link mid-overtake (scenarios/fw_link_cut.toml).

Flown with MAVLink in the loop (real UDP sockets; the cut drops every datagram both ways
at the companion's end). Judged from the written logs: the aircraft was overtaking when
cut, its autopilot fell back to LOITER after the GUIDED timeout, its neighbours held it
as a non-cooperating obstacle, and no two aircraft came closer than r.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from shoal import batch, scenario
from shoal.analysis import load_grid, pair_separation, read_table
from shoal.mavlink_loop import MavlinkOptions

CUT_ID, CUT_AT = 6, 40.0
GUIDED_TIMEOUT_S = 3.0  # aircraft/vehicle/config.py default, ArduPlane's GUID_TIMEOUT class
LOITER_BANK_DEG = 20.0


@pytest.fixture(scope="module")
def cut_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("link_cut")
    sc = scenario.load("scenarios/fw_link_cut.toml")
    res = batch.run(sc, out, mavlink=MavlinkOptions())
    return sc, res.summary, load_grid(out / "trajectory.parquet"), read_table(out / "constraints.parquet")


def test_the_aircraft_was_overtaking_when_its_link_was_cut(cut_run):
    _, _, g, _ = cut_run
    k = np.argmin(np.abs(g.t - CUT_AT))
    assert g["n_constraints"][k - 5:k + 1, CUT_ID].min() >= 1


def test_it_falls_back_to_loiter_after_the_guided_timeout(cut_run):
    _, summary, g, _ = cut_run
    t = g.t
    coop = g["cooperating"][:, CUT_ID]
    t_fb = t[np.flatnonzero(~coop)[0]]
    assert CUT_AT + GUIDED_TIMEOUT_S - 0.15 <= t_fb <= CUT_AT + GUIDED_TIMEOUT_S + 0.25
    assert not coop[t >= t_fb].any()  # never back: the link stays cut
    bank = np.degrees(g["bank"][:, CUT_ID])
    assert np.all(np.abs(bank[t > t_fb + 3.0] - LOITER_BANK_DEG) < 2.0)
    assert summary["mavlink"]["fallbacks"] == 1 and summary["mavlink"]["datagrams_cut"] > 0
    others = np.delete(g["cooperating"], CUT_ID, axis=1)
    assert others.all()


def test_its_neighbours_treat_it_as_a_non_cooperating_obstacle(cut_run):
    _, _, g, c = cut_run
    after = (c["j"] == CUT_ID) & (c["t"] > CUT_AT + GUIDED_TIMEOUT_S + 0.5)
    avoiding = np.unique(c["i"][after & c["active"]])
    assert len(avoiding) >= 3  # several aircraft had to steer around it


def test_no_two_aircraft_come_closer_than_r(cut_run):
    sc, _, g, _ = cut_run
    n = g["x"].shape[1]
    r = sc.groups[0].r
    d, viol = pair_separation(g["x"], g["y"], g["active"], np.full((n, n), r))
    assert viol == 0, f"{viol} pair-ticks closer than r = {r} m"
    assert d.min() > r
    # and the loitering aircraft itself was given room
    dx = g["x"] - g["x"][:, CUT_ID:CUT_ID + 1]
    dy = g["y"] - g["y"][:, CUT_ID:CUT_ID + 1]
    dist = np.hypot(dx, dy)
    dist[:, CUT_ID] = math.inf
    dist[~g["active"]] = math.inf
    assert dist[g.t > CUT_AT].min() > r
