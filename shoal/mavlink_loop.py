"""MAVLink in the loop for batch runs: guidance reaches every aircraft only over MAVLink.

Each aircraft of the JSBSim fleet gets a simulated autopilot endpoint
(:class:`aircraft.vehicle.Vehicle`, its own UDP port on 127.0.0.1 and system id
``id + 1``) and a companion (:class:`aircraft.companion.Companion`) that follows its
telemetry and streams SET_ATTITUDE_TARGET roll-only. Guidance decides from what the
companions heard (GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD), not from JSBSim's memory.

One tick, in simulated time (lockstep: nothing blocks, nothing sleeps):

  1. companions read the telemetry the vehicles sent at the end of the last tick;
  2. guidance decides; each companion is given its bank command;
  3. companions advance their clocks and send what is due (the attitude target);
  4. vehicles read their sockets and apply the targets (the latency is measured here);
  5. the fleet steps; 6. vehicles send their telemetry.

With ``tlog`` each aircraft's link is recorded, companion side, as
``DIR/tlogs/aircraft_NNN.tlog`` for pymavlink's and the ground stations' log tools: the
companion also asks its vehicle for GPS_RAW_INT (2 Hz), SYS_STATUS and SYSTEM_TIME
(1 Hz each) and, in the start handshake, for every parameter (PARAM_REQUEST_LIST), and
the log opens with a STATUSTEXT naming the run. None of that reaches guidance (the
companion's view takes nothing from those messages), so a run's trajectory.parquet is the
same with and without ``tlog`` (tests/test_logs_for_tools.py). The .tlog stamps are the
run's start time (:attr:`MavlinkOptions.start_unix_s`: the wall clock at the start, or
one configured) plus the simulated time; the vehicles' SYSTEM_TIME uses the same start.
trajectory.parquet itself holds simulated time only.

Command latency is logged per aircraft: ``cmd_latency_s`` is the wall-clock time from
the guidance decision to the autopilot applying it (the MAVLink path's own cost:
encode, UDP on loopback, decode), and ``cmd_age_s`` the simulated age of the command
the autopilot holds (0 when a target goes out every tick).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fdm.base import FleetState
from shoal.errors import ShoalError

#: what the companion also asks of its vehicle when recording a .tlog, (message id, Hz):
#: GPS_RAW_INT (24: the GPS track pymavlink's mavsummarize / mavflighttime / mavtogpx read),
#: SYS_STATUS (1) and SYSTEM_TIME (2: the vehicle's UTC clock)
RECORDING_TELEMETRY_HZ: tuple[tuple[int, float], ...] = ((24, 2.0), (1, 1.0), (2, 1.0))


@dataclass(frozen=True)
class MavlinkOptions:
    """MAVLink-in-the-loop settings.

    command_rate_hz : SET_ATTITUDE_TARGET rate (10..25 Hz; ArduPlane needs >= ~1/3 Hz).
    telemetry_hz : GLOBAL_POSITION_INT and ATTITUDE rate asked of each vehicle
        (default: the guidance rate).
    tlog : write one .tlog per aircraft (companion side) into ``DIR/tlogs/``.
    handshake_rounds : bound on the zero-time exchanges that set GUIDED at start/launch.
    start_unix_s : Unix time (s, UTC) of the run's simulated time 0: the .tlogs' stamps and
        the vehicles' SYSTEM_TIME start there. None = the wall clock when the run starts
        (``shoal run --tlog-start`` sets it). trajectory.parquet does not depend on it.
    """

    command_rate_hz: float = 20.0
    telemetry_hz: float | None = None
    tlog: bool = False
    handshake_rounds: int = 50
    start_unix_s: float | None = None

    def __post_init__(self) -> None:
        if not 10.0 <= self.command_rate_hz <= 25.0:
            raise ShoalError(f"MAVLink command rate must be 10..25 Hz, got {self.command_rate_hz}")
        if self.start_unix_s is not None and not (math.isfinite(self.start_unix_s) and
                                                  0.0 <= self.start_unix_s < 2.0 ** 63 / 1e6 - 1e7):
            raise ShoalError(f"MAVLink start time must be a finite Unix time >= 0 (1970-01-01T00:00:00Z or "
                             f"later), got {self.start_unix_s}")


def telemetry_rates(tel: float) -> tuple[tuple[int, float], ...]:
    """(message id, Hz) a vehicle streams for guidance: position and attitude at ``tel``
    Hz, VFR_HUD at up to 10 Hz, HEARTBEAT at 1 Hz."""
    from pymavlink.dialects.v20 import ardupilotmega as M

    return ((M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, tel), (M.MAVLINK_MSG_ID_ATTITUDE, tel),
            (M.MAVLINK_MSG_ID_VFR_HUD, min(tel, 10.0)), (M.MAVLINK_MSG_ID_HEARTBEAT, 1.0))


def vehicle_config(ac, sysid: int, airspeed_m_s: float, rates, epoch_unix_s: float | None = None):
    """The simulated autopilot of one aircraft of a scenario's ``[aircraft]`` section.

    Its stream loss is :attr:`aircraft.vehicle.StreamLoss.MODE_CHANGE` (LOITER, reported as
    a failsafe), not the vehicle's ArduPlane-like default, on purpose. A scenario's
    ``[faults.mavlink_cut]`` models an aircraft whose autopilot gives up on the companion
    and says so: :meth:`MavlinkAdapter.cooperating` reads that failsafe, the cut aircraft's
    position broadcast marks it non-cooperating and its neighbours hold it as an obstacle
    circling where it was cut (scenarios/fw_link_cut.toml, tests/test_link_cut.py,
    docs/dropout.md). ArduPlane's behaviour would instead fly it back, unannounced, to its
    guided point -- where GUIDED was entered, at launch -- across the swarm, with nothing
    for the swarm to see. Runs without a cut never reach the timeout, so for them the
    choice changes nothing. Its SYSTEM_TIME epoch is ``epoch_unix_s``: in a batch run the
    run's start (:attr:`MavlinkOptions.start_unix_s`), the .tlogs' time base too; None =
    the wall clock when the vehicle is made (the SITL hosts, which do not stream SYSTEM_TIME).
    """
    from aircraft.vehicle import StreamLoss, VehicleConfig

    return VehicleConfig(sysid=sysid, port=0, origin_lat_deg=ac.origin_lat_deg,
                         origin_lon_deg=ac.origin_lon_deg, origin_h_m=ac.origin_h_m,
                         alt_m=ac.altitude_m, airspeed_m_s=airspeed_m_s,
                         airspeed_min_m_s=min(airspeed_m_s, 10.0), airspeed_max_m_s=max(airspeed_m_s, 35.0),
                         bank_limit_rad=ac.bank_limit_rad, fdm_rate_hz=ac.fdm_rate_hz,
                         stream_rates_hz=rates, loiter_bank_rad=min(math.radians(20.0), ac.bank_limit_rad),
                         stream_loss=StreamLoss.MODE_CHANGE, epoch_unix_s=epoch_unix_s)


def companion_config(ac, vehicle_address, sysid: int, rates, command_rate_hz: float = 20.0):
    """The companion of that aircraft: ENU about the scenario's origin, telemetry ``rates``."""
    from aircraft.companion import CompanionConfig

    return CompanionConfig(vehicle=vehicle_address, target_system=sysid,
                           origin_lat_deg=ac.origin_lat_deg, origin_lon_deg=ac.origin_lon_deg,
                           origin_h_m=ac.origin_h_m, command_rate_hz=command_rate_hz,
                           telemetry_hz=tuple(r for r in rates if r[0] != _HEARTBEAT_ID))


