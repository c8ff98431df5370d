"""aircraft.companion against a simulated vehicle (lockstep on the simulated clock, real UDP
on 127.0.0.1), against a fake autopilot that refuses things, and its CLI entry point in
real time."""

import io
import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from aircraft.companion import Companion, CompanionConfig, CompanionError, main
from aircraft.vehicle import RealtimeThread, StreamLoss, Vehicle, VehicleConfig
from comms import mavlink_messages as mm
from comms.ardupilot import ATTITUDE_TARGET_ROLL_ONLY, PlaneMode
from comms.mavlink_link import UdpLink
from fdm.flight_controller import FlightMode
from guidance.fixedwing import turn_rate_for_bank

ML = mavlink2
DT = 1.0 / 60.0


class Pair:
    """Companion and vehicle in lockstep: companion step, then vehicle step, same dt."""

    def __init__(self, vehicle, companion):
        self.v, self.c = vehicle, companion

    def run(self, seconds, until=None):
        for _ in range(int(round(seconds / DT))):
            self.c.step(DT)
            if until is not None and until(self):
                return True
            self.v.step(DT)
        return False


@pytest.fixture
def pair():
    with Vehicle(VehicleConfig(port=0, sysid=4, start_armed=False, course_rad=1.0)) as v, \
            Companion(CompanionConfig(vehicle=v.address, target_system=4)) as c:
        yield Pair(v, c)


@pytest.fixture
def pair_mode_change():
    """The vehicle's earlier stream-loss option: LOITER, announced, reported as a failsafe."""
    with Vehicle(VehicleConfig(port=0, sysid=4, start_armed=False, course_rad=1.0,
                               stream_loss=StreamLoss.MODE_CHANGE)) as v, \
            Companion(CompanionConfig(vehicle=v.address, target_system=4)) as c:
        yield Pair(v, c)


def _arm_guided_and_stream(pair, bank_rad):
    """Arm, set GUIDED, stream ``bank_rad`` until the companion sees it flown; the streaming start time."""
    c = pair.c
    pair.run(0.5)
    arm, guided = c.arm(), c.set_mode(PlaneMode.GUIDED)
    assert pair.run(1.0, until=lambda p: arm.done and guided.done)
    assert arm.accepted and guided.accepted
    assert pair.run(1.5, until=lambda p: p.c.view.armed and p.c.view.mode is PlaneMode.GUIDED)
    assert c.view.flight_mode is FlightMode.GUIDED
    c.set_bank(bank_rad)
    c.start_streaming()
    t0 = c.time_s
    assert pair.run(2.0, until=lambda p: abs(p.c.view.bank_rad - bank_rad) < math.radians(2.0))
    assert c.time_s - t0 < 1.0
    return t0


def test_view_follows_the_vehicle(pair):
    assert pair.run(2.0, until=lambda p: p.c.view.position_time_s is not None and p.c.view.attitude_time_s)
    v, c = pair.v, pair.c
    pair.run(1.0)
    # sample right after a fresh GLOBAL_POSITION_INT: the vehicle has not moved since it sent it
    assert pair.run(1.0, until=lambda p: p.c.view.position_time_s == p.c.time_s)
    st = v.fleet.state()
    view = c.view
    assert view.sysid == 4 and view.mode is PlaneMode.FLY_BY_WIRE_B and view.flight_mode is FlightMode.WINGS_LEVEL
    assert not view.armed and view.system_status == ML.MAV_STATE_STANDBY
    assert math.hypot(view.pos_enu_m[0] - st.pos_m[0, 0], view.pos_enu_m[1] - st.pos_m[0, 1]) < 0.03
    assert view.pos_enu_m[2] == pytest.approx(st.alt_m[0], abs=1e-3)
    assert view.course_rad == pytest.approx(st.course_rad[0], abs=1e-3)
    assert view.ground_speed_m_s == pytest.approx(st.ground_speed_m_s[0], abs=0.01)
    assert view.vel_enu_m_s[0] == pytest.approx(st.vel_m_s[0, 0], abs=0.006)
    assert view.airspeed_m_s == pytest.approx(st.airspeed_m_s[0], abs=0.05)
    assert abs(view.bank_rad - st.bank_rad[0]) < math.radians(0.5)


