"""``shoal fly``: one aircraft's companion, in real time, as it runs on a companion computer.

    shoal fly SCENARIO.toml --id K --autopilot URL [--zenoh ENDPOINT ...] [--takeoff] [--out DIR]

Each tick the companion takes its own telemetry from the autopilot (MAVLink, any link of
:mod:`comms.mavlink_url`), the neighbour states it received over Zenoh, makes the same
per-aircraft decision as a SITL companion (:func:`shoal.sitl.decide_from_pairs`: GVF
plus C3BF over its own view of its neighbours) and streams the bank target
(SET_ATTITUDE_TARGET, roll only) at ``rate_hz``; a fresh position report triggers a
decision and its target at once.

Time.  Every state carries the autopilot's own time: ``time_boot_ms`` of the position
report plus the autopilot's SYSTEM_TIME offset (GPS time on a real aircraft; SITL's
clock on ArduPlane SITL, so ``--speedup`` works), so neighbour states share one time
base and their age is known; :mod:`guidance.stale` brings them to the decision time.

Lifecycle (safe by default).

1. Connect and wait for the autopilot's heartbeat, position and clock. With a signing key
   (``signing_key_file``, or this aircraft's passphrase in ``keys``; not with ``insecure``)
   every frame the companion sends is signed (MAVLink 2 signing, :mod:`comms.mavlink_signing`),
   and before anything else the autopilot must sign too: if it does not yet, the companion
   gives it the key (SETUP_SIGNING with a current timestamp; ArduPilot takes it only while
   disarmed, so before arming), waits for its HEARTBEAT to arrive correctly signed, and
   checks that a signed command (MAV_CMD_REQUEST_MESSAGE) gets a signed COMMAND_ACK. From
   then on unsigned or wrongly signed frames are dropped; an autopilot that is armed and not
   signing with this key is not flown (exit 3).
2. Never arms: an aircraft on the ground waits until it is airborne (someone else flew
   it off). Only with ``takeoff`` (for SITL) does the companion set TAKEOFF and arm, at
   its slot of the scenario's launch queue (``[launch]``).
3. Join once airborne (above ``[launch].join_alt_m``): airspeed (MAV_CMD_DO_CHANGE_SPEED),
   guided point (MAV_CMD_DO_REPOSITION: where ArduPlane flies if the companion goes
   silent, a *park point* outside the path), GUIDED, altitude (MAV_CMD_DO_CHANGE_ALTITUDE);
   the C3BF is active from the first target.
4. Fly until ``duration_s`` has passed, then hand back: stop the targets and set the
   hand-back mode (RTL by default, LOITER on request).
   If the autopilot leaves GUIDED (the pilot switched mode, a failsafe), the companion
   stops at once and never takes the aircraft back.
5. Hand back at once, and exit non-zero, on any fault of its own: telemetry silent for
   ``telemetry_timeout_s``, Zenoh lost or silent for ``zenoh_timeout_s``, an exception,
   SIGINT/SIGTERM, or a main loop stalled for ``watchdog_s`` (a watchdog thread sends the
   mode command itself).

Neighbours see an aircraft that is not under shoal's guidance (taking off, handed back)
as non-cooperating: its turn rate is flagged unknown, so they assume the worst; a silent
one is lost (an obstacle predicted straight on) and then forgotten (``[stale]``).

Closed-loop turn rate.  ArduPlane turns at 0.745 of g tan(bank) / V (its plane model's
turns are not coordinated: ../shared/ardupilot/README.md). The companion converts a
turn rate to bank with ``atan(omega V / (k g))`` and measures ``k`` in flight: whenever
the measured bank exceeds 10 deg and is within 2 deg of the command (a steady turn, not a
roll, during which the course rate lags the bank), the measured ``k_meas`` updates
``k`` through a first-order filter (time constant 10 s; signs: bank right wing down,
rates counter-clockwise, so k_meas = -omega_achieved V / (g tan(bank))), starting from the scenario's
``[aircraft].turn_gain``. Commanded and achieved rates are logged.

Outputs (in ``out``): ``fly_K.csv``, one row per decision and per phase change, written
line by line (flushed every second, so a SIGKILL loses at most the last second), and
``fly_K.json`` at exit: why it ended, CPU, latencies, turn-rate tracking.
"""

from __future__ import annotations

import csv
import enum
import math
import os
import resource
import select
import signal
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from comms.ardupilot import PlaneMode
from comms.arrivals import ArrivalTrigger, WakePipe
from comms.zenoh_link import ZenohConfig
from guidance.fixedwing import bank_for_turn_rate, turn_rate_for_bank
from shoal.errors import ShoalError
from shoal.keys import KeyStore
from shoal.outdir import write_json

BANK_FOR_GAIN_RAD = math.radians(10.0)
BANK_STEADY_RAD = math.radians(2.0)
MODE_REPORT_S = 3.0
LEAVE_STEP_M = 20.0  # parking layers: aircraft k parks (k + 1) x max(r + 5 m, this) above the swarm
CLIMB_M_S = 3.0  # ArduPlane climbs at 3.7 m/s on DO_CHANGE_ALTITUDE (its README)  # a mode accepted must show in the (1 Hz) heartbeat within this
GAIN_TAU_S = 10.0
GAIN_LIMITS = (0.3, 1.5)
RATE_FILTER = 0.5  # weight of the newest sample in the achieved-rate filter

M_GPI, M_ATT, M_VFR, M_SYS, M_TIME = 33, 30, 74, 1, 2
M_AUTOPILOT_VERSION = 148
SIGNED_HEARTBEAT_S = 3.0  # HEARTBEAT is 1 Hz: a signed one within this, or signing is not on
M_AUTOPILOT_ARDUPILOT = 3  # MAV_AUTOPILOT_ARDUPILOTMEGA
PLANE_TYPES = (1, 19, 20, 21, 22, 23, 24, 25)  # MAV_TYPE fixed wing and the VTOL planes (common.xml)
FLY_TELEMETRY_HZ = ((M_GPI, 20.0), (M_ATT, 20.0), (M_VFR, 4.0), (M_SYS, 1.0), (M_TIME, 1.0))
#: one SET_ATTITUDE_TARGET frame, MAVLink 2: 39 bytes of payload + 12 (pymavlink's pack), + 13 signed
TARGET_FRAME_BYTES = 51
SIGNATURE_BYTES = 13
#: on a serial autopilot link the bank targets take at most this share of its byte rate
TARGET_LINK_SHARE = 0.5


#: an arrival decision flies the own state forward from its last report by at most this
ARRIVAL_OWN_PREDICT_MAX_S = 0.25


def _own_ahead(own, dt: float):
    """``own`` flown ``dt`` s forward along its measured turn (guidance.stale.predict's arc)."""
    from guidance.stale import predict

    if dt <= 0.0:
        return own
    x, y, c = predict(np.array([own.x]), np.array([own.y]), np.array([own.course]), np.array([own.speed]),
                      np.array([own.omega_last]), np.array([dt]), np.array([True]))
    return replace(own, x=float(x[0]), y=float(y[0]), course=float(c[0]))


