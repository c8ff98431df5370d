"""The hardened simulated vehicle (issue 14, item 3): hostile parameter values, non-finite
commands and states, floods of junk and of commands, rogue senders.

Real UDP sockets on 127.0.0.1 and a real Vehicle with JSBSim throughout. The lockstep tests
step the vehicle by 1/60 s of simulated time; the flood tests run it in real time
(:class:`aircraft.vehicle.RealtimeThread`) against flooders in their own processes, and
measure the simulated clock against the wall clock and the telemetry a real ground station
(a plain pymavlink client) receives.
"""

import dataclasses
import math
import socket
import subprocess
import sys
import textwrap
import time

import pytest
from pymavlink import mavutil

from aircraft import param_ranges as pr
from aircraft.vehicle import CONTROLLER_GAIN_PARAMS, RealtimeThread, Vehicle, VehicleConfig
from fdm.flight_controller import ControllerGains, ControllerInputError
from mavlink_support import lockstep_vehicle, plain_client, send_bank

ML = mavutil.mavlink
DT = 1.0 / 60.0
SYSID = 3


def lockstep(**config):
    return lockstep_vehicle(SYSID, DT, **config)


@pytest.fixture
def ls():
    with lockstep() as pair:
        yield pair


def _gain_param_values():
    """(parameter name, range, value in its unit) of every controller gain and vehicle parameter."""
    out = [(CONTROLLER_GAIN_PARAMS[f], r) for f, r in pr.GAIN_RANGES.items()]
    out += [("ROLL_LIMIT_DEG", pr.ROLL_LIMIT_DEG), ("AIRSPEED_MIN", pr.AIRSPEED_ENVELOPE),
            ("AIRSPEED_MAX", pr.AIRSPEED_ENVELOPE), ("MAV_GCS_SYSID", pr.GCS_SYSID),
            ("SH_GUIDED_TMO", pr.GUIDED_TIMEOUT_S)]
    return out


def _hostile(r: pr.ParamRange) -> list[float]:
    eps = max(1e-4, 1e-3 * (r.hi - r.lo))  # well past the float32 tolerance of the ends
    return [r.lo - eps, r.hi + eps, math.nan, math.inf, -math.inf, 1e30, -1e30, -1000.0]


def _assert_flies_level(v, seconds: float = 15.0, alt_m: float = 100.0, airspeed_m_s: float = 22.0):
    """Fly on in FBWB (wings level) and check bank, height and airspeed at the end."""
    for _ in range(int(seconds / DT)):
        v.step(DT)
    st = v.fleet.state()
    assert v.state_finite()
    assert abs(st.bank_rad[0]) < math.radians(3.0), math.degrees(st.bank_rad[0])
    assert abs(st.alt_m[0] - alt_m) < 5.0, st.alt_m[0]
    assert abs(st.airspeed_m_s[0] - airspeed_m_s) < 2.0, st.airspeed_m_s[0]


# ----------------------------------------------------------------------------- parameters
def test_hostile_parameter_values_are_refused_and_the_vehicle_flies_level(ls):
    """For every parameter: just below and just above its range, NaN, +-inf, +-1e30 and -1000
    (the issue's SH_RLL_RATE_P = -1000): each set answered by a PARAM_VALUE with the old value,
    nothing changed, the refusals counted, the STATUSTEXTs rate-limited; then the aircraft
    flies level at its height and speed."""
    v = ls.vehicle
    before = {name: v.param_value(name) for name, _ in _gain_param_values()}
    sent = 0
    for name, r in _gain_param_values():
        for x in _hostile(r):
            ls.conn.mav.param_set_send(SYSID, 1, name.encode(), x, ML.MAV_PARAM_TYPE_REAL32)
            sent += 1
        ls.step()  # at most a few dozen per step, as a ground station would
    ls.step(30)
    echoes = [m for _, m in ls.of_type("PARAM_VALUE")]
    assert len(echoes) == sent
    for m in echoes:  # each answer carries the value still in force (float32 on the wire)
        assert m.param_value == pytest.approx(before[m.param_id], rel=1e-6, abs=1e-6), m.param_id
    assert {name: v.param_value(name) for name, _ in _gain_param_values()} == before
    assert v.counters.param_sets_rejected == sent and v.counters.param_sets_applied == 0
    n_text = len(ls.of_type("STATUSTEXT"))
    print(f"\n[measured] {sent} hostile PARAM_SETs: {sent} refused, {n_text} STATUSTEXTs sent, "
          f"{v.counters.statustexts_suppressed} suppressed by the rate limit")
    assert n_text >= 1 and v.counters.statustexts_suppressed > 0
    assert n_text <= 10 + 5.0 * v.time_s + 1  # burst + rate x simulated time
    assert v.counters.handler_errors == 0 and v.counters.nonfinite_recoveries == 0
    _assert_flies_level(v)


