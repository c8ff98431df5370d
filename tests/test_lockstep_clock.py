"""The lockstep clock over real Zenoh sessions on loopback: no participant runs ahead,
and a participant that dies is reported lost instead of hanging the clock."""

import socket
import threading

import pytest

from comms.lockstep import STOP_TICK, LockstepCoordinator, LockstepParticipant
from comms.zenoh_link import ZenohConfig


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _configs(prefix):
    port = _port()
    hub = ZenohConfig(prefix=prefix, mode="router", listen=(f"tcp/127.0.0.1:{port}",), lease_ms=500)
    spoke = ZenohConfig(prefix=prefix, mode="client", connect=(f"tcp/127.0.0.1:{port}",), lease_ms=500)
    return hub, spoke


def _worker(p: LockstepParticipant, events, lock, stop_after=None):
    last = -1
    while True:
        got = p.wait_tick(last, timeout_s=5.0)
        if got is None:
            return
        tick, _ = got
        if tick == STOP_TICK:  # end of run
            return
        with lock:
            events.append(("done", p.name, tick))
        last = tick
        p.done(tick)
        if stop_after is not None and tick >= stop_after:
            p.close()  # this participant dies
            return


def test_no_participant_runs_ahead_of_the_clock():
    hub, spoke = _configs("shoal/ls1")
    names = ["a", "b", "c"]
    events, lock = [], threading.Lock()
    with LockstepCoordinator(hub, names) as coord:
        parts = [LockstepParticipant(spoke, n) for n in names]
        threads = [threading.Thread(target=_worker, args=(p, events, lock)) for p in parts]
        try:
            for t in threads:
                t.start()
            assert coord.wait_for_participants(5.0) == set()
            for k in range(100):
                with lock:
                    events.append(("tick", k))
                res = coord.advance(k, 0.1 * k, timeout_s=5.0)
                assert res.done == set(names) and not res.lost and not res.late
            coord.stop()
        finally:
            for t in threads:
                t.join(timeout=5)
            for p in parts:
                p.close()
    # every participant did every tick, in order, and tick k+1 was published only after
    # all three had finished tick k
    for n in names:
        assert [e[2] for e in events if e[0] == "done" and e[1] == n] == list(range(100))
    pos = {e: i for i, e in enumerate(events)}
    for k in range(1, 100):
        assert all(pos[("done", n, k - 1)] < pos[("tick", k)] for n in names)


def test_a_dead_participant_is_reported_and_the_clock_goes_on():
    hub, spoke = _configs("shoal/ls2")
    events, lock = [], threading.Lock()
    with LockstepCoordinator(hub, ["a", "b"]) as coord:
        a, b = LockstepParticipant(spoke, "a"), LockstepParticipant(spoke, "b")
        ta = threading.Thread(target=_worker, args=(a, events, lock))
        tb = threading.Thread(target=_worker, args=(b, events, lock, 20))
        try:
            ta.start()
            tb.start()
            assert coord.wait_for_participants(5.0) == set()
            lost_at = None
            for k in range(60):
                res = coord.advance(k, 0.1 * k, timeout_s=3.0)
                if "b" in res.lost and lost_at is None:
                    lost_at = k
                assert "a" in res.done
            # b finished tick 20 and died: it is reported lost at tick 20 (if its death is seen
            # before its last answer) or 21, never later than the lease allows
            assert lost_at is not None and 20 <= lost_at <= 30
            assert "b" in coord.lost
            coord.stop()
        finally:
            ta.join(timeout=5)
            tb.join(timeout=5)
            a.close()
            b.close()
    assert [e[2] for e in events if e[1] == "a"] == list(range(60))
    assert max(e[2] for e in events if e[1] == "b") == 20


def test_names_are_checked():
    with pytest.raises(ValueError, match="plain key chunk"):
        LockstepParticipant(ZenohConfig(prefix="shoal/x"), "a/b")


def test_ready_reports_gate_tick_0_and_ticks_and_dones_carry_bodies():
    hub, spoke = _configs("shoal/ls3")
    with LockstepCoordinator(hub, ["a"], require_ready=True) as coord:
        with LockstepParticipant(spoke, "a") as p:
            # alive is not enough: the coordinator waits for the ready report
            assert coord.wait_for_participants(1.0) == {"a"}
            got = {}
            t = threading.Thread(target=lambda: got.setdefault("first", p.announce_ready(b"hello", 10.0)))
            t.start()
            assert coord.wait_for_participants(10.0) == set()
            assert coord.ready["a"] == b"hello"
            res_box = {}
            c = threading.Thread(target=lambda: res_box.setdefault(
                "r", coord.advance(0, 0.0, timeout_s=10.0, body=b"plan-0")))
            c.start()
            t.join(timeout=10)
            assert got["first"] == (0, 0.0, b"plan-0")
            p.done(0, b"report-0")
            c.join(timeout=10)
            assert res_box["r"].reports == {"a": b"report-0"} and res_box["r"].done == {"a"}
            coord.stop()
            assert p.wait(0, 5.0).tick == STOP_TICK