_HEARTBEAT_ID = 0  # MAVLINK_MSG_ID_HEARTBEAT


def attach_guided(c, v, now_s: float, rounds: int = 50, who: str = "aircraft", params: bool = False) -> None:
    """Zero-time handshake between a companion and its (stepped) vehicle: heartbeats
    both ways, (with ``params``) every parameter asked for, GUIDED accepted, first
    telemetry in, attitude stream on. Bounded by ``rounds`` exchanges; raises ShoalError
    if the autopilot refuses GUIDED."""
    from comms import ardupilot as ap

    for _ in range(rounds):
        c.step(0.0)
        v.service(now_s)
        v.publish(now_s)
        c.pump()
        if c.view.heard:
            break
    if params:
        c.request_param_list()  # answered in the vehicle's next service, before GUIDED
    pending = c.set_mode(ap.PlaneMode.GUIDED)
    for _ in range(rounds):
        v.service(now_s)
        v.publish(now_s)
        c.step(0.0)
        if pending.done and c.view.position_time_s is not None:
            break
    if not pending.accepted:
        raise ShoalError(f"{who}: the autopilot did not accept GUIDED over MAVLink")
    c.set_bank(0.0)
    c.start_streaming()


def _statustext_frame(src_system: int, src_component: int, text: str) -> bytes:
    """A STATUSTEXT (INFO) frame from the companion's ids, for the .tlog only (not sent)."""
    from pymavlink.dialects.v20 import ardupilotmega as M

    from comms.mavlink_messages import StatusText

    mav = M.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
    return bytes(StatusText(M.MAV_SEVERITY_INFO, text).to_wire().pack(mav))