def decision_cap_hz(autopilot_url: str, max_decision_hz: float, rate_hz: float, signed: bool) -> float:
    """The cap on decisions on arrivals for this autopilot link: ``max_decision_hz``, lowered
    on a serial line so that all bank targets (the own reports' decisions, at the position
    rate, plus the capped ones) take at most TARGET_LINK_SHARE of its bytes (8N1: 10 bits a
    byte); never below the target stream's own ``rate_hz``. UDP and TCP are not lowered."""
    from comms.mavlink_url import parse_url

    url = parse_url(autopilot_url)
    if url.kind != "serial":
        return float(max_decision_hz)
    frame = TARGET_FRAME_BYTES + (SIGNATURE_BYTES if signed else 0)
    link_hz = TARGET_LINK_SHARE * url.baud / 10.0 / frame - dict(FLY_TELEMETRY_HZ)[M_GPI]
    return float(max(rate_hz, min(max_decision_hz, link_hz)))


class FlyError(ShoalError):
    """A companion that cannot start as configured."""


class Phase(enum.Enum):
    CONNECTING = "connecting"
    WAITING = "waiting"  # on the ground / for its launch slot / for someone to fly it off
    TAKING_OFF = "taking_off"
    JOINING = "joining"
    FLYING = "flying"
    LEAVING = "leaving"  # the planned end: climbing to its own layer, still under the C3BF
    HANDED_BACK = "handed_back"


#: the phases in which the companion streams targets (the aircraft is shoal's)
CONTROLLED = (Phase.JOINING, Phase.FLYING, Phase.LEAVING)


@dataclass(frozen=True)
class FlyConfig:
    """One ``shoal fly`` companion (see the module docstring)."""

    aid: int
    autopilot: str
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    duration_s: float | None = None
    takeoff: bool = False
    handback: PlaneMode = PlaneMode.RTL
    out: Path | None = None
    target_system: int | None = None  # None: aid + 1 (ArduPilot SITL instance aid's id)
    rate_hz: float = 20.0
    launch_at_unix_s: float | None = None  # takeoff: not before this time (the swarm's time base)
    end_at_unix_s: float | None = None  # hand back at this time (the swarm's time base)
    connect_timeout_s: float = 90.0
    airborne_timeout_s: float = 180.0
    telemetry_timeout_s: float = 2.0
    zenoh_timeout_s: float = 5.0
    watchdog_s: float = 2.0
    arm_retry_s: float = 5.0
    progress: bool = False
    take_control: bool = False  # airborne and not in GUIDED: switch to GUIDED itself (else wait for the pilot)
    age_by: str = "sender"  # neighbour ages: "sender" (its autopilot's clock: GPS time) or "arrival"
    at_end: str = "park"  # planned end: "park" (targets stop, GUIDED flies to the park point) or "handback"
    keys: KeyStore | None = None  # the swarm's key directory (shoal keys): Zenoh TLS identity, passphrase
    signing_key_file: Path | None = None  # MAVLink signing passphrase file (default: keys' for this id)
    insecure: bool = False  # lab use: no Zenoh TLS/ACL and no MAVLink signing (a warning is printed)
    #: neighbour states whose time is further than this from the swarm's time base now are
    #: dropped (comms.neighbour_table.Plausibility.time_window_s), s
    neighbour_window_s: float = 10.0
    #: when to decide: "arrival" (on each own position report, and as soon as a neighbour
    #: state within sensing range arrives, at most max_decision_hz) or "own" (on own reports only)
    decide_on: str = "arrival"
    #: the cap on decisions (and so on bank targets sent) triggered by arrivals, per second
    max_decision_hz: float = 100.0
    #: neighbour exchange: "all" (every state to every companion) or "spatial" (keyed by
    #: cells of the sensing range: a companion hears the 3 x 3 cells around it)
    exchange: str = "all"

    def __post_init__(self) -> None:
        if self.handback not in (PlaneMode.RTL, PlaneMode.LOITER):
            raise FlyError(f"hand-back mode must be RTL or LOITER, got {self.handback.name}")
        if self.duration_s is not None and not self.duration_s > 0:
            raise FlyError(f"duration must be positive, got {self.duration_s}")
        if self.age_by not in ("sender", "arrival"):
            raise FlyError(f"age_by must be 'sender' or 'arrival', got {self.age_by!r}")
        if self.at_end not in ("park", "handback"):
            raise FlyError(f"at_end must be 'park' or 'handback', got {self.at_end!r}")
        if not 10.0 <= self.rate_hz <= 25.0:
            raise FlyError(f"rate_hz must be 10..25 Hz (ArduPlane drops a target after 3 s), got {self.rate_hz}")
        if self.exchange not in ("all", "spatial"):
            raise FlyError(f"exchange must be 'all' or 'spatial', got {self.exchange!r}")
        if self.decide_on not in ("arrival", "own"):
            raise FlyError(f"decide_on must be 'arrival' or 'own', got {self.decide_on!r}")
        if not (math.isfinite(self.max_decision_hz) and self.rate_hz <= self.max_decision_hz <= 500.0):
            raise FlyError(f"max_decision_hz must be {self.rate_hz:g}..500 Hz (at least the target rate), "
                           f"got {self.max_decision_hz}")
        if not (self.neighbour_window_s > 0 and math.isfinite(self.neighbour_window_s)):
            raise FlyError(f"neighbour_window_s must be a finite time > 0, got {self.neighbour_window_s}")


def secured_client(z: ZenohConfig, keys: KeyStore, aid: int) -> ZenohConfig:
    """``z`` with aircraft ``aid``'s TLS identity from ``keys``: the router's endpoints must be
    ``tls/HOST:PORT`` (a secured companion neither scouts nor speaks plain tcp)."""
    from comms.zenoh_link import TlsIdentity
    from shoal.keys import aircraft_name

    if not z.connect:
        raise FlyError("secured Zenoh needs the router's endpoint: --zenoh tls/HOST:PORT (or --insecure for "
                       "peer discovery on an open lab network)")
    plain = [e for e in z.connect if not e.startswith("tls/")]
    if plain:
        raise FlyError(f"--zenoh {plain[0]}: with --keys the router is reached over TLS (tls/HOST:PORT); "
                       f"plain endpoints need --insecure")
    try:
        ident = TlsIdentity.from_store(keys, aircraft_name(aid))
    except ValueError as exc:
        raise FlyError(f"{keys.root}: no Zenoh identity for aircraft {aid}: {exc}") from None
    return replace(z, tls=ident, acl_json=None)


def signing_key_of(config: FlyConfig) -> bytes | None:
    """The MAVLink signing key of a companion: from ``signing_key_file``, else this aircraft's
    passphrase in ``keys``; None with ``insecure`` or neither given (unsigned)."""
    from comms.mavlink_signing import SigningError, key_from_file, key_from_passphrase

    if config.insecure:
        return None
    try:
        if config.signing_key_file is not None:
            return key_from_file(config.signing_key_file)
        if config.keys is not None:
            return key_from_passphrase(config.keys.passphrase(config.aid))
    except SigningError as exc:
        raise FlyError(f"MAVLink signing key: {exc}") from None
    return None


def _height(v) -> float:
    """Height above the autopilot's home (relative_alt), else above the scenario's origin."""
    return v.relative_alt_m if math.isfinite(v.relative_alt_m) else v.pos_enu_m[2]


def _mode_command(companion, mode: PlaneMode):
    """A MAV_CMD_DO_SET_MODE frame (the watchdog sends it from its own thread, unacknowledged)."""
    from comms.mavlink_messages import CommandLong

    return CommandLong(companion.target_system, companion.target_component, 176,
                       (1.0, float(int(mode)), 0.0, 0.0, 0.0, 0.0, 0.0), 0)


