"""The issue-4 done-when checks against a vehicle running in real time (a background thread,
``Vehicle.serve_realtime``), driven by a plain pymavlink client that knows nothing of shoal.

Documented bounds (docs/mavlink.md, "Measured behaviour"), wall-clock seconds:

* ATTITUDE roll within 2 deg of a 30 deg SET_ATTITUDE_TARGET: < REACH_30_MAX_S after the
  first target is sent (measured 0.52-0.53 s);
* fallback after the stream stops (the vehicle's mode-change option, StreamLoss.MODE_CHANGE):
  between the 3 s guided timeout and FALLBACK_MAX_S after the last target (measured
  3.03-3.04 s);
* SYSTEM_TIME of two vehicles started 0.5 s apart: the same Unix time within
  UNIX_AGREE_S.

Every wait is on a condition with a timeout; the only fixed pacing is the 20 Hz stream.
"""

import math
import random
import select
import socket
import time

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from aircraft.vehicle import RealtimeThread, StreamLoss, Vehicle, VehicleConfig
from mavlink_support import BANK_30_RAD, plain_client, roll_quaternion, send_bank, wait_message

ML = mavutil.mavlink
SYSID = 7
REACH_30_MAX_S = 2.0
TIMEOUT_S = 3.0
FALLBACK_MAX_S = TIMEOUT_S + 1.0
STREAM_HZ = 20.0
UNIX_AGREE_S = 0.05
LAST_SEND = {}


def _stream_until(conn, roll_rad, duration_s, condition=None, mtype="ATTITUDE"):
    """Send the bank target at STREAM_HZ for up to ``duration_s``; return (elapsed since the
    first send, msg) for the first ``mtype`` message satisfying ``condition``, or (None, None)
    once the duration is over (``condition`` None = just stream). ``LAST_SEND["t"]`` is the
    wall-clock time of the last target sent."""
    t0 = time.monotonic()
    next_send = t0
    while True:
        now = time.monotonic()
        if now - t0 >= duration_s:
            return None, None
        if now >= next_send:
            send_bank(conn, SYSID, roll_rad)
            LAST_SEND["t"] = time.monotonic()
            next_send += 1.0 / STREAM_HZ
        m = conn.recv_match(type=mtype, blocking=True, timeout=max(0.0, next_send - time.monotonic()))
        if m is not None and condition is not None and condition(m):
            return time.monotonic() - t0, m


def _command(conn, cmd, *params, target=SYSID, timeout_s=2.0):
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(target, 1, cmd, 0, *p)
    return wait_message(conn, "COMMAND_ACK", timeout_s, lambda m: m.command == cmd)


def test_plain_pymavlink_client_guided_bank_fallback_and_acks():
    cfg = VehicleConfig(port=0, sysid=SYSID, stream_loss=StreamLoss.MODE_CHANGE)  # the fallback is the subject
    with RealtimeThread(Vehicle(cfg)) as rt:
        conn = plain_client(rt.vehicle.address)
        try:
            # 1. a fixed-wing ArduPilot HEARTBEAT
            hb = wait_message(conn, "HEARTBEAT", 5.0, lambda m: m.get_srcSystem() == SYSID)
            assert hb is not None, "no HEARTBEAT"
            assert hb.type == ML.MAV_TYPE_FIXED_WING and hb.autopilot == ML.MAV_AUTOPILOT_ARDUPILOTMEGA
            assert hb.base_mode & ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED

            # 2. faster ATTITUDE, then GUIDED
            ack = _command(conn, ML.MAV_CMD_SET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_ATTITUDE, 50000)
            assert ack is not None and ack.result == ML.MAV_RESULT_ACCEPTED
            ack = _command(conn, ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 15)
            assert ack is not None and ack.result == ML.MAV_RESULT_ACCEPTED
            hb = wait_message(conn, "HEARTBEAT", 2.0, lambda m: m.custom_mode == 15)
            assert hb is not None and mavutil.mode_string_v10(hb) == "GUIDED"

            # 3. stream a 30-degree bank: ATTITUDE roll within 2 degrees
            t_reach, att = _stream_until(conn, BANK_30_RAD, 5.0,
                                         lambda m: abs(m.roll - BANK_30_RAD) < math.radians(2.0))
            assert t_reach is not None, "roll never came within 2 deg of 30 deg"
            print(f"\n[measured] 30 deg bank within 2 deg after {t_reach:.2f} s (wall clock)")
            assert t_reach < REACH_30_MAX_S
            # and it stays there while the stream goes on
            _, off = _stream_until(conn, BANK_30_RAD, 1.0, lambda m: abs(m.roll - BANK_30_RAD) > math.radians(2.0))
            assert off is None, f"roll left the 2-degree band: {math.degrees(off.roll):.1f} deg"

            # 4. stop the stream: the fallback after the timeout, reported in HEARTBEAT and STATUSTEXT
            t_last = LAST_SEND["t"]
            texts = []
            hb = wait_message(conn, ["HEARTBEAT", "STATUSTEXT"], FALLBACK_MAX_S + 1.0,
                              lambda m: texts.append(m.text) if m.get_type() == "STATUSTEXT"
                              else m.custom_mode != 15)
            t_fb = time.monotonic() - t_last
            assert hb is not None, "no fallback"
            print(f"[measured] fallback {t_fb:.2f} s after the last attitude target "
                  f"(mode {mavutil.mode_string_v10(hb)}, system_status {hb.system_status})")
            assert TIMEOUT_S - 0.02 <= t_fb <= FALLBACK_MAX_S
            assert hb.custom_mode == 12 and hb.system_status == ML.MAV_STATE_CRITICAL
            assert any("Guided attitude timeout" in t for t in texts)

            # 5. unknown and malformed commands: an error ACK, never silence
            ack = _command(conn, 31999)
            assert ack is not None and ack.result == ML.MAV_RESULT_UNSUPPORTED
            ack = _command(conn, ML.MAV_CMD_DO_SET_MODE, ML.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, math.nan)
            assert ack is not None and ack.result == ML.MAV_RESULT_DENIED
            ack = _command(conn, ML.MAV_CMD_COMPONENT_ARM_DISARM, 7.0)
            assert ack is not None and ack.result == ML.MAV_RESULT_DENIED
            assert rt.vehicle.counters.handler_errors == 0
        finally:
            conn.close()


