"""MAVLink 2 signing (comms.mavlink_signing) against MAVProxy's key, pymavlink's signing and
ArduPilot's rules; a real Vehicle on real UDP sockets refusing unsigned, wrongly signed and
replayed frames and counting them; SETUP_SIGNING as ArduPilot takes it; a pymavlink mavutil
connection (what MAVProxy uses) and shoal's own companion flying a vehicle signed; and, with
SHOAL_ARDUPLANE, ArduPlane SITL set up and flown signed by ``shoal fly``.

Vehicle tests run in lockstep (the vehicle stepped by 1/60 s of simulated time, the client
drained after every step); the signing clock is the wall clock.
"""

from __future__ import annotations

import contextlib
import math
import os
import socket
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from aircraft.vehicle import Vehicle, VehicleConfig, VehicleError
from comms.ardupilot import PlaneMode
from comms.mavlink_signing import (
    MAX_STREAMS,
    NEW_STREAM_LAG,
    SIGNING_EPOCH_UNIX_S,
    SigningConfig,
    SigningError,
    SigningState,
    Verdict,
    key_from_file,
    key_from_passphrase,
    sign_frame,
    timestamp_from_unix,
    write_passphrase_file,
)
from mavlink_support import Lockstep, send_bank

ML = mavutil.mavlink
DT = 1.0 / 60.0
PASSPHRASE = "shoal-test-passphrase-1"
KEY = key_from_passphrase(PASSPHRASE)
OTHER_KEY = key_from_passphrase("not-the-key")
GUIDED = 15


def now_ts() -> int:
    return timestamp_from_unix(time.time())


def hb_frame(mav) -> bytes:
    return bytes(mavlink2.MAVLink_heartbeat_message(ML.MAV_TYPE_GCS, ML.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3).pack(mav))


# ------------------------------------------------------------------ key and timestamps
def test_the_key_of_a_passphrase_is_mavproxys():
    mod = pytest.importorskip("MAVProxy.modules.mavproxy_signing",
                              reason="MAVProxy is not installed (the Makefile installs it for the tests)")
    SigningModule = mod.SigningModule

    for phrase in (PASSPHRASE, "a", "correct horse battery staple"):
        # MAVProxy's own method (it uses nothing of the module's state)
        assert key_from_passphrase(phrase) == SigningModule.passphrase_to_key(None, phrase)
    assert len(KEY) == 32 and KEY != OTHER_KEY


def test_a_key_file_must_be_private_and_hold_a_passphrase(tmp_path):
    p = write_passphrase_file(tmp_path / "k.passphrase", PASSPHRASE)
    assert key_from_file(p) == KEY
    os.chmod(p, 0o644)
    with pytest.raises(SigningError, match="chmod 600"):
        key_from_file(p)
    empty = tmp_path / "empty"
    empty.write_text("\n")
    os.chmod(empty, 0o600)
    with pytest.raises(SigningError, match="empty"):
        key_from_file(empty)
    with pytest.raises(SigningError, match="No such file"):
        key_from_file(tmp_path / "missing")
    with pytest.raises(SigningError, match="ASCII"):
        key_from_passphrase("schlüssel")


def test_own_timestamps_increase_strictly_and_never_fall_behind_the_clock():
    wall = [SIGNING_EPOCH_UNIX_S + 1000.0]
    st = SigningState(SigningConfig(KEY), clock=lambda: wall[0])
    seen = []
    for step_s in (0.0, 0.0, 1.0, -5.0, -5.0, 0.00001, 30.0, -100.0, 0.0):
        wall[0] += step_s
        ts = st.next_timestamp()
        assert ts >= timestamp_from_unix(wall[0])  # never behind the clock
        seen.append(ts)
    assert all(b > a for a, b in zip(seen, seen[1:]))  # strictly increasing, also when the clock steps back
    assert timestamp_from_unix(SIGNING_EPOCH_UNIX_S + 1.0) == 100_000  # 10 us units since 2015-01-01


