"""A fleet of JSBSim fixed-wing aircraft behind the :class:`fdm.base.Fleet` protocol.

One ``jsbsim.FGFDMExec`` per aircraft, each flying the project's
``shoal_uav`` model (``aircraft/models``), whose autopilot system
(``Systems/shoal_autopilot.xml``) tracks the bank command and holds altitude and
airspeed inside JSBSim; an :class:`fdm.flight_controller.FlightController`
per aircraft is its Python face (setpoints, mode, gains as properties).

Frames.  The fleet talks ENU (x east, y north, metres; course counter-clockwise
from east, radians).  JSBSim talks geodetic position and a heading ``psi``
clockwise from north.  Positions go through :mod:`fdm.geo` (the one
geodetic<->ENU pair); the heading convention is converted in exactly one place,
:func:`course_to_jsbsim_psi_deg`, used for the initial conditions.  Afterwards
the course is measured from JSBSim's ground-velocity vector
(``velocities/v-north-fps``, ``v-east-fps``), never from ``psi``.

Step.  ``step(dt_s)`` runs ``round(dt_s * fdm_rate_hz)`` FDM steps
(``FGFDMExec.run()``) on every flying aircraft and nothing else: the autopilot
loops run inside ``run()`` on every ``fdm_rate_hz / controller_rate_hz``-th FDM
step (default: each; the servo commands are held in between, as on an autopilot
whose loop is slower than the physics), on one schedule for the whole fleet.  The
bank commands are written once per :meth:`JsbsimFleet.command`, the outputs read
once after the last FDM step.  The time actually simulated is that whole number
of FDM steps; :attr:`JsbsimFleet.sim_time_s` keeps the total.

Parked aircraft (e.g. on a mother ship) have no JSBSim instance: they are
reported where :meth:`JsbsimFleet.park` put them and are created, trimmed and
started by :meth:`JsbsimFleet.launch`.

Processes. :class:`fdm.fleet_workers.WorkerFleet` is this fleet with its JSBSim
instances in worker processes (``shoal run --workers``): it overrides the few methods
that touch them (see "internals" below) and keeps the rest, so both build the same
state from the same property reads.
"""

from __future__ import annotations

import math
import operator
import os
import time
from dataclasses import dataclass

import numpy as np

from fdm import kernels
from fdm.base import CommandKind, FleetState
from fdm.flight_controller import ControllerGains, FlightController, FlightMode
from fdm.geo import GeoOrigin, enu_to_geodetic
from fdm.kernels import COURSE, GS, H_SL, LAT, LON, PARKED_VE, PARKED_VN, PHI, TURN, VT
from guidance.fixedwing import turn_rate_for_bank
from guidance.wind import heading_for_course
from guidance.units import M_TO_FT

import jsbsim


MODEL_NAME = "shoal_uav"
MODEL_ROOT_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "aircraft", "models")

# JSBSim's FGTrim modes (FGTrim.h): 0 longitudinal, 1 full
TRIM_FULL = 1

# spin-up before the trim: JSBSim's trim keeps the propeller's RPM frozen
# except inside FGPropulsion::GetSteadyState, which marches 0.5 s steps; from a
# standing propeller that march diverges, so the prop is brought to speed first
_SPINUP_THROTTLE = 0.2
_SPINUP_S = 2.0


def course_to_jsbsim_psi_deg(course_rad):
    """ENU course (rad, counter-clockwise from east) -> JSBSim psi (deg, clockwise from north).

    The single place where the two heading conventions meet.
    """
    return np.mod(90.0 - np.degrees(course_rad), 360.0)


@dataclass(frozen=True)
class Turbulence:
    """JSBSim's MIL-F-8785C / MIL-HDBK-1797 turbulence (``atmosphere/turb-type`` 3).

    windspeed_20ft_m_s : wind speed 20 ft above ground, sets the low-altitude intensity.
    severity : JSBSim's probability-of-exceedance index, 0 (off) ... 7
        (3 is about "moderate").
    seed : random seed; aircraft ``i`` uses ``seed + i``.
    """

    windspeed_20ft_m_s: float = 5.0
    severity: int = 3
    seed: int = 1


