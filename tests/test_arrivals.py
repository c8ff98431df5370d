"""Deciding on a neighbour's arrival (comms/arrivals.py): the wake pipe makes ``select``
return on a table change and holds at most one byte; the trigger fires only on an
in-range state that no decision has considered, counts a state that came in during a
decision as news, and caps the decision rate. Real pipes, real ``select``, a real
NeighbourTable fed wire bytes."""

from __future__ import annotations

import math
import os
import select
import threading
import time

import pytest

from comms.arrivals import ArrivalTrigger, WakePipe
from comms.neighbour_msg import NeighbourState, to_wire
from comms.neighbour_table import NeighbourTable, Plausibility


def _state(aid: int, seq: int, x: float, y: float = 0.0) -> bytes:
    return to_wire(NeighbourState(aid, 0, seq, 100.0 + 0.05 * seq, x, y, 100.0, 0.0, 20.0, 0.0, 20.0))


def _table(wake=None) -> NeighbourTable:
    return NeighbourTable(0, notify=wake, plausibility=Plausibility(roster=frozenset(range(10)), time_window_s=1e9,
                                                                    max_seq_rate_hz=1e6))


def test_the_wake_pipe_wakes_a_select_on_a_table_change_from_another_thread_and_holds_one_byte():
    wake = WakePipe()
    tab = _table(wake)
    try:
        assert select.select([wake.fileno()], [], [], 0.0)[0] == []  # nothing yet
        t = threading.Timer(0.05, lambda: tab.feed(_state(1, 1, 10.0), 0.0, sender=1))
        t0 = time.monotonic()
        t.start()
        ready = select.select([wake.fileno()], [], [], 5.0)[0]
        assert ready == [wake.fileno()] and time.monotonic() - t0 < 4.0
        for seq in range(2, 50):  # many changes before the loop reads: still one byte pending
            assert tab.feed(_state(1, seq, 10.0 + seq), 0.0, sender=1)
        assert os.read(wake.fileno(), 1024) == b"\0"
        wake.drain()
        assert select.select([wake.fileno()], [], [], 0.0)[0] == []  # drained, re-armed
        tab.feed(_state(1, 60, 80.0), 0.0, sender=1)
        assert select.select([wake.fileno()], [], [], 1.0)[0] == [wake.fileno()]
        assert wake.count == 50  # every change notified
    finally:
        wake.close()
    with wake:  # closed: a late notification from a Zenoh thread must not raise
        wake.notify_all()


def test_the_trigger_fires_on_an_in_range_state_no_decision_has_seen_and_only_on_that():
    tab = _table()
    trig = ArrivalTrigger(range_m=200.0, max_hz=100.0)
    assert not trig.news(tab, 0.0, 0.0)  # empty table
    tab.feed(_state(1, 1, 500.0), 0.0, sender=1)  # out of range: no decision would change
    assert not trig.news(tab, 0.0, 0.0)
    # the aircraft moving into range of a state it holds is not an arrival: its own position
    # report, which moved it, triggers a decision of its own
    assert not trig.news(tab, 400.0, 0.0)
    tab.feed(_state(1, 2, 510.0), 0.0, sender=1)
    assert trig.news(tab, 400.0, 0.0)  # a new state of it, within 200 m
    v = tab.version
    trig.decided(1.0, v, [tab.get(1)])
    assert not trig.news(tab, 400.0, 0.0)  # considered
    tab.feed(_state(2, 1, 150.0), 0.0, sender=2)  # in range, new
    assert trig.news(tab, 0.0, 0.0)
    assert trig.news(tab, 0.0, 0.0)  # still pending until a decision is made
    # a state arriving while the decision runs (after its version was read) is news afterwards
    v = tab.version
    read = [tab.get(1), tab.get(2)]
    tab.feed(_state(2, 2, 140.0), 0.0, sender=2)
    trig.decided(2.0, v, read)
    assert trig.news(tab, 0.0, 0.0)
    trig.decided(3.0, tab.version, [tab.get(1), tab.get(2)])
    assert not trig.news(tab, 0.0, 0.0)
    # a state that a decision read but left out (stale, out of range) is not news again
    tab.feed(_state(3, 1, 190.0), 0.0, sender=3)
    trig.decided(4.0, tab.version, [tab.get(3)])
    assert not trig.news(tab, 0.0, 0.0)


def test_the_cap_spaces_decisions_by_one_over_the_rate_and_says_how_long_to_wait():
    trig = ArrivalTrigger(range_m=math.inf, max_hz=50.0)
    assert trig.wait_s(0.0) == 0.0  # never decided: at once
    tab = _table()
    trig.decided(10.0, tab.version, [])
    assert trig.wait_s(10.0) == pytest.approx(0.02)
    assert trig.wait_s(10.015) == pytest.approx(0.005)
    assert trig.wait_s(10.02) == 0.0 and trig.wait_s(11.0) == 0.0
    for bad in (0.0, -5.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="max decision rate"):
            ArrivalTrigger(200.0, bad)
