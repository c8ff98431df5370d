"""MAVSDK's classic Python API (``mavsdk<4``, the ``test`` extra) drives the simulated vehicle.

A third-party ground-station library, as a new user would use it: ``mavsdk_server`` (the
binary in MAVSDK's wheel) talks MAVLink over real UDP to one vehicle flying JSBSim in real
time (:class:`aircraft.vehicle.RealtimeThread`), and the test talks gRPC to the server
through ``mavsdk.System``. Every value MAVSDK reports is held against the vehicle's own
truth: JSBSim's properties and the :class:`~aircraft.vehicle.Vehicle`'s attributes.

How MAVSDK finds the vehicle: the vehicle binds a UDP port and answers whoever sends it a
valid frame. MAVSDK's ``udpout://HOST:PORT`` sends its GCS HEARTBEAT there at once (seen:
"System discovered" about 1 s after start), so no ``--gcs`` target is needed. The server
is started here with ``-p 0`` (a free gRPC port, which it prints as "Server set to listen on
0.0.0.0:PORT") and killed in teardown; ``System(mavsdk_server_address=..., port=...)`` then
only connects to it.

Truth and tolerances. The vehicle records, at every step and before it sends that step's
telemetry, its JSBSim state (:class:`TruthVehicle`); MAVSDK's values are matched to it:

* attitude: MAVSDK's ``EulerAngle.timestamp_us`` is ATTITUDE's ``time_boot_ms`` (MAVSDK
  ``telemetry_impl.cpp``, ``process_attitude``), so each sample is compared with the truth
  of the step it was sent at. ATTITUDE carries float32 radians and MAVSDK converts to
  float32 degrees: about 1e-5 deg at 180 deg; 1e-3 deg is allowed.
* position: GLOBAL_POSITION_INT has no time MAVSDK passes on, so a sample is matched to the
  nearest recorded step of the last ``POSITION_AGE_MAX_S``. lat/lon are 1e-7 deg integers
  (1.1 cm north, 0.8 cm east at 47 deg: at most ~0.7 cm off after rounding), so 3 cm;
  altitudes are mm integers, MAVSDK hands them on as float32 (6e-5 m at 512 m): 3 mm.
  The age bound: GLOBAL_POSITION_INT streams at 5 Hz (0.2 s) and loopback UDP + gRPC add
  milliseconds; 1 s leaves room for a loaded machine.
"""

from __future__ import annotations

import asyncio
import collections
import math
import queue
import re
import subprocess
import threading
import time
import warnings
from contextlib import asynccontextmanager
from dataclasses import dataclass
from pathlib import Path

import pytest

from aircraft.vehicle import RealtimeThread, Vehicle, VehicleConfig
from comms.ardupilot import PlaneMode
from fdm.flight_controller import FlightMode as VehicleFlightMode

with warnings.catch_warnings():
    # mavsdk 3.17.4 warns on import that the gRPC API moves to 'mavsdk-grpc' for v4; we pin mavsdk<4
    warnings.simplefilter("ignore", FutureWarning)
    try:
        import mavsdk
        from mavsdk import System
        from mavsdk.offboard import Attitude as OffboardAttitude
        from mavsdk.offboard import OffboardError, OffboardResult
        from mavsdk.param import ParamError, ParamResult
        from mavsdk.telemetry import FlightMode, LandedState
    except ImportError as exc:  # it is in the test extra: a missing MAVSDK is a broken install, not a skip
        raise ImportError(f"MAVSDK is not installed ({exc}); pip install -e '.[test]' (mavsdk<4)") from exc

MAVSDK_SERVER = Path(mavsdk.__file__).with_name("bin") / "mavsdk_server"