class MavlinkAdapter:
    """Wraps a :class:`shoal.fleets.JsbsimAdapter`; the runner drives it the same way."""

    fixed_wing = True

    def __init__(self, inner, sc, out_dir: Path | None, options: MavlinkOptions) -> None:
        self.inner = inner
        self.fleet = inner.fleet
        self.sc = sc
        self.options = options
        n = self.fleet.n
        self._t = 0.0
        self._telemetry = telemetry_rates(options.telemetry_hz or min(50.0, 1.0 / sc.dt_s))
        #: Unix time of simulated time 0 (the .tlogs' and SYSTEM_TIME's start)
        self.start_unix_s = float(time.time() if options.start_unix_s is None else options.start_unix_s)
        self.vehicles: dict[int, object] = {}
        self.companions: dict[int, object] = {}
        self.tlogs: dict[int, object] = {}
        self._tlog_dir = None
        if options.tlog:
            if out_dir is None:
                raise ShoalError("a .tlog needs an output directory")
            self._tlog_dir = Path(out_dir) / "tlogs"
            self._tlog_dir.mkdir(parents=True, exist_ok=True)
        self.latency_s = np.full(n, np.nan)
        self._decided_wall = np.full(n, np.nan)
        self._decided_sim = np.full(n, np.nan)
        self.cmd_age_s = np.full(n, np.nan)
        self.latencies: list[float] = []
        self._last_bank = np.zeros(n)
        self._cuts: tuple = ()
        self.cut_now = np.zeros(n, dtype=bool)
        try:
            for i in np.flatnonzero(self.fleet.flying):
                self._attach(int(i))
        except Exception:
            self.close()
            raise

    # ----------------------------------------------------------------- set-up
    def _attach(self, i: int) -> None:
        from aircraft.companion import Companion
        from aircraft.vehicle import Vehicle
        from comms.tlog import TlogWriter

        ac = self.sc.aircraft
        sysid = i + 1
        if sysid > 255:
            raise ShoalError(f"MAVLink system ids run to 255: aircraft {i} has none")
        airspeed = float(self.inner.airspeed_m_s[i])
        v = Vehicle(vehicle_config(ac, sysid, airspeed, self._telemetry, self.start_unix_s), fleet=self.fleet,
                    index=i)
        v.on_attitude_target = lambda bank, now_s, i=i: self._applied(i, now_s)
        self.vehicles[i] = v
        rec = None
        telemetry = self._telemetry
        if self._tlog_dir is not None:
            cfg = companion_config(ac, v.address, sysid, telemetry)
            rec = TlogWriter(self._tlog_dir / f"aircraft_{i:03d}.tlog",
                             lambda: int(round((self.start_unix_s + self._t) * 1e6)),
                             omit_heartbeats_of=cfg.own_system)
            self.tlogs[i] = rec
            rec(_statustext_frame(cfg.own_system, cfg.own_component,
                                  f"shoal {self.sc.name}: aircraft {i} sysid {sysid}"))
            telemetry = telemetry + RECORDING_TELEMETRY_HZ
        c = Companion(companion_config(ac, v.address, sysid, telemetry, self.options.command_rate_hz),
                      recorder=rec)
        self.companions[i] = c
        attach_guided(c, v, self._t, self.options.handshake_rounds, f"aircraft {i}", params=rec is not None)

    def _applied(self, i: int, now_s: float) -> None:
        lat = time.perf_counter() - self._decided_wall[i]
        self.latency_s[i] = lat
        self.cmd_age_s[i] = now_s - self._decided_sim[i]
        self.latencies.append(lat)

    # ---------------------------------------------------------- link faults
    def schedule_cuts(self, cuts) -> None:
        """Cut companion-autopilot links at the times of ``cuts`` (comms.faults.MavlinkCut)."""
        self._cuts = tuple(cuts)
        self._apply_cuts()

    def _apply_cuts(self) -> None:
        if not self._cuts:
            return
        want = np.zeros(self.fleet.n, dtype=bool)
        for c in self._cuts:
            if c.at_s <= self._t + 1e-9 < c.until_s:
                want[list(c.aircraft)] = True
        self.cut_now = want
        for i, comp in self.companions.items():
            comp.link.cut = bool(want[i])

    def cooperating(self) -> np.ndarray:
        """(N,) False for an aircraft whose autopilot has left GUIDED (its failsafe):
        it no longer follows the swarm law, and says so in its own position broadcast."""
        out = np.ones(self.fleet.n, dtype=bool)
        for i, v in self.vehicles.items():
            out[i] = not v.failsafe
        return out

    # ---------------------------------------------------------- runner hooks
    def state(self) -> FleetState:
        """Fleet state as the companions heard it (parked aircraft: the fleet's own)."""
        truth = self.fleet.state()
        pos = truth.pos_m.copy()
        course = truth.course_rad.copy()
        gs = truth.ground_speed_m_s.copy()
        alt = None if truth.alt_m is None else truth.alt_m.copy()
        tas = None if truth.airspeed_m_s is None else truth.airspeed_m_s.copy()
        bank = None if truth.bank_rad is None else truth.bank_rad.copy()
        lat = None if truth.lat_deg is None else truth.lat_deg.copy()
        lon = None if truth.lon_deg is None else truth.lon_deg.copy()
        for i, c in self.companions.items():
            c.pump()
            v = c.view
            if self.cut_now[i]:
                # the companion hears nothing: what the neighbours get is the autopilot's own
                # position broadcast (ADS-B / Remote ID class, not over the cut link): the truth
                continue
            if v.position_time_s is None:
                continue  # nothing heard yet: keep the launch state
            pos[i] = v.pos_enu_m[:2]
            ve, vn = v.vel_enu_m_s[:2]
            gs[i] = math.hypot(ve, vn)
            if gs[i] > 0.1:
                course[i] = math.atan2(vn, ve)
            if alt is not None:
                alt[i] = v.pos_enu_m[2]
            if tas is not None and math.isfinite(v.airspeed_m_s):
                tas[i] = v.airspeed_m_s
            if bank is not None and math.isfinite(v.bank_rad):
                bank[i] = v.bank_rad
            if lat is not None:
                lat[i], lon[i] = v.lat_deg, v.lon_deg
        return FleetState(pos_m=pos, course_rad=course, ground_speed_m_s=gs,
                          turn_rate_rad_s=truth.turn_rate_rad_s, alt_m=alt, airspeed_m_s=tas,
                          bank_rad=bank, lat_deg=lat, lon_deg=lon)

    def command_turn_rate(self, omega: np.ndarray, state: FleetState) -> np.ndarray:
        bank = self.inner.bank_for(omega, state)
        now = time.perf_counter()
        for i, c in self.companions.items():
            c.set_bank(float(bank[i]))
            self._decided_wall[i] = now
            self._decided_sim[i] = self._t
        self._last_bank = bank
        return bank

    def step(self, dt_s: float) -> None:
        for c in self.companions.values():
            c.step(self._t - c.time_s)  # bring the companion's clock to now; sends what is due
        for v in self.vehicles.values():
            v.service(self._t)
        self.fleet.step(dt_s)
        self._t += dt_s
        self._apply_cuts()
        for v in self.vehicles.values():
            v.publish(self._t)

    def applied_turn_rate(self, omega: np.ndarray) -> np.ndarray:
        return self.inner.applied_turn_rate(omega)

    def place(self, ids, pos, course_rad) -> None:
        self.inner.place(ids, pos, course_rad)

    def launch(self, ids) -> None:
        self.inner.launch(ids)
        for i in np.atleast_1d(ids):
            self._attach(int(i))

    def extra_columns(self, state: FleetState, command: np.ndarray) -> dict[str, np.ndarray]:
        cols = self.inner.extra_columns(state, command)
        cols["cmd_latency_s"] = self.latency_s.copy()
        cols["cmd_age_s"] = self.cmd_age_s.copy()
        return cols

    def counters(self) -> dict:
        """Link health, summed over the fleet (for summary.json)."""
        out = {"vehicles": len(self.vehicles)}
        drops = sum(v.link_counters.frames_dropped for v in self.vehicles.values())
        out["vehicle_frames_dropped"] = int(drops)
        out["attitude_targets_applied"] = int(sum(v.counters.attitude_targets_applied for v in self.vehicles.values()))
        out["fallbacks"] = int(sum(1 for v in self.vehicles.values() if v.failsafe))
        out["datagrams_cut"] = int(sum(c.link.counters.datagrams_cut for c in self.companions.values()))
        if self.latencies:
            lat = np.asarray(self.latencies)
            out["cmd_latency_median_s"] = float(np.median(lat))
            out["cmd_latency_p99_s"] = float(np.percentile(lat, 99))
            out["cmd_latency_max_s"] = float(lat.max())
        if self.tlogs:
            out["tlogs"] = {int(i): str(t.path) for i, t in self.tlogs.items()}
            out["tlog_start_unix_s"] = self.start_unix_s
        return out

    def close(self) -> None:
        for c in self.companions.values():
            c.close()
        for v in self.vehicles.values():
            v.close()
        for t in self.tlogs.values():
            t.close()
        self.companions, self.vehicles = {}, {}
        self.inner.close()