def park_point(sc, aid: int, n: int) -> np.ndarray:
    """The ENU point aircraft ``aid`` of ``n`` parks at (its guided point): on the path's
    outward normal at polar angle 2 pi aid / n + pi / 2, ``[launch].park_distance_m`` out."""
    path = sc.path.build()
    d = sc.launch.park_distance_m if sc.launch is not None else 250.0
    ang = 2.0 * math.pi * aid / max(n, 1) + math.pi / 2.0
    p0 = np.asarray(path.point_at(np.array([ang])), dtype=float).reshape(2)
    g = np.asarray(path.grad(p0.reshape(1, 2)), dtype=float).reshape(2)
    return p0 + d * g / max(float(np.hypot(*g)), 1e-9)


class _Log:
    """fly_K.csv, line by line; flushed at most a second apart (and at close)."""

    COLUMNS = ("wall_s", "t_s", "phase", "mode", "armed", "cooperating", "x_m", "y_m", "z_m", "lat_deg",
               "lon_deg", "course_rad", "ground_speed_m_s", "airspeed_m_s", "bank_rad", "bank_cmd_rad",
               "omega_cmd_rad_s", "omega_ref_rad_s", "omega_ach_rad_s", "turn_gain", "n_constraints",
               "n_neighbours", "max_age_s", "latency_s", "trigger")

    def __init__(self, path: Path | None) -> None:
        self._f = None
        if path is not None:
            self._f = open(path, "w", newline="")
            self._w = csv.writer(self._f)
            self._w.writerow(self.COLUMNS)
        self._flushed = time.monotonic()

    def row(self, **v) -> None:
        if self._f is None:
            return
        self._w.writerow([_fmt(v.get(c)) for c in self.COLUMNS])
        now = time.monotonic()
        if now - self._flushed >= 1.0:
            self._f.flush()
            self._flushed = now

    def close(self) -> None:
        if self._f is not None:
            self._f.flush()
            os.fsync(self._f.fileno())
            self._f.close()
            self._f = None


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "1" if v else "0"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    return str(v)


