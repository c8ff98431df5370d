"""How a SITL host waits for a tick's neighbour states (shoal.sitl.host._wait_for_states).

The tables are real (comms.neighbour_table); the links stand in for Zenoh subscriptions: each
poll() hands its table the samples that have "arrived" by then (the real Zenoh path is flown
end to end in tests/test_sitl.py). What is checked here is the waiting itself: every link is
looked at once, then only the links of aircraft still short of a state, then every link
once more as the wait ends, and nothing is fetched that came in time; and what a tick plan
says each aircraft waits for (its answers are kept per plan, so a caller's list must be its
own).
"""

from __future__ import annotations

from types import SimpleNamespace

from comms.neighbour_msg import NeighbourState, to_wire
from comms.neighbour_table import NeighbourTable
from shoal.sitl.host_aircraft import Arrivals
from shoal.sitl.host import _wait_for_states

K = 7  # the tick waited for


def _state(aid: int, seq: int) -> bytes:
    return to_wire(NeighbourState(aid, 0, seq, 0.1 * seq, 10.0 * aid, 0.0, 100.0, 0.0, 20.0, 0.0, 20.0))


class _Link:
    """Feeds its table ``arrivals[n]`` (payloads) on its n-th poll; counts polls and fetches."""

    def __init__(self, table: NeighbourTable, arrivals: dict[int, list[bytes]]) -> None:
        self.table, self.arrivals = table, arrivals
        self.polls = 0
        self.fetches: list[tuple[int, int]] = []

    def poll(self) -> int:
        got = self.arrivals.get(self.polls, [])
        self.polls += 1
        for payload in got:
            self.table.feed(payload, 0.1 * K)
        return len(got)

    def fetch(self, sender: int, seq: int) -> None:
        self.fetches.append((sender, seq))


def _aircraft(aid: int, arrivals: dict[int, list[bytes]], notify: Arrivals):
    table = NeighbourTable(aid, notify=notify)
    return SimpleNamespace(aid=aid, table=table, link=_Link(table, arrivals))


def test_after_one_look_only_the_links_still_waiting_are_polled():
    notify = Arrivals()
    a = _aircraft(1, {0: [_state(5, K)]}, notify)  # its neighbour's state is there at once
    b = _aircraft(2, {3: [_state(6, K)]}, notify)  # its neighbour's comes on the 4th look
    parked = _aircraft(3, {}, notify)  # decides nothing: not waited for, looked at once
    complete, fetches = _wait_for_states(K, [(a, [5]), (b, [6])], notify, wait_s=5.0,
                                         links=[a.link, b.link, parked.link])
    assert complete and fetches == 0
    assert [s.aircraft_id for s in a.table.states_at(K, [5])] == [5]
    assert [s.aircraft_id for s in b.table.states_at(K, [6])] == [6]
    # the first look, then none until the wait ends, then one more look at every link
    assert a.link.polls == 2 and parked.link.polls == 2
    assert b.link.polls == 5  # looked at until its state came (the 4th look), then the last look
    assert a.link.fetches == b.link.fetches == []


def test_a_state_that_comes_at_the_last_look_counts_the_wait_complete():
    """The last look at every link, as the deadline passes, can bring the missing state: the
    decision will have it, so the tick is not counted late."""
    notify = Arrivals()
    a = _aircraft(1, {0: [_state(5, K)]}, notify)
    # a parked aircraft's link, which brings a's missing state on its second poll (standing in
    # for a state that lands in a queue only the last look drains)
    b = _aircraft(2, {}, notify)
    late = _state(6, K)
    polls = []

    def b_poll() -> int:
        polls.append(1)
        if len(polls) == 2:
            a.table.feed(late, 0.1 * K)
        return 0

    b.link.poll = b_poll
    complete, _ = _wait_for_states(K, [(a, [5, 6])], notify, wait_s=0.005, links=[a.link, b.link])
    assert len(polls) == 2  # the first look and the last
    assert complete and [s.aircraft_id for s in a.table.states_at(K, [5, 6])] == [5, 6]


def test_a_state_that_does_not_come_is_fetched_and_the_wait_ends_incomplete():
    notify = Arrivals()
    a = _aircraft(1, {0: [_state(5, K)]}, notify)  # 6's state never comes
    complete, fetches = _wait_for_states(K, [(a, [5, 6])], notify, wait_s=0.5, links=[a.link])
    assert not complete and fetches >= 1
    assert a.link.fetches and set(a.link.fetches) == {(6, K)}
    assert a.link.polls > 1  # still waiting: still looked at


def test_a_plans_expected_neighbours_are_the_3x3_cells_and_each_caller_gets_its_own_list():
    import numpy as np

    from shoal.sitl.plan import TickPlan, decode_plan, encode_plan

    present = np.array([True, True, False, True, True])
    cells = np.array([[0, 0], [1, 1], [0, 0], [3, 0], [-1, 0]])
    plan = decode_plan(encode_plan(TickPlan((), present, cells, True)), 5)
    # spatially keyed: the present aircraft in the 3 x 3 cells around one's own, itself left out
    assert plan.expected(0) == [1, 4] and plan.expected(3) == [] and plan.expected(4) == [0]
    got = plan.expected(0)
    got.append(99)  # a caller's list is its own
    assert plan.expected(0) == [1, 4]
    everyone = decode_plan(encode_plan(TickPlan((), present, cells, False)), 5)
    assert everyone.expected(1) == [0, 3, 4]