def _frame(msg, system=255):
    return msg.pack(mavlink2.MAVLink(None, srcSystem=system, srcComponent=250))


def test_garbage_and_truncated_frames_are_dropped_counted_and_the_aircraft_flies_on():
    rng = random.Random(2024)
    bank = math.radians(20.0)
    with RealtimeThread(Vehicle(VehicleConfig(port=0, sysid=SYSID))) as rt, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as fuzz, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:
        v = rt.vehicle
        fuzz.bind(("127.0.0.1", 0))  # sends malformed datagrams only
        conn = plain_client(v.address)
        try:
            assert wait_message(conn, "HEARTBEAT", 5.0) is not None
            assert _command(conn, ML.MAV_CMD_DO_SET_MODE, 1, 15).result == ML.MAV_RESULT_ACCEPTED
            t_ok, _ = _stream_until(conn, bank, 4.0, lambda m: abs(m.roll - bank) < math.radians(2.0))
            assert t_ok is not None
            before = v.link_counters.snapshot()

            # the fuzz, sent while the companion-like stream goes on at 20 Hz
            good = [_frame(mavlink2.MAVLink_set_attitude_target_message(0, SYSID, 1, 0b11000110,
                                                                        roll_quaternion(-bank), 0, 0, 0, 0)),
                    _frame(mavlink2.MAVLink_command_long_message(SYSID, 1, 176, 0, 1, 12, 0, 0, 0, 0, 0))]
            n_random = n_trunc = n_crc = n_wrong = 0
            t_end = time.monotonic() + 2.0
            next_send = time.monotonic()
            while time.monotonic() < t_end:
                if time.monotonic() >= next_send:
                    send_bank(conn, SYSID, bank)
                    next_send += 1.0 / STREAM_HZ
                for _ in range(10):
                    kind = rng.randrange(4)
                    if kind == 0:  # random bytes, rich in start markers
                        data = bytes(rng.choice((0xFD, 0xFE, rng.randrange(256))) for _ in range(rng.randrange(1, 300)))
                        n_random += 1
                    elif kind == 1:  # a real frame cut short (a roll the other way / LOITER, never applied)
                        f = rng.choice(good)
                        data = f[:rng.randrange(1, len(f) - 1)]
                        n_trunc += 1
                    elif kind == 2:  # a real frame with one payload byte flipped
                        f = bytearray(rng.choice(good))
                        f[10 + rng.randrange(f[1])] ^= 1 << rng.randrange(8)
                        data = bytes(f)
                        n_crc += 1
                    else:  # well-formed, but for another system
                        other.sendto(_frame(mavlink2.MAVLink_command_long_message(99, 1, 176, 0, 1, 12, 0, 0, 0, 0, 0)),
                                     v.address)
                        n_wrong += 1
                        continue
                    fuzz.sendto(data, v.address)
                conn.recv_match(blocking=True, timeout=max(0.0, next_send - time.monotonic()))
            n_sent = n_random + n_trunc + n_crc + n_wrong

            # barrier: a command sent after the fuzz is answered only once every datagram queued
            # before it has been read (one socket, read in order)
            ack = _command(conn, ML.MAV_CMD_GET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_ATTITUDE, timeout_s=5.0)
            assert ack is not None and ack.result == ML.MAV_RESULT_ACCEPTED
            lc = v.link_counters.snapshot()
            vc = v.counters.snapshot()
            print(f"\n[measured] fuzz sent: {n_random} random, {n_trunc} truncated, {n_crc} bad-CRC, "
                  f"{n_wrong} wrong-target datagrams")
            print(f"[measured] link counters: datagrams_rx +{lc.datagrams_rx - before.datagrams_rx}, "
                  f"bytes_skipped +{lc.bytes_skipped - before.bytes_skipped}, "
                  f"truncated +{lc.frames_truncated - before.frames_truncated}, "
                  f"bad_crc +{lc.frames_bad_crc - before.frames_bad_crc}, "
                  f"unknown_id +{lc.frames_unknown_id - before.frames_unknown_id}, "
                  f"bad_flags +{lc.frames_bad_flags - before.frames_bad_flags}, "
                  f"undecodable +{lc.frames_undecodable - before.frames_undecodable}; "
                  f"vehicle wrong_target {vc.wrong_target}, handler_errors {vc.handler_errors}")
            assert lc.datagrams_rx - before.datagrams_rx >= n_sent
            # ... and dropped and counted
            assert lc.frames_truncated - before.frames_truncated >= n_trunc
            assert lc.frames_bad_crc - before.frames_bad_crc >= n_crc
            assert lc.bytes_skipped - before.bytes_skipped > 0
            assert vc.wrong_target == n_wrong
            assert vc.handler_errors == 0
            # garbage does not make its sender a peer (a valid frame does, whoever it is for)
            assert fuzz.getsockname() not in v.link.peers

            # the aircraft kept flying the companion's bank, at its height and speed ...
            assert v.plane_mode.name == "GUIDED" and vc.fallbacks == 0
            att = wait_message(conn, "ATTITUDE", 2.0)
            assert abs(att.roll - bank) < math.radians(2.0)
            st = v.fleet.state()
            assert abs(st.alt_m[0] - 100.0) < 5.0 and abs(st.airspeed_m_s[0] - 22.0) < 1.5
            # ... and keeps answering
            ack = _command(conn, ML.MAV_CMD_GET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_ATTITUDE)
            assert ack is not None and ack.result == ML.MAV_RESULT_ACCEPTED
            assert wait_message(conn, "HEARTBEAT", 2.0) is not None
            # SYS_STATUS reports the drops too (errors_comm, drop_rate_comm)
            sys_status = wait_message(conn, "SYS_STATUS", 3.0)
            assert sys_status.errors_comm >= min(lc.frames_dropped, 0xFFFF) and sys_status.drop_rate_comm > 0
        finally:
            conn.close()


