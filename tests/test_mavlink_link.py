"""comms.mavlink_link: the datagram splitter drops and counts garbage, truncated frames and bad
CRCs without losing the good frames around them; UdpLink peers and non-blocking reads."""

import random
import socket

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from pymavlink.dialects.v10 import ardupilotmega as mavlink1

from comms import mavlink_messages as mm
from comms.errors import CommsError
from comms.mavlink_link import FrameParser, UdpLink


def _frame(msg=None, system=9):
    mav = mavlink2.MAVLink(None, srcSystem=system, srcComponent=1)
    msg = msg or mm.Heartbeat(1, 3, 1, 5, 4)
    return msg.to_wire().pack(mav)


def _good_bytes(parser_out):
    return sum(len(m.get_msgbuf()) for m in parser_out)


def test_good_frames_v2_and_v1():
    p = FrameParser()
    v1 = mavlink1.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mavlink1.MAVLink(None, 255, 0))
    out = p.parse_datagram(_frame() + v1 + _frame())
    assert [m.get_type() for m in out] == ["HEARTBEAT"] * 3
    assert p.counters.frames_rx == 3 and p.counters.bytes_skipped == 0 and p.counters.frames_dropped == 0


def test_truncated_frame_is_dropped_and_the_datagram_boundary_respected():
    p = FrameParser()
    f = _frame()
    assert p.parse_datagram(f[:-3]) == []
    assert p.counters.frames_truncated == 1
    # the rest of the frame in the next datagram does not complete it
    assert p.parse_datagram(f[-3:]) == []
    assert p.counters.frames_rx == 0
    assert p.counters.bytes_skipped == len(f)


def test_bad_crc_is_dropped_and_the_next_frame_found():
    p = FrameParser()
    bad = bytearray(_frame())
    bad[12] ^= 0x55  # a payload byte
    out = p.parse_datagram(bytes(bad) + _frame())
    assert len(out) == 1
    assert p.counters.frames_bad_crc == 1
    assert p.counters.bytes_skipped == len(bad)


def test_unknown_message_id_and_bad_flags_are_dropped():
    p = FrameParser()
    f = bytearray(_frame())
    f[7:10] = (0xFF, 0xFF, 0x0F)  # message id 0x0FFFFF
    g = bytearray(_frame())
    g[2] = 0x02  # an incompatibility flag nobody knows
    assert p.parse_datagram(bytes(f) + bytes(g)) == []
    assert p.counters.frames_unknown_id == 1 and p.counters.frames_bad_flags == 1


def test_random_bytes_every_byte_accounted_for():
    """Fuzz: random datagrams with good frames spliced in; every good frame is found
    and every other byte is counted as skipped (bytes_rx = good + skipped)."""
    rng = random.Random(4)
    p = FrameParser()
    n_good = 0
    for i in range(300):
        junk = bytes(rng.choice((0xFD, 0xFE, rng.randrange(256))) for _ in range(rng.randrange(1, 120)))
        if i % 3 == 0:
            data = junk + _frame() + junk[: rng.randrange(len(junk) + 1)]
            n_good += 1
        else:
            data = junk
        skipped_before = p.counters.bytes_skipped
        out = p.parse_datagram(data)
        assert len(data) == _good_bytes(out) + p.counters.bytes_skipped - skipped_before
    c = p.counters
    assert c.frames_rx >= n_good  # random bytes can, very rarely, hold a valid frame
    assert c.datagrams_rx == 300
    assert c.frames_truncated > 0 and c.bytes_skipped > 0


def test_bytes_invariant_over_many_datagrams():
    rng = random.Random(11)
    p = FrameParser()
    good = 0
    for _ in range(200):
        parts = []
        for _ in range(rng.randrange(4)):
            parts.append(_frame() if rng.random() < 0.5 else bytes(rng.randrange(256) for _ in range(rng.randrange(40))))
        out = p.parse_datagram(b"".join(parts))
        good += _good_bytes(out)
    assert p.counters.bytes_rx == good + p.counters.bytes_skipped


def test_udp_link_learns_peers_from_valid_frames_only():
    with UdpLink(("127.0.0.1", 0), src_system=1) as link, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as junk, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as gcs:
        junk.bind(("127.0.0.1", 0))
        gcs.bind(("127.0.0.1", 0))
        junk.sendto(b"\xfd\x09garbage", link.address)
        gcs.sendto(_frame(), link.address)
        got = []
        for _ in range(100):  # loopback delivery is immediate; bounded retries all the same
            got += link.poll()
            if got:
                break
        assert len(got) == 1 and isinstance(got[0].msg, mm.Heartbeat) and got[0].src_system == 9
        assert link.peers == (gcs.getsockname(),)
        link.send(mm.StatusText(6, "hi"))
        gcs.settimeout(2.0)
        data, _ = gcs.recvfrom(1024)
        assert mm.decode(FrameParser().parse_datagram(data)[0]) == mm.StatusText(6, "hi")
        assert link.counters.frames_truncated == 1


def test_poll_never_blocks_and_closed_link_is_inert():
    link = UdpLink(("127.0.0.1", 0))
    assert link.poll() == []
    link.close()
    assert link.poll() == [] and link.closed
    link.send(mm.StatusText(6, "nobody"))  # no error


def test_bind_failure_is_a_comms_error():
    with UdpLink(("127.0.0.1", 0)) as a:
        with pytest.raises(CommsError, match="cannot bind"):
            UdpLink(a.address)