def test_every_parameter_accepts_its_range_ends(ls):
    """The ends of every gain's range are accepted (each set alone, then the default restored),
    unless a combination rule refuses that end with the other gains at their defaults."""
    v = ls.vehicle
    defaults = ControllerGains()
    n = 0
    for f, r in pr.GAIN_RANGES.items():
        name = CONTROLLER_GAIN_PARAMS[f]
        for x in (r.lo, r.hi):
            if pr.gain_combination_error(dataclasses.replace(defaults, **{f: x})) is not None:
                continue
            ls.conn.mav.param_set_send(SYSID, 1, name.encode(), x, ML.MAV_PARAM_TYPE_REAL32)
            ls.step()
            assert v.param_value(name) == pytest.approx(x, rel=1e-6), name
            n += 1
        ls.conn.mav.param_set_send(SYSID, 1, name.encode(), getattr(defaults, f), ML.MAV_PARAM_TYPE_REAL32)
        ls.step()
    assert v.counters.param_sets_rejected == 0 and n >= len(pr.GAIN_RANGES)
    _assert_flies_level(v, seconds=10.0)


def test_a_combination_of_in_range_values_that_breaks_a_rule_is_refused(ls):
    """THR_MIN 0.4 with THR_MAX 0.6 leaves the speed loop no room, and roll rate P 0.08 with
    FF 0.1 too little authority: each value is in range, the pair is not."""
    v = ls.vehicle
    for name, x in ((b"SH_THR_MAX", 0.6), (b"SH_THR_MIN", 0.4), (b"SH_RLL_RATE_P", 0.08), (b"SH_RLL_RATE_FF", 0.1)):
        ls.conn.mav.param_set_send(SYSID, 1, name, x, ML.MAV_PARAM_TYPE_REAL32)
        ls.step()
    ls.step(3)
    assert v.param_value("SH_THR_MAX") == pytest.approx(0.6) and v.param_value("SH_THR_MIN") == 0.0
    assert v.param_value("SH_RLL_RATE_P") == pytest.approx(0.08) and v.param_value("SH_RLL_RATE_FF") == 0.4
    assert v.counters.param_sets_rejected == 2
    texts = [m.text for _, m in ls.of_type("STATUSTEXT")]
    assert any("SH_THR_MIN" in t for t in texts) and any("SH_RLL_RATE_FF" in t for t in texts), texts


# ------------------------------------------------------------------------ non-finite input
def test_a_non_finite_attitude_target_is_refused(ls):
    v = ls.vehicle
    ls.conn.mav.command_long_send(SYSID, 1, ML.MAV_CMD_DO_SET_MODE, 0, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                  15, 0, 0, 0, 0, 0)
    ls.step(2)
    send_bank(ls.conn, SYSID, math.radians(20.0))
    ls.step()
    for q in ([math.nan, 0, 0, 0], [math.inf, 0.2, 0, 0], [1.0, -math.inf, 0, 0], [math.nan] * 4):
        ls.conn.mav.set_attitude_target_send(0, SYSID, 1, 0b11000110, q, math.nan, math.inf, 0, math.nan)
    ls.step(2)
    assert v.bank_command_rad == pytest.approx(math.radians(20.0))
    assert v.counters.attitude_targets_applied == 1
    assert v.counters.attitude_targets_malformed + v.counters.controller_refused >= 3
    assert v.state_finite() and v.counters.handler_errors == 0


