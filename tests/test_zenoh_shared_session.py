"""Links of one process sharing one Zenoh session and its subscriptions
(NeighbourLink(session=SessionHub(...))), over real sessions on loopback: every table gets
the others' states and not its own, the hub holds one subscription per key whoever asks
for it and lets it go with the last link, a closed link leaves the hub open for the rest,
and a secured configuration (or anything but a hub) is refused."""

import socket
import time
from pathlib import Path

import pytest
import zenoh

from comms.neighbour_msg import NeighbourState
from comms.neighbour_table import NeighbourTable
from comms.zenoh_link import Keys, NeighbourLink, SessionHub, TlsIdentity, ZenohConfig


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _network(stem: str):
    """A router on a free loopback port and the client configuration to reach it."""
    prefix = f"shoal/{stem}{_port()}"
    ep = f"tcp/127.0.0.1:{_port()}"
    router = zenoh.open(ZenohConfig(prefix=prefix, mode="router", listen=(ep,)).to_zenoh())
    return prefix, router, ZenohConfig(prefix=prefix, mode="client", connect=(ep,))


def _state(aid, seq):
    return NeighbourState(aid, 0, seq, 0.1 * seq, 5.0 * aid, 6.0 + seq, 100.0, 0.0, 20.0, 0.0, 20.0)


def _exchange(links, tables, seq, timeout_s=10.0):
    """Every link publishes state ``seq`` until every table holds every other's."""
    want = {i: set(tables) - {i} for i in tables}
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for i, lk in links.items():
            lk.publish(_state(i, seq))
        time.sleep(0.05)
        if all(all(tables[i].state_at(j, seq) is not None for j in want[i]) for i in tables):
            return True
    return False


@pytest.mark.parametrize("cell_m", [None, 200.0])
def test_links_on_one_shared_session_exchange_with_a_link_of_their_own(cell_m):
    prefix, router, cfg = _network("shared")
    shared = SessionHub(cfg)
    tables = {i: NeighbourTable(i) for i in (0, 1, 2)}
    cell0 = None if cell_m is None else (0, 0)
    links = {0: NeighbourLink(cfg, 0, tables[0], cell_m=cell_m, initial_cell=cell0, session=shared),
             1: NeighbourLink(cfg, 1, tables[1], cell_m=cell_m, initial_cell=cell0, session=shared),
             2: NeighbourLink(cfg, 2, tables[2], cell_m=cell_m, initial_cell=cell0)}  # its own session
    try:
        for i, lk in links.items():  # tokens of links on the same session are seen too
            assert not lk.wait_for_peers({0, 1, 2}, 10.0)
        assert _exchange(links, tables, 1)
        for i, t in tables.items():
            assert t.get(i) is None  # its own publication, echoed by the shared session, is dropped
            assert not t.dropped, t.dropped
        assert links[0].received >= 2 and links[1].received >= 2
        links[0].close()  # the shared session stays open for link 1
        assert links[1].routers_connected() == 1
        closed = tables.pop(0)
        del links[0]
        assert _exchange(links, tables, 2)
        # the closed link undeclared what it had on the shared session: no more states for
        # its table, and its token's end reached the link beside it
        assert closed.state_at(1, 2) is None and closed.state_at(2, 2) is None
        end = time.monotonic() + 10.0
        while 0 in links[1].alive_ids and time.monotonic() < end:
            time.sleep(0.05)
        assert 0 not in links[1].alive_ids
    finally:
        for lk in links.values():
            lk.close()
        shared.close()
        router.close()


def test_a_link_that_fails_to_start_takes_back_what_it_declared_on_a_shared_session():
    prefix, router, cfg = _network("shared")
    shared = SessionHub(cfg)
    try:
        bad_table = NeighbourTable(0)
        with pytest.raises(Exception, match="forbidden"):  # its cells are subscribed, its queryable's key is bad
            NeighbourLink(cfg, "#", bad_table, cell_m=200.0, initial_cell=(0, 0), session=shared)
        assert shared.keys == []  # the nine cells and the all-states key went with it
        tables = {1: NeighbourTable(1), 2: NeighbourTable(2)}
        links = {i: NeighbourLink(cfg, i, tables[i], session=shared) for i in tables}
        try:
            assert _exchange(links, tables, 1)
            assert bad_table.state_at(1, 1) is None and bad_table.state_at(2, 1) is None
            k = Keys(prefix)
            assert shared.keys == sorted([k.all_states(), k.all_cells()])  # the all-to-all links' only
        finally:
            for lk in links.values():
                lk.close()
    finally:
        shared.close()
        router.close()


def test_a_secured_configuration_refuses_a_shared_session(tmp_path: Path):
    for name in ("ca.pem", "cert.pem", "key.pem"):
        (tmp_path / name).write_text("x")
    cfg = ZenohConfig(prefix="shoal/sec", connect=("tls/127.0.0.1:7447",),
                      tls=TlsIdentity(tmp_path / "ca.pem", tmp_path / "cert.pem", tmp_path / "key.pem"))
    with pytest.raises(ValueError, match="shared Zenoh session holds one identity"):
        NeighbourLink(cfg, 0, NeighbourTable(0), session=object())
    with pytest.raises(ValueError, match="SessionHub holds one identity"):
        SessionHub(cfg)


def test_a_raw_session_is_not_taken_as_a_shared_one():
    cfg = ZenohConfig(prefix="shoal/a", mode="client", connect=("tcp/127.0.0.1:9",))
    with pytest.raises(TypeError, match="session must be a SessionHub"):
        NeighbourLink(cfg, 0, NeighbourTable(0), session=object())


class _Sample:  # what the hub reads of a Zenoh sample
    def __init__(self, key, data):
        self.key_expr, self.attachment = key, None
        self.payload = type("P", (), {"to_bytes": lambda _self: data})()