# ------------------------------------------------------------- interoperability with pymavlink
def test_shoal_and_pymavlink_accept_each_others_signed_frames():
    tx_mav = mavlink2.MAVLink(None, 7, 1)
    st = SigningState(SigningConfig(KEY, link_id=4))
    f = st.sign(hb_frame(tx_mav))
    rx = mavlink2.MAVLink(None)
    rx.signing.secret_key = KEY
    rx.signing.timestamp = now_ts()
    m = rx.decode(bytearray(f))
    assert m.get_signed() and m.get_link_id() == 4 and rx.signing.goodsig_count == 1

    pm = mavlink2.MAVLink(None, 9, 2)
    pm.signing.secret_key, pm.signing.sign_outgoing, pm.signing.link_id = KEY, True, 3
    pm.signing.timestamp = now_ts()
    g = bytes(mavlink2.MAVLink_heartbeat_message(1, 3, 0, 0, 0, 3).pack(pm))
    rx2 = SigningState(SigningConfig(KEY))
    assert rx2.check(g, 0, 9, 2) is Verdict.SIGNED
    assert rx2.streams == {(9, 2, 3): int.from_bytes(g[-12:-6], "little")}


# ---------------------------------------------------------------------- ArduPilot's rules
def _signed(key, src=(5, 1), link_id=0, ts=None):
    mav = mavlink2.MAVLink(None, *src)
    return sign_frame(hb_frame(mav), key, link_id, now_ts() if ts is None else ts)


def test_verification_follows_mavlink_signature_check():
    st = SigningState(SigningConfig(KEY))
    t0 = now_ts()
    a = _signed(KEY, ts=t0)
    assert st.check(a, 0, 5, 1) is Verdict.SIGNED
    assert st.check(a, 0, 5, 1) is Verdict.REPLAY  # the same frame again
    assert st.check(_signed(KEY, ts=t0 - 1), 0, 5, 1) is Verdict.REPLAY  # older on a known stream
    assert st.check(_signed(KEY, ts=t0 + 1), 0, 5, 1) is Verdict.SIGNED
    assert st.check(_signed(OTHER_KEY, ts=t0 + 2), 0, 5, 1) is Verdict.BAD_SIGNATURE
    unsigned = hb_frame(mavlink2.MAVLink(None, 5, 1))
    assert st.check(unsigned, 0, 5, 1) is Verdict.UNSIGNED
    # a new stream (another link id) may lag the receiver's time by 60 s, not more
    assert st.check(_signed(KEY, link_id=1, ts=now_ts() - NEW_STREAM_LAG + 200_000), 0, 5, 1) is Verdict.SIGNED
    assert st.check(_signed(KEY, link_id=2, ts=now_ts() - NEW_STREAM_LAG - 200_000), 0, 5, 1) is Verdict.STALE
    c = st.counters
    assert (c.signed_accepted, c.replayed, c.bad_signature, c.unsigned_refused, c.stale) == (3, 2, 1, 1, 1)


def test_a_forged_frame_cannot_block_the_genuine_stream():
    """pymavlink's check_signature records the timestamp before checking the signature; the
    MAVLink C library (ArduPilot) checks the signature first. shoal does as ArduPilot."""
    far = now_ts() + 10 * 365 * 86400 * 100_000
    forged = _signed(OTHER_KEY, ts=far)
    st = SigningState(SigningConfig(KEY))
    assert st.check(forged, 0, 5, 1) is Verdict.BAD_SIGNATURE
    assert st.check(_signed(KEY), 0, 5, 1) is Verdict.SIGNED
    # pymavlink itself would now refuse the genuine frame:
    pm = mavlink2.MAVLink(None)
    pm.signing.secret_key = KEY
    pm.signing.timestamp = now_ts()
    with pytest.raises(mavlink2.MAVError):
        pm.decode(bytearray(forged))
    with pytest.raises(mavlink2.MAVError, match="signature"):
        pm.decode(bytearray(_signed(KEY)))


def test_at_most_16_streams_and_radio_status_passes_unsigned():
    st = SigningState(SigningConfig(KEY))
    for link in range(MAX_STREAMS):
        assert st.check(_signed(KEY, link_id=link), 0, 5, 1) is Verdict.SIGNED
    assert st.check(_signed(KEY, link_id=MAX_STREAMS), 0, 5, 1) is Verdict.STREAMS_FULL
    rs = bytes(mavlink2.MAVLink_radio_status_message(200, 190, 90, 10, 10, 0, 0).pack(mavlink2.MAVLink(None, 51, 68)))
    assert st.check(rs, ML.MAVLINK_MSG_ID_RADIO_STATUS, 51, 68) is Verdict.UNSIGNED_ALLOWED  # GCS_Signing.cpp accept_list
    assert st.counters.let_in == 1 and st.counters.streams_full == 1


