"""comms.mavlink_messages: one round trip per to_wire/from_wire pair, through real MAVLink 2
bytes (pack -> comms.mavlink_link.FrameParser -> decode), plus the ArduPlane mapping of
comms.ardupilot. Tolerances are the wire resolutions (float32, 1e-7 deg, mm, cm/s, 0.01 deg)."""

import dataclasses
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from comms import ardupilot as ap
from comms import mavlink_messages as mm
from comms.ardupilot import PlaneMode
from comms.mavlink_link import FrameParser
from fdm.flight_controller import FlightMode

F32 = 1e-6  # relative float32 tolerance
EXAMPLES = [
    mm.Heartbeat(1, 3, 0b10011001, 15, 4, 3),
    mm.SysStatus(0x20FC3F, 0x20FC3F, 0x20FC3E, 0.125, 12.6, 3.5, 0.8, 0.0123, 17),
    mm.SysStatus(1, 1, 1),  # unknown battery: None on both sides
    mm.SystemTime(1767225600.123456, 12.345),
    mm.SystemTime(0.0, 0.5),  # the sender's clock not set yet
    mm.Attitude(12.345, 0.5236, -0.05, 2.9, 0.1, -0.02, 0.2),
    mm.GlobalPositionInt(3.5, 47.1234567, -122.7654321, 512.345, 100.25, (12.34, -5.67, 0.89), math.radians(271.23)),
    mm.GlobalPositionInt(0.0, 0.0, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0), None),
    mm.LocalPositionNed(1.0, (100.5, -20.25, -99.5), (1.5, 21.0, -0.1)),
    mm.VfrHud(22.5, 21.75, math.radians(359.0), 0.42, 155.5, -0.75),
    mm.GpsRawInt(123.456789, 3, 47.0000001, 8.0000002, 400.001, 0.8, 1.2, 22.01, math.radians(90.5), 14),
    mm.GpsRawInt(0.0, 0, 0.0, 0.0, 0.0, None, None, 0.0, None, 255),
    mm.StatusText(4, "Guided attitude timeout 3.0s: LOITER"),
    mm.CommandLong(1, 1, 176, (1.0, 15.0, 0.0, 0.0, 0.0, 0.0, 0.0), 2),
    mm.CommandLong(1, 1, 400, (math.nan, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0), 0),  # NaN survives
    mm.CommandInt(1, 1, 176, (1.0, 12.0, 0.0, 0.0), 470000000, 80000000, 100.0, 6, 0, 1),
    mm.CommandAck(176, 0, 255, 190, 0, 0),
    mm.SetMode(1, 1, 15),
    mm.SetAttitudeTarget(4.25, 1, 1, 0b11000110, (0.9659258, 0.2588190, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0),
    mm.ParamRequestList(1, 1),
    mm.ParamRequestRead(1, 1, "ROLL_LIMIT_DEG", -1),
    mm.ParamRequestRead(1, 1, "", 7),
    mm.ParamValue("SH_RLL_RATE_MAX", 1.6, 9, 38, 10),
    mm.ParamSet(1, 1, "AIRSPEED_CRUISE", 24.0, 9),
    mm.ParamError(255, 190, "ROLL_LIMIT_DEG", -1, 2),
    mm.RequestDataStream(1, 1, 10, 4, True),
    mm.MessageInterval(30, 0.05),
    mm.MessageInterval(30, None),
    mm.AutopilotVersion(0x2204A, 0x000100FF, 0, 0, 0, 0, 0, 7),
    mm.SetupSigning(3, 1, bytes(range(1, 31)) + b"\0\0", 37744528100129),  # trailing zero key bytes trimmed, refilled
    mm.HomePosition(47.0001234, 8.0004321, 412.5, (13.75, -2.5, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 12.5),
    mm.ExtendedSysState(0, 2),
    mm.MissionRequestList(1, 1, 0),
    mm.MissionCount(255, 190, 1, 0),
    mm.MissionRequestInt(1, 1, 0, 0),
    mm.MissionRequest(1, 0, 3, 1),
    mm.MissionItemInt(255, 190, 0, 0, 16, 47.0001234, 8.0004321, 412.5, (0.0, 0.0, 0.0, 0.0), 1, 1, 0),
    mm.MissionItem(255, 190, 0, 0, 16, 47.0001234, 8.0004321, 412.5, (0.0, 0.0, 0.0, 0.0), 0, 1, 0),
    mm.MissionAck(255, 190, 14, 0),
    mm.MissionCurrent(0, 0, 1, 0),
    mm.MissionClearAll(1, 1, 0),
    mm.FileTransferProtocol(0, 1, 1, 7, 3, 4, 0, 0, b"@PARAM/param.pck"),
    mm.FileTransferProtocol(0, 255, 190, 8, 3, 129, 4, 0, bytes([7])),  # a NAK, UnknownCommand
]


def _wire_round_trip(msg):
    sender = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
    frame = msg.to_wire().pack(sender)
    parser = FrameParser()
    out = parser.parse_datagram(frame)
    assert len(out) == 1 and parser.counters.frames_dropped == 0
    assert out[0].get_srcSystem() == 7
    return mm.decode(out[0])


def _close(a, b, name):
    if isinstance(a, tuple):
        assert isinstance(b, tuple) and len(a) == len(b), name
        for i, (x, y) in enumerate(zip(a, b)):
            _close(x, y, f"{name}[{i}]")
    elif isinstance(a, float) and math.isnan(a):
        assert math.isnan(b), name
    elif isinstance(a, float):
        # half the wire resolution of the field (VFR_HUD heading: whole degrees; default: mm, cm/s, ms)
        tol = {"heading_rad": math.radians(0.51), "course_ned_rad": math.radians(0.006), "lat_deg": 0.6e-7,
               "lon_deg": 0.6e-7, "throttle_frac": 0.005, "load_frac": 0.0005, "drop_rate_comm_frac": 0.00005,
               "time_s": 0.6e-6}.get(name, 5e-3)
        assert b == pytest.approx(a, rel=F32, abs=tol), name
    else:
        assert a == b, name


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip_through_bytes(msg):
    back = _wire_round_trip(msg)
    assert type(back) is type(msg)
    for f in dataclasses.fields(msg):
        _close(getattr(msg, f.name), getattr(back, f.name), f.name)


def test_every_message_type_has_a_round_trip_example():
    assert {type(m) for m in EXAMPLES} == set(mm.MESSAGE_TYPES.values())


@settings(max_examples=200)
@given(st.floats(-89.9, 89.9), st.floats(-179.9, 179.9), st.floats(-400.0, 8000.0),
       st.floats(-300.0, 300.0), st.floats(0.0, 6.28))
def test_global_position_resolution(lat, lon, alt, v, hdg):
    msg = mm.GlobalPositionInt(1.0, lat, lon, alt, alt, (v, -v, v / 10), hdg)
    back = _wire_round_trip(msg)
    assert abs(back.lat_deg - lat) <= 0.5e-7 + 1e-12 and abs(back.lon_deg - lon) <= 0.5e-7 + 1e-12
    assert abs(back.alt_msl_m - alt) <= 0.5e-3 + 1e-9
    assert all(abs(a - b) <= 0.5e-2 + 1e-9 for a, b in zip(back.vel_ned_m_s, msg.vel_ned_m_s))
    assert abs((back.heading_rad - hdg + math.pi) % (2 * math.pi) - math.pi) <= math.radians(0.005) + 1e-9


def test_system_time_keeps_the_microsecond_of_a_present_day_unix_time():
    """A float64 holds a 2026 Unix time to 0.24 us: the wire's microseconds survive the
    round trip exactly, and the boot time to its millisecond."""
    for unix_s in (1767225600.0, 1767225600.000001, 1798761599.999999, 0.0):
        back = _wire_round_trip(mm.SystemTime(unix_s, 3600.0016))
        assert round(back.time_unix_s * 1e6) == round(unix_s * 1e6)
        assert back.time_boot_s == pytest.approx(3600.002, abs=1e-9)
    w = mm.SystemTime(-5.0, -1.0).to_wire()  # before the epoch / boot: clipped to 0, not an error
    assert w.time_unix_usec == 0 and w.time_boot_ms == 0


def test_wire_fields_saturate_instead_of_raising():
    w = mm.GlobalPositionInt(1e12, 91.0, 0.0, 1e9, -1e9, (1e6, -1e6, math.nan), -0.1).to_wire()
    assert w.time_boot_ms == 0xFFFFFFFF and w.vx == 32767 and w.vy == -32768 and w.vz == 0
    assert w.alt == 0x7FFFFFFF and w.relative_alt == -0x80000000
    assert 0 <= w.hdg < 36000
    assert mm.StatusText(6, "x" * 80).to_wire().text == "x" * 50
    assert mm.VfrHud(1, 1, -0.001, 2.0, 0, 0).to_wire().throttle == 100


def test_decode_ignores_unused_messages():
    assert mm.decode(mavlink2.MAVLink_rc_channels_override_message(1, 1, *([0] * 8))) is None


# ------------------------------------------------------------------------ ArduPlane mapping
def test_plane_modes_match_the_ardupilotmega_definitions():
    names = {"FLY_BY_WIRE_A": "FLY_BY_WIRE_A", "INITIALISING": "INITIALIZING"}
    for mode in PlaneMode:
        assert getattr(mavlink2, "PLANE_MODE_" + names.get(mode.name, mode.name)) == mode.value
    assert (PlaneMode.MANUAL, PlaneMode.FLY_BY_WIRE_A, PlaneMode.LOITER, PlaneMode.GUIDED) == (0, 5, 12, 15)


def test_plane_mode_parse():
    assert PlaneMode.parse("guided") is PlaneMode.GUIDED
    assert PlaneMode.parse("FBWB") is PlaneMode.FLY_BY_WIRE_B
    assert PlaneMode.parse("12") is PlaneMode.LOITER
    with pytest.raises(ValueError, match="unknown ArduPlane mode"):
        PlaneMode.parse("HOVER")


def test_roll_only_type_mask_as_arduplane_reads_it():
    assert ap.ATTITUDE_TARGET_ROLL_ONLY == 0b11000110
    assert ap.attitude_target_fields(0b11000110) == ap.AttitudeTargetUse(True, False, False, False)
    # "attitude only" in the MAVLink spec's sense: ArduPlane takes all three angles
    assert ap.attitude_target_fields(0b00000111) == ap.AttitudeTargetUse(True, True, True, True)
    # attitude ignored and every angle bit set: nothing but throttle
    assert ap.attitude_target_fields(0b10000111) == ap.AttitudeTargetUse(False, False, False, True)
    assert not ap.attitude_target_fields(0xFF).roll


def test_roll_only_target_carries_the_bank_in_q():
    from comms.frames import euler_from_quat

    m = ap.roll_only_attitude_target(math.radians(-25.0), 2.0, 3)
    assert m.type_mask == ap.ATTITUDE_TARGET_ROLL_ONLY and m.target_system == 3 and m.target_component == 1
    roll, pitch, yaw = euler_from_quat(m.q)
    assert math.isclose(roll, math.radians(-25.0), abs_tol=1e-12) and pitch == 0.0 == yaw


def test_base_mode_like_arduplane():
    M = mavlink2
    armed_guided = ap.base_mode_for(PlaneMode.GUIDED, True)
    assert armed_guided == (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED
                            | M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_SAFETY_ARMED)
    assert ap.base_mode_for(PlaneMode.FLY_BY_WIRE_B, False) == (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                                                              | M.MAV_MODE_FLAG_STABILIZE_ENABLED)
    assert ap.base_mode_for(PlaneMode.MANUAL, False) == (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                                                       | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED)


def test_mode_tables_are_consistent():
    for fm, pm in ap.REPORTED_MODE.items():
        assert ap.SIMULATED_MODES[pm] is fm
    assert set(ap.REPORTED_MODE) == set(FlightMode)


def test_param_name_aliases():
    assert ap.ROLL_LIMIT.name == "ROLL_LIMIT_DEG"
    assert math.isclose(ap.ROLL_LIMIT.to_si("LIM_ROLL_CD", 4500.0), math.radians(45.0))
    assert ap.AIRSPEED_CRUISE.to_si("TRIM_ARSPD_CM", 2200.0) == pytest.approx(22.0)