def test_the_controller_refuses_non_finite_commands_and_gains(ls):
    ctrl = ls.vehicle._ctrl
    bank = ctrl.bank_cmd_rad
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ControllerInputError):
            ctrl.set_bank_command(bad)
        with pytest.raises(ControllerInputError):
            ctrl.altitude_sp_m = bad
        with pytest.raises(ControllerInputError):
            ctrl.airspeed_sp_m_s = bad
        with pytest.raises(ControllerInputError):
            ControllerGains(roll_rate_p_norm_per_rad_s=bad)
    assert ctrl.bank_cmd_rad == bank and math.isfinite(ctrl.altitude_sp_m)


def test_a_non_finite_state_is_recovered_and_reported(ls):
    """Should the flight state ever go non-finite (here forced: NaN written into the roll
    integrator inside JSBSim), the vehicle restores a finite aircraft, says so and flies on."""
    v = ls.vehicle
    ls.step(30)
    v._ctrl._set["ap/roll/i"](math.nan)
    ls.step(120)
    assert v.counters.nonfinite_recoveries == 1
    assert v.state_finite()
    texts = [m.text for _, m in ls.of_type("STATUSTEXT")]
    assert any("Non-finite" in t for t in texts), texts
    hbs = ls.of_type("HEARTBEAT")
    assert hbs and hbs[-1][0] > v.time_s - 1.5  # still talking
    _assert_flies_level(v, seconds=20.0)


# ---------------------------------------------------------------------------------- peers
def _heartbeat_frame(system: int) -> bytes:
    mav = mavutil.mavlink.MAVLink(None, srcSystem=system, srcComponent=1)
    return mav.heartbeat_encode(ML.MAV_TYPE_GCS, ML.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav)


def test_eight_rogue_senders_do_not_evict_the_ground_station(ls):
    """The ground station says hello first; then eight rogue sockets send valid HEARTBEATs
    every step for 10 s. The station keeps its place and its telemetry (ATTITUDE at 10 Hz)."""
    v = ls.vehicle
    ls.step(5)
    gcs_addr = ("127.0.0.1", ls.conn.port.getsockname()[1])
    assert gcs_addr in v.link.peers
    rogues = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(8)]
    try:
        for s in rogues:
            s.bind(("127.0.0.1", 0))
        t0 = v.time_s
        for k in range(int(10.0 / DT)):
            for i, s in enumerate(rogues):
                s.sendto(_heartbeat_frame(100 + i), v.address)
            if k % 60 == 0:
                ls.conn.mav.heartbeat_send(ML.MAV_TYPE_GCS, ML.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            ls.step()
            assert gcs_addr in v.link.peers
        n_att = sum(1 for t, m in ls.received if t > t0 and m.get_type() == "ATTITUDE")
        print(f"\n[measured] 8 rogues: ATTITUDE at the ground station {n_att / 10.0:.1f} Hz, peers "
              f"{len(v.link.peers)}, refused {v.link_counters.peers_refused}")
        assert n_att / 10.0 == pytest.approx(10.0, abs=0.5)
        assert v.link_counters.peers_refused > 0
    finally:
        for s in rogues:
            s.close()


def test_fixed_peers_are_never_evicted_and_answers_to_refused_senders_are_rate_limited():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as fixed:
        fixed.bind(("127.0.0.1", 0))
        fixed.setblocking(False)
        with lockstep(gcs=(fixed.getsockname(),)) as ls:
            v = ls.vehicle
            rogues = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(10)]
            try:
                for s in rogues:
                    s.bind(("127.0.0.1", 0))
                for k in range(30):
                    for i, s in enumerate(rogues[:9]):
                        s.sendto(_heartbeat_frame(100 + i), v.address)
                    ls.step()
                assert fixed.getsockname() in v.link.peers
                # the tenth, refused a place, asks for something 200 times in 2 s
                late = rogues[9]
                late.setblocking(False)
                mav = mavutil.mavlink.MAVLink(None, srcSystem=77, srcComponent=1)
                for k in range(120):
                    for _ in range(2):
                        late.sendto(mav.command_long_encode(SYSID, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav),
                                    v.address)
                    ls.step()
                n_answers = 0
                while True:
                    try:
                        late.recvfrom(65535)
                        n_answers += 1
                    except BlockingIOError:
                        break
                got_fixed = 0
                while True:
                    try:
                        fixed.recvfrom(65535)
                        got_fixed += 1
                    except BlockingIOError:
                        break
            finally:
                for s in rogues:
                    s.close()
            print(f"\n[measured] refused sender: 240 commands, {n_answers} answers "
                  f"({v.link_counters.answers_rate_limited} rate-limited); fixed peer got {got_fixed} frames")
            assert v.counters.commands_rx == 240  # handled all the same
            assert n_answers <= 20 + 10 * 3  # the burst plus 10/s over the wall time of the loop
            assert v.link_counters.answers_rate_limited > 0
            assert got_fixed > 50  # its telemetry: ~35 messages per simulated second, 2.5 s