def test_view_updated_is_dataclasses_replace():
    """The companion's cheap copy-with-changes gives what dataclasses.replace gives, leaves
    the original as it was, and refuses a field the view does not have."""
    import dataclasses

    from aircraft.companion import VehicleView

    v = VehicleView(sysid=3, armed=True, pos_enu_m=(1.0, 2.0, 3.0), bank_rad=0.25)
    for changes in ({}, {"bank_rad": -0.5}, {"pos_enu_m": (4.0, 5.0, 6.0), "position_time_s": 1.5, "armed": False},
                    {f.name: getattr(v, f.name) for f in dataclasses.fields(v)}):
        got = v.updated(**changes)
        want = dataclasses.replace(v, **changes)
        assert got == want and type(got) is VehicleView and got is not v
    assert v.bank_rad == 0.25 and v.armed
    with pytest.raises(TypeError, match="no field 'bank'"):
        v.updated(bank=0.1)
    # what updated() leans on: nothing to run on construction, and a __dict__ to copy
    assert not hasattr(VehicleView, "__post_init__") and "__slots__" not in VehicleView.__dict__
    assert all(f.init for f in dataclasses.fields(VehicleView))
    with pytest.raises(dataclasses.FrozenInstanceError):
        v.updated(bank_rad=0.1).bank_rad = 0.2


def test_telemetry_rates_requested(pair):
    pair.run(1.0)
    assert all(pc.accepted for pc in pair.c._interval_requests.values())
    before = pair.c.counters.snapshot().rx_by_type
    pair.run(3.0)
    after = pair.c.counters.rx_by_type
    assert after["Attitude"] - before["Attitude"] == pytest.approx(60, abs=2)  # 20 Hz
    assert after["GlobalPositionInt"] - before["GlobalPositionInt"] == pytest.approx(30, abs=2)  # 10 Hz
    assert after["VfrHud"] - before["VfrHud"] == pytest.approx(15, abs=2)  # 5 Hz


def test_arm_guided_bank_and_a_stream_loss_the_companion_cannot_see(pair):
    c, v = pair.c, pair.v
    t0 = _arm_guided_and_stream(pair, math.radians(30.0))
    # the turn the bank makes: course rate = -g tan(bank) / V (coordinated, no wind)
    pair.run(3.0)
    c0, t_a = v.fleet.state().course_rad[0], v.time_s
    pair.run(2.0)
    rate = ((v.fleet.state().course_rad[0] - c0 + math.pi) % (2 * math.pi) - math.pi) / (v.time_s - t_a)
    assert rate == pytest.approx(float(turn_rate_for_bank(math.radians(30.0), 22.0)), rel=0.05)
    sent = c.counters.attitude_targets_sent
    assert sent == pytest.approx((c.time_s - t0) * 20.0, abs=2)
    assert v.counters.attitude_targets_applied >= sent - 1

    # the stream stops: like ArduPlane the vehicle stays in GUIDED, healthy and silent, and
    # after the 3 s timeout flies its own bank to the guided point; nothing tells the companion
    c.stop_streaming()
    t_stop = c.time_s
    assert not pair.run(2.9, until=lambda p: p.v.navigating)
    assert pair.run(0.3, until=lambda p: p.v.navigating)
    assert not pair.run(3.0, until=lambda p: p.c.view.mode is not PlaneMode.GUIDED
                        or p.c.view.system_status != ML.MAV_STATE_ACTIVE)
    assert c.time_s - t_stop > 6.0 and v.counters.stream_losses == 1 and v.counters.fallbacks == 0
    assert not any("Guided attitude timeout" in text for _, _, text in c.statustexts)