def test_two_vehicles_started_half_a_second_apart_agree_on_unix_time():
    """Each vehicle's SYSTEM_TIME is its wall-clock start plus its simulated time: run in real
    time, two of them started 0.5 s apart tell the same Unix time. Judged by the largest
    (unix time - receive time) of each, i.e. the least delayed message: within UNIX_AGREE_S
    of each other, and both within 0.1 s of this machine's clock."""
    with RealtimeThread(Vehicle(VehicleConfig(port=0, sysid=21))) as a:
        time.sleep(0.5)  # the point of the test: one starts later
        with RealtimeThread(Vehicle(VehicleConfig(port=0, sysid=22))) as b:
            conns = {21: plain_client(a.vehicle.address), 22: plain_client(b.vehicle.address)}
            try:
                for sysid, conn in conns.items():
                    ack = _command(conn, ML.MAV_CMD_SET_MESSAGE_INTERVAL, ML.MAVLINK_MSG_ID_SYSTEM_TIME, 50000,
                                   target=sysid)
                    assert ack is not None and ack.result == ML.MAV_RESULT_ACCEPTED
                ahead = {21: [], 22: []}
                by_socket = {conn.port: (sysid, conn) for sysid, conn in conns.items()}
                t_end = time.monotonic() + 2.0
                while time.monotonic() < t_end:
                    ready, _, _ = select.select(list(by_socket), [], [], 0.05)
                    for sock in ready:
                        t_rx = time.time()
                        sysid, conn = by_socket[sock]
                        while (m := conn.recv_match(blocking=False)) is not None:
                            if m.get_type() == "SYSTEM_TIME":
                                ahead[sysid].append(m.time_unix_usec / 1e6 - t_rx)
            finally:
                for conn in conns.values():
                    conn.close()
    assert min(len(x) for x in ahead.values()) >= 20, {k: len(x) for k, x in ahead.items()}
    best = {sysid: max(x) for sysid, x in ahead.items()}
    print(f"\n[measured] SYSTEM_TIME - wall clock: vehicle 21 {best[21] * 1e3:+.1f} ms, "
          f"vehicle 22 {best[22] * 1e3:+.1f} ms")
    assert abs(best[21] - best[22]) < UNIX_AGREE_S
    assert all(abs(x) < 0.1 for x in best.values())