# --------------------------------------------------------------------------------- floods
FLOODER = textwrap.dedent("""
    import os, socket, sys, time
    host, port, seconds, rate_bytes_s, kind = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), \\
        float(sys.argv[4]), sys.argv[5]
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(4)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    if kind == "junk":
        big = os.urandom(65000)
        small = [os.urandom(n) for n in (40, 120, 300, 900)]
        small = [b"\\xfd" + x[1:] for x in small]  # start markers, to cost the parser something
        payloads = [big, small[0], small[1], big, small[2], small[3]]
    else:
        sys.path.insert(0, os.getcwd())
        from pymavlink.dialects.v20 import ardupilotmega as m2
        mav = m2.MAVLink(None, srcSystem=200, srcComponent=1)
        payloads = [mav.command_long_encode(int(sys.argv[6]), 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav)]
    sent = 0
    n = 0
    t0 = time.monotonic()
    t_end = t0 + seconds
    while True:
        now = time.monotonic()
        if now >= t_end:
            break
        if sent > rate_bytes_s * (now - t0):
            time.sleep(0.0005)
            continue
        p = payloads[n % len(payloads)]
        try:
            socks[n % len(socks)].sendto(p, (host, port))
            sent += len(p)
        except OSError:
            pass
        n += 1
    print(sent, n, time.monotonic() - t0)
""")


def _flood(address, seconds: float, rate_bytes_s: float, kind: str = "junk", target: int = SYSID):
    return subprocess.Popen([sys.executable, "-c", FLOODER, address[0], str(address[1]), str(seconds),
                             str(rate_bytes_s), kind, str(target)], stdout=subprocess.PIPE, text=True)