def test_the_mode_change_option_shows_the_companion_loiter_and_the_failsafe(pair_mode_change):
    pair = pair_mode_change
    c = pair.c
    _arm_guided_and_stream(pair, math.radians(30.0))
    c.stop_streaming()
    t_stop = c.time_s
    assert pair.run(4.0, until=lambda p: p.c.view.mode is not PlaneMode.GUIDED)
    assert c.view.mode is PlaneMode.LOITER and c.view.system_status == ML.MAV_STATE_CRITICAL
    assert 3.0 < c.time_s - t_stop < 3.0 + 0.2
    assert any("Guided attitude timeout" in text for _, _, text in c.statustexts)


def test_change_airspeed_and_read_params(pair):
    c = pair.c
    pair.run(0.5)
    pc = c.change_airspeed(24.0)
    c.request_param("AIRSPEED_CRUISE")
    c.request_param("ROLL_LIMIT_DEG")
    assert pair.run(1.0, until=lambda p: pc.done and len(p.c.params) == 2)
    assert pc.accepted
    assert c.params == {"AIRSPEED_CRUISE": 24.0, "ROLL_LIMIT_DEG": pytest.approx(45.0)}
    bad = c.change_airspeed(80.0)
    assert pair.run(1.0, until=lambda p: bad.done) and bad.result == ML.MAV_RESULT_DENIED


def test_listen_mode_like_udpin():
    """The autopilot sends to the companion's port (SITL --out style); the companion learns it."""
    with Companion(CompanionConfig(vehicle=None, target_system=0)) as c, \
            Vehicle(VehicleConfig(port=0, sysid=9, gcs=(c.link.address,))) as v:
        p = Pair(v, c)
        assert p.run(2.0, until=lambda p: p.c.view.heard)
        assert c.target_system == 9  # adopted from the first autopilot HEARTBEAT
        g = c.set_mode(PlaneMode.LOITER)
        assert p.run(1.0, until=lambda p: g.done) and g.accepted
        assert v.plane_mode is PlaneMode.LOITER


class FakeAutopilot:
    """An autopilot that answers every command with ``result`` and records what it gets."""

    def __init__(self, result):
        self.link = UdpLink(("127.0.0.1", 0), src_system=1, src_component=1)
        self.result = result
        self.got = []

    def pump(self):
        for r in self.link.poll():
            self.got.append(r.msg)
            if isinstance(r.msg, mm.CommandLong):
                self.link.send(mm.CommandAck(r.msg.command, self.result, r.src_system, r.src_component), r.address)
        self.link.send(mm.Heartbeat(ML.MAV_TYPE_FIXED_WING, ML.MAV_AUTOPILOT_ARDUPILOTMEGA, 1, 15, 4))


def test_refused_message_interval_falls_back_to_request_data_stream():
    fake = FakeAutopilot(ML.MAV_RESULT_UNSUPPORTED)
    with fake.link, Companion(CompanionConfig(vehicle=fake.link.address)) as c:
        for _ in range(30):
            c.step(DT)
            fake.pump()
        streams = {m.stream_id: m.rate_hz for m in fake.got if isinstance(m, mm.RequestDataStream)}
        assert streams == {ML.MAV_DATA_STREAM_EXTRA1: 20, ML.MAV_DATA_STREAM_POSITION: 10,
                           ML.MAV_DATA_STREAM_EXTRA2: 5, ML.MAV_DATA_STREAM_EXTENDED_STATUS: 1}
        assert c.counters.stream_fallbacks == 4


def test_streamed_targets_are_arduplane_roll_only():
    fake = FakeAutopilot(ML.MAV_RESULT_ACCEPTED)
    with fake.link, Companion(CompanionConfig(vehicle=fake.link.address, command_rate_hz=10.0)) as c:
        c.set_bank(math.radians(-12.0))
        c.start_streaming()
        for _ in range(60):  # 1 s
            c.step(DT)
            fake.pump()
        targets = [m for m in fake.got if isinstance(m, mm.SetAttitudeTarget)]
        assert len(targets) in (10, 11)
        t = targets[-1]
        assert t.type_mask == ATTITUDE_TARGET_ROLL_ONLY and t.target_system == 1 and t.target_component == 1
        from comms.frames import euler_from_quat

        assert euler_from_quat(t.q)[0] == pytest.approx(math.radians(-12.0), abs=1e-6)