#: every test's whole run, and each single await (a hang fails, with what it waited for)
TEST_TIMEOUT_S = 80.0
AWAIT_TIMEOUT_S = 10.0
ORIGIN_H_M = 430.0  # an origin above sea level, so absolute and relative altitudes differ
POSITION_AGE_MAX_S = 1.0
LATLON_TOL_M = 0.03
ALT_TOL_M = 3e-3
ANGLE_TOL_DEG = 1e-3
#: MAVSDK's telemetry FlightMode for the ArduPlane modes used here (MAVSDK flight_mode.cpp:
#: LOITER is Hold; FBWB and GUIDED have their own core modes, which the telemetry API, having
#: no FBWB or GUIDED, reports as UNKNOWN; seen with mavsdk_server 3.17.4)
MAVSDK_MODE = {PlaneMode.FLY_BY_WIRE_B: FlightMode.UNKNOWN, PlaneMode.LOITER: FlightMode.HOLD,
               PlaneMode.GUIDED: FlightMode.UNKNOWN}
#: STATUSTEXTs a whole MAVSDK session may cost: the one refused PARAM_SET's text (ArduPilot
#: sends one too) and a few spare; the issue saw 2.6 per second from MAVSDK's home requests
STATUSTEXT_BUDGET = 5


@dataclass(frozen=True)
class Truth:
    t_s: float
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float
    airspeed_m_s: float


class TruthVehicle(Vehicle):
    """The vehicle, recording JSBSim's state at every step before it sends that step's telemetry."""

    def __init__(self, config: VehicleConfig) -> None:
        super().__init__(config)
        self.truth: collections.deque[Truth] = collections.deque(maxlen=1200)  # 20 s at 60 Hz
        self._fdm = self.fleet.fdms[self.index]

    def publish(self, now_s: float) -> None:
        f = self._fdm
        self.truth.append(Truth(now_s, f["position/lat-geod-deg"], f["position/long-gc-deg"],
                                f["position/h-sl-meters"], math.degrees(f["attitude/phi-rad"]),
                                math.degrees(f["attitude/theta-rad"]), math.degrees(f["attitude/psi-rad"]),
                                f["velocities/vtrue-fps"] * 0.3048))
        super().publish(now_s)

    def history(self) -> list[Truth]:
        return list(self.truth)  # a copy: the vehicle thread appends


