"""Connection strings as pymavlink/MAVProxy users write them, and MAVLink over byte streams
(a real TCP socket and a real pseudo-terminal standing in for a serial line)."""

from __future__ import annotations

import os
import socket
import time

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from comms.errors import CommsError
from comms.mavlink_link import UdpLink
from comms.mavlink_messages import Heartbeat
from comms.mavlink_url import LinkUrl, StreamLink, UrlError, open_link, parse_url


@pytest.mark.parametrize("text, want", [
    ("udpin:0.0.0.0:14550", LinkUrl("udpin", "0.0.0.0", 14550)),
    ("udp:127.0.0.1:14551", LinkUrl("udpin", "127.0.0.1", 14551)),
    ("udpout:10.0.0.2:14550", LinkUrl("udpout", "10.0.0.2", 14550)),
    ("tcp:127.0.0.1:5760", LinkUrl("tcp", "127.0.0.1", 5760)),
    ("tcp::5770", LinkUrl("tcp", "127.0.0.1", 5770)),
    ("/dev/ttyUSB0,57600", LinkUrl("serial", device="/dev/ttyUSB0", baud=57600)),
    ("/dev/ttyACM0", LinkUrl("serial", device="/dev/ttyACM0", baud=57600)),
    ("serial:/dev/ttyAMA0:921600", LinkUrl("serial", device="/dev/ttyAMA0", baud=921600)),
])
def test_connection_strings_parse_as_mavproxy_writes_them(text, want):
    assert parse_url(text) == want


@pytest.mark.parametrize("text, words", [
    ("tcp:127.0.0.1", "HOST:PORT"),
    ("udpout:host:0", "remote port"),
    ("tcp:host:99999", "HOST:PORT"),
    ("/dev/ttyUSB0,fast", "baud"),
    ("http://example.com", "expected udpin"),
    ("", "expected udpin"),
])
def test_a_bad_connection_string_is_refused_naming_what_is_wrong(text, words):
    with pytest.raises(UrlError, match=words):
        parse_url(text)


def _heartbeat_frames(n: int, sysid: int = 7) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=1)
    return b"".join(Heartbeat(1, 3, 0, 0, 4).to_wire().pack(mav) for _ in range(n))


def _poll_until(link, want: int, timeout_s: float = 3.0) -> list:
    got = []
    end = time.monotonic() + timeout_s
    while len(got) < want and time.monotonic() < end:
        got += link.poll()
        time.sleep(0.01)
    return got


def test_tcp_stream_joins_a_frame_split_across_reads_and_counts_a_bad_crc():
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(1)
    port = srv.getsockname()[1]
    link = open_link(f"tcp:127.0.0.1:{port}", 255, 191)
    conn, _ = srv.accept()
    try:
        frames = _heartbeat_frames(3)
        cut = len(frames) // 2 + 3  # inside the second frame
        conn.sendall(frames[:cut])
        time.sleep(0.05)
        first = link.poll()
        assert len(first) == 1  # the first frame; the second waits for its other half
        conn.sendall(frames[cut:])
        rest = _poll_until(link, 3 - len(first))
        got = first + rest
        assert len(got) == 3 and all(isinstance(r.msg, Heartbeat) and r.src_system == 7 for r in got)
        bad = bytearray(_heartbeat_frames(1))
        bad[-1] ^= 0xFF  # CRC broken
        conn.sendall(bytes(bad) + _heartbeat_frames(1))
        after = _poll_until(link, 1)
        assert len(after) == 1 and link.counters.frames_bad_crc == 1
        # and what the link sends arrives as MAVLink on the other end
        link.send(Heartbeat(18, 8, 0, 0, 4))
        conn.settimeout(2.0)
        data = conn.recv(4096)
        parsed = mavlink2.MAVLink(None).parse_buffer(data)
        assert parsed and parsed[0].get_type() == "HEARTBEAT" and parsed[0].get_srcSystem() == 255
    finally:
        conn.close()
        link.close()
        srv.close()


def test_tcp_link_reconnects_after_the_autopilot_drops_the_connection():
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(2)
    port = srv.getsockname()[1]
    link = StreamLink(parse_url(f"tcp:127.0.0.1:{port}"))
    c1, _ = srv.accept()
    c1.close()
    time.sleep(0.05)
    assert link.poll() == [] and not link.connected
    srv.settimeout(3.0)
    deadline = time.monotonic() + 3.0
    c2 = None
    while c2 is None and time.monotonic() < deadline:
        link.poll()  # reconnects once RECONNECT_S has passed
        try:
            srv.settimeout(0.1)
            c2, _ = srv.accept()
        except socket.timeout:
            pass
    assert c2 is not None and link.reconnects == 1
    c2.sendall(_heartbeat_frames(1))
    assert len(_poll_until(link, 1)) == 1
    c2.close()
    link.close()
    srv.close()


def test_serial_link_reads_and_writes_a_pseudo_terminal_at_its_baud_rate():
    import termios

    master, slave = os.openpty()
    name = os.ttyname(slave)
    link = open_link(f"{name},115200", 255, 191)
    try:
        assert isinstance(link, StreamLink)
        attrs = termios.tcgetattr(slave)
        assert attrs[4] == termios.B115200 and attrs[5] == termios.B115200
        os.write(master, _heartbeat_frames(2, sysid=3))
        got = _poll_until(link, 2)
        assert [r.src_system for r in got] == [3, 3]
        link.send(Heartbeat(18, 8, 0, 0, 4))
        time.sleep(0.05)
        data = os.read(master, 4096)
        assert mavlink2.MAVLink(None).parse_buffer(data)[0].get_type() == "HEARTBEAT"
    finally:
        link.close()
        os.close(master)
        os.close(slave)


def test_opening_a_missing_serial_device_or_closed_tcp_port_says_which():
    with pytest.raises(CommsError, match="/dev/no-such-tty"):
        open_link("/dev/no-such-tty,57600", 255, 191)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # bound, never listening: refused
    with pytest.raises(CommsError, match=f"tcp:127.0.0.1:{port}"):
        open_link(f"tcp:127.0.0.1:{port}", 255, 191)


def test_udp_strings_give_the_udp_link_with_the_right_direction():
    a = open_link("udpin:127.0.0.1:0", 255, 191)
    try:
        assert isinstance(a, UdpLink) and a.peers == ()
        port = a.address[1]
        b = open_link(f"udpout:127.0.0.1:{port}", 200, 191)
        try:
            assert b.peers == (("127.0.0.1", port),)
            b.send(Heartbeat(18, 8, 0, 0, 4))
            got = _poll_until(a, 1)
            assert got and got[0].src_system == 200
            assert a.peers == (got[0].address,)  # udpin answers whoever sent
        finally:
            b.close()
    finally:
        a.close()