def test_unanswered_command_is_resent_then_times_out():
    with UdpLink(("127.0.0.1", 0)) as silent, Companion(CompanionConfig(vehicle=silent.address)) as c:
        pc = c.arm()
        for _ in range(int(4.0 / DT)):
            c.step(DT)
        got = [r.msg for r in silent.poll() if isinstance(r.msg, mm.CommandLong)]
        assert [m.confirmation for m in got] == [0, 1, 2]
        assert pc.timed_out and pc.result is None and c.counters.commands_timed_out == 1


@pytest.mark.parametrize("kw", [dict(command_rate_hz=30.0), dict(command_rate_hz=5.0), dict(own_system=0),
                                dict(telemetry_hz=((30, 0.0),))])
def test_config_is_validated(kw):
    with pytest.raises(CompanionError):
        CompanionConfig(**kw)


def test_bank_must_be_finite(pair):
    with pytest.raises(CompanionError, match="finite"):
        pair.c.set_bank(math.nan)


def test_cli_entry_points_parse(capsys):
    from aircraft import companion, vehicle

    with pytest.raises(SystemExit) as e:
        vehicle.cli(["--help"])
    assert e.value.code == 0 and "--sysid" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        companion.cli(["--help"])
    assert e.value.code == 0 and "--bank-deg" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        companion.cli(["--rate", "50"])  # outside 10..25 Hz: a clear error, exit status 2
    assert e.value.code == 2 and "command_rate_hz" in capsys.readouterr().err
    cfg = vehicle.config_from_args(vehicle.build_parser().parse_args(
        ["--sysid", "3", "--port", "0", "--course-deg", "0", "--start-mode", "loiter", "--stream-loss", "mode_change",
         "--fallback", "wings_level", "--loiter-radius", "-80"]))
    assert cfg.sysid == 3 and cfg.start_mode is PlaneMode.LOITER and cfg.fallback_mode is FlightMode.WINGS_LEVEL
    assert cfg.stream_loss is StreamLoss.MODE_CHANGE and cfg.loiter_radius_m == -80.0
    assert cfg.course_rad == pytest.approx(math.pi / 2)  # north
    assert vehicle.config_from_args(vehicle.build_parser().parse_args([])).stream_loss is StreamLoss.GUIDED_POINT
    # the companion arms only when told to
    assert companion.build_parser().parse_args([]).arm is False
    assert companion.build_parser().parse_args(["--arm"]).arm is True
    with pytest.raises(SystemExit):
        companion.build_parser().parse_args(["--no-arm"])  # gone: not arming is the default
    capsys.readouterr()


def test_vehicle_cli_runs_for_a_duration(capsys):
    from aircraft import vehicle

    assert vehicle.cli(["--port", "0", "--sysid", "8", "--duration", "0.3"]) == 0
    err = capsys.readouterr().err
    assert "sysid 8" in err and "stopped" in err


def test_cli_main_against_a_real_time_vehicle():
    with RealtimeThread(Vehicle(VehicleConfig(port=0, sysid=5, start_armed=False))) as rt:
        out = io.StringIO()
        rc = main(CompanionConfig(vehicle=rt.vehicle.address, target_system=5), math.radians(20.0), 1.5, arm=True,
                  out=out)
        assert rc == 0, out.getvalue()
        assert rt.vehicle.armed and rt.vehicle.plane_mode is PlaneMode.GUIDED
        assert "mode GUIDED" in out.getvalue()
        assert rt.vehicle.counters.attitude_targets_applied >= 20


def test_companion_cli_without_arm_leaves_a_disarmed_vehicle_disarmed():
    from aircraft import companion

    with RealtimeThread(Vehicle(VehicleConfig(port=0, sysid=6, start_armed=False))) as rt:
        host, port = rt.vehicle.address
        rc = companion.cli(["--vehicle", f"{host}:{port}", "--sysid", "6", "--bank-deg", "10", "--duration", "1"])
        assert rc == 0
        v = rt.vehicle
        assert v.plane_mode is PlaneMode.GUIDED and v.counters.attitude_targets_applied >= 10  # it did its job
        assert not v.armed  # but sent no arm command
