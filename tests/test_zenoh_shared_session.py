"""Links of one process sharing one Zenoh session (NeighbourLink(session=...)), over real
sessions on loopback: every table gets the others' states and not its own, a closed link
leaves the shared session open for the rest, and a secured configuration refuses it."""

import socket
import time
from pathlib import Path

import pytest
import zenoh

from comms.neighbour_msg import NeighbourState
from comms.neighbour_table import NeighbourTable
from comms.zenoh_link import NeighbourLink, TlsIdentity, ZenohConfig


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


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
    prefix = f"shoal/shared{_port()}"
    ep = f"tcp/127.0.0.1:{_port()}"
    router = zenoh.open(ZenohConfig(prefix=prefix, mode="router", listen=(ep,)).to_zenoh())
    cfg = ZenohConfig(prefix=prefix, mode="client", connect=(ep,))
    shared = zenoh.open(cfg.to_zenoh())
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
    prefix = f"shoal/shared{_port()}"
    ep = f"tcp/127.0.0.1:{_port()}"
    router = zenoh.open(ZenohConfig(prefix=prefix, mode="router", listen=(ep,)).to_zenoh())
    cfg = ZenohConfig(prefix=prefix, mode="client", connect=(ep,))
    shared = zenoh.open(cfg.to_zenoh())
    try:
        bad_table = NeighbourTable(0)
        with pytest.raises(Exception):  # fails after its first subscription is declared
            NeighbourLink(cfg, 0, bad_table, cell_m=200.0, initial_cell=("x",), session=shared)
        tables = {1: NeighbourTable(1), 2: NeighbourTable(2)}
        links = {i: NeighbourLink(cfg, i, tables[i], session=shared) for i in tables}
        try:
            assert _exchange(links, tables, 1)
            assert bad_table.state_at(1, 1) is None and bad_table.state_at(2, 1) is None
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