def _quiet_jsbsim() -> None:
    # FGJSBBase::debug_lvl is one static for the whole library: set it before
    # the first FGFDMExec exists so not even the start-up banner is printed
    jsbsim.FGJSBBase().debug_lvl = 0


def make_trimmed_fdm(
    lat_deg: float,
    lon_deg: float,
    h_sl_m: float,
    course_rad: float,
    airspeed_m_s: float,
    fdm_rate_hz: float = 120.0,
    wind_enu_m_s=(0.0, 0.0, 0.0),
    terrain_m: float = 0.0,
    root_dir: str = MODEL_ROOT_DIR,
):
    """A loaded, silent, trimmed ``FGFDMExec`` flying level at ``airspeed_m_s``.

    ``course_rad`` is the course over ground wanted (ENU convention); with a
    wind the heading is crabbed so that the trimmed ground track has that course.
    Raises ``RuntimeError`` if JSBSim's trim fails.
    """
    _quiet_jsbsim()
    fdm = jsbsim.FGFDMExec(root_dir)
    fdm.set_debug_level(0)
    fdm.disable_output()
    if not fdm.load_model(MODEL_NAME):
        raise RuntimeError(f"JSBSim could not load {MODEL_NAME!r} from {root_dir}")
    fdm.set_dt(1.0 / fdm_rate_hz)

    we, wn, wu = (float(w) for w in wind_enu_m_s)
    heading_rad = heading_for_course(course_rad, airspeed_m_s, we, wn)  # the wind triangle

    fdm["ic/terrain-elevation-ft"] = terrain_m * M_TO_FT
    fdm["ic/lat-geod-deg"] = lat_deg
    fdm["ic/long-gc-deg"] = lon_deg
    fdm["ic/h-sl-ft"] = h_sl_m * M_TO_FT
    # JSBSim's initial-condition setters each keep some other quantity fixed, so
    # the order matters: horizontal wind first (ic/vw-dir-deg is the direction
    # the wind blows towards, clockwise from north), then the heading, then the
    # ground velocity last (air velocity along the heading + wind), which leaves
    # sideslip and angle of attack zero and the airspeed as asked
    fdm["ic/vw-mag-fps"] = math.hypot(we, wn) * M_TO_FT
    fdm["ic/vw-dir-deg"] = math.degrees(math.atan2(we, wn))
    fdm["ic/psi-true-deg"] = float(course_to_jsbsim_psi_deg(heading_rad))
    fdm["ic/phi-deg"] = 0.0
    fdm["ic/p-rad_sec"] = 0.0
    fdm["ic/q-rad_sec"] = 0.0
    fdm["ic/r-rad_sec"] = 0.0
    fdm["ic/vn-fps"] = (airspeed_m_s * math.sin(heading_rad) + wn) * M_TO_FT
    fdm["ic/ve-fps"] = (airspeed_m_s * math.cos(heading_rad) + we) * M_TO_FT
    fdm["ic/vd-fps"] = 0.0
    if not fdm.run_ic():
        raise RuntimeError("JSBSim run_ic failed")

    # bring the propeller to speed (the RPM survives run_ic), then start over
    fdm["fcs/throttle-cmd-norm"] = _SPINUP_THROTTLE
    for _ in range(int(round(_SPINUP_S * fdm_rate_hz))):
        fdm.run()
    if not fdm.run_ic():
        raise RuntimeError("JSBSim run_ic failed")

    try:
        fdm["simulation/do_simple_trim"] = TRIM_FULL
    except jsbsim.TrimFailureError as exc:
        raise RuntimeError(f"JSBSim trim failed at {airspeed_m_s} m/s, {h_sl_m} m: {exc}") from exc
    # the initial conditions carry only a horizontal wind; a vertical one is
    # applied after the trim (the autopilot absorbs it)
    if wu != 0.0:
        fdm["atmosphere/wind-down-fps"] = -wu * M_TO_FT
    return fdm


def _apply_turbulence(fdm, turb: Turbulence, seed: int) -> None:
    pm = fdm.get_property_manager()
    for path in ("simulation/randomseed", "atmosphere/randomseed"):
        if pm.hasNode(path):
            fdm[path] = seed
    fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = turb.windspeed_20ft_m_s * M_TO_FT
    fdm["atmosphere/turbulence/milspec/severity"] = int(turb.severity)
    fdm["atmosphere/turb-type"] = 3 if turb.severity > 0 else 0


