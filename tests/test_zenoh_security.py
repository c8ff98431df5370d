"""Zenoh secured: mutual TLS against the swarm's CA and the router's per-certificate access
control (comms/zenoh_acl.py), with real Zenoh sessions on free loopback ports; the
neighbour table's plausibility checks; one short secured SITL run end to end.

Negative checks ("never arrives") are ordered: the forbidden message is sent first and an
allowed one from the same session after it; once the allowed one has arrived, the
forbidden one would have too (one session's messages keep their order)."""

import json
import math
import threading
import time
from pathlib import Path

import pytest
import zenoh

from comms.lockstep import LockstepCoordinator, LockstepParticipant
from comms.neighbour_msg import NeighbourState, to_wire
from comms.neighbour_table import NeighbourTable, Plausibility
from comms.zenoh_acl import secured_router, swarm_acl
from comms.zenoh_link import NeighbourLink, TlsIdentity, ZenohConfig
from shoal.keys import aircraft_name, create_keys
from tests.zenoh_support import free_port, issue_identity, raw_client

P = "shoal/sectest"
IDS = (0, 1, 2)


@pytest.fixture(scope="module")
def swarm(tmp_path_factory):
    """A secured router (launcher identity, ACL for aircraft 0..2 and participant host0 =
    aircraft-0) and the key store."""
    keys = create_keys(tmp_path_factory.mktemp("keys") / "k", IDS)
    ep = f"tls/127.0.0.1:{free_port()}"
    hub = secured_router(P, ep, keys, IDS, participants={"host0": aircraft_name(0)})
    coord = LockstepCoordinator(hub, ["host0"])
    yield keys, ep, coord
    coord.close()


def _client(keys, ep, name) -> ZenohConfig:
    return ZenohConfig(prefix=P, mode="client", connect=(ep,), tls=TlsIdentity.from_store(keys, name))


def _state(aid, seq, t_s, x=0.0, parked=False, gs=20.0):
    return NeighbourState(aid, 0, seq, t_s, x, 10.0 * aid, 100.0, 0.3, gs, 0.01, gs, parked=parked)


def _wait(pred, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


class _Seen:
    def __init__(self, session, key):
        self.got: list[tuple[str, bytes]] = []
        self._lock = threading.Lock()
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample):
        with self._lock:
            self.got.append((str(sample.key_expr), sample.payload.to_bytes()))

    def keys(self):
        with self._lock:
            return [k for k, _ in self.got]


def _open_fails(cfg) -> str:
    try:
        s = zenoh.open(cfg)
    except Exception as exc:  # zenoh raises ZError: the connection was refused
        return str(exc)
    s.close()
    return ""


def test_the_acl_is_accepted_by_zenoh_and_checks_its_input():
    acl = swarm_acl(P, [0, 1], {"host0": "aircraft-0"})
    assert acl["default_permission"] == "deny" and acl["enabled"] is True
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["own state 1"]["key_exprs"] == [f"{P}/state/1", f"{P}/cell/*/*/1"]
    assert rules["launcher clock"]["key_exprs"] == [f"{P}/clock/tick", f"{P}/launch/**"]
    c = zenoh.Config()
    c.insert_json5("access_control", json.dumps(acl))  # a wrong key name would raise here
    for bad in ("a/*", "a/"):
        with pytest.raises(ValueError, match="plain key"):
            swarm_acl(bad, [0])
    with pytest.raises(ValueError, match="participant"):
        swarm_acl(P, [0], {"h/1": "aircraft-0"})
    with pytest.raises(ValueError, match="tls/HOST:PORT"):
        ZenohConfig(mode="client", connect=("tcp/127.0.0.1:1",),
                    tls=TlsIdentity(Path(__file__), Path(__file__), Path(__file__)))
    with pytest.raises(ValueError, match="needs TLS"):
        ZenohConfig(mode="router", acl_json="{}")