# ------------------------------------------------------------------ a raw ground station
class RawGcs:
    """A ground station on a plain UDP socket: packs with pymavlink, signs (or not) as told,
    and reads the vehicle's frames with pymavlink's parser holding ``read_key`` (so a
    vehicle frame that parses was signed with that key, when one is given)."""

    def __init__(self, address, sysid=255, compid=190, read_key=None):
        self.address = address
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.mav = mavlink2.MAVLink(None, sysid, compid)
        self.rx = mavlink2.MAVLink(None)
        self.rx.robust_parsing = True
        if read_key is not None:
            self.rx.signing.secret_key = read_key
            self.rx.signing.timestamp = now_ts()
        self.received = []
        self.signed_rx = 0
        self.unsigned_rx = 0

    def send(self, wire_msg, key=None, link_id=0, ts=None) -> bytes:
        buf = bytes(wire_msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        if key is not None:
            buf = sign_frame(buf, key, link_id, now_ts() if ts is None else ts)
        self.sock.sendto(buf, self.address)
        return buf

    def raw(self, data: bytes) -> None:
        self.sock.sendto(data, self.address)

    def drain(self):
        new = []
        while True:
            try:
                data = self.sock.recv(65535)
            except BlockingIOError:
                return new
            except ConnectionRefusedError:  # an earlier datagram found no one listening yet
                continue
            signed = len(data) > 2 and data[0] == 0xFD and data[2] & 1
            for m in self.rx.parse_buffer(data) or []:
                if m.get_type() == "BAD_DATA":
                    continue
                if signed:
                    self.signed_rx += 1
                else:
                    self.unsigned_rx += 1
                new.append(m)
                self.received.append(m)

    def close(self):
        self.sock.close()


@contextlib.contextmanager
def signed_vehicle(tmp_path, key_file=True, **cfg):
    kf = write_passphrase_file(tmp_path / "aircraft-0.passphrase", PASSPHRASE) if key_file else None
    with Vehicle(VehicleConfig(port=0, sysid=3, signing_key_file=kf, **cfg)) as v:
        yield v


def run(v, gcs, seconds, until=None):
    for _ in range(int(math.ceil(seconds / DT))):
        v.step(DT)
        for m in gcs.drain():
            if until is not None and until(m):
                return m
    return None


def set_mode_msg(mode=GUIDED, target=3):
    return mavlink2.MAVLink_command_long_message(target, 1, ML.MAV_CMD_DO_SET_MODE, 0,
                                                 ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode, 0, 0, 0, 0, 0)


def is_ack(m, cmd=ML.MAV_CMD_DO_SET_MODE):
    return m.get_type() == "COMMAND_ACK" and m.command == cmd


def test_a_signing_vehicle_refuses_unsigned_wrongly_signed_and_replayed_frames_and_counts_them(tmp_path):
    with signed_vehicle(tmp_path) as v:
        gcs = RawGcs(v.address, read_key=KEY)
        try:
            assert v.plane_mode is PlaneMode.FLY_BY_WIRE_B
            gcs.send(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3), key=KEY)  # signed hello: a peer
            run(v, gcs, 1.2)
            # the vehicle's own telemetry is signed with the key (pymavlink verified it)
            assert gcs.signed_rx > 10 and gcs.unsigned_rx == 0 and gcs.rx.signing.goodsig_count == gcs.signed_rx
            gcs.send(set_mode_msg())  # unsigned
            gcs.send(set_mode_msg(), key=OTHER_KEY)  # signed with a random key
            assert run(v, gcs, 1.0, until=is_ack) is None
            assert v.plane_mode is PlaneMode.FLY_BY_WIRE_B
            c = v.counters
            assert (c.unsigned_refused, c.bad_signature, c.commands_rx) == (1, 1, 0)
            assert v.link_counters.frames_unauthenticated == 2

            good = gcs.send(set_mode_msg(mode=12), key=KEY)  # LOITER, correctly signed
            ack = run(v, gcs, 1.0, until=is_ack)
            assert ack is not None and ack.result == ML.MAV_RESULT_ACCEPTED and ack.get_signed()
            assert v.plane_mode is PlaneMode.LOITER and v.counters.signed_rx == 2
            # the same datagram replayed later: refused
            gcs.send(set_mode_msg(mode=6), key=KEY)  # FBWB, signed, fresh: accepted
            assert run(v, gcs, 1.0, until=is_ack) is not None and v.plane_mode is PlaneMode.FLY_BY_WIRE_B
            gcs.raw(good)
            assert run(v, gcs, 1.0, until=is_ack) is None
            assert v.plane_mode is PlaneMode.FLY_BY_WIRE_B and v.counters.replayed == 1
            # a stale new stream (another link id, 2 minutes old): refused too
            gcs.send(set_mode_msg(mode=12), key=KEY, link_id=9, ts=now_ts() - 2 * NEW_STREAM_LAG)
            assert run(v, gcs, 1.0, until=is_ack) is None
            assert v.plane_mode is PlaneMode.FLY_BY_WIRE_B and v.counters.replayed == 2
            assert v.counters.signed_rx == 3 and v.counters.handler_errors == 0
        finally:
            gcs.close()


