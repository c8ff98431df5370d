"""Neighbour-state messages: wire round trip, rejection of bad payloads, the table,
and real Zenoh sessions on loopback (explicit endpoints, multicast scouting off)."""

import math
import socket
import struct
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from comms.neighbour_msg import SIZE, NeighbourState, WireError, from_wire, to_wire
from comms.neighbour_table import NeighbourTable

f32 = lambda lo, hi: st.floats(float(np.float32(lo)), float(np.float32(hi)), width=32)  # noqa: E731


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 65535), st.integers(0, 65535), st.integers(0, 2**32 - 1), st.floats(0, 1e6),
       f32(-1e5, 1e5), f32(-1e5, 1e5), f32(-1e3, 1e4), f32(-3.14, 3.14), f32(0, 150),
       f32(-5, 5), f32(0, 150), st.booleans())
def test_round_trip(aid, group, seq, t, x, y, z, course, gs, w, tas, known):
    s = NeighbourState(aid, group, seq, t, x, y, z, course, gs, w, tas, known)
    data = to_wire(s)
    assert len(data) == SIZE == 48
    assert from_wire(data) == s


def _good():
    return to_wire(NeighbourState(3, 0, 10, 1.5, 10.0, -20.0, 100.0, 0.5, 22.0, 0.1, 22.0))


@pytest.mark.parametrize("mutate, reason", [
    (lambda b: b[:-1], "length"),
    (lambda b: b + b"\x00", "length"),
    (lambda b: b"XX" + b[2:], "magic"),
    (lambda b: b[:2] + bytes([9]) + b[3:], "version"),
    (lambda b: b[:3] + bytes([0x80]) + b[4:], "flags"),
    (lambda b: b[:20] + struct.pack("<f", math.nan) + b[24:], "non_finite"),
    (lambda b: b[:36] + struct.pack("<f", -3.0) + b[40:], "implausible"),
    (lambda b: b[:40] + struct.pack("<f", 99.0) + b[44:], "implausible"),
])
def test_bad_payloads_are_rejected_with_a_reason(mutate, reason):
    with pytest.raises(WireError) as err:
        from_wire(mutate(_good()))
    assert err.value.reason == reason


def test_table_drops_and_counts_bad_input_and_keeps_the_newest():
    t = NeighbourTable(own_id=1)
    rng = np.random.default_rng(0)
    for _ in range(200):
        t.feed(rng.bytes(int(rng.integers(0, 100))), 0.0)
    assert sum(t.dropped.values()) == 200 and t.known_ids() == []
    s = lambda seq, x: NeighbourState(2, 0, seq, float(seq), x, 0.0, 0.0, 0.0, 10.0, 0.0, 10.0)  # noqa: E731
    assert t.feed(to_wire(s(5, 1.0)), 0.0)
    assert not t.feed(to_wire(s(4, 2.0)), 0.0)  # older: out of order
    assert t.get(2).x_m == 1.0 and t.dropped["out_of_order"] == 1
    assert t.feed(to_wire(s(2**32 - 1, 3.0)), 0.0) is False  # far behind, not a wrap
    assert not t.feed(to_wire(NeighbourState(1, 0, 9, 0, 0, 0, 0, 0, 1, 0, 1)), 0.0)  # own echo
    snap = t.snapshot(now_s=7.0)
    assert snap.ids.tolist() == [2] and snap.age_s[0] == pytest.approx(2.0)
    assert np.allclose(snap.vel_m_s[0], [10.0, 0.0])
    assert t.snapshot(now_s=7.0, max_age_s=1.0).ids.size == 0
    t.mark_lost(2)
    assert t.known_ids() == [] and t.lost == {2}


def test_latest_is_the_newest_state_of_every_aircraft_by_id():
    t = NeighbourTable(own_id=0)
    assert t.latest() == []
    for seq in (1, 2):
        for aid in (7, 3, 5):  # fed out of id order
            t.feed(to_wire(NeighbourState(aid, 0, seq, float(seq), 10.0 * aid + seq, 0.0, 0.0, 0.0, 10.0, 0.0, 10.0)),
                   float(seq))
    t.feed(to_wire(NeighbourState(5, 0, 1, 1.0, 51.0, 0.0, 0.0, 0.0, 10.0, 0.0, 10.0)), 3.0)  # a repeat, older
    got = t.latest()
    assert [s.aircraft_id for s in got] == [3, 5, 7] and [s.seq for s in got] == [2, 2, 2]
    assert got == [t.get(j) for j in t.known_ids()]
    t.mark_lost(5)
    assert [s.aircraft_id for s in t.latest()] == [3, 7]