def test_a_session_without_the_swarms_certificate_cannot_connect(swarm, tmp_path):
    keys, ep, _ = swarm
    port = ep.rsplit(":", 1)[1]
    t0 = time.monotonic()
    # plain tcp to the tls port, tls without a certificate, tls with a certificate of another CA
    assert _open_fails(raw_client(f"tcp/127.0.0.1:{port}"))
    assert _open_fails(raw_client(ep, ca=keys.zenoh_ca()))
    rogue = create_keys(tmp_path / "rogue", IDS)  # same names, another CA
    assert _open_fails(raw_client(ep, ca=keys.zenoh_ca(), cert=rogue.zenoh_cert("aircraft-1"),
                                  key=rogue.zenoh_key("aircraft-1")))
    assert _open_fails(raw_client(ep, ca=rogue.zenoh_ca(), cert=rogue.zenoh_cert("launcher"),
                                  key=rogue.zenoh_key("launcher")))
    # the genuine identity connects
    with zenoh.open(_client(keys, ep, "aircraft-1").to_zenoh()) as s:
        assert _wait(lambda: len(list(s.info.routers_zid())) == 1)
    print(f"4 refused connections and one accepted in {time.monotonic() - t0:.2f} s")


def test_an_aircraft_cannot_publish_under_another_aircrafts_key(swarm):
    keys, ep, _ = swarm
    with zenoh.open(_client(keys, ep, "launcher").to_zenoh()) as watcher, \
            zenoh.open(_client(keys, ep, "aircraft-2").to_zenoh()) as victim, \
            zenoh.open(_client(keys, ep, "aircraft-1").to_zenoh()) as forger:
        seen_l = _Seen(watcher, f"{P}/**")
        seen_2 = _Seen(victim, f"{P}/state/*")
        seen_2c = _Seen(victim, f"{P}/cell/*/*/*")
        time.sleep(0.3)  # the subscriptions reach the router (the marker below confirms delivery)
        t = time.time()
        forger.put(f"{P}/state/2", to_wire(_state(2, 99, t)))
        forger.put(f"{P}/cell/0/0/2", to_wire(_state(2, 99, t)))
        forger.put(f"{P}/alive/2", b"x")
        forger.put(f"{P}/other/1", b"x")  # outside the swarm's keys altogether
        forger.put(f"{P}/cell/0/0/1", to_wire(_state(1, 1, t)))
        forger.put(f"{P}/state/1", to_wire(_state(1, 1, t)))  # its own key: the marker
        assert _wait(lambda: f"{P}/state/1" in seen_2.keys() and f"{P}/state/1" in seen_l.keys())
        assert f"{P}/cell/0/0/1" in seen_2c.keys()
        for s in (seen_l, seen_2, seen_2c):
            assert not [k for k in s.keys() if k.endswith("/2") or "/other/" in k], s.keys()
        # a liveliness token or a queryable under aircraft 2's keys is refused too
        # (declarations are kept in variables: a dropped token or queryable is undeclared)
        forged_tok = forger.liveliness().declare_token(f"{P}/alive/2")
        forged_q = forger.declare_queryable(f"{P}/hist/2",
                                            lambda q: q.reply(f"{P}/hist/2", to_wire(_state(2, 5, t))))
        own_q = forger.declare_queryable(f"{P}/hist/1", lambda q: q.reply(f"{P}/hist/1", to_wire(_state(1, 5, t))))
        alive = []
        watch = watcher.liveliness().declare_subscriber(f"{P}/alive/*", lambda s: alive.append(str(s.key_expr)),
                                                        history=True)
        own_tok = forger.liveliness().declare_token(f"{P}/alive/1")  # the marker
        assert _wait(lambda: f"{P}/alive/1" in alive)
        assert f"{P}/alive/2" not in alive, alive
        assert [r.ok.key_expr for r in watcher.get(f"{P}/hist/1", timeout=3.0) if r.ok is not None] == [f"{P}/hist/1"]
        replies = [r.ok for r in watcher.get(f"{P}/hist/2", timeout=1.0) if r.ok is not None]
        assert replies == [], "the forger's queryable answered for aircraft 2"
        for d in (forged_tok, forged_q, own_q, watch, own_tok):
            d.undeclare()