def _watch(conn, seconds: float, v) -> tuple[int, int, float, float]:
    """Receive at the ground station for ``seconds`` (wall): (ATTITUDE count, HEARTBEAT count,
    simulated seconds, wall seconds)."""
    n_att = n_hb = 0
    t_wall0, t_sim0 = time.monotonic(), v.time_s
    t_end = t_wall0 + seconds
    next_hb = 0.0
    while (now := time.monotonic()) < t_end:
        if now >= next_hb:
            conn.mav.heartbeat_send(ML.MAV_TYPE_GCS, ML.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            next_hb = now + 1.0
        m = conn.recv_match(blocking=True, timeout=0.1)
        if m is None:
            continue
        if m.get_type() == "ATTITUDE":
            n_att += 1
        elif m.get_type() == "HEARTBEAT":
            n_hb += 1
    return n_att, n_hb, v.time_s - t_sim0, time.monotonic() - t_wall0


def _flood_run(kind: str, rate_bytes_s: float, seconds: float = 6.0):
    with RealtimeThread(Vehicle(VehicleConfig(port=0, sysid=SYSID))) as rt:
        v = rt.vehicle
        conn = plain_client(v.address)
        try:
            base_att, _, base_sim, base_wall = _watch(conn, 2.0, v)
            proc = _flood(v.address, seconds, rate_bytes_s, kind)
            time.sleep(0.3)
            while conn.recv_match(blocking=False) is not None:  # what queued meanwhile is not counted
                pass
            n_att, n_hb, sim_s, wall_s = _watch(conn, seconds - 1.0, v)
            out, _ = proc.communicate(timeout=30)
            sent_bytes, sent_n, flood_s = out.split()
        finally:
            conn.close()
        return dict(base_rate=base_att / base_wall, rate=n_att / wall_s, hb=n_hb, rtf=sim_s / wall_s,
                    base_rtf=base_sim / base_wall, wall=wall_s, sent_mb_s=int(sent_bytes) / float(flood_s) / 1e6,
                    sent_n=int(sent_n), lc=v.link_counters.snapshot(), vc=v.counters.snapshot(),
                    overruns=v.realtime_overruns)


def test_a_10mb_per_s_junk_flood_keeps_the_clock_and_the_telemetry():
    """Four rogue sockets send 65 kB and small junk datagrams (start markers included) at
    10 MB/s for 6 s: the simulated clock keeps >= 0.9 of real time and the ground station
    keeps receiving ATTITUDE at its usual 10 Hz and a HEARTBEAT every second."""
    r = _flood_run("junk", 10e6)
    lc = r["lc"]
    print(f"\n[measured] junk flood {r['sent_mb_s']:.1f} MB/s ({r['sent_n']} datagrams): clock {r['rtf']:.3f} of "
          f"real time (before: {r['base_rtf']:.3f}), ATTITUDE {r['rate']:.1f} Hz (before {r['base_rate']:.1f}), "
          f"{r['hb']} HEARTBEATs in {r['wall']:.1f} s; vehicle read {lc.datagrams_rx} datagrams, "
          f"{lc.datagrams_unknown_dropped} dropped unparsed, {lc.ticks_over_budget} ticks over budget")
    assert r["sent_mb_s"] >= 8.0  # the flood was the size asked (the flooder may lag a little)
    assert lc.datagrams_rx > 1000  # and it reached the vehicle
    assert r["rtf"] >= 0.9
    assert r["rate"] >= 0.9 * 10.0
    assert r["hb"] >= int(r["wall"]) - 1
    assert r["vc"].handler_errors == 0


def test_a_command_flood_does_not_slow_the_clock():
    """A (known) sender floods unsupported COMMAND_LONGs as fast as it can for 6 s: the clock
    keeps >= 0.9 of real time and telemetry flows; the answers are bounded by the budget."""
    r = _flood_run("commands", 50e6)
    lc, vc = r["lc"], r["vc"]
    print(f"\n[measured] command flood: {r['sent_n']} commands sent in 6 s, {vc.commands_rx} handled, "
          f"clock {r['rtf']:.3f} of real time, ATTITUDE {r['rate']:.1f} Hz, STATUSTEXTs sent "
          f"{vc.statustexts_sent} / suppressed {vc.statustexts_suppressed}, {lc.ticks_over_budget} ticks over budget")
    assert r["rtf"] >= 0.9
    assert r["rate"] >= 0.9 * 10.0
    assert vc.commands_rx > 1000
    assert vc.statustexts_sent <= 10 + 5.0 * 12.0


def test_peer_table_policy_authenticated_never_evicted_idle_ones_give_way():
    """The peer table's admission rules, driven directly (on the wire, ``authenticated`` is a
    frame whose Received has ``signed`` True, from the signing layer): a full table refuses an
    unauthenticated newcomer; an authenticated newcomer takes the least recently heard
    unauthenticated peer's slot, never an authenticated one's; a peer silent for
    ``peer_idle_s`` gives way to any newcomer, a silent authenticated one to an authenticated newcomer."""
    from comms.mavlink_link import RxBudget, UdpLink

    with UdpLink(("127.0.0.1", 0), max_peers=3, rx_budget=RxBudget(peer_idle_s=0.3)) as link:
        a, b, c, d, e = (("127.0.0.1", 40000 + i) for i in range(5))
        link._admit(a, True)
        link._admit(b, False)
        link._admit(c, True)
        link._admit(d, False)  # full, d unauthenticated: refused
        assert set(link.peers) == {a, b, c} and link.counters.peers_refused == 1
        link._admit(e, True)  # authenticated: takes b's slot (the only unauthenticated one)
        assert set(link.peers) == {a, c, e} and link.counters.peers_evicted == 1
        link._admit(d, True)  # all three authenticated now: even an authenticated newcomer waits
        assert set(link.peers) == {a, c, e} and link.counters.peers_refused == 2
    with UdpLink(("127.0.0.1", 0), max_peers=2, rx_budget=RxBudget(peer_idle_s=0.2)) as link:
        link._admit(("127.0.0.1", 1), False)
        link._admit(("127.0.0.1", 2), False)
        link._admit(("127.0.0.1", 3), False)
        assert ("127.0.0.1", 3) not in link.peers
        time.sleep(0.3)
        link._admit(("127.0.0.1", 2), False)  # heard again: stays
        link._admit(("127.0.0.1", 3), False)  # 1 has been silent 0.3 s > 0.2 s: gives way
        assert set(link.peers) == {("127.0.0.1", 2), ("127.0.0.1", 3)}
    # a companion restarted on a new port (udpout): its old, authenticated entry falls silent
    # and gives way to the new authenticated one; an unauthenticated newcomer still waits
    with UdpLink(("127.0.0.1", 0), max_peers=2, rx_budget=RxBudget(peer_idle_s=0.2)) as link:
        old_port, gcs, new_port = (("127.0.0.1", 41000 + i) for i in range(3))
        link._admit(old_port, True)
        link._admit(gcs, True)
        time.sleep(0.3)
        link._admit(gcs, True)  # the ground station is still heard
        link._admit(("127.0.0.1", 41009), False)
        assert ("127.0.0.1", 41009) not in link.peers
        link._admit(new_port, True)
        assert set(link.peers) == {gcs, new_port}


def test_every_message_packs_with_non_finite_fields():
    """to_wire never raises for NaN or infinite values (the vehicle's telemetry of a state that
    went bad still goes out while it recovers)."""
    from pymavlink.dialects.v20 import ardupilotmega as m2

    from comms import mavlink_messages as mm

    mav = m2.MAVLink(None, srcSystem=1, srcComponent=1)
    for bad in (math.nan, math.inf, -math.inf):
        msgs = [mm.Attitude(bad, bad, bad, bad, bad, bad, bad),
                mm.GlobalPositionInt(bad, bad, bad, bad, bad, (bad, bad, bad), bad),
                mm.LocalPositionNed(bad, (bad, bad, bad), (bad, bad, bad)),
                mm.VfrHud(bad, bad, bad, bad, bad, bad),
                mm.GpsRawInt(bad, 3, bad, bad, bad, bad, bad, bad, bad, 10),
                mm.SystemTime(bad, bad), mm.ParamValue("X", bad, 9, 1, 0), mm.MessageInterval(30, bad),
                mm.SysStatus(0, 0, 0, load_frac=bad, drop_rate_comm_frac=bad)]
        for m in msgs:
            buf = m.to_wire().pack(mav)
            assert len(buf) > 10, type(m).__name__