# --------------------------------------------------------------------------- Zenoh

from comms.zenoh_link import NeighbourLink, ZenohConfig  # noqa: E402


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(cond, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.01)
    return cond()


def _state(aid, x, y, seq=1):
    return NeighbourState(aid, 0, seq, 0.1 * seq, x, y, 100.0, 0.0, 20.0, 0.0, 20.0)


def test_two_companions_exchange_states_and_notice_a_lost_neighbour():
    port = _port()
    lost = threading.Event()
    ta, tb = NeighbourTable(1), NeighbourTable(2)
    a = NeighbourLink(ZenohConfig(prefix="shoal/t1", listen=(f"tcp/127.0.0.1:{port}",), lease_ms=500), 1, ta)
    b = NeighbourLink(ZenohConfig(prefix="shoal/t1", connect=(f"tcp/127.0.0.1:{port}",), lease_ms=500), 2, tb,
                      on_lost=lambda aid: lost.set())
    try:
        seq = iter(range(1, 10_000))
        assert _wait(lambda: (a.publish(_state(1, 5.0, 6.0, next(seq))), tb.get(1) is not None)[1])
        assert _wait(lambda: (b.publish(_state(2, 7.0, 8.0, next(seq))), ta.get(2) is not None)[1])
        assert tb.get(1).x_m == 5.0 and ta.get(2).y_m == 8.0
        t0 = time.monotonic()
        a.close()  # aircraft 1 disappears (clean close: token undeclared)
        assert lost.wait(3.0), "neighbour loss noticed through liveliness"
        assert time.monotonic() - t0 < 3.0
        assert 1 in tb.lost and tb.get(1) is None
    finally:
        a.close()
        b.close()


def test_prefixes_keep_two_swarms_apart_and_garbage_is_counted():
    port = _port()
    t_other, t_same = NeighbourTable(8), NeighbourTable(9)
    src = NeighbourLink(ZenohConfig(prefix="shoal/red", listen=(f"tcp/127.0.0.1:{port}",)), 1, NeighbourTable(1))
    other = NeighbourLink(ZenohConfig(prefix="shoal/blue", connect=(f"tcp/127.0.0.1:{port}",)), 8, t_other)
    same = NeighbourLink(ZenohConfig(prefix="shoal/red", connect=(f"tcp/127.0.0.1:{port}",)), 9, t_same)
    try:
        seq = iter(range(1, 10_000))
        assert _wait(lambda: (src.publish(_state(1, 0.0, 0.0, next(seq))), t_same.get(1) is not None)[1])
        # raw garbage on the same key space is dropped and counted by the receiver
        pub = src._session.declare_publisher("shoal/red/state/1")
        assert _wait(lambda: (pub.put(b"\x00garbage"), t_same.dropped["length"] > 0)[1])
        pub.undeclare()
        assert t_other.known_ids() == [] and other.received == 0
    finally:
        for link in (src, other, same):
            link.close()


def test_spatially_keyed_exchange_reaches_only_nearby_cells():
    port = _port()
    cfg = lambda **k: ZenohConfig(prefix="shoal/cells", **k)  # noqa: E731
    tabs = {i: NeighbourTable(i) for i in (1, 2, 3)}
    pos = {1: (10.0, 10.0), 2: (60.0, 10.0), 3: (500.0, 500.0)}  # cell 50 m: 1 and 2 adjacent, 3 far
    links = {1: NeighbourLink(cfg(listen=(f"tcp/127.0.0.1:{port}",)), 1, tabs[1], cell_m=50.0)}
    for i in (2, 3):
        links[i] = NeighbourLink(cfg(connect=(f"tcp/127.0.0.1:{port}",)), i, tabs[i], cell_m=50.0)
    try:
        seq = iter(range(1, 10_000))

        def round_():
            k = next(seq)
            for i, link in links.items():
                link.publish(_state(i, *pos[i], k))
            return tabs[1].get(2) is not None and tabs[2].get(1) is not None

        assert _wait(round_)
        for _ in range(20):
            round_()
        time.sleep(0.2)
        assert tabs[1].get(3) is None and tabs[2].get(3) is None
        assert tabs[3].known_ids() == [] and links[3].received == 0
    finally:
        for link in links.values():
            link.close()