def test_a_payload_naming_another_aircraft_on_its_own_key_is_dropped(swarm):
    """The router lets aircraft 1 publish on state/1 only; the receiver ties the payload's
    id to that key, so a state claiming aircraft 2 is counted and dropped."""
    keys, ep, _ = swarm
    table = NeighbourTable(0, plausibility=Plausibility(roster=frozenset(IDS), time_window_s=10.0))
    with NeighbourLink(_client(keys, ep, "aircraft-0"), 0, table, clock=time.time) as link, \
            zenoh.open(_client(keys, ep, "aircraft-1").to_zenoh()) as forger:
        assert not link.wait_for_peers({0}, 5.0)
        time.sleep(0.3)
        t = time.time()
        forger.put(f"{P}/state/1", to_wire(_state(2, 7, t)))
        forger.put(f"{P}/state/1", to_wire(_state(1, 7, t)))
        assert _wait(lambda: table.get(1) is not None)
        assert table.get(2) is None and table.dropped["sender_mismatch"] == 1, table.dropped


def test_only_the_launcher_publishes_the_clock(swarm):
    keys, ep, coord = swarm
    part = LockstepParticipant(_client(keys, ep, "aircraft-0"), "host0")
    try:
        assert not coord.wait_for_participants(10.0)
        with zenoh.open(_client(keys, ep, "aircraft-1").to_zenoh()) as forger, \
                zenoh.open(_client(keys, ep, "aircraft-2").to_zenoh()) as other:
            time.sleep(0.3)
            import struct

            forger.put(f"{P}/clock/tick", struct.pack("<Qd", 2**64 - 1, math.nan))  # "stop" to everyone
            forger.put(f"{P}/clock/done/host0", struct.pack("<Q", 500))
            forger.put(f"{P}/clock/ready/host0", b"forged")
            forger.put(f"{P}/launch/3", b"x")
            other.put(f"{P}/clock/done/host0", struct.pack("<Q", 600))
            threading.Thread(target=lambda: (g := part.wait(-1, 10.0)) and part.done(g.tick, b"ok"),
                             daemon=True).start()
            res = coord.advance(0, 0.0, timeout_s=10.0)  # the launcher's tick goes through
            assert res.done == {"host0"} and res.reports["host0"] == b"ok"
            assert part._latest.tick == 0, "a forged tick reached the participant"
            assert coord._done["host0"][0] == 0, "a forged done reached the coordinator"
            assert "host0" not in coord.ready
    finally:
        part.close()


def test_a_certificate_of_the_ca_outside_the_roster_gets_nothing_through(swarm):
    keys, ep, _ = swarm
    cert, key = issue_identity(keys, "mallory")
    mallory = zenoh.open(raw_client(ep, ca=keys.zenoh_ca(), cert=cert, key=key))
    try:
        assert _wait(lambda: len(list(mallory.info.routers_zid())) == 1)  # TLS accepts it ...
        heard = _Seen(mallory, f"{P}/**")
        with zenoh.open(_client(keys, ep, "launcher").to_zenoh()) as watcher, \
                zenoh.open(_client(keys, ep, "aircraft-1").to_zenoh()) as a1:
            seen = _Seen(watcher, f"{P}/**")
            time.sleep(0.3)
            mallory.put(f"{P}/state/1", b"x" * 48)
            mallory.put(f"{P}/clock/tick", b"x" * 16)
            genuine = to_wire(_state(1, 3, time.time()))
            a1.put(f"{P}/state/1", genuine)
            assert _wait(lambda: seen.keys() == [f"{P}/state/1"]), seen.keys()
            assert seen.got[0][1] == genuine
            time.sleep(0.3)
            # ... but the ACL lets nothing in or out: mallory hears only its own puts (delivered
            # inside its own session), never aircraft 1's
            assert sorted(heard.keys()) == [f"{P}/clock/tick", f"{P}/state/1"]
            assert genuine not in [p for _, p in heard.got]
    finally:
        mallory.close()


# ------------------------------------------------------------------ plausibility

def _table(**kw):
    return NeighbourTable(0, plausibility=Plausibility(**kw))