def test_a_key_subscribed_again_gets_a_route_of_its_own_and_a_raising_link_keeps_no_sample_from_the_others():
    cfg = ZenohConfig(prefix=f"shoal/route{_port()}", mode="peer")  # no network needed
    k = Keys(cfg.prefix)
    with SessionHub(cfg) as hub:
        got = {"a": [], "b": [], "c": []}

        class Rec:
            def __init__(self, name, fail=False):
                self.name, self.fail = name, fail

            def _take(self, key, data, raw):
                got[self.name].append(data)
                if self.fail:
                    raise RuntimeError("a broken link")

        a, b, c = Rec("a", fail=True), Rec("b"), Rec("c")
        key = k.cell_sub(0, 0)
        sa = hub.subscribe(key, a)
        old = hub._routes[key]
        sa.undeclare()  # the last one: the old subscription's route is emptied ...
        assert hub.keys == []
        hub.subscribe(key, b)
        new = hub._routes[key]
        assert new is not old and old[0] == ()
        hub._deliver(old, _Sample(k.cell(0, 0, 7), b"late"))  # ... so what it still had queued goes nowhere
        assert got == {"a": [], "b": [], "c": []}
        hub.subscribe(key, a)
        hub.subscribe(key, c)
        hub._deliver(new, _Sample(k.cell(0, 0, 7), b"s1"))  # a raises: b and c still get it, once each
        assert got == {"a": [b"s1"], "b": [b"s1"], "c": [b"s1"]}
        assert hub.errors == 1 and hub.samples == 1
    assert hub.samples == 1  # still counted once the hub is closed
    with pytest.raises(RuntimeError, match="closed"):
        hub.subscribe(key, b)


def test_the_hub_holds_one_subscription_per_key_and_feeds_each_link_only_its_own_keys():
    prefix, router, cfg = _network("hub")
    k = Keys(prefix)
    hub = SessionHub(cfg)
    # 0 and 1 in cell (0, 0), 2 in cell (5, 5): far apart, so 2 shares only the all-states key
    cells = {0: (0, 0), 1: (0, 0), 2: (5, 5)}
    tables = {i: NeighbourTable(i) for i in cells}
    links = {i: NeighbourLink(cfg, i, tables[i], cell_m=200.0, initial_cell=cells[i], session=hub) for i in cells}
    other = ZenohConfig(prefix=f"{prefix}x", mode="client", connect=cfg.connect)
    try:
        with pytest.raises(ValueError, match="prefix"):
            NeighbourLink(other, 3, NeighbourTable(3), session=hub)
        with pytest.raises(ValueError, match="callback delivery"):
            NeighbourLink(cfg, 3, NeighbourTable(3), deliver="poll", session=hub)
        around = lambda c: {k.cell_sub(c[0] + dx, c[1] + dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)}
        assert set(hub.keys) == around((0, 0)) | around((5, 5)) | {k.all_states()}  # 19, not 30
        for lk in links.values():
            assert not lk.wait_for_peers(set(cells), 10.0)
        before = hub.samples
        for seq in range(1, 6):  # 0 and 2 publish in their own cells (cell_m 200 m)
            links[0].publish(NeighbourState(0, 0, seq, 0.1 * seq, 10.0, 10.0 + seq, 100.0, 0.0, 20.0, 0.0, 20.0))
            links[2].publish(NeighbourState(2, 0, seq, 0.1 * seq, 1010.0, 1010.0 + seq, 100.0, 0.0, 20.0, 0.0, 20.0))
            time.sleep(0.05)
        end = time.monotonic() + 10.0  # every publication reached the hub
        while (tables[1].state_at(0, 5) is None or hub.samples - before < 10) and time.monotonic() < end:
            time.sleep(0.05)
        time.sleep(0.3)  # and nothing more comes
        assert tables[1].state_at(0, 5) is not None  # 0's cell is 1's cell
        assert tables[0].get(2) is None and tables[1].get(2) is None  # 2's cell is none of theirs
        assert tables[2].get(0) is None and tables[2].get(1) is None
        assert tables[0].get(0) is None and not any(t.dropped for t in tables.values())
        # one sample per publication reached the hub's cell (0, 0) subscription and fed two
        # links (0 drops its own echo), plus 2's own echo: 10 samples, not one per link
        assert hub.samples - before == 10, hub.samples - before
        assert links[1].received == 5 and links[0].received == 0 and links[2].received == 0
        links[0].close()  # 1 still holds the cells around (0, 0)
        assert set(hub.keys) == around((0, 0)) | around((5, 5)) | {k.all_states()}
        links[1].close()  # the last one around (0, 0): its 9 subscriptions go
        assert set(hub.keys) == around((5, 5)) | {k.all_states()}
        links[2].publish(NeighbourState(2, 0, 6, 0.6, 250.0, 10.0, 100.0, 0.0, 20.0, 0.0, 20.0))  # moves to (1, 0)
        assert set(hub.keys) == around((1, 0)) | {k.all_states()}
    finally:
        for lk in links.values():
            lk.close()
        assert hub.keys == []
        hub.close()
        router.close()
    with pytest.raises(RuntimeError, match="closed"):
        hub.subscribe(k.all_states(), links[0])


def test_a_link_on_a_closed_hub_says_so_when_it_publishes():
    cfg = ZenohConfig(prefix=f"shoal/closed{_port()}", mode="peer")
    hub = SessionHub(cfg)
    lk = NeighbourLink(cfg, 0, NeighbourTable(0), session=hub)
    hub.close()
    with pytest.raises(RuntimeError, match="aircraft 0's link: its SessionHub is closed"):
        lk.publish(_state(0, 1))
    lk.close()