def test_companions_keyed_differently_still_hear_each_other():
    """One companion all-to-all, its neighbour keyed by cells (a swarm configured unevenly):
    each gets the other's states, so a pair within range never goes unseen for a setting."""
    port = _port()
    cfg = lambda **k: ZenohConfig(prefix="shoal/mixed", **k)  # noqa: E731
    t_all, t_cell = NeighbourTable(1), NeighbourTable(2)
    by_all = NeighbourLink(cfg(listen=(f"tcp/127.0.0.1:{port}",)), 1, t_all)
    by_cell = NeighbourLink(cfg(connect=(f"tcp/127.0.0.1:{port}",)), 2, t_cell, cell_m=50.0)
    try:
        seq = iter(range(1, 10_000))

        def round_():
            k = next(seq)
            by_all.publish(_state(1, 10.0, 10.0, k))
            by_cell.publish(_state(2, 60.0, 10.0, k))  # on its cell's key
            return t_all.get(2) is not None and t_cell.get(1) is not None

        assert _wait(round_)
        assert t_all.get(2).x_m == 60.0 and t_cell.get(1).x_m == 10.0
        # moving to another cell keeps the all-to-all publishers' key
        k = next(seq)
        by_cell.publish(_state(2, 260.0, 10.0, k))
        n0 = by_cell.received
        assert _wait(lambda: (by_all.publish(_state(1, 10.0, 10.0, next(seq))), by_cell.received > n0 + 2)[1])
    finally:
        by_all.close()
        by_cell.close()


def test_config_validation():
    with pytest.raises(ValueError, match="mode"):
        ZenohConfig(mode="mesh")
    with pytest.raises(ValueError, match="prefix"):
        ZenohConfig(prefix="shoal/*")


_CHILD = r"""
import sys, time
from comms.neighbour_msg import NeighbourState
from comms.neighbour_table import NeighbourTable
from comms.zenoh_link import NeighbourLink, ZenohConfig
cfg = ZenohConfig(prefix="shoal/kill", mode="client", connect=(sys.argv[1],), lease_ms=1000)
link = NeighbourLink(cfg, 7, NeighbourTable(7))
seq = 0
while True:  # publish until killed
    seq += 1
    link.publish(NeighbourState(7, 0, seq, 0.1 * seq, 1.0, 2.0, 100.0, 0.0, 20.0, 0.0, 20.0))
    print("up", flush=True) if seq == 1 else None
    time.sleep(0.05)
"""


def test_a_killed_aircraft_process_is_noticed_within_the_lease(tmp_path):
    """SIGKILL gives the process no chance to undeclare its token: the router notices the
    dead session by its lease and the neighbour's table forgets it."""
    import os
    import signal
    import subprocess
    import sys

    port = _port()
    lost = threading.Event()
    table = NeighbourTable(1)
    hub = NeighbourLink(ZenohConfig(prefix="shoal/kill", mode="router", listen=(f"tcp/127.0.0.1:{port}",),
                                    lease_ms=1000), 1, table, on_lost=lambda aid: lost.set())
    env = dict(os.environ, PYTHONPATH=os.getcwd())
    child = subprocess.Popen([sys.executable, "-c", _CHILD, f"tcp/127.0.0.1:{port}"], env=env,
                             stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "up"
        assert _wait(lambda: table.get(7) is not None, timeout=10.0)
        t0 = time.monotonic()
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=5)
        assert lost.wait(6.0), "the killed aircraft is reported lost"
        took = time.monotonic() - t0
        # the kernel resets the dead process's TCP link, so this is usually well under the
        # 1 s lease; a silent host (no reset) is bounded by the lease instead
        assert took < 2.0, took
        assert table.get(7) is None and 7 in table.lost
    finally:
        if child.poll() is None:
            child.kill()
        hub.close()