def test_implausible_states_are_counted_by_reason_and_never_raise():
    t = 1000.0
    tab = _table(roster=frozenset(range(4)), time_window_s=5.0, parked_max_speed_m_s=3.0)
    assert tab.feed(to_wire(_state(1, 1, t)), t)
    cases = [
        (to_wire(_state(9, 1, t)), "not_in_roster"),
        (to_wire(_state(2, 1, t + 60.0)), "time_window"),  # from the future: fresh for ever
        (to_wire(_state(2, 1, t - 60.0)), "time_window"),
        (to_wire(_state(3, 1, t, parked=True, gs=20.0)), "parked_moving"),
        (to_wire(_state(1, 2, t + 0.1, parked=True, gs=0.0)), "parked_jump"),  # flying at 20 m/s, then parked
        (to_wire(_state(1, 100000, t + 0.1)), "seq_jump"),
        (to_wire(_state(1, 3, t - 3.0)), "time_order"),
        (to_wire(_state(1, 4, t + 0.1, x=5000.0)), "jump"),
        (b"\x00" * 47, "length"),
        (b"SH" + b"\xff" * 46, "version"),
    ]
    for payload, why in cases:
        before = tab.dropped[why]
        assert tab.feed(payload, t) is False, why
        assert tab.dropped[why] == before + 1, (why, tab.dropped)
    assert tab.feed(object(), t) is False and tab.dropped["malformed"] == 1
    assert tab.feed(to_wire(_state(1, 5, t + 0.5, x=10.0)), t + 0.5)  # the genuine track goes on
    assert tab.get(1).seq == 5 and tab.known_ids() == [1]


def test_the_table_is_bounded_by_the_roster():
    t = 50.0
    tab = _table(max_ids=3)
    for a in range(1, 10):
        tab.feed(to_wire(_state(a, 1, t)), t)
    assert tab.known_ids() == [1, 2, 3] and tab.dropped["table_full"] == 6
    ros = _table(roster=frozenset({0, 1, 2}))
    for a in range(1, 10):
        ros.feed(to_wire(_state(a, 1, t)), t)
    assert ros.known_ids() == [1, 2] and ros.dropped["not_in_roster"] == 7


def test_a_forged_state_with_a_higher_sequence_number_does_not_displace_the_genuine_ones():
    """Before: a forged state with seq + 1000 made every genuine state "out of order". Now a
    sequence number that runs ahead of its time is refused, and one that passes (its time
    pushed ahead to match) holds the slot only until the genuine track has been silent on
    it for resync_s; then the genuine states take the aircraft back."""
    tab = _table(roster=frozenset(range(3)), time_window_s=10.0, max_seq_rate_hz=50.0, resync_s=2.0)
    t = 100.0
    for k in range(10):
        assert tab.feed(to_wire(_state(1, k, t + 0.1 * k, x=2.0 * k)), t + 0.1 * k)
    assert not tab.feed(to_wire(_state(1, 1010, t + 1.1, x=20.0)), t + 1.1)
    assert tab.dropped["seq_jump"] == 1
    # a forger who also moves the time ahead (within the window) gets one state in ...
    assert tab.feed(to_wire(_state(1, 400, t + 8.0, x=20.0)), t + 1.1)
    seqs = []
    for k in range(10, 60):  # ... the genuine 20 Hz track carries on
        now = t + 0.1 * k
        tab.feed(to_wire(_state(1, k, now, x=2.0 * k)), now)
        seqs.append(tab.get(1).seq)
    assert tab.resyncs == 1 and tab.get(1).seq == 59, (seqs, tab.dropped)
    taken_back = seqs.index(next(s for s in seqs if s < 400))  # genuine state 10 + i at t + 1.0 + 0.1 i
    held_s = (1.0 + 0.1 * taken_back) - 1.1  # since the forged one arrived
    assert 2.0 < held_s <= 2.0 + 0.1 + 1e-9, held_s  # the first genuine state after resync_s


def test_states_from_a_restarted_sender_are_taken_back():
    tab = _table(resync_s=1.0)
    for k in range(100, 105):
        tab.feed(to_wire(_state(2, k, 10.0 + k * 0.1)), 10.0 + k * 0.1)
    assert not tab.feed(to_wire(_state(2, 0, 21.0)), 20.6)  # restarted: seq 0 (held newest 0.1 s old)
    assert tab.feed(to_wire(_state(2, 1, 22.0)), 22.0)  # silent for > resync_s: taken back
    assert tab.get(2).seq == 1


# ------------------------------------------------------------------ end to end