class JsbsimFleet:
    """N JSBSim aircraft commanded by bank angle (:class:`fdm.base.Fleet`).

    Parameters
    ----------
    origin_lat_deg, origin_lon_deg : geodetic origin of the ENU frame.
    pos_m : (N, 2) initial ENU positions (x east, y north), metres.
    course_rad : (N,) or scalar initial course over ground, counter-clockwise from east.
    airspeed_m_s : (N,) or scalar true-airspeed setpoints (also the trim speeds).
    alt_m : (N,) or scalar altitude above the origin (held by the autopilot).
    bank_limit_rad : bank commands are clipped to +-this.
    fdm_rate_hz : JSBSim integration rate.
    wind_enu_m_s : constant wind (east, north, up), m/s.
    turbulence : :class:`Turbulence` or None.
    origin_h_m : height of the origin above mean sea level; the terrain is put there.
    gains : :class:`ControllerGains` shared by every aircraft (each aircraft's
        controller can be given its own later).
    controller_rate_hz : rate of the autopilot loops; the FDM rate divided by it
        must be a whole number. Default: every FDM step. Between two runs of the
        loops the servo commands are held, as on an autopilot whose main loop is
        slower than the physics.
    parked : optional (N,) bool. A parked aircraft (e.g. waiting on a mother
        ship) has no JSBSim instance: it is reported at the position and course
        given to :meth:`park` (initially ``pos_m``, ``course_rad``), wings level at
        its airspeed setpoint, and is not stepped. :meth:`launch` creates and trims
        its JSBSim instance there.
    """

    command_kind = CommandKind.BANK_ANGLE

    def __init__(
        self,
        origin_lat_deg: float,
        origin_lon_deg: float,
        pos_m,
        course_rad,
        airspeed_m_s=22.0,
        alt_m=100.0,
        bank_limit_rad: float = math.radians(45.0),
        fdm_rate_hz: float = 120.0,
        wind_enu_m_s=None,
        turbulence: Turbulence | None = None,
        origin_h_m: float = 0.0,
        gains: ControllerGains | None = None,
        controller_rate_hz: float | None = None,
        parked=None,
    ) -> None:
        pos = np.atleast_2d(np.asarray(pos_m, dtype=float))
        if pos.ndim != 2 or pos.shape[1] != 2:
            raise ValueError(f"pos_m must be (N, 2), got {pos.shape}")
        n = pos.shape[0]
        if n < 1:
            raise ValueError("a fleet needs at least one aircraft")
        course = np.broadcast_to(np.asarray(course_rad, dtype=float), (n,)).copy()
        airspeed = np.broadcast_to(np.asarray(airspeed_m_s, dtype=float), (n,)).copy()
        alt = np.broadcast_to(np.asarray(alt_m, dtype=float), (n,)).copy()
        if not fdm_rate_hz > 0:
            raise ValueError("fdm_rate_hz must be positive")
        ctrl_rate = float(fdm_rate_hz if controller_rate_hz is None else controller_rate_hz)
        ratio = fdm_rate_hz / ctrl_rate if ctrl_rate > 0 else 0.0
        if not (ratio >= 1.0 and abs(ratio - round(ratio)) < 1e-9):
            raise ValueError(f"fdm_rate_hz ({fdm_rate_hz:g}) must be a whole multiple of "
                             f"controller_rate_hz ({ctrl_rate:g})")
        parked_mask = (np.zeros(n, dtype=bool) if parked is None
                       else np.broadcast_to(np.asarray(parked, dtype=bool), (n,)).copy())

        self._n = n
        self.origin = GeoOrigin(float(origin_lat_deg), float(origin_lon_deg), float(origin_h_m))
        self.fdm_rate_hz = float(fdm_rate_hz)
        self.fdm_dt_s = 1.0 / self.fdm_rate_hz
        self.controller_rate_hz = ctrl_rate
        self._ctrl_every = int(round(ratio))
        self._ctrl_phase = 0  # FDM steps since the last controller update (fleet-wide clock)
        self.bank_limit_rad = float(bank_limit_rad)
        self.wind_enu_m_s = tuple(float(w) for w in (wind_enu_m_s if wind_enu_m_s is not None else (0.0, 0.0, 0.0)))
        self.turbulence = turbulence
        self.gains = gains
        self.sim_time_s = 0.0
        self.wall_time_in_step_s = 0.0
        self.aircraft_fdm_steps = 0
        self.launches = 0

        self._airspeed_sp = airspeed
        self._alt_sp = alt
        self._h_sl_base = np.zeros(n)  # each aircraft's altitude setpoint above MSL at its start
        self._alt_off = np.zeros(n)  # offsets from it (set_altitude_offsets)
        self._park_pos = pos.copy()
        self._park_course = course.copy()
        self._bank_cmd = np.zeros(n)
        self._parked_cols = np.zeros((kernels.PARKED_ROWS, n))  # the parked aircraft's state (fdm.kernels)
        self._fdms: list = [None] * n
        self._controllers: list = [None] * n
        self._reader_of: list = [None] * n
        self._runs: list = []
        self._flying = ~parked_mask
        try:
            for i in np.flatnonzero(self._flying):
                self._start(int(i), pos[i], float(course[i]))
        except Exception:
            self.close()
            raise
        k_east, k_north = self.origin.metres_per_rad
        self._origin_row = np.array([self.origin.lat_deg, self.origin.lon_deg, self.origin.h_m, k_east, k_north])
        self._fill_parked(np.flatnonzero(parked_mask))
        self._rebuild()
        self._read()  # before any step the turn rates are those of coordinated turns at the bank

    # ---------------------------------------------------------------- protocol
    @property
    def n(self) -> int:
        return self._n

    @property
    def controllers(self) -> list:
        """The per-aircraft flight controllers (modes, setpoints, gains); None while parked."""
        return self._controllers

    @property
    def fdms(self) -> list:
        """The per-aircraft ``FGFDMExec`` instances (read-only use, please); None while parked."""
        return self._fdms

    @property
    def turn_rate_rad_s(self) -> np.ndarray:
        """(N,) course rate over the last step, counter-clockwise positive (0 while parked)."""
        return self._block[TURN].copy()

    @property
    def flying(self) -> np.ndarray:
        """(N,) bool: aircraft with a JSBSim instance (not parked)."""
        return self._flying.copy()

    def command(self, values) -> None:
        """Bank-angle commands, (N,) radians, right wing down positive.

        Commands to parked aircraft are kept and apply from their launch on."""
        v = np.array(values, dtype=float).reshape(-1)
        if v.shape[0] != self._n:
            raise ValueError(f"expected {self._n} bank commands, got {v.shape[0]}")
        self._bank_cmd = v
        # one property write per flying aircraft (node handles held since the launch)
        for set_bank, b in zip(self._bank_setters, (v if len(self._bank_setters) == self._n
                                                    else v[self._flying_idx]).tolist()):
            set_bank(b)

    def set_altitude_offsets(self, offsets_m) -> None:
        """Altitude setpoints ``offsets_m`` (N,) metres above each aircraft's own altitude
        (``alt_m``), e.g. guidance.vertical's layers; the autopilot climbs or descends to them
        (climb rate limited). Parked aircraft keep theirs for their launch."""
        off = np.array(offsets_m, dtype=float).reshape(-1)
        if off.shape[0] != self._n or not np.all(np.isfinite(off)):
            raise ValueError(f"expected {self._n} finite altitude offsets, got {off!r}")
        self._alt_off = off
        self._apply_altitude_offsets()

    def _apply_altitude_offsets(self) -> None:
        off = self._alt_off
        for i in np.flatnonzero(self._flying).tolist():
            self._controllers[i].altitude_sp_m = float(self._h_sl_base[i] + off[i])

    def set_mode(self, mode: FlightMode, index=None) -> None:
        """Set the flight mode of every flying aircraft, or of aircraft ``index`` (int or iterable)."""
        idx = np.flatnonzero(self._flying) if index is None else ([index] if isinstance(index, int) else index)
        for i in idx:
            if self._controllers[i] is None:
                raise ValueError(f"aircraft {i} is parked; launch it first")
            self._controllers[i].set_mode(mode)

    def park(self, index, pos_m, course_rad) -> None:
        """Put aircraft ``index`` (int array) on the ground/ship at ENU ``pos_m`` ((2,) or
        (K, 2)) with course ``course_rad``: their JSBSim instances (if any) are dropped and
        they are no longer stepped until :meth:`launch`."""
        idx = np.atleast_1d(np.asarray(index, dtype=np.int64))
        if idx.size == 0:
            return
        self._park_pos[idx] = pos_m
        self._park_course[idx] = course_rad
        self._fill_parked(idx)
        was_flying = self._flying[idx]
        if was_flying.any():
            self._drop(idx[was_flying])
            self._flying[idx] = False
            self._rebuild()
        # the flying aircraft keep their turn rates (the read is of the same FDM state)
        self._read(keep_turn=self._block[TURN])

    def launch(self, index) -> None:
        """Create, trim and start aircraft ``index`` (int array) at their parked position and
        course, level at their altitude and airspeed setpoints, flying their last bank command."""
        idx = np.atleast_1d(np.asarray(index, dtype=np.int64))
        todo = [int(i) for i in idx if not self._flying[i]]
        if not todo:
            return
        self._launch(todo)
        self._rebuild()
        turn = self._block[TURN].copy()
        turn[todo] = 0.0
        self._read(keep_turn=turn)

    def restart(self, index: int, pos_m, course_rad: float, alt_m: float, airspeed_m_s: float) -> None:
        """Replace aircraft ``index``'s JSBSim instance and controller by a fresh trimmed one at
        ENU ``pos_m`` (2,), ``course_rad``, ``alt_m`` above the origin and ``airspeed_m_s``
        (e.g. after its state went non-finite); its altitude offset is kept, the default
        gains restored."""
        i = int(index)
        if not (np.all(np.isfinite(np.asarray(pos_m, dtype=float))) and math.isfinite(course_rad)
                and math.isfinite(alt_m) and math.isfinite(airspeed_m_s) and airspeed_m_s > 0.0):
            raise ValueError("restart needs a finite position, course, altitude and a positive airspeed")
        self.park([i], pos_m, course_rad)
        self._alt_sp[i] = float(alt_m)
        self._airspeed_sp[i] = float(airspeed_m_s)
        self.launch([i])

    #: whether :meth:`begin_step` starts the step elsewhere, so that the caller's work between
    #: it and :meth:`step` overlaps the stepping (worker processes); here, one process, it does not
    overlaps_step = False

    def begin_step(self, dt_s: float) -> None:
        """Let the next :meth:`step` of ``dt_s`` start now, where the fleet can overlap it
        with the caller's work (its worker processes, :mod:`fdm.fleet_workers`); here, in
        one process, nothing happens before :meth:`step`. Between the two the caller may
        read :meth:`state` and :meth:`heading_rad` as they were, and call nothing else."""
        self._steps_for(dt_s)

    def _steps_for(self, dt_s: float) -> int:
        n_sub = int(round(dt_s * self.fdm_rate_hz))
        if n_sub < 1:
            raise ValueError(f"dt_s={dt_s} is shorter than one FDM step ({self.fdm_dt_s} s)")
        return n_sub

    def step(self, dt_s: float) -> None:
        n_sub = self._steps_for(dt_s)
        prev_course = self._block[COURSE]
        t0 = time.perf_counter()
        self._advance(n_sub)
        self.wall_time_in_step_s += time.perf_counter() - t0
        self._ctrl_phase = (self._ctrl_phase + n_sub) % self._ctrl_every
        self.aircraft_fdm_steps += n_sub * len(self._flying_idx)
        stepped_s = n_sub * self.fdm_dt_s
        self.sim_time_s += stepped_s
        self._read(prev_course=prev_course, dt_s=stepped_s)

    @property
    def block(self) -> np.ndarray:
        """(9, N) the block behind :meth:`state`, rows ``fdm.kernels.LAT ... TURN``
        (read-only, uncopied, as the state's arrays)."""
        return self._block

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(block, pos, vel): :attr:`block` and the state's (N, 2) ENU position and ground
        velocity, the arrays :meth:`state` is made of, without making it."""
        return self._block, self._pos, self._vel

    def state(self) -> FleetState:
        """The state after the last step. Its arrays are read-only (each step makes new
        ones), so the same state is handed out until the next step, at no copy."""
        st = self._state
        if st is None:
            # positional, in FleetState's field order: pos, course, ground speed, turn rate,
            # alt, airspeed, bank, lat, lon, vel
            lat, lon, _, course, gs, vt, phi, up, turn = self._block
            st = self._state = FleetState(self._pos, course, gs, turn, up, vt, phi, lat, lon, self._vel)
        return st

    def close(self) -> None:
        """Drop every JSBSim instance (each ``FGFDMExec`` is freed with its last reference)."""
        n = getattr(self, "_n", 0)
        self._runs = []
        self._bank_setters = []
        self._getters = []
        self._flying_idx = np.empty(0, dtype=np.int64)
        self._reader_of = [None] * n
        self._controllers = [None] * n
        self._fdms = [None] * n
        if hasattr(self, "_flying"):
            self._flying[:] = False

    def __enter__(self) -> "JsbsimFleet":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------- internals
    # The JSBSim instances are reached only through _start, _launch, _drop, _advance,
    # _apply_altitude_offsets, _raw_reads, _psi, command and set_mode: fdm.fleet_workers
    # puts them in worker processes by overriding these and keeps the rest (parked
    # columns, the state block, the turn rates) as it is here.
    def _advance(self, n_sub: int) -> None:
        """Run ``n_sub`` FDM steps on every flying aircraft, one aircraft after the other."""
        sub = range(n_sub)
        # JSBSim only: the autopilot runs inside run() on its own schedule
        for run in self._runs:
            for _ in sub:
                run()

    def _launch(self, todo: list[int]) -> None:
        """Start aircraft ``todo`` at their parked positions, flying their last bank commands."""
        for i in todo:
            self._start(i, self._park_pos[i], float(self._park_course[i]))
            self._controllers[i].bank_cmd_rad = float(self._bank_cmd[i])
            self._flying[i] = True
            self.launches += 1

    def _drop(self, idx: np.ndarray) -> None:
        """Free the JSBSim instances of flying aircraft ``idx`` (they are being parked)."""
        for i in idx:
            self._fdms[i] = self._controllers[i] = self._reader_of[i] = None

    def _raw_reads(self) -> np.ndarray:
        """(7 M,) the ``fdm.kernels.READ_PROPERTIES`` of the M flying aircraft, aircraft-major."""
        return np.fromiter(map(operator.call, self._getters), float, len(self._getters))

    def _psi(self) -> np.ndarray:
        """(M,) JSBSim's yaw ``attitude/psi-rad`` of the flying aircraft, in id order."""
        return np.fromiter(map(operator.call, self._psi_getters), float, len(self._psi_getters))

    def _start(self, i: int, pos_m, course_rad: float) -> None:
        """Create, trim and hook up the JSBSim instance and controller of aircraft ``i``."""
        lat, lon, h_sl = enu_to_geodetic(float(pos_m[0]), float(pos_m[1]), float(self._alt_sp[i]), self.origin)
        fdm = make_trimmed_fdm(
            float(lat),
            float(lon),
            float(h_sl),
            course_rad,
            float(self._airspeed_sp[i]),
            fdm_rate_hz=self.fdm_rate_hz,
            wind_enu_m_s=self.wind_enu_m_s,
            terrain_m=self.origin.h_m,
        )
        if self.turbulence is not None:
            _apply_turbulence(fdm, self.turbulence, self.turbulence.seed + i)
        # engages the autopilot system on the fleet's schedule
        self._h_sl_base[i] = float(h_sl)
        ctrl = FlightController(
            fdm,
            airspeed_m_s=float(self._airspeed_sp[i]),
            altitude_m=float(h_sl) + float(self._alt_off[i]),
            bank_limit_rad=self.bank_limit_rad,
            gains=self.gains,
            every=self._ctrl_every,
            phase=self._ctrl_phase,
        )
        node = fdm.get_property_manager().get_node
        self._reader_of[i] = tuple(node(p).get_double_value for p in kernels.READ_PROPERTIES)
        self._fdms[i] = fdm
        self._controllers[i] = ctrl

    def _rebuild(self) -> None:
        """Cache the per-aircraft bound methods of the flying aircraft, in id order."""
        self._flying_idx = np.flatnonzero(self._flying)
        self._parked_idx = np.flatnonzero(~self._flying)
        self._runs = [self._fdms[i].run for i in self._flying_idx]
        self._bank_setters = [self._controllers[i].bank_setter for i in self._flying_idx]
        self._getters = [g for i in self._flying_idx for g in self._reader_of[i]]
        self._psi_getters = [self._fdms[i].get_property_manager().get_node("attitude/psi-rad").get_double_value
                             for i in self._flying_idx]

    def heading_rad(self) -> np.ndarray:
        """(N,) airframe headings (JSBSim's yaw ``attitude/psi-rad``), ENU: counter-clockwise
        from east, in (-pi, pi]; a parked aircraft's is its park course. Unlike the course
        (from the ground velocity) it includes the sideslip and, in wind, the crab angle."""
        out = self._park_course.astype(float, copy=True)
        if self._flying_idx.size:
            out[self._flying_idx] = np.pi / 2.0 - self._psi()
        return np.arctan2(np.sin(out), np.cos(out))

    def _read(self, prev_course=None, dt_s: float = 0.0, keep_turn=None) -> None:
        """Read the flying aircraft's properties into a new state (block, position, velocity).

        The turn rates: with ``prev_course`` the course change over ``dt_s``; else
        ``keep_turn`` (N,); else (before the first step) the coordinated-turn rate at the
        current bank, -g tan(phi) / V. The parked aircraft's are 0 in every case."""
        n = self._n
        fly = self._flying_idx
        raw = self._raw_reads()
        block, pos, vel = np.empty((kernels.BLOCK_ROWS, n)), np.empty((n, 2)), np.empty((n, 2))
        kernels.fleet_read(raw, fly, self._origin_row, self._parked_cols, block, pos, vel)
        # numpy's arctangent, not libm's (fdm.kernels says why)
        if fly.size == n:
            np.arctan2(vel[:, 1], vel[:, 0], out=block[COURSE])
        elif fly.size:
            block[COURSE, fly] = np.arctan2(vel[fly, 1], vel[fly, 0])
        if prev_course is not None:
            kernels.turn_rates(block, fly, prev_course, dt_s)
        elif keep_turn is not None:
            block[TURN] = keep_turn
            block[TURN, self._parked_idx] = 0.0
        else:
            block[TURN] = turn_rate_for_bank(block[PHI], np.maximum(block[GS], 1.0))
            block[TURN, self._parked_idx] = 0.0
        block.setflags(write=False)
        pos.setflags(write=False)
        vel.setflags(write=False)
        self._block, self._pos, self._vel = block, pos, vel
        self._state = None  # built by state() when asked for (the batch runner's fast tick is not)

    def _fill_parked(self, idx: np.ndarray) -> None:
        """Write parked aircraft ``idx`` into the parked columns the read starts from (fdm.kernels):
        at the park position and course, at their altitude, wings level, moving at their
        airspeed setpoint."""
        cols = self._parked_cols
        pp = self._park_pos[idx]
        cols[LAT, idx], cols[LON, idx], cols[H_SL, idx] = enu_to_geodetic(pp[:, 0], pp[:, 1], self._alt_sp[idx],
                                                                          self.origin)
        course = self._park_course[idx]
        cols[COURSE, idx] = course
        cols[GS, idx] = cols[VT, idx] = self._airspeed_sp[idx]
        cols[PHI, idx] = 0.0
        cols[PARKED_VE, idx] = self._airspeed_sp[idx] * np.cos(course)
        cols[PARKED_VN, idx] = self._airspeed_sp[idx] * np.sin(course)

    @property
    def throughput_aircraft_steps_per_s(self) -> float:
        """Aircraft-FDM-steps per wall-clock second spent inside :meth:`step` so far."""
        if self.wall_time_in_step_s <= 0.0:
            return float("nan")
        return self.aircraft_fdm_steps / self.wall_time_in_step_s