class Flight:
    """One companion's flight (build with :meth:`from_scenario`, then :meth:`run`)."""

    def __init__(self, sc, config: FlyConfig) -> None:
        from aircraft.companion import Companion, CompanionConfig
        from comms.neighbour_table import NeighbourTable, Plausibility
        from comms.zenoh_link import NeighbourLink
        from guidance.stale import StaleSpec
        from shoal.swarm import core_from_scenario, spec_from_scenario

        if sc.aircraft is None:
            raise FlyError(f"{sc.source}: shoal fly flies fixed-wing scenarios (backend = \"jsbsim\" with [aircraft])")
        self.sc, self.cfg = sc, config
        self.spec = spec_from_scenario(sc)
        n = self.spec.n
        if not 0 <= config.aid < n:
            raise FlyError(f"--id {config.aid}: the scenario has aircraft 0..{n - 1}")
        self.aid, self.n = config.aid, n
        self.core = core_from_scenario(sc, self.spec)
        self.stale = sc.stale or StaleSpec()
        self.airspeed = float(self.spec.airspeed_m_s[self.aid])
        self.group = int(self.spec.group[self.aid])
        ac = sc.aircraft
        self.bank_cmd_limit_rad = float(ac.bank_cmd_limit_rad)
        self.gain = float(ac.turn_gain)
        sysid = config.target_system if config.target_system is not None else self.aid + 1
        self.signing_key = signing_key_of(config)
        self.companion = Companion(CompanionConfig(
            url=config.autopilot, target_system=sysid, origin_lat_deg=ac.origin_lat_deg,
            origin_lon_deg=ac.origin_lon_deg, origin_h_m=ac.origin_h_m, command_rate_hz=config.rate_hz,
            telemetry_hz=FLY_TELEMETRY_HZ, signing_key=self.signing_key))
        self.signing_result: str | None = None  # "already", "set up", or why not
        self._zenoh_error: str | None = None
        # spatially keyed: cells of the sensing range, so every neighbour in range is in the 3 x 3
        # cells around (comms/zenoh_link.py); the cells are subscribed at the first publish
        self.cell_m = None
        try:
            if config.exchange == "spatial":
                rng = float(self.core.neighbours.radius)
                if not math.isfinite(rng):
                    raise FlyError("exchange = spatial needs a finite [guidance] sensing_range (the cell size)")
                self.cell_m = rng
            zcfg = config.zenoh
            if config.keys is not None:
                zcfg = secured_client(zcfg, config.keys, config.aid)
            # the cap: lowered on a slow serial link to the autopilot (decision_cap_hz)
            self.decision_cap_hz = decision_cap_hz(config.autopilot, config.max_decision_hz, config.rate_hz,
                                                   signed=self.signing_key is not None)
        except Exception:
            self.companion.close()
            raise
        self.trigger = ArrivalTrigger(float(self.core.neighbours.radius), self.decision_cap_hz)
        self._on_arrival = config.decide_on == "arrival"
        self.decisions_on = {"own": 0, "arrival": 0}
        # a neighbour state wakes the main loop's select (comms/arrivals.py), as telemetry does
        self._wake = WakePipe()
        # plausibility of what neighbours send (docs: comms/neighbour_table.py): the roster, UTC within
        # the window, parked = on the ground (not armed, below 5 m): no more than walking speed
        self.table = NeighbourTable(self.aid, notify=self._wake, plausibility=Plausibility(
            roster=frozenset(range(n)), time_window_s=config.neighbour_window_s, parked_max_speed_m_s=3.0,
            max_seq_rate_hz=5.0 * 20.0))
        try:
            self.link = NeighbourLink(zcfg, self.aid, self.table, cell_m=self.cell_m, clock=self._now_unix)
        except Exception as exc:
            self.companion.close()
            self._wake.close()
            raise FlyError(f"cannot open the Zenoh session ({config.zenoh.mode}, connect "
                           f"{list(config.zenoh.connect)}): {exc}") from None
        self.phase = Phase.CONNECTING
        self.reason: str | None = None
        self.exit_code = 0
        self._seq = 0
        self._last_gpi_boot = math.nan
        self._last_gpi_wall = math.nan
        self._last_gpi_ns: int | None = None
        self._course_prev = math.nan
        self._omega_ach = 0.0
        self._omega_cmd = 0.0
        self._fly_start_t: float | None = None
        self._heard_neighbour_wall: float | None = None
        self._loop_beat = time.monotonic()
        self._stop = threading.Event()
        self._stop_reason: str | None = None
        self._watchdog_fired = False
        self._zenoh_cut = False
        self._wall_offset: float | None = None
        self.bad_own_states = 0
        self._router_seen_wall = time.monotonic()
        self._last_step = time.monotonic()
        self._rx_seen = 0  # neighbour samples counted at the last Zenoh check
        self._guided_at: float | None = None  # GUIDED accepted (wall), not yet reported
        self._guided_seen = False  # the heartbeat has reported GUIDED since
        self._leave_alt = math.nan
        self.handback_mode: str | None = None
        self.handback_accepted: bool | None = None
        self.signal_code: int | None = None
        self._held: dict[int, tuple] = {}  # neighbour id -> (last state, its receive time)
        self.join_results: dict[str, bool] = {}
        self.latencies: list[float] = []
        # a neighbour's telemetry -> the bank target of this companion's first decision using that state
        self.neighbour_e2e: list[float] = []
        self._used_seq: dict[int, int] = {}  # neighbour -> sequence number of its state last used
        self.track_err: list[float] = []
        self.ages: list[float] = []
        out = Path(config.out) if config.out is not None else None
        if out is not None:
            out.mkdir(parents=True, exist_ok=True)
        self.out = out
        self.log = _Log(out / f"fly_{self.aid}.csv" if out is not None else None)
        self.park = park_point(sc, self.aid, n)

    @classmethod
    def from_file(cls, scenario_path, config: FlyConfig) -> "Flight":
        from shoal import scenario

        return cls(scenario.load(scenario_path), config)

    # ---------------------------------------------------------------- time
    def _now_unix(self) -> float:
        """The swarm's time base now: the autopilot's clock, advanced by the wall clock
        since its last position report."""
        v = self.companion.view
        if v.unix_offset_s is not None and math.isfinite(self._last_gpi_boot):
            return self._last_gpi_boot + v.unix_offset_s + (time.monotonic() - self._last_gpi_wall)
        return time.time()

    def _state_time(self) -> float:
        v = self.companion.view
        if v.unix_offset_s is not None:
            return v.time_boot_s + v.unix_offset_s
        if self._wall_offset is None:
            self._wall_offset = time.time() - v.time_boot_s
        return v.time_boot_s + self._wall_offset

    # ------------------------------------------------------------- signals
    def request_stop(self, reason: str) -> None:
        if self._stop_reason is None:
            self._stop_reason = reason
        self._stop.set()

    def cut_zenoh(self) -> None:
        """Fault injection (SIGUSR1 in ``shoal fly``): this companion's Zenoh session
        closes, as if its radio link were gone; its own watchdog must notice."""
        self._zenoh_cut = True

    # ---------------------------------------------------------------- loop
    def run(self) -> int:
        """Fly; returns the exit status (0: flew and handed back as planned)."""
        wd = threading.Thread(target=self._watchdog, name=f"fly-{self.aid}-watchdog", daemon=True)
        wd.start()
        try:
            self._connect()
            if self.phase is not Phase.HANDED_BACK:
                self._get_airborne()
            if self.phase is not Phase.HANDED_BACK:
                self._join()
            if self.phase is not Phase.HANDED_BACK:
                self._fly()
        except Exception as exc:  # any fault of its own: hand back, then report
            self._hand_back(f"exception: {type(exc).__name__}: {exc}", code=4)
        finally:
            self._stop.set()
            self._finish()
        return self.exit_code

    def _spin(self, seconds: float) -> None:
        """Run the link for ``seconds`` of wall time (publishing as telemetry comes)."""
        end = time.monotonic() + seconds
        while not self._stop.is_set():
            self._service()
            now = time.monotonic()
            if now >= end:
                return
            self._wait(min(0.02, end - now))

    def _wait(self, timeout: float, arrivals: bool = False) -> None:
        """Wait for telemetry, at most ``timeout`` s; with ``arrivals``, a neighbour state
        wakes it too."""
        fd = self.companion.link.fileno()
        fds = [fd] if fd >= 0 else []
        if arrivals:
            fds.append(self._wake.fileno())
        if fds:
            ready, _, _ = select.select(fds, [], [], max(0.0, timeout))
            if arrivals and self._wake.fileno() in ready:
                self._wake.drain()
        else:
            time.sleep(max(0.0, timeout))

    def _service(self) -> bool:
        """Read the link, publish on a new position; True when a new position came in."""
        self._loop_beat = time.monotonic()
        c = self.companion
        now = time.monotonic()
        c.step(now - self._last_step)
        self._last_step = now
        v = c.view
        if v.position_time_s is None or v.time_boot_s == self._last_gpi_boot:
            return False
        dt = v.time_boot_s - self._last_gpi_boot if math.isfinite(self._last_gpi_boot) else math.nan
        self._last_gpi_boot = v.time_boot_s
        self._last_gpi_wall = now
        self._last_gpi_ns = time.time_ns()  # the telemetry's arrival, carried with the state
        crs = v.course_rad
        if math.isfinite(dt) and dt > 0 and math.isfinite(crs) and math.isfinite(self._course_prev):
            d = (crs - self._course_prev + math.pi) % (2 * math.pi) - math.pi
            self._omega_ach += RATE_FILTER * (d / dt - self._omega_ach)
            self._update_gain(v, dt)
        self._course_prev = crs
        self._publish(v)
        return True

    def _update_gain(self, v, dt: float) -> None:
        if self.phase is not Phase.FLYING or not math.isfinite(v.bank_rad) or abs(v.bank_rad) < BANK_FOR_GAIN_RAD:
            return
        if abs(v.bank_rad - self.companion.bank_command_rad) > BANK_STEADY_RAD:
            return  # rolling: the course rate lags the bank, the ratio means nothing yet
        coordinated = float(turn_rate_for_bank(v.bank_rad, max(v.ground_speed_m_s, 1.0)))
        k_meas = self._omega_ach / coordinated  # the achieved fraction of a coordinated turn
        if GAIN_LIMITS[0] <= k_meas <= GAIN_LIMITS[1]:
            self.gain += min(1.0, dt / GAIN_TAU_S) * (k_meas - self.gain)

    def _cooperating(self) -> bool:
        return self.phase in (Phase.FLYING, Phase.LEAVING)

    def _on_ground(self, v) -> bool:
        return (not v.armed) and _height(v) < 5.0

    def _publish(self, v) -> None:
        from comms.neighbour_msg import NeighbourState, WireError

        if self._zenoh_cut:
            if self.link is not None:
                try:
                    self.link.close()
                except Exception:
                    pass
                self.link = None
            return
        if self.link is None:
            return
        x, y, z = v.pos_enu_m
        if not self._plausible(v):
            return  # no fix yet (ArduPlane reports 0, 0 before its EKF has an origin)
        crs = v.course_rad if math.isfinite(v.course_rad) else 0.0
        tas = v.airspeed_m_s if math.isfinite(v.airspeed_m_s) else v.ground_speed_m_s
        s = NeighbourState(self.aid, self.group, self._seq, self._state_time(), x, y, z, crs,
                           min(max(v.ground_speed_m_s, 0.0), 199.0), float(np.clip(self._omega_ach, -19.0, 19.0)),
                           min(max(tas, 0.0), 199.0), omega_known=self._cooperating(), parked=self._on_ground(v))
        self._seq += 1
        try:
            self.link.publish(s, telemetry_ns=self._last_gpi_ns)
        except WireError as exc:  # our own state would not decode: not sent, counted
            self.bad_own_states += 1
            self._say(f"own state not published: {exc}") if self.bad_own_states == 1 else None
        except Exception as exc:
            self._zenoh_error = f"{type(exc).__name__}: {exc}"

    @staticmethod
    def _plausible(v) -> bool:
        x, y, z = v.pos_enu_m
        return all(math.isfinite(a) for a in (x, y, z)) and max(abs(x), abs(y)) < 1.0e5 and z > -100.0

    # ------------------------------------------------------------ phases
    def _set_phase(self, phase: Phase) -> None:
        self.phase = phase
        self._say(f"phase {phase.value}")
        self._log_row()

    def _say(self, text: str) -> None:
        if self.cfg.progress:
            sys.stderr.write(f"[fly {self.aid}] {text}\n")
            sys.stderr.flush()

    def _command(self, pending, what: str, timeout_s: float = 5.0) -> bool:
        end = time.monotonic() + timeout_s
        while not pending.done and time.monotonic() < end and not self._stop.is_set():
            if self._service() and self.phase in CONTROLLED:
                if self._left_guided():
                    return False
                self._decide_and_send()  # guidance goes on while a command is answered
            self._wait(0.02)
        if not pending.accepted:
            self._say(f"{what}: {'no answer' if pending.result is None else f'refused (result {pending.result})'}")
        return pending.accepted

    def _left_guided(self) -> bool:
        """Someone else (pilot, ground station, failsafe) took the mode: let go for good."""
        mode = self.companion.view.mode
        if self.phase not in CONTROLLED:
            return False
        if self._guided_seen and mode is not None and mode is not PlaneMode.GUIDED:
            self._hand_back(f"the autopilot left GUIDED for {mode.name}: control is theirs", code=3, send=False)
            return True
        if mode is PlaneMode.GUIDED:
            self._guided_seen = True
        elif (not self._guided_seen and self._guided_at is not None
              and time.monotonic() - self._guided_at > MODE_REPORT_S):
            self._hand_back(f"GUIDED was accepted but the heartbeat still reports "
                            f"{mode.name if mode else None} after {MODE_REPORT_S:g} s", code=3)
            return True
        return False

    def _connect(self) -> None:
        c = self.companion
        end = time.monotonic() + self.cfg.connect_timeout_s
        self._say(f"connecting to {self.cfg.autopilot}")
        while not self._stop.is_set():
            self._service()
            v = c.view
            if v.heard and v.position_time_s is not None and self._plausible(v) and (v.unix_offset_s is not None
                                                              or time.monotonic() > end - self.cfg.connect_timeout_s + 10):
                break
            if time.monotonic() > end:
                self._hand_back(f"no autopilot heard on {self.cfg.autopilot} within {self.cfg.connect_timeout_s:g} s",
                                code=3, send=False)
                return
            self._wait(0.05)
        if self._stop.is_set():
            self._hand_back(self._stop_reason or "stopped", code=130, send=False)
            return
        v = c.view
        if v.autopilot != M_AUTOPILOT_ARDUPILOT or v.mav_type not in PLANE_TYPES:
            self._hand_back(f"not an ArduPlane (HEARTBEAT autopilot {v.autopilot}, type {v.mav_type}): shoal fly "
                            f"commands ArduPlane's GUIDED only", code=2, send=False)
            return
        if c.view.unix_offset_s is None:
            self._say("the autopilot sends no SYSTEM_TIME with a set clock: states are stamped with this "
                      "computer's clock")
        if c.signing is not None and not self._secure_link():
            return
        self._set_phase(Phase.WAITING)

    def _secure_link(self) -> bool:
        """MAVLink signing before the aircraft is ours (see the module docstring, step 1);
        False (handed back, exit 3) when the autopilot cannot be made to sign."""
        c = self.companion
        t_end = time.monotonic() + SIGNED_HEARTBEAT_S
        while not c.signing_confirmed and time.monotonic() < t_end and not self._stop.is_set():
            self._spin(0.05)
        if c.signing_confirmed:
            self.signing_result = "already"
        elif c.view.armed:
            self.signing_result = "armed, not signing"
            self._hand_back("the autopilot is armed and does not sign with this aircraft's key; ArduPilot takes "
                            "SETUP_SIGNING only while disarmed: set signing up on the ground", code=3, send=False)
            return False
        else:
            for _ in range(3):
                if self._stop.is_set():
                    break
                self._say("giving the autopilot the signing key (SETUP_SIGNING)")
                c.setup_signing()
                t_end = time.monotonic() + SIGNED_HEARTBEAT_S
                while not c.signing_confirmed and time.monotonic() < t_end and not self._stop.is_set():
                    self._spin(0.05)
                if c.signing_confirmed:
                    break
            if not c.signing_confirmed:
                self.signing_result = "not taken"
                self._hand_back(self._stop_reason or "the autopilot did not take the signing key (no signed "
                                "HEARTBEAT after SETUP_SIGNING)", code=3, send=False)
                return False
            self.signing_result = "set up"
        pc = c.command(512, (float(M_AUTOPILOT_VERSION),))  # MAV_CMD_REQUEST_MESSAGE, signed
        if not (self._command(pc, "signed MAV_CMD_REQUEST_MESSAGE") and pc.ack_signed):
            self.signing_result = "signed command not acknowledged"
            self._hand_back(self._stop_reason or "a signed command got no signed COMMAND_ACK", code=3, send=False)
            return False
        self._say(f"MAVLink signing: {self.signing_result}; signed commands acknowledged")
        return True

    def _airborne(self) -> bool:
        v = self.companion.view
        join = self.sc.launch.join_alt_m if self.sc.launch is not None else 20.0
        return v.armed and _height(v) >= join

    def _get_airborne(self) -> None:
        c = self.companion
        if not self.cfg.takeoff:
            self._say("waiting for the aircraft to be airborne (shoal fly never arms or takes off "
                      "without --takeoff)" + ("" if self.cfg.take_control else
                                               ", then for the pilot to select GUIDED"))
            end = time.monotonic() + self.cfg.airborne_timeout_s
            while not (self._airborne() and (self.cfg.take_control or c.view.mode is PlaneMode.GUIDED)):
                if self._stop.is_set():
                    return self._hand_back(self._stop_reason or "stopped", code=130, send=False)
                if time.monotonic() > end:
                    why = ("the pilot did not select GUIDED" if self._airborne() else "not airborne")
                    return self._hand_back(f"{why} within {self.cfg.airborne_timeout_s:g} s", code=3, send=False)
                self._spin(0.1)
            return
        if self._airborne():
            return  # --takeoff on an aircraft already flying: it was asked to fly it
        if self.cfg.launch_at_unix_s is not None:
            while self._now_unix() < self.cfg.launch_at_unix_s and not self._stop.is_set():
                self._spin(0.05)
        if self._stop.is_set():
            return self._hand_back(self._stop_reason or "stopped", code=130, send=False)
        self._set_phase(Phase.TAKING_OFF)
        if not self._command(c.set_mode(PlaneMode.TAKEOFF), "mode TAKEOFF"):
            return self._hand_back("the autopilot refused TAKEOFF", code=3)
        end = time.monotonic() + MODE_REPORT_S  # from when the heartbeat says TAKEOFF, leaving it is an abort
        while c.view.mode is not PlaneMode.TAKEOFF:
            if self._stop.is_set() or time.monotonic() > end:
                return self._hand_back(self._stop_reason or "TAKEOFF accepted but not reported", code=3)
            self._spin(0.1)
        end = time.monotonic() + 60.0
        while not c.view.armed:  # ArduPlane may refuse the first arm ("Gyros inconsistent")
            if c.view.mode is not None and c.view.mode is not PlaneMode.TAKEOFF:
                return self._hand_back(f"the take-off was taken over ({c.view.mode.name}): control is theirs",
                                       code=3, send=False)
            if self._stop.is_set() or time.monotonic() > end:
                return self._hand_back(self._stop_reason or "could not arm within 60 s", code=3)
            if not self._command(c.arm(), "arm"):
                self._spin(self.cfg.arm_retry_s)
            else:
                self._spin(0.5)
        end = time.monotonic() + self.cfg.airborne_timeout_s
        while not self._airborne():
            if self._stop.is_set():
                return self._hand_back(self._stop_reason or "stopped", code=130)
            if c.view.mode is not None and c.view.mode is not PlaneMode.TAKEOFF:
                return self._hand_back(f"the take-off was taken over ({c.view.mode.name}): control is theirs",
                                       code=3, send=False)
            if time.monotonic() > end:
                return self._hand_back(f"not at join height within {self.cfg.airborne_timeout_s:g} s", code=3)
            self._spin(0.1)

    def _set_park_point(self, alt_m: float, what: str) -> bool:
        """MAV_CMD_DO_REPOSITION (COMMAND_INT, as ArduPilot takes it) to the park point at
        ``alt_m`` above home; True if accepted."""
        from fdm.geo import enu_to_geodetic

        c = self.companion
        lat, lon, _ = enu_to_geodetic(self.park[0], self.park[1], 0.0, c.origin)
        return self._command(c.command_int(192, (-1.0, 0.0, 0.0, math.nan), float(lat), float(lon), alt_m), what)

    def _join(self) -> None:
        c = self.companion
        fault = self._zenoh_fault(time.monotonic())
        if fault:
            return self._hand_back(f"not joining: {fault}", code=3, send=False)
        self._set_phase(Phase.JOINING)
        if c.view.mode is not PlaneMode.GUIDED and not self._command(c.set_mode(PlaneMode.GUIDED), "mode GUIDED"):
            return self._hand_back("the autopilot refused GUIDED", code=3)
        self._guided_at = time.monotonic()
        # the first target at once: the C3BF is active from the moment the aircraft is ours
        self._decide_and_send()
        ac = self.sc.aircraft
        # guided point (ArduPlane's fallback when the targets stop): the park point at the swarm's height
        r = self.join_results
        r["guided_point"] = self._set_park_point(float(ac.altitude_m), "guided point (DO_REPOSITION)")
        if self.phase is Phase.HANDED_BACK:
            return
        if not r["guided_point"]:
            # without it, a silent companion's aircraft would fly back to where GUIDED began: maybe the path
            return self._hand_back("the autopilot refused the park point (DO_REPOSITION)", code=3)
        r["airspeed"] = self._command(c.change_airspeed(self.airspeed), f"airspeed {self.airspeed:g} m/s")
        r["altitude"] = self._command(c.command(186, (float(ac.altitude_m), 3.0)), f"altitude {ac.altitude_m:g} m")
        if self.phase is Phase.HANDED_BACK:
            return
        self._fly_start_t = self._now_unix()
        self._set_phase(Phase.FLYING)

    def _leave_layer(self) -> float:
        """The planned end: climb to this aircraft's own layer, ``LEAVE_STEP_M`` x (id + 1)
        above the swarm, still under the C3BF, with the park point moved up to it; returns
        the wall time by which the climb is given up waiting for. Every aircraft parks on a
        different layer, so their straight flights to the park points cannot meet."""
        ac = self.sc.aircraft
        r = float(self.spec.r_safety_m.max())
        self._leave_alt = float(ac.altitude_m) + max(r + 5.0, LEAVE_STEP_M) * (self.aid + 1)
        self._set_phase(Phase.LEAVING)
        c = self.companion
        self._set_park_point(self._leave_alt, "park point on the leaving layer")
        self._command(c.command(186, (self._leave_alt, 3.0)), f"altitude {self._leave_alt:g} m")
        return time.monotonic() + (self._leave_alt - ac.altitude_m) / CLIMB_M_S + 15.0

    def _fly(self) -> None:
        leave_until = None
        done_reason = ""
        period = 1.0 / self.cfg.rate_hz
        next_report = time.monotonic() + 5.0
        while True:
            if self._stop.is_set():
                return self._hand_back(self._stop_reason or "stopped", code=3 if self._watchdog_fired else 130)
            fresh = self._service()
            now = time.monotonic()
            if now - self._last_gpi_wall > self.cfg.telemetry_timeout_s:
                return self._hand_back(f"telemetry lost: no position for {now - self._last_gpi_wall:.1f} s",
                                       code=3, send=True)
            fault = self._zenoh_fault(now)
            if fault:
                return self._hand_back(fault, code=3)
            if self._left_guided():
                return
            if fresh:
                self._decide_and_send()
            wait = min(period, 0.02)
            if self._on_arrival and not self._stop.is_set():
                x, y, _ = self.companion.view.pos_enu_m
                if self.trigger.news(self.table, x, y):
                    left = self.trigger.wait_s(time.monotonic())
                    if left <= 0.0:
                        self._decide_and_send(trigger="arrival")
                    else:  # the cap: decide at its deadline (the select's timeout), not later
                        wait = min(wait, left)
            done = None
            if self.cfg.duration_s is not None and self._now_unix() - self._fly_start_t >= self.cfg.duration_s:
                done = f"flew {self.cfg.duration_s:g} s"
            if self.cfg.end_at_unix_s is not None and self._now_unix() >= self.cfg.end_at_unix_s:
                done = f"flew {self._now_unix() - self._fly_start_t:.0f} s, to the end time"
            if done and self.cfg.at_end == "handback":
                return self._hand_back(done, code=0)
            if done and leave_until is None:
                leave_until = self._leave_layer()
                if self.phase is Phase.HANDED_BACK:
                    return
            if leave_until is not None and (time.monotonic() >= leave_until
                                            or _height(self.companion.view) >= self._leave_alt - 3.0):
                # on its own layer: the targets stop and GUIDED flies to the park point at that height
                return self._hand_back(f"{done_reason}; parking at {self._leave_alt:.0f} m (GUIDED to its park "
                                       f"point)", code=0, send=False)
            if done:
                done_reason = done
            if now >= next_report:
                next_report = now + 5.0
                v = self.companion.view
                self._say(f"t+{self._now_unix() - self._fly_start_t:6.1f} s  x={v.pos_enu_m[0]:7.1f} "
                          f"y={v.pos_enu_m[1]:7.1f} z={v.pos_enu_m[2]:6.1f}  gain {self.gain:.3f}  "
                          f"neighbours {len(self.table.known_ids())}")
            self._wait(wait, arrivals=self._on_arrival)

    def _zenoh_fault(self, now: float) -> str | None:
        """A fault of this companion's own Zenoh link, or None.

        * a publish that raised;
        * client mode: no router connected for ``zenoh_timeout_s`` (a closed session counts);
        * neighbours whose liveliness tokens are still there but whose states stopped
          arriving for ``zenoh_timeout_s`` (the data path is broken); keyed by cells, only
          the neighbours that should be in the cells heard count (:meth:`_audible_alive`).
        Neighbours that all left (tokens gone, router still connected) are not a fault of
        ours: they have handed back or ended, and are then lost obstacles, then forgotten."""
        if self._zenoh_error is not None:
            return f"Zenoh lost: {self._zenoh_error}"
        if self.cfg.zenoh.mode == "client":
            up = self.link is not None and self.link.routers_connected() > 0
            if up:
                self._router_seen_wall = now
            elif now - self._router_seen_wall > self.cfg.zenoh_timeout_s:
                return f"Zenoh lost: no router connection for {now - self._router_seen_wall:.1f} s"
            if not up:
                return None
        if self.link is None:
            return "Zenoh lost: the session is closed"
        if self.n < 2:
            return None
        got = self.link.received
        if got > self._rx_seen:  # armed by the first neighbour state heard
            self._rx_seen = got
            self._heard_neighbour_wall = now
        if self._heard_neighbour_wall is None or now - self._heard_neighbour_wall <= self.cfg.zenoh_timeout_s:
            return None
        alive = self._audible_alive()  # counted only once the silence is long enough to matter
        if alive:
            return (f"Zenoh lost: {alive} neighbour(s) alive but no state from any for "
                    f"{now - self._heard_neighbour_wall:.1f} s")
        return None

    def _audible_alive(self) -> int:
        """How many neighbours whose liveliness token is there should be heard now. All of them
        when every state goes to everyone; keyed by cells, only those that, flown straight on
        from their last state, are within half a cell of this aircraft: a neighbour farther
        away may have left the 3 x 3 cells heard, and its silence is no fault of the link."""
        alive = list(self.link.alive_ids)
        if self.cell_m is None:
            return len(alive)
        x, y, _ = self.companion.view.pos_enu_m
        if not (math.isfinite(x) and math.isfinite(y)):
            return 0
        from guidance.stale import predict

        now = self._now_unix()
        last = []
        for j in alive:
            s_j, recv = self.table.get(j), self.table.recv_time(j)
            if s_j is None or recv is None:
                if j not in self._held:
                    continue  # never heard: where it is is unknown
                s_j, recv = self._held[j]
            last.append((s_j.x_m, s_j.y_m, s_j.course_rad, s_j.ground_speed_m_s, max(0.0, now - recv)))
        if not last:
            return 0
        a = np.array(last)
        straight = np.zeros(len(a), dtype=bool)
        px, py, _ = predict(a[:, 0], a[:, 1], a[:, 2], a[:, 3], np.zeros(len(a)), a[:, 4], straight)
        return int(np.count_nonzero(np.hypot(px - x, py - y) < 0.5 * self.cell_m))

    # ------------------------------------------------------------ decision
    def own_state(self):
        from shoal.sitl import OwnState

        v = self.companion.view
        x, y, z = v.pos_enu_m
        return OwnState(x, y, z, v.course_rad if math.isfinite(v.course_rad) else 0.0, v.ground_speed_m_s,
                        v.airspeed_m_s, v.bank_rad, v.lat_deg, v.lon_deg, self._omega_ach, False)

    def pairs_now(self, t_s: float, own):
        """The PairSet of this aircraft's neighbours at ``t_s``: every state held, aged by
        the time base and brought to t_s by the stale measures."""
        from guidance import stale as st
        from shoal.exchange import PairSet

        for j in self.table.known_ids():
            s_j, recv = self.table.get(j), self.table.recv_time(j)
            if s_j is not None and recv is not None:
                self._held[j] = (s_j, recv)
        lost_ids = self.table.lost
        # a neighbour whose session went away keeps its last state (a lost obstacle) until forgotten
        for j in [j for j, (s_j, recv) in self._held.items() if t_s - recv > self.stale.forget_after_s + 1.0]:
            del self._held[j]
        held = [(s_j, recv) for s_j, recv in self._held.values()]
        nb = [(s_j, recv) for s_j, recv in held if s_j.aircraft_id != self.aid and 0 <= s_j.aircraft_id < self.n
              and not s_j.parked]
        recv_t = np.array([r for _, r in nb])
        nb = [s_j for s_j, _ in nb]
        m = len(nb)
        if m == 0:
            z = np.zeros(0)
            return PairSet(i=np.zeros(0, np.int64), j=np.zeros(0, np.int64), pos=np.zeros((0, 2)),
                           vel=np.zeros((0, 2)), omega=z, known=np.zeros(0, bool), r_c3bf_m=z, age=z,
                           lost=np.zeros(0, bool)), 0.0
        j = np.array([s.aircraft_id for s in nb], dtype=np.int64)
        # age on the sender's clock (GPS time on aircraft: includes the radio's delay), or on arrival by
        # this companion's own clock (SITL instances' clocks drift apart: up to 0.5 s in minutes, measured)
        age = (np.array([t_s - s.t_s for s in nb]) if self.cfg.age_by == "sender" else t_s - recv_t)
        # a neighbour whose session went away is lost at once, however recent its last state
        age = np.where(np.isin(j, list(lost_ids)), np.maximum(age, self.stale.lost_after_s + 1e-3), age)
        known = np.array([s.omega_known for s in nb], dtype=bool)
        f = lambda a: np.array([getattr(s, a) for s in nb], dtype=float)  # noqa: E731
        r_c3bf_m = np.full(m, float(self.spec.r_c3bf_m[self.aid]))
        v = st.apply(self.stale, f("x_m"), f("y_m"), f("course_rad"), f("ground_speed_m_s"), f("omega_rad_s"),
                     known, age, self.spec.omega_max_rad_s[j], r_c3bf_m, np.full(m, own.x), np.full(m, own.y))
        keep = v.keep & (np.hypot(v.x - own.x, v.y - own.y) < self.core.neighbours.radius)
        k = np.flatnonzero(keep)
        ps = PairSet(i=np.full(k.size, self.aid, np.int64), j=j[k], pos=np.stack((v.x[k], v.y[k]), -1),
                     vel=np.stack((v.vx[k], v.vy[k]), -1), omega=v.omega[k], known=v.known[k] & ~v.lost[k],
                     r_c3bf_m=v.r_c3bf_m[k], age=age[k], lost=v.lost[k], spread=None if v.spread is None else v.spread[k])
        return ps, float(age[k].max()) if k.size else 0.0

    def bank_for(self, omega: float, ground_speed: float) -> float:
        """Bank (right wing down positive) for course rate ``omega`` (counter-clockwise
        positive) at ``ground_speed``, with the measured turn gain."""
        return float(bank_for_turn_rate(omega, max(ground_speed, 1.0), self.bank_cmd_limit_rad, self.gain))

    def _decide_and_send(self, trigger: str = "own") -> None:
        """Decide from the own state and the neighbour states held, send the bank target.
        ``trigger``: "own" (a fresh position report) or "arrival" (a neighbour's state)."""
        from shoal.sitl import decide_from_pairs

        if self._stop.is_set() or self._watchdog_fired:
            return
        own = self.own_state()
        if not all(math.isfinite(a) for a in (own.x, own.y, own.speed)):
            return
        t = self._state_time() if self.cfg.age_by == "sender" else self._now_unix()
        if trigger == "arrival":
            # between own reports: the own state is flown forward to now along its turn (up to one
            # report period, 50 ms), and the neighbours are brought to the same time
            dt = min(max(time.monotonic() - self._last_gpi_wall, 0.0), ARRIVAL_OWN_PREDICT_MAX_S)
            own = _own_ahead(own, dt)
            if self.cfg.age_by == "sender":
                t += dt
        version = self.table.version  # before the states are read: one arriving meanwhile is news
        pairs, max_age = self.pairs_now(t, own)
        dec = decide_from_pairs(self.core, self.aid, own, pairs)
        bank = self.bank_for(dec.omega, own.speed)
        self.companion.send_bank_now(bank)
        self._note_neighbour_latency(pairs.j, time.time_ns())
        decided_wall = time.time()  # the row's time: the decision's, as the cap counts it
        self.trigger.decided(time.monotonic(), version, [s_j for s_j, _ in self._held.values()])
        self.decisions_on[trigger] += 1
        # own telemetry -> target: for a decision on a position report (an arrival's is e2e above)
        lat = time.monotonic() - self._last_gpi_wall if trigger == "own" else None
        if lat is not None:
            self.latencies.append(lat)
        if trigger == "own":  # both measured report to report, as before arrivals were decided on
            self.ages.append(max_age)
            self.track_err.append(self._omega_ach - self._omega_cmd)
        self._omega_cmd = dec.omega
        self._log_row(omega_cmd=dec.omega, omega_ref=dec.omega_ref, bank_cmd=bank, n_constraints=dec.n_constraints,
                      n_neighbours=int(pairs.j.size), max_age=max_age, latency=lat, trigger=trigger,
                      wall_s=decided_wall)

    def _note_neighbour_latency(self, ids, bank_ns: int) -> None:
        """End to end: for each neighbour in this decision whose state is new to it, the time
        from that state's telemetry (the sender's attachment) to this bank target."""
        if self.link is None:
            return
        for j in ids.tolist():
            held = self._held.get(j)
            if held is None or self._used_seq.get(j) == held[0].seq:
                continue
            self._used_seq[j] = held[0].seq
            tel = self.link.telemetry_ns(j, held[0].seq)
            if tel is not None and len(self.neighbour_e2e) < 1_000_000:
                self.neighbour_e2e.append((bank_ns - tel) * 1e-9)

    def _log_row(self, **d) -> None:
        v = self.companion.view
        x, y, z = v.pos_enu_m
        self.log.row(wall_s=d.get("wall_s", time.time()), t_s=self._state_time() if v.position_time_s is not None else None,
                     phase=self.phase.value, mode=v.mode.name if v.mode is not None else v.custom_mode,
                     armed=v.armed, cooperating=self._cooperating(), x_m=x, y_m=y, z_m=z, lat_deg=v.lat_deg,
                     lon_deg=v.lon_deg, course_rad=v.course_rad, ground_speed_m_s=v.ground_speed_m_s,
                     airspeed_m_s=v.airspeed_m_s, bank_rad=v.bank_rad, bank_cmd_rad=d.get("bank_cmd"),
                     omega_cmd_rad_s=d.get("omega_cmd"), omega_ref_rad_s=d.get("omega_ref"),
                     omega_ach_rad_s=self._omega_ach, turn_gain=self.gain, n_constraints=d.get("n_constraints"),
                     n_neighbours=d.get("n_neighbours"), max_age_s=d.get("max_age"), latency_s=d.get("latency"),
                     trigger=d.get("trigger"))

    # ----------------------------------------------------------- hand back
    def _hand_back(self, reason: str, code: int, send: bool = True) -> None:
        if self.phase is Phase.HANDED_BACK:
            return
        self.reason, self.exit_code = reason, code
        self.handback_wall_s = time.monotonic()
        c = self.companion
        c.stop_streaming()
        was_ours = self.phase in CONTROLLED or self.phase is Phase.TAKING_OFF
        self.phase = Phase.HANDED_BACK
        self._say(f"handing back ({reason})")
        if send and was_ours:
            # the configured mode; LOITER if the autopilot refuses it (e.g. no RTL)
            for mode in dict.fromkeys((self.cfg.handback, PlaneMode.LOITER)):
                p = c.set_mode(mode)
                end = time.monotonic() + 3.0
                while not p.done and time.monotonic() < end:
                    try:
                        self._service()
                    except Exception:
                        break
                    self._wait(0.02)
                self.handback_accepted, self.handback_mode = p.accepted, mode.name
                if p.accepted:
                    break
        self._log_row()

    def _watchdog(self) -> None:
        """If the main loop stops turning, stop the targets and send the hand-back mode from
        this thread, once a second until the heartbeat shows it (latched: the main loop, if
        it resumes, hands back too and never streams again)."""
        while not self._stop.wait(0.25):
            stalled = time.monotonic() - self._loop_beat > self.cfg.watchdog_s
            if not self._watchdog_fired and not (stalled and self.phase in CONTROLLED):
                continue
            if not self._watchdog_fired:
                self._watchdog_fired = True
                self.request_stop(f"watchdog: main loop stalled for more than {self.cfg.watchdog_s:g} s")
            try:
                self.companion.stop_streaming()
                if self.companion.view.mode is self.cfg.handback:
                    return
                self.companion.link.send(_mode_command(self.companion, self.cfg.handback))
            except Exception:
                pass
            if self._stop.wait(1.0) and self.phase is Phase.HANDED_BACK:
                return

    def _finish(self) -> None:
        ru = resource.getrusage(resource.RUSAGE_SELF)
        lat = np.array(self.latencies)
        err = np.abs(np.array(self.track_err[1:]))
        ages = np.array(self.ages)
        e2e = np.array(self.neighbour_e2e)
        flew = (self._now_unix() - self._fly_start_t) if self._fly_start_t is not None else 0.0
        summary = {
            "aircraft": self.aid, "autopilot": self.cfg.autopilot, "reason": self.reason, "exit_code": self.exit_code,
            "handback_mode": self.handback_mode, "handback_accepted": self.handback_accepted,
            "watchdog_fired": self._watchdog_fired, "flown_s": flew, "join_results": self.join_results,
            "age_by": self.cfg.age_by, "turn_gain_scenario": float(self.sc.aircraft.turn_gain),
            "decisions": sum(self.decisions_on.values()), "decide_on": self.cfg.decide_on,
            "max_decision_hz": self.decision_cap_hz, "exchange": self.cfg.exchange,
            "cell_m": self.cell_m, "decisions_on_report": self.decisions_on["own"],
            "decisions_on_arrival": self.decisions_on["arrival"], "arrivals_deferred_by_cap": self.trigger.deferred,
            "cpu_s": ru.ru_utime + ru.ru_stime, "turn_gain_final": self.gain,
            "latency_p50_ms": float(np.percentile(lat, 50) * 1e3) if lat.size else None,
            "latency_p99_ms": float(np.percentile(lat, 99) * 1e3) if lat.size else None,
            "turn_error_median_deg_s": float(np.degrees(np.median(err))) if err.size else None,
            "turn_error_p95_deg_s": float(np.degrees(np.percentile(err, 95))) if err.size else None,
            "neighbour_age_p50_ms": float(np.percentile(ages, 50) * 1e3) if ages.size else None,
            "neighbour_age_p99_ms": float(np.percentile(ages, 99) * 1e3) if ages.size else None,
            # wall clocks of two machines: meaningful with synchronised clocks (one machine: one clock)
            "neighbour_e2e_p50_ms": float(np.percentile(e2e, 50) * 1e3) if e2e.size else None,
            "neighbour_e2e_p99_ms": float(np.percentile(e2e, 99) * 1e3) if e2e.size else None,
            "zenoh_received": self.link.received if self.link is not None else None,
            "mavlink": {k: v for k, v in vars(self.companion.counters).items() if isinstance(v, int)},
            "mavlink_signing": None if self.companion.signing is None else {
                "result": self.signing_result, "confirmed": self.companion.signing_confirmed,
                "refused": self.companion.signing.counters.refused, **vars(self.companion.signing.counters)},
        }
        self.summary = summary
        self.log.close()
        if self.out is not None:
            write_json(self.out / f"fly_{self.aid}.json", summary)  # shoal's one summary writer
        try:
            if self.link is not None:
                self.link.close()
        finally:
            self.companion.close()
            self._wake.close()
        self._say(f"done: {self.reason} (exit {self.exit_code})")


def main_fly(scenario_path, config: FlyConfig) -> int:
    """``shoal fly``: signals hand back before exiting (SIGINT 130, SIGTERM 143); SIGUSR1
    cuts this companion's Zenoh session (fault injection for tests and drills)."""
    from comms.signals import EventOnSignal

    flight = Flight.from_file(scenario_path, config)
    codes = {signal.SIGINT: 130, signal.SIGTERM: 143}

    def on_signal(sig: signal.Signals) -> None:  # the first signal only; a burst is one stop
        flight.signal_code = codes.get(sig, 130)
        flight.request_stop(f"signal {sig.name}")

    # the handler takes no lock (comms/signals.py): a swarm killed outright sends a burst
    old_usr1 = signal.signal(signal.SIGUSR1, lambda *_: flight.cut_zenoh())  # sets a flag only
    try:
        with EventOnSignal(signals=codes, then=on_signal):
            code = flight.run()
    finally:
        signal.signal(signal.SIGUSR1, old_usr1)
    if code == 130 and flight.signal_code is not None:
        code = flight.signal_code
    return code