def test_snapshot_at_a_sequence_number_ignores_newer_states():
    t = NeighbourTable(own_id=0)
    for seq in (1, 2, 3):
        t.put(NeighbourState(5, 0, seq, 0.1 * seq, float(seq), 0.0, 0.0, 0.0, 10.0, 0.0, 10.0), 0.0)
    assert t.snapshot(1.0).pos_m[0, 0] == 3.0
    assert t.snapshot(1.0, at_seq=2).pos_m[0, 0] == 2.0
    assert t.snapshot(1.0, at_seq=9).pos_m[0, 0] == 3.0
    assert t.snapshot(1.0, at_seq=0).ids.size == 0


def test_parked_flag_round_trips_and_flying_messages_are_unchanged():
    from comms.neighbour_msg import FLAG_PARKED

    flying = NeighbourState(3, 0, 10, 1.5, 10.0, -20.0, 100.0, 0.5, 22.0, 0.1, 22.0)
    assert to_wire(flying) == _good()  # the v1 bytes of a flying aircraft did not change
    parked = NeighbourState(3, 0, 10, 1.5, 10.0, -20.0, 100.0, 0.5, 22.0, 0.0, 22.0, parked=True)
    data = to_wire(parked)
    assert data[3] & FLAG_PARKED and from_wire(data) == parked


def test_lockstep_reads_take_exactly_one_sequence_number_whatever_the_arrival_order():
    t = NeighbourTable(own_id=0, history=8)
    s = lambda aid, seq: NeighbourState(aid, 0, seq, 0.1 * seq, float(seq), float(aid), 0.0, 0.0, 10.0, 0.0,
                                        10.0)  # noqa: E731
    t.put(s(1, 5), 0.0)
    t.put(s(2, 6), 0.0)
    assert t.missing(5, [1, 2, 3]) == [2, 3]
    assert not t.put(s(2, 5), 0.0)  # late (6 already in), kept for lockstep reads
    assert t.get(2).seq == 6 and t.dropped["out_of_order"] == 1
    assert t.missing(5, [1, 2]) == [] and [x.aircraft_id for x in t.states_at(5, [2, 1])] == [1, 2]
    assert t.state_at(2, 5).x_m == 5.0 and t.state_at(2, 6).x_m == 6.0
    assert not t.put(s(2, 5), 0.0) and t.dropped["duplicate"] == 1
    t.mark_lost(3)
    assert t.missing(5, [1, 2, 3]) == []  # a lost neighbour is not waited for


def test_a_state_published_before_the_subscriber_existed_is_fetched_from_the_queryable():
    """The lockstep gap this closes: a sample sent before a subscription is routed is
    never delivered; the receiver asks the sender's queryable for it by sequence number."""
    port = _port()
    ta, tb = NeighbourTable(1), NeighbourTable(2)
    a = NeighbourLink(ZenohConfig(prefix="shoal/q1", mode="router", listen=(f"tcp/127.0.0.1:{port}",)), 1, ta)
    try:
        for seq in (1, 2, 3):
            a.publish(_state(1, 10.0 * seq, 0.0, seq))  # nobody is listening yet
        b = NeighbourLink(ZenohConfig(prefix="shoal/q1", mode="client", connect=(f"tcp/127.0.0.1:{port}",)), 2,
                          tb)
        try:
            assert b.wait_for_peers({1, 2}, 10.0) == set()
            assert tb.state_at(1, 2) is None
            assert _wait(lambda: (b.fetch(1, 2), tb.state_at(1, 2) is not None)[1], timeout=10.0)
            assert tb.state_at(1, 2).x_m == 20.0 and b.fetched >= 1
            assert tb.state_at(1, 1) is None and tb.state_at(1, 3) is None  # only what was asked
            # and the live exchange carries the wall-clock attachment for latency
            assert _wait(lambda: (a.publish(_state(1, 0.0, 0.0, 4)), sum(b.latency_hist) > 0)[1])
        finally:
            b.close()
    finally:
        a.close()