def _angle_diff_deg(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def _ground_m(lat1, lon1, lat2, lon2) -> float:
    """Small distances on the WGS-84 ellipsoid at latitude lat1 (metres; plenty for cm)."""
    a, e2 = 6378137.0, 6.69437999014e-3
    s = math.sin(math.radians(lat1))
    rn = a / math.sqrt(1.0 - e2 * s * s)
    rm = rn * (1.0 - e2) / (1.0 - e2 * s * s)
    dn = math.radians(lat2 - lat1) * rm
    de = math.radians(lon2 - lon1) * rn * math.cos(math.radians(lat1))
    return math.hypot(dn, de)


# --------------------------------------------------------------------------- MAVSDK plumbing
class MavsdkServer:
    """``mavsdk_server -p 0 URL`` as a subprocess; its output is kept for failure messages."""

    def __init__(self, url: str) -> None:
        assert MAVSDK_SERVER.exists(), f"mavsdk_server missing from the MAVSDK wheel: {MAVSDK_SERVER}"
        self.lines: list[str] = []
        self._q: queue.Queue[str | None] = queue.Queue()
        self.proc = subprocess.Popen([str(MAVSDK_SERVER), "-p", "0", url], stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, text=True)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            line = re.sub(r"\x1b\[[0-9;]*m", "", line.rstrip("\n"))
            self.lines.append(line)
            self._q.put(line)
        self._q.put(None)

    def grpc_port(self, timeout_s: float) -> int:
        """The gRPC port it prints once it has discovered the vehicle ("listen on 0.0.0.0:PORT")."""
        t_end = time.monotonic() + timeout_s
        while (left := t_end - time.monotonic()) > 0:
            try:
                line = self._q.get(timeout=left)
            except queue.Empty:
                break
            if line is None:
                break
            m = re.search(r"listen on \S*:(\d+)", line)
            if m:
                return int(m.group(1))
        raise AssertionError(f"mavsdk_server found no vehicle / started no gRPC server in {timeout_s} s:\n"
                             + self.log())

    def log(self, last: int = 40) -> str:
        return "\n".join(f"  | {s}" for s in self.lines[-last:])

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(timeout=10)
        self._reader.join(timeout=5)


async def bounded(aw, what: str, timeout_s: float = AWAIT_TIMEOUT_S):
    """``await aw`` within ``timeout_s``, failing with ``what`` it was waiting for."""
    try:
        return await asyncio.wait_for(aw, timeout_s)
    except asyncio.TimeoutError:
        raise AssertionError(f"MAVSDK: no {what} within {timeout_s:g} s") from None


async def _first(stream, condition=None):
    async for x in stream:
        if condition is None or condition(x):
            return x


async def first(stream, what: str, condition=None, timeout_s: float = AWAIT_TIMEOUT_S):
    """The first value of a MAVSDK stream (satisfying ``condition``), within ``timeout_s``."""
    return await bounded(_first(stream, condition), what, timeout_s)


@asynccontextmanager
async def mavsdk_session(vehicle: Vehicle):
    """A connected ``mavsdk.System`` for ``vehicle`` (and its server), the server killed on exit."""
    host, port = vehicle.address
    server = MavsdkServer(f"udpout://{host}:{port}")
    try:
        grpc_port = await asyncio.to_thread(server.grpc_port, 20.0)
        drone = System(mavsdk_server_address="127.0.0.1", port=grpc_port)
        await bounded(drone.connect(), "gRPC connection to mavsdk_server")
        state = await first(drone.core.connection_state(), "connection", lambda s: s.is_connected)
        assert state.is_connected
        # the server is ours to kill: System's own __del__ would try again (and, at
        # interpreter exit, fail noisily importing subprocess)
        drone._stop_mavsdk_server = lambda: None
        try:
            yield drone
        except AssertionError as exc:
            raise AssertionError(f"{exc}\n[mavsdk_server output]\n{server.log()}") from None
    finally:
        server.kill()


def run(scenario, vehicle_config: VehicleConfig) -> TruthVehicle:
    """Fly ``scenario(drone, vehicle)`` against a real-time vehicle, within TEST_TIMEOUT_S."""
    async def main(v):
        async with mavsdk_session(v) as drone:
            await scenario(drone, v)

    with RealtimeThread(TruthVehicle(vehicle_config)) as rt:
        try:
            asyncio.run(asyncio.wait_for(main(rt.vehicle), TEST_TIMEOUT_S))
        except asyncio.TimeoutError:
            raise AssertionError(f"the MAVSDK scenario took over {TEST_TIMEOUT_S} s") from None
        assert rt.vehicle.counters.handler_errors == 0 and rt.vehicle.counters.publish_errors == 0
        return rt.vehicle


def config(**kw) -> VehicleConfig:
    return VehicleConfig(**{"port": 0, "sysid": 1, "origin_h_m": ORIGIN_H_M, **kw})


# --------------------------------------------------------------------------- truth checks
def check_attitude(e, v: TruthVehicle) -> Truth:
    """One MAVSDK EulerAngle against the truth of the step whose ATTITUDE it came from."""
    hist = v.history()
    t = min(hist, key=lambda h: abs(h.t_s * 1e6 - e.timestamp_us))
    assert abs(t.t_s * 1e6 - e.timestamp_us) < 1000.0, (
        f"no recorded step at ATTITUDE time {e.timestamp_us} us (truth {hist[0].t_s:.2f}..{hist[-1].t_s:.2f} s)")
    assert abs(e.roll_deg - t.roll_deg) < ANGLE_TOL_DEG, (e, t)
    assert abs(e.pitch_deg - t.pitch_deg) < ANGLE_TOL_DEG, (e, t)
    assert _angle_diff_deg(e.yaw_deg, t.yaw_deg) < ANGLE_TOL_DEG, (e, t)
    return t


def check_position(p, v: TruthVehicle, now_s: float) -> Truth:
    """One MAVSDK Position against the nearest recorded step of the last POSITION_AGE_MAX_S."""
    recent = [h for h in v.history() if h.t_s >= now_s - POSITION_AGE_MAX_S]
    assert recent, "no truth recorded"
    t = min(recent, key=lambda h: _ground_m(h.lat_deg, h.lon_deg, p.latitude_deg, p.longitude_deg))
    d = _ground_m(t.lat_deg, t.lon_deg, p.latitude_deg, p.longitude_deg)
    assert d < LATLON_TOL_M, (f"MAVSDK position {p} is {d:.3f} m from every step of the last "
                              f"{POSITION_AGE_MAX_S} s (nearest {t})")
    assert abs(p.absolute_altitude_m - t.alt_msl_m) < ALT_TOL_M, (p, t)
    assert abs(p.relative_altitude_m - (t.alt_msl_m - ORIGIN_H_M)) < ALT_TOL_M, (p, t)
    return t


def statustexts(v: Vehicle) -> int:
    return v.counters.statustexts_sent + v.counters.statustexts_suppressed


# --------------------------------------------------------------------------- the tests
def test_mavsdk_connects_and_reads_health_home_in_air_position_attitude_mode():
    """The usual first MAVSDK script: connect, wait until health_all_ok (global position and
    home ok, armable), then home, in air, landed state, position, attitude, flight mode."""

    async def scenario(drone, v: TruthVehicle):
        # the usual "wait until global position and home are ok" loop must end
        assert await first(drone.telemetry.health_all_ok(), "health_all_ok() True", lambda ok: ok,
                           timeout_s=15.0)
        h = await first(drone.telemetry.health(), "health()")
        assert (h.is_gyrometer_calibration_ok and h.is_accelerometer_calibration_ok
                and h.is_magnetometer_calibration_ok and h.is_local_position_ok and h.is_global_position_ok
                and h.is_home_position_ok and h.is_armable), h
        assert await first(drone.telemetry.armed(), "armed()") is v.armed is True

        # home is the vehicle's start point: its origin (start at ENU (0, 0)), on the ground.
        # MAVSDK asks for HOME_POSITION (REQUEST_MESSAGE) every 2 s until it has one
        # (is_home_position_ok above), then stops (telemetry_impl.cpp,
        # request_home_position_again); a home() subscription made after that sees only new
        # HOME_POSITIONs, which ArduPilot sends when asked or when home moves. So, as a MAVSDK
        # user would, ask for it to be streamed (SET_MESSAGE_INTERVAL 242)
        await bounded(drone.telemetry.set_rate_home(1.0), "set_rate_home(1 Hz) result")
        home = await first(drone.telemetry.home(), "home()")
        cfg = v.config
        d_home = _ground_m(cfg.origin_lat_deg, cfg.origin_lon_deg, home.latitude_deg, home.longitude_deg)
        assert d_home < LATLON_TOL_M, home
        assert abs(home.absolute_altitude_m - cfg.origin_h_m) < ALT_TOL_M, home
        assert abs(home.relative_altitude_m) < ALT_TOL_M, home

        # in the air, as the vehicle is: flying at its airspeed, 100 m above home
        assert await first(drone.telemetry.in_air(), "in_air()") is True
        assert await first(drone.telemetry.landed_state(), "landed_state()") == LandedState.IN_AIR
        t = v.history()[-1]
        assert t.airspeed_m_s > 15.0 and t.alt_msl_m - ORIGIN_H_M > 90.0, t

        # position: ten samples, each matched to the truth; relative altitude is above home
        for _ in range(10):
            p = await first(drone.telemetry.position(), "position()")
            check_position(p, v, v.time_s)
            assert abs((p.absolute_altitude_m - p.relative_altitude_m) - home.absolute_altitude_m) < ALT_TOL_M

        # attitude: ten samples, each against the step it was sent at
        for _ in range(10):
            check_attitude(await first(drone.telemetry.attitude_euler(), "attitude_euler()"), v)

        # flight mode: the vehicle starts in FBWB, which MAVSDK's telemetry calls UNKNOWN
        assert v.plane_mode is PlaneMode.FLY_BY_WIRE_B
        assert await first(drone.telemetry.flight_mode(), "flight_mode()") == MAVSDK_MODE[v.plane_mode]
        assert statustexts(v) <= STATUSTEXT_BUDGET, f"{statustexts(v)} STATUSTEXTs sent to a MAVSDK session"

    v = run(scenario, config())
    print(f"\n[vehicle] t={v.time_s:.1f} s, STATUSTEXTs {statustexts(v)}, commands rejected "
          f"{v.counters.commands_rejected} of {v.counters.commands_rx}")


def test_mavsdk_hold_params_and_speed():
    """action.hold() is ArduPlane's LOITER, reported and flown (the attitude checked in the
    turn); parameters read, set in range and read back, refused out of range (an error, not
    a timeout); set_current_speed (DO_CHANGE_SPEED, ground speed) accepted."""

    async def scenario(drone, v: TruthVehicle):
        await first(drone.core.connection_state(), "connection", lambda s: s.is_connected)

        # hold: LOITER, reported as HOLD, and flown: the bank goes to the loiter bank (20 deg)
        await bounded(drone.action.hold(), "hold() result")
        assert v.plane_mode is PlaneMode.LOITER and v.flight_mode is VehicleFlightMode.LOITER
        assert await first(drone.telemetry.flight_mode(), "flight_mode() HOLD",
                           lambda m: m == FlightMode.HOLD) == MAVSDK_MODE[PlaneMode.LOITER]
        loiter_deg = math.degrees(v.config.loiter_bank_rad)
        e = await first(drone.telemetry.attitude_euler(), f"roll near the loiter bank {loiter_deg:g} deg",
                        lambda e: abs(e.roll_deg - loiter_deg) < 1.0, timeout_s=15.0)
        check_attitude(e, v)
        for _ in range(10):  # in the turn: roll, pitch and a turning yaw against the truth
            t = check_attitude(await first(drone.telemetry.attitude_euler(), "attitude_euler()"), v)
        assert abs(t.roll_deg - loiter_deg) < 2.0, t
        check_position(await first(drone.telemetry.position(), "position()"), v, v.time_s)

        # parameters: a real one read, one set in range and read back, one refused
        assert await bounded(drone.param.get_param_float("ROLL_LIMIT_DEG"), "ROLL_LIMIT_DEG") \
            == pytest.approx(v.param_value("ROLL_LIMIT_DEG")) == pytest.approx(45.0)
        await bounded(drone.param.set_param_float("ROLL_LIMIT_DEG", 40.0), "set ROLL_LIMIT_DEG 40")
        assert await bounded(drone.param.get_param_float("ROLL_LIMIT_DEG"), "ROLL_LIMIT_DEG") == pytest.approx(40.0)
        assert v.param_value("ROLL_LIMIT_DEG") == pytest.approx(40.0)
        assert math.degrees(v.fleet.controllers[v.index].bank_limit_rad) == pytest.approx(40.0)
        # set_current_speed: MAVSDK sends DO_CHANGE_SPEED with speed type 1 (ground speed),
        # which ArduPlane takes as its minimum ground speed (Plane::do_change_speed)
        accepted = v.counters.commands_accepted
        await bounded(drone.action.set_current_speed(20.0), "set_current_speed() result")
        assert v.counters.commands_accepted == accepted + 1
        assert v.param_value("MIN_GROUNDSPEED") == pytest.approx(20.0)
        assert await bounded(drone.param.get_param_float("MIN_GROUNDSPEED"), "MIN_GROUNDSPEED") == pytest.approx(20.0)
        t0 = time.monotonic()
        with pytest.raises(ParamError) as err:
            await bounded(drone.param.set_param_float("ROLL_LIMIT_DEG", 400.0), "refusal of ROLL_LIMIT_DEG 400")
        # MAVSDK answers a PARAM_SET refused by PARAM_ERROR (id 345) with VALUE_OUT_OF_RANGE; a
        # PARAM_VALUE with the old value alone makes it resend 5 times and report TIMEOUT
        # (MAVSDK mavlink_parameter_client.cpp, process_param_value)
        assert err.value._result.result == ParamResult.Result.VALUE_OUT_OF_RANGE, (
            f"refused PARAM_SET surfaced as {err.value._result.result} after {time.monotonic() - t0:.2f} s")
        assert v.param_value("ROLL_LIMIT_DEG") == pytest.approx(40.0)

        assert statustexts(v) <= STATUSTEXT_BUDGET, f"{statustexts(v)} STATUSTEXTs sent to a MAVSDK session"

    run(scenario, config())


def test_mavsdk_offboard_attitude_is_guided_roll():
    """MAVSDK's offboard attitude on ArduPlane: refused by MAVSDK itself before a setpoint is
    set (NO_SETPOINT_SET, nothing sent); then offboard.start() switches the vehicle to
    GUIDED (MAVSDK's offboard mode for ArduPilot) and streams SET_ATTITUDE_TARGET (attitude
    and thrust, body rates ignored); the vehicle follows the roll, as ArduPlane's GUIDED
    does, and keeps its own height and speed loops (so the pitch asked for is not flown);
    offboard.stop() switches to HOLD, ArduPlane's LOITER."""

    async def scenario(drone, v: TruthVehicle):
        roll_deg, pitch_deg = 25.0, 8.0
        # MAVSDK starts offboard only with a setpoint to stream (offboard_impl.cpp: NO_SETPOINT_SET)
        with pytest.raises(OffboardError) as err:
            await bounded(drone.offboard.start(), "offboard.start() refusal without a setpoint")
        assert err.value._result.result == OffboardResult.Result.NO_SETPOINT_SET
        assert v.plane_mode is PlaneMode.FLY_BY_WIRE_B  # and nothing was sent
        await bounded(drone.offboard.set_attitude(OffboardAttitude(roll_deg, pitch_deg, 0.0, 0.6)),
                      "offboard.set_attitude()")
        await bounded(drone.offboard.start(), "offboard.start() result")
        assert await bounded(drone.offboard.is_active(), "offboard.is_active()") is True
        assert v.plane_mode is PlaneMode.GUIDED
        assert await first(drone.telemetry.flight_mode(), "flight_mode()") == MAVSDK_MODE[PlaneMode.GUIDED]
        e = await first(drone.telemetry.attitude_euler(), f"roll near {roll_deg:g} deg",
                        lambda e: abs(e.roll_deg - roll_deg) < 0.5, timeout_s=15.0)
        t = check_attitude(e, v)
        assert math.degrees(v.bank_command_rad) == pytest.approx(roll_deg, abs=1e-4)
        assert v.counters.attitude_targets_applied > 10
        # the pitch is the vehicle's height loop's: near level flight, far from 8 deg, height held
        assert abs(t.pitch_deg) < 4.0 and abs(t.alt_msl_m - ORIGIN_H_M - v.hold_altitude_m) < 3.0, t
        await bounded(drone.offboard.stop(), "offboard.stop() result")
        assert v.plane_mode is PlaneMode.LOITER
        assert await first(drone.telemetry.flight_mode(), "flight_mode() HOLD",
                           lambda m: m == FlightMode.HOLD) == FlightMode.HOLD

    run(scenario, config())