def test_refused_senders_do_not_become_peers(tmp_path):
    with signed_vehicle(tmp_path) as v:
        rogue = RawGcs(v.address)
        try:
            rogue.send(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
            run(v, rogue, 1.5)
            assert rogue.received == [] and v.link.peers == ()
        finally:
            rogue.close()


def test_a_radio_status_let_in_unsigned_does_not_make_its_sender_a_peer(tmp_path):
    """RADIO_STATUS passes ArduPilot's rules unsigned (a radio's own report); it must not
    buy its sender a peer slot, telemetry or the known peers' budget."""
    with signed_vehicle(tmp_path) as v:
        rogue = RawGcs(v.address)
        try:
            for _ in range(20):
                rogue.send(mavlink2.MAVLink_radio_status_message(200, 190, 100, 10, 5, 0, 0))
                run(v, rogue, 0.05)
            run(v, rogue, 1.0)
            assert v.link.peers == () and rogue.received == []
            assert v.link.signing.counters.let_in >= 20  # they were let in, as ArduPilot does
        finally:
            rogue.close()


# ------------------------------------------------------------------------ SETUP_SIGNING
def setup_msg(key, ts, target=3):
    return mavlink2.MAVLink_setup_signing_message(target, 1, list(key), ts)


def test_setup_signing_as_ardupilot_takes_it(tmp_path):
    with signed_vehicle(tmp_path, key_file=False, start_armed=False) as v:
        gcs = RawGcs(v.address)
        try:
            gcs.send(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
            run(v, gcs, 1.2)
            assert v.signing is None and gcs.unsigned_rx > 0
            # no key yet: an unsigned SETUP_SIGNING is taken (ArduPilot: unsigned frames pass
            # while no key is set); the vehicle then signs everything
            gcs.send(setup_msg(KEY, now_ts()))
            run(v, gcs, 0.2)
            assert v.signing is not None and v.counters.setup_signing_accepted == 1
            gcs.rx.signing.secret_key, gcs.rx.signing.timestamp = KEY, now_ts()
            n_signed = gcs.signed_rx
            run(v, gcs, 1.2)
            assert gcs.signed_rx > n_signed and gcs.rx.signing.badsig_count == 0
            # now an unsigned SETUP_SIGNING (an attacker's key) is refused by the link
            gcs.send(setup_msg(OTHER_KEY, now_ts()))
            run(v, gcs, 0.2)
            assert v.signing.key == KEY and v.counters.unsigned_refused == 1
            # a signed one rotates the key (disarmed)
            gcs.send(setup_msg(OTHER_KEY, now_ts()), key=KEY)
            run(v, gcs, 0.2)
            assert v.signing.key == OTHER_KEY and v.counters.setup_signing_accepted == 2
            # armed: refused with ArduPilot's words, key unchanged
            arm = mavlink2.MAVLink_command_long_message(3, 1, ML.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            gcs.rx.signing.secret_key = OTHER_KEY
            gcs.send(arm, key=OTHER_KEY)
            assert run(v, gcs, 1.0, until=lambda m: is_ack(m, ML.MAV_CMD_COMPONENT_ARM_DISARM)) is not None
            assert v.armed
            gcs.send(setup_msg(KEY, now_ts()), key=OTHER_KEY)
            st = run(v, gcs, 0.5, until=lambda m: m.get_type() == "STATUSTEXT")
            assert st is not None and st.text == "ERROR: Won't setup signing when armed"
            assert v.signing.key == OTHER_KEY and v.counters.setup_signing_refused == 1
            # disarmed again, an all-zero key with timestamp 0 (signed) turns signing off
            disarm = mavlink2.MAVLink_command_long_message(3, 1, ML.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196,
                                                           0, 0, 0, 0, 0)
            gcs.send(disarm, key=OTHER_KEY)
            run(v, gcs, 0.5)
            assert not v.armed
            gcs.send(setup_msg(bytes(32), 0), key=OTHER_KEY)
            run(v, gcs, 0.2)
            assert v.signing is None
            gcs.rx.signing.secret_key = None  # the vehicle's frames are unsigned again
            gcs.send(set_mode_msg(mode=12))  # unsigned, accepted again
            assert run(v, gcs, 1.0, until=is_ack) is not None and v.plane_mode is PlaneMode.LOITER
            assert v.counters.handler_errors == 0
        finally:
            gcs.close()


def test_setup_signing_for_another_system_is_ignored(tmp_path):
    with signed_vehicle(tmp_path, key_file=False, start_armed=False) as v:
        gcs = RawGcs(v.address)
        try:
            gcs.send(setup_msg(KEY, now_ts(), target=42))
            run(v, gcs, 0.3)
            assert v.signing is None and v.counters.wrong_target == 1
        finally:
            gcs.close()


def test_a_bad_key_file_stops_the_vehicle_saying_why(tmp_path):
    p = tmp_path / "open.passphrase"
    p.write_text(PASSPHRASE)
    os.chmod(p, 0o644)
    with pytest.raises(VehicleError, match="chmod 600"):
        Vehicle(VehicleConfig(port=0, signing_key_file=p))


def test_the_vehicle_command_line_takes_a_signing_key_file(tmp_path):
    import subprocess
    import sys

    kf = write_passphrase_file(tmp_path / "k.passphrase", PASSPHRASE)
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    p = subprocess.Popen([sys.executable, "-m", "aircraft.vehicle", "--sysid", "3", "--port", str(port),
                          "--signing-key", str(kf), "--duration", "25"], stderr=subprocess.PIPE, text=True)
    gcs = RawGcs(("127.0.0.1", port), read_key=KEY)
    try:
        def wait(pred, seconds):
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end:
                for m in gcs.drain():
                    if pred(m):
                        return m
                time.sleep(0.02)
            return None

        heard = None
        t_end = time.monotonic() + 15.0
        while heard is None and time.monotonic() < t_end:  # the process starts (JSBSim) ...
            gcs.send(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3), key=KEY)
            heard = wait(lambda m: m.get_type() == "HEARTBEAT", 0.5)
        assert heard is not None and heard.get_signed()
        gcs.send(set_mode_msg(mode=12))  # unsigned: no answer
        assert wait(is_ack, 1.5) is None
        gcs.send(set_mode_msg(mode=12), key=KEY)
        ack = wait(is_ack, 2.0)
        assert ack is not None and ack.result == ML.MAV_RESULT_ACCEPTED and ack.get_signed()
        assert gcs.unsigned_rx == 0
    finally:
        gcs.close()
        p.send_signal(2)  # SIGINT: the vehicle stops and prints its counters
        _, err = p.communicate(timeout=20)
    assert "MAVLink signing on" in err and "unsigned refused 1" in err, err


# --------------------------------------------------------- MAVProxy's way: mavutil + setup_signing
def test_a_mavutil_connection_with_setup_signing_flies_the_vehicle_signed(tmp_path, monkeypatch):
    """What MAVProxy's ``signing key PASSPHRASE`` does to its links: setup_signing(key,
    sign_outgoing=True) on a mavutil connection (RADIO_STATUS / RADIO let in unsigned).
    MAVProxy speaks MAVLink 2 by setting MAVLINK20 (mavproxy.py); so does this test."""
    monkeypatch.setenv("MAVLINK20", "1")
    with signed_vehicle(tmp_path) as v:
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{v.address[1]}", source_system=255, source_component=190,
                                          dialect="ardupilotmega")
        conn.setup_signing(KEY, sign_outgoing=True,
                           allow_unsigned_callback=lambda mav, msg_id: msg_id in (109, 166))
        try:
            conn.mav.heartbeat_send(ML.MAV_TYPE_GCS, ML.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            ls = Lockstep(v, conn, DT)
            assert ls.run_until(lambda m: m.get_type() == "HEARTBEAT", 2.0) is not None
            conn.mav.command_long_send(3, 1, ML.MAV_CMD_DO_SET_MODE, 0, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                       GUIDED, 0, 0, 0, 0, 0)
            hit = ls.run_until(lambda m: is_ack(m), 1.0)
            assert hit is not None and hit[1].result == ML.MAV_RESULT_ACCEPTED and hit[1].get_signed()
            assert v.plane_mode is PlaneMode.GUIDED
            for k in range(120):  # 30 deg right for 4 s at 30 Hz
                if k % 2 == 0:
                    send_bank(conn, 3, math.radians(30.0))
                ls.step(1)
            assert v.counters.attitude_targets_applied >= 55
            assert abs(v.bank_command_rad - math.radians(30.0)) < 1e-6
            att = [m for _, m in ls.of_type("ATTITUDE")][-1]
            assert abs(math.degrees(att.roll) - 30.0) < 3.0
            assert v.counters.unsigned_refused == 0 and v.counters.bad_signature == 0 and v.counters.replayed == 0
            s = conn.mav.signing  # every frame from the vehicle verified by pymavlink
            assert s.goodsig_count > 50 and s.badsig_count == 0 and s.unsigned_count == 0 and s.reject_count == 0
        finally:
            conn.close()


# ------------------------------------------------------------ shoal's companion, end to end
def _fly_scenario():
    from shoal import scenario

    return scenario.load(os.path.join(os.path.dirname(__file__), "..", "scenarios", "arduplane_ellipse.toml"))


def _fly_vehicle(sc, key_file, armed=True):
    from comms.frames import course_ned_to_enu

    ac = sc.aircraft
    return Vehicle(VehicleConfig(port=0, sysid=1, origin_lat_deg=ac.origin_lat_deg, origin_lon_deg=ac.origin_lon_deg,
                                 origin_h_m=ac.origin_h_m, pos_enu_m=(0.0, 100.0), alt_m=60.0, airspeed_m_s=16.0,
                                 course_rad=float(course_ned_to_enu(0.0)), bank_limit_rad=math.radians(65.0),
                                 start_armed=armed, signing_key_file=key_file))


def _zenoh(tag):
    from comms.zenoh_link import ZenohConfig

    return ZenohConfig(prefix=f"shoal/test_signing/{os.getpid()}/{tag}", mode="peer")


def test_the_companion_gives_a_disarmed_vehicle_the_key_and_then_flies_signed_only(tmp_path):
    from aircraft.companion import Companion, CompanionConfig
    from aircraft.vehicle import RealtimeThread

    with RealtimeThread(Vehicle(VehicleConfig(port=0, sysid=1, start_armed=False))) as rt:
        v = rt.vehicle
        with Companion(CompanionConfig(vehicle=v.address, target_system=1, signing_key=KEY)) as c:
            assert c.spin(5.0, until=lambda c: c.view.heard)
            assert not c.signing_confirmed and v.signing is None
            c.setup_signing()
            assert c.spin(5.0, until=lambda c: c.signing_confirmed)  # the vehicle's heartbeat, signed
            assert v.signing is not None and v.signing.key == KEY
            pc = c.set_mode(PlaneMode.LOITER)
            assert c.spin(3.0, until=lambda c: pc.done) and pc.accepted and pc.ack_signed
            # the companion now drops unsigned frames that claim to be the vehicle
            rogue = RawGcs(c.link.address, sysid=1, compid=1)
            try:
                n0 = c.counters.heartbeats_rx
                for _ in range(5):
                    rogue.send(mavlink2.MAVLink_heartbeat_message(1, 3, 0x81, 0, 4, 3))  # "armed, MANUAL"
                c.spin(0.5)
                assert c.signing.counters.unsigned_refused >= 5 and c.view.mode is PlaneMode.LOITER
                assert c.counters.heartbeats_rx - n0 <= 1
            finally:
                rogue.close()
        assert v.counters.setup_signing_accepted == 1 and v.counters.signed_rx >= 2  # the mode command at least
        assert v.counters.unsigned_refused == 0 and v.counters.bad_signature == 0


def test_shoal_fly_and_a_signing_vehicle_fly_signed_end_to_end(tmp_path):
    from aircraft.vehicle import RealtimeThread
    from shoal.fly import FlyConfig, Flight, Phase

    sc = _fly_scenario()
    kf = write_passphrase_file(tmp_path / "aircraft-0.passphrase", PASSPHRASE)
    with RealtimeThread(_fly_vehicle(sc, kf)) as rt:
        v = rt.vehicle
        f = Flight(sc, FlyConfig(aid=0, autopilot=f"udpout:127.0.0.1:{v.address[1]}", zenoh=_zenoh("e2e"),
                                 take_control=True, duration_s=60.0, signing_key_file=kf, out=tmp_path))
        import threading

        th = threading.Thread(target=f.run)
        th.start()
        try:
            t_end = time.monotonic() + 40.0
            while f.phase is not Phase.FLYING and time.monotonic() < t_end and th.is_alive():
                time.sleep(0.1)
            assert f.phase is Phase.FLYING, f.reason
            time.sleep(3.0)
            assert v.plane_mode is PlaneMode.GUIDED and v.counters.attitude_targets_applied > 30
            assert f.signing_result == "already" and f.companion.signing_confirmed
            vc = v.counters
            assert vc.signed_rx > 50 and vc.unsigned_refused == 0 and vc.bad_signature == 0 and vc.replayed == 0
            cs = f.companion.signing.counters
            assert cs.signed_accepted > 50 and cs.refused == 0 and cs.signed_sent > 50
        finally:
            f.request_stop("test over")
            th.join(15.0)
        assert not th.is_alive()
    import json

    s = json.loads((tmp_path / "fly_0.json").read_text())
    assert s["mavlink_signing"]["confirmed"] and s["mavlink_signing"]["result"] == "already"
    assert s["mavlink_signing"]["refused"] == 0 and s["mavlink_signing"]["signed_accepted"] > 50
    assert s["handback_accepted"]  # the signed hand-back command was acknowledged


def test_shoal_fly_with_the_wrong_key_does_not_fly_an_armed_vehicle(tmp_path):
    from aircraft.vehicle import RealtimeThread
    from shoal.fly import FlyConfig, Flight

    sc = _fly_scenario()
    kf = write_passphrase_file(tmp_path / "aircraft-0.passphrase", PASSPHRASE)
    wrong = write_passphrase_file(tmp_path / "other.passphrase", "not-the-key")
    with RealtimeThread(_fly_vehicle(sc, kf)) as rt:
        v = rt.vehicle
        # the vehicle refuses everything the companion sends, so it never becomes a peer: the
        # companion hears nothing and gives up
        f = Flight(sc, FlyConfig(aid=0, autopilot=f"udpout:127.0.0.1:{v.address[1]}", zenoh=_zenoh("wrong"),
                                 take_control=True, duration_s=30.0, connect_timeout_s=4.0, signing_key_file=wrong))
        assert f.run() == 3 and "no autopilot heard" in f.reason
        assert v.plane_mode is PlaneMode.FLY_BY_WIRE_B and v.counters.bad_signature > 0
        assert v.counters.commands_rx == 0


# --------------------------------------------------------------------- ArduPlane SITL
ARDUPLANE = os.environ.get("SHOAL_ARDUPLANE")


@pytest.mark.skipif(not ARDUPLANE, reason="SHOAL_ARDUPLANE is not set: no ArduPlane SITL binary to set up "
                    "signing on (.ci/run sets it to ../shared/ardupilot/arduplane when that file exists)")
def test_shoal_fly_sets_up_signing_on_arduplane_flies_signed_and_an_unsigned_mode_change_is_refused(tmp_path):
    """One ArduPlane SITL instance, ports as ``shoal swarm`` lays them out (the companion on
    SERIAL2 tcp:5763, not on SERIAL0 = channel 0, which ArduPilot accepts unsigned):
    ``shoal fly --takeoff`` gives the disarmed autopilot its key (SETUP_SIGNING), takes off
    and joins signed; an unsigned DO_SET_MODE sent down the companion's own TCP connection is
    then refused (no ACK, the mode stays GUIDED); the signed hand-back is accepted."""
    import subprocess
    import threading

    from shoal import scenario
    from shoal.flight_swarm import ARDUPLANE_PORT0, COMPANION_PORT_OFFSET, _port_free, _write_parm
    from shoal.fly import FlyConfig, Flight, Phase
    from fdm.geo import GeoOrigin, enu_to_geodetic

    busy = [p for p in (ARDUPLANE_PORT0, ARDUPLANE_PORT0 + 2, ARDUPLANE_PORT0 + 3) if not _port_free(p)]
    assert not busy, f"TCP ports {busy} in use: another ArduPlane SITL on this machine?"
    src = os.path.join(os.path.dirname(__file__), "..", "scenarios", "arduplane_ellipse.toml")
    p = tmp_path / "one.toml"
    p.write_text(open(src).read().replace("count = 5", "count = 1"))
    sc = scenario.load(p)
    ac, la = sc.aircraft, sc.launch
    home = la.home_enu(1)[0]
    lat, lon, _ = enu_to_geodetic(home[0], home[1], 0.0, GeoOrigin(ac.origin_lat_deg, ac.origin_lon_deg,
                                                                      ac.origin_h_m))
    binary = os.path.abspath(ARDUPLANE)
    parm = _write_parm(tmp_path / "shoal.parm", sc)
    defaults = ",".join(str(x) for x in (os.path.join(os.path.dirname(binary), "plane.parm"), parm)
                        if os.path.exists(x))
    wd = tmp_path / "ardupilot"
    wd.mkdir()
    log_f = open(wd / "arduplane.log", "w")
    ap = subprocess.Popen([binary, "--model", "plane", "--speedup", "1", "-I", "0", "--defaults", defaults,
                           "--sysid", "1", "-w", "--serial0", "tcp:0", "--start-time", str(int(time.time())),
                           "--home", f"{float(lat):.7f},{float(lon):.7f},{ac.origin_h_m:g},{la.heading_deg % 360:g}"],
                          cwd=wd, stdout=log_f, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                          start_new_session=True)
    kf = write_passphrase_file(tmp_path / "aircraft-0.passphrase", PASSPHRASE)
    f = th = None
    try:
        time.sleep(2.0)  # the TCP ports open
        f = Flight(sc, FlyConfig(aid=0, autopilot=f"tcp:127.0.0.1:{ARDUPLANE_PORT0 + COMPANION_PORT_OFFSET}",
                                 zenoh=_zenoh("arduplane"), takeoff=True, duration_s=240.0, signing_key_file=kf,
                                 out=tmp_path, connect_timeout_s=60.0))
        th = threading.Thread(target=f.run)
        th.start()
        t_end = time.monotonic() + 150.0
        while f.phase is not Phase.FLYING and time.monotonic() < t_end and th.is_alive():
            time.sleep(0.2)
        assert f.phase is Phase.FLYING, f.reason
        c = f.companion
        assert f.signing_result == "set up" and c.signing_confirmed and c.counters.setup_signing_sent >= 1
        time.sleep(2.0)
        st = c.signing.counters.snapshot()
        assert st.signed_accepted > 100 and c.view.mode is PlaneMode.GUIDED
        # an unsigned mode change on the companion's channel (its own TCP connection)
        n_acks = len(c.acks)
        mav = mavlink2.MAVLink(None, 255, 191)
        frame = bytes(mavlink2.MAVLink_command_long_message(
            1, 1, ML.MAV_CMD_DO_SET_MODE, 0, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 12, 0, 0, 0, 0, 0).pack(mav))
        legacy = bytes(mavlink2.MAVLink_set_mode_message(1, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 12).pack(mav))
        for _ in range(3):
            c.link._sock.sendall(frame + legacy)
            time.sleep(0.3)
        time.sleep(3.0)
        assert f.phase is Phase.FLYING and c.view.mode is PlaneMode.GUIDED, (f.phase, c.view.mode, f.reason)
        assert not any(a.command in (ML.MAV_CMD_DO_SET_MODE, 11) for a in list(c.acks)[n_acks:])
        # ArduPlane's frames stay signed and verify: nothing let in unsigned since signing was set up
        st2 = c.signing.counters
        assert st2.signed_accepted > st.signed_accepted + 50 and st2.let_in == st.let_in and st2.refused == 0
        assert c.view.heartbeat_time_s is not None and c.time_s - c.view.heartbeat_time_s < 2.0
    finally:
        if f is not None:
            f.request_stop("test over")
        if th is not None:
            th.join(20.0)
        ap.terminate()
        try:
            ap.wait(10.0)
        except subprocess.TimeoutExpired:
            ap.kill()
        log_f.close()
    assert f.handback_accepted and f.handback_mode == "RTL"  # the signed hand-back was accepted


def test_a_timestamp_beyond_48_bits_is_held_at_the_maximum_not_wrapped():
    """SETUP_SIGNING may carry any 64-bit initial timestamp; the wire has 48 bits. The own
    timestamp is held at the largest one (a wrapped one would make every peer refuse the
    link's frames as replays) and signing never raises."""
    from comms.mavlink_signing import TIMESTAMP_MAX, SigningState

    st = SigningState(SigningConfig(b"k" * 32))
    for ts in (TIMESTAMP_MAX + 6, 2**63, 2**64 - 1):
        st.set_key(b"k" * 32, ts)
        assert st.next_timestamp() == TIMESTAMP_MAX
        mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        frame = mav.heartbeat_encode(6, 8, 0, 0, 0).pack(mav)
        signed = st.sign(frame)
        assert int.from_bytes(signed[-12:-6], "little") == TIMESTAMP_MAX
