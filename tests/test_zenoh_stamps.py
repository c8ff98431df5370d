"""The neighbour states' Zenoh attachment (publish and telemetry wall clocks), over real
sessions on loopback: what a receiver learns of each state's telemetry time, and that an
older 8-byte attachment is still read."""

import socket
import struct
import threading
import time

from comms.neighbour_msg import NeighbourState, to_wire
from comms.neighbour_table import NeighbourTable
from comms.zenoh_link import STAMP_HISTORY, NeighbourLink, ZenohConfig


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _state(aid, seq):
    return NeighbourState(aid, 0, seq, 0.1 * seq, 5.0 + seq, 6.0, 100.0, 0.0, 20.0, 0.0, 20.0)


class _Arrivals(threading.Condition):
    def __init__(self):
        super().__init__()
        self.count = 0

    def notify_all(self):
        self.count += 1
        super().notify_all()


def _pair(prefix, express=False):
    port = _port()
    cv = _Arrivals()
    ta, tb = NeighbourTable(1), NeighbourTable(2, notify=cv)
    a = NeighbourLink(ZenohConfig(prefix=prefix, listen=(f"tcp/127.0.0.1:{port}",)), 1, ta, express=express)
    b = NeighbourLink(ZenohConfig(prefix=prefix, connect=(f"tcp/127.0.0.1:{port}",)), 2, tb)
    assert not b.wait_for_peers({1}, 10.0) and not a.wait_for_peers({2}, 10.0)
    return a, b, tb, cv


def _publish_until_held(a, tb, cv, seq, **kw):
    """Publish state ``seq`` of aircraft 1 until aircraft 2's table holds it (the first
    samples may go out before the subscription is routed); waits on the table's condition."""
    end = time.monotonic() + 10.0
    while time.monotonic() < end:
        a.publish(_state(1, seq), **kw)
        with cv:
            cv.wait_for(lambda: tb.state_at(1, seq) is not None, timeout=0.2)
        if tb.state_at(1, seq) is not None:
            return True
    return False


def test_the_telemetry_time_travels_with_each_state_and_is_found_by_sequence():
    a, b, tb, cv = _pair("shoal/stamp1", express=True)
    try:
        t_tel = time.time_ns() - 7_000_000  # the telemetry came 7 ms before the publish
        assert _publish_until_held(a, tb, cv, 5, telemetry_ns=t_tel)
        assert b.telemetry_ns(1, 5) == t_tel
        assert b.telemetry_ns(1, 6) is None  # never sent
        assert b.telemetry_ns(3, 5) is None  # never heard of
        assert sum(b.latency_hist) >= 1  # publish -> delivery still histogrammed
        before = time.time_ns()
        assert _publish_until_held(a, tb, cv, 6)  # no telemetry time given: the publish time
        assert before <= b.telemetry_ns(1, 6) <= time.time_ns()
        # a state older than the ring's length is forgotten, not confused with a newer one
        for seq in range(7, 7 + STAMP_HISTORY + 1):
            assert _publish_until_held(a, tb, cv, seq, telemetry_ns=seq)
        assert b.telemetry_ns(1, 7 + STAMP_HISTORY) == 7 + STAMP_HISTORY
        assert b.telemetry_ns(1, 7) is None
    finally:
        a.close()
        b.close()


def test_an_eight_byte_attachment_is_still_read_as_the_publish_time():
    import zenoh

    port = _port()
    cv = _Arrivals()
    tb = NeighbourTable(2, notify=cv)
    b = NeighbourLink(ZenohConfig(prefix="shoal/stamp2", listen=(f"tcp/127.0.0.1:{port}",)), 2, tb)
    cfg = ZenohConfig(prefix="shoal/stamp2", connect=(f"tcp/127.0.0.1:{port}",))
    raw = zenoh.open(cfg.to_zenoh())
    try:
        pub = raw.declare_publisher("shoal/stamp2/state/1")
        end = time.monotonic() + 10.0
        while tb.state_at(1, 3) is None and time.monotonic() < end:
            pub.put(to_wire(_state(1, 3)), attachment=struct.pack("<q", time.time_ns()))
            with cv:
                cv.wait_for(lambda: tb.state_at(1, 3) is not None, timeout=0.2)
        assert tb.state_at(1, 3) is not None
        assert sum(b.latency_hist) >= 1
        assert b.telemetry_ns(1, 3) is None  # an old sender says nothing of its telemetry
        pub.undeclare()
    finally:
        raw.close()
        b.close()