def test_a_short_secured_sitl_run_flies_with_nothing_dropped(tmp_path):
    from shoal import scenario
    from shoal.sitl import run_sitl

    sc = scenario.load("scenarios/fw_counter_rotating.toml").with_duration(4.0)
    t0 = time.monotonic()
    s = run_sitl(sc, tmp_path, hosts=2)
    wall = time.monotonic() - t0
    print(f"secured SITL, {s['n']} aircraft, 2 hosts, {sc.duration_s:g} s simulated: {wall:.1f} s wall")
    assert s["zenoh_security"] == "mtls+acl" and s["lost_hosts"] == []
    assert s["rows"] == s["n"] * (s["ticks"] + 1)
    assert s["sitl"]["late_ticks"] == 0 and not s["sitl"]["dropped"], s["sitl"]
    # each aircraft's MAVLink link inside its host is signed too: the vehicles accepted
    # signed frames from their companions and refused none
    assert s["mavlink_signing"] == "signed"
    assert s["sitl"]["mavlink_signed_rx"] > 10 * s["n"] and s["sitl"]["mavlink_unsigned_refused"] == 0, s["sitl"]
    assert (tmp_path / "keys" / "zenoh" / "launcher.pem").is_file()
    assert (tmp_path / "keys").stat().st_mode & 0o077 == 0


def test_shoal_router_as_a_process_admits_the_roster_and_enforces_the_acl(tmp_path):
    """``shoal router`` (the real-flight router): aircraft-1 publishes its own state and
    aircraft-2 receives it; aircraft-1 under aircraft-2's key and a session without a
    certificate get nothing through; SIGTERM stops it with exit 0."""
    import signal as _signal
    import subprocess
    import sys

    keys = create_keys(tmp_path / "k", IDS)
    ep = f"tls/127.0.0.1:{free_port()}"
    p = subprocess.Popen([sys.executable, "-m", "shoal.cli", "router", "--keys", str(keys.root), "--listen", ep,
                          "--prefix", P, "--report", "0.5"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True)
    try:
        line = p.stdout.readline()
        assert "listening on" in line and "mutual TLS" in line, line
        assert _open_fails(raw_client(ep)), "a plain session connected to the secured router"
        with zenoh.open(_client(keys, ep, "aircraft-2").to_zenoh()) as victim, \
                zenoh.open(_client(keys, ep, "aircraft-1").to_zenoh()) as sender:
            seen = _Seen(victim, f"{P}/state/*")
            time.sleep(0.3)
            t = time.time()
            sender.put(f"{P}/state/2", to_wire(_state(2, 7, t)))
            sender.put(f"{P}/state/1", to_wire(_state(1, 1, t)))
            assert _wait(lambda: f"{P}/state/1" in seen.keys())
            assert f"{P}/state/2" not in seen.keys()
    finally:
        p.send_signal(_signal.SIGTERM)
        out, _ = p.communicate(timeout=20)
    assert p.returncode == 0 and "stopped" in out and "Traceback" not in out, out


def test_shoal_router_refuses_a_plain_endpoint_and_missing_keys(tmp_path):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "shoal.cli", "router", "--keys", str(tmp_path / "none")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "shoal keys" in r.stderr and "Traceback" not in r.stderr
    keys = create_keys(tmp_path / "k", IDS)
    r = subprocess.run([sys.executable, "-m", "shoal.cli", "router", "--keys", str(keys.root), "--listen",
                        "tcp/127.0.0.1:7447"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "tls/HOST:PORT" in r.stderr


def test_an_aircraft_certificate_cannot_pose_as_the_router(tmp_path):
    """An insider holding aircraft-1's files runs a router with them: aircraft-2's companion
    refuses to connect (the certificate is for clients only and names no host), while the
    launcher's identity on the same port is accepted."""
    keys = create_keys(tmp_path / "k", IDS)
    ep = f"tls/127.0.0.1:{free_port()}"
    fake = ZenohConfig(prefix=P, mode="router", listen=(ep,), tls=TlsIdentity.from_store(keys, aircraft_name(1)))
    with zenoh.open(fake.to_zenoh()):
        why = _open_fails(_client(keys, ep, aircraft_name(2)).to_zenoh())
    assert why, "aircraft-2 connected to a router serving aircraft-1's certificate"
    ep2 = f"tls/127.0.0.1:{free_port()}"
    real = ZenohConfig(prefix=P, mode="router", listen=(ep2,), tls=TlsIdentity.from_store(keys, "launcher"))
    with zenoh.open(real.to_zenoh()):
        assert _open_fails(_client(keys, ep2, aircraft_name(2)).to_zenoh()) == ""
