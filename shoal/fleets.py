"""Build the flight-dynamics fleet a scenario asks for, and drive it by turn rate.

The runner speaks turn rate (rad/s, counter-clockwise) everywhere; an adapter turns
that into the fleet's own command (the unicycle takes it as is; a fixed wing takes a
bank angle) and supplies the backend's extra log columns.
"""

from __future__ import annotations

import functools

import numpy as np

from fdm.base import Fleet, FleetState
from fdm.kernels import TURN
from fdm.unicycle import UnicycleFleet
from guidance.core import SwarmSpec
from guidance.fixedwing import bank_for_turn_rate, bank_for_turn_rate_fleet
from shoal.errors import ShoalError
from shoal.modes import Mode
from shoal.scenario import Backend, Scenario


class UnicycleAdapter:
    """The seed's kinematic unicycles: the turn rate is the command."""

    fixed_wing = False

    def __init__(self, fleet: UnicycleFleet) -> None:
        self.fleet = fleet

    def command_turn_rate(self, omega: np.ndarray, state: FleetState) -> np.ndarray:
        self.fleet.command(omega)
        return omega

    def state(self) -> FleetState:
        return self.fleet.state()

    def step(self, dt_s: float) -> None:
        self.fleet.step(dt_s)

    def place(self, ids: np.ndarray, pos: np.ndarray, course_rad: float) -> None:
        self.fleet.place(ids, pos, course_rad)

    def launch(self, ids: np.ndarray) -> None:
        """A unicycle riding a ship is already where place() put it: nothing to do."""

    def applied_turn_rate(self, omega: np.ndarray) -> np.ndarray:
        """The turn rates the robots flew over the last step: exactly the commanded ones."""
        return omega

    def extra_columns(self, state: FleetState, command: np.ndarray) -> dict[str, np.ndarray]:
        return {"heading": state.course_rad}  # a unicycle points where it goes

    def close(self) -> None:
        self.fleet.close()


class JsbsimAdapter:
    """JSBSim fixed-wing aircraft at constant airspeed and altitude, turned by bank angle.

    The swarm law's turn rate is the air-relative heading rate psi_dot (rad/s,
    counter-clockwise; in still air it is the course rate over the ground): the guidance
    works in the control the bank sets (guidance.wind). It becomes a bank command through
    the coordinated turn (guidance.fixedwing): bank = atan(-V_a psi_dot / g), clipped to the
    bank command limit ``bank_cmd_limit_rad`` (below the fleet's own ``bank_limit_rad``), with
    V_a the aircraft's airspeed setpoint.

    Aircraft waiting on a mother ship have no JSBSim instance: :meth:`place` parks them at
    the ship, :meth:`launch` creates and trims them there, flying the ship's heading.
    """

    fixed_wing = True

    def __init__(self, fleet, airspeed_m_s: np.ndarray, bank_cmd_limit_rad: float,
                 wind_enu_m_s=(0.0, 0.0, 0.0), source: str = "<memory>") -> None:
        self.fleet = fleet
        self.airspeed_m_s = np.asarray(airspeed_m_s, dtype=float)
        self.bank_cmd_limit_rad = float(bank_cmd_limit_rad)
        self.wind_h_m_s = np.asarray(wind_enu_m_s[:2], dtype=float)
        self._windy = bool(np.any(self.wind_h_m_s != 0.0))
        self._neg_va = -self.airspeed_m_s
        self.source = source

    @property
    def still_air(self) -> bool:
        """No mean wind: the heading rate is the course rate."""
        return not self._windy

    def bank_for(self, omega: np.ndarray, state: FleetState) -> np.ndarray:
        """Bank commands (rad, limited) that fly heading rates ``omega`` (N,)."""
        if type(omega) is not np.ndarray or omega.shape != self._neg_va.shape:
            return bank_for_turn_rate(omega, self.airspeed_m_s, self.bank_cmd_limit_rad)
        # the guidance tick's call: bank_for_turn_rate's arithmetic, in the order it does it,
        # in one buffer (tests/test_fixedwing_config.py holds the two equal)
        return bank_for_turn_rate_fleet(omega, self._neg_va, self.bank_cmd_limit_rad)

    def command_turn_rate(self, omega: np.ndarray, state: FleetState) -> np.ndarray:
        """Command bank angles for heading rates ``omega`` (N,); returns the bank commands (rad)."""
        bank = self.bank_for(omega, state)
        self.fleet.command(bank)
        return bank

    def command_altitude(self, offsets_m: np.ndarray) -> None:
        """Altitude offsets (N,) m from the common altitude (guidance.vertical's layers)."""
        self.fleet.set_altitude_offsets(offsets_m)

    def applied_turn_rate(self, omega: np.ndarray) -> np.ndarray:
        """The course rates the aircraft flew over the last step, measured from their ground
        velocity (the roll response makes them lag the commanded ``omega``); these are what
        neighbours use as omega_j. Read-only (the fleet's state, uncopied)."""
        return self.fleet.block[TURN]

    def state(self) -> FleetState:
        return self.fleet.state()

    @property
    def overlaps_step(self) -> bool:
        """Whether :meth:`begin_step` starts the step in worker processes (then work done
        between it and :meth:`step` costs no time on the critical path)."""
        return self.fleet.overlaps_step

    def begin_step(self, dt_s: float) -> None:
        """Start the next :meth:`step` where the fleet can overlap it with the caller's
        logging (JSBSim worker processes); the state read until :meth:`step` is the last one."""
        self._stepping(self.fleet.begin_step, dt_s)

    def step(self, dt_s: float) -> None:
        self._stepping(self.fleet.step, dt_s)

    def _stepping(self, call, dt_s: float) -> None:
        """``call(dt_s)``, a worker process's death (only a fleet split over processes has
        them) turned into this run's error."""
        try:
            call(dt_s)
        except RuntimeError as exc:
            from fdm.fleet_workers import WorkerDied  # jsbsim is loaded by now

            if isinstance(exc, WorkerDied):
                raise ShoalError(f"{self.source}: {exc}") from None
            raise

    def place(self, ids: np.ndarray, pos: np.ndarray, course_rad: float) -> None:
        self.fleet.park(ids, pos, course_rad)

    def launch(self, ids: np.ndarray) -> None:
        try:
            self.fleet.launch(ids)
        except (RuntimeError, ValueError) as exc:
            raise ShoalError(f"{self.source}: JSBSim could not launch aircraft {list(np.atleast_1d(ids))}: "
                             f"{exc}") from None

    def extra_columns(self, state: FleetState, command: np.ndarray) -> dict[str, np.ndarray]:
        return {"heading": self.fleet.heading_rad(), "z": state.alt_m, "airspeed": state.airspeed_m_s,
                "bank": state.bank_rad, "bank_cmd": np.asarray(command, dtype=float), "lat_deg": state.lat_deg,
                "lon_deg": state.lon_deg}

    def close(self) -> None:
        self.fleet.close()


#: ``--workers auto`` flies one process below this many aircraft-seconds (aircraft times
#: simulated seconds): a worker's start-up (a fresh interpreter importing numpy, numba
#: and JSBSim) costs about 0.6 s of wall clock, which the split of JSBSim's stepping pays
#: back from roughly 1,500 aircraft-seconds on this project's 2-core test machine (10 to
#: 20 aircraft for 60 s: 1.2-2.3 s on two workers against 0.8-1.6 s on one; 50 aircraft
#: for 360 s: 17-19 s against 24-26 s, measured 2026-12-17 under a load average of 1.7);
#: twice that, so that auto never costs time where it cannot gain much
AUTO_WORKERS_MIN_AIRCRAFT_S = 3000.0
#: and gives each worker at least this many aircraft: a lockstep round costs some 30 us
#: per worker (60 us with two, measured), against about 1.3 ms of JSBSim stepping a tick
#: for 10 aircraft, so more workers than N / 10 would spend more on the round than they
#: save (a reasoned bound: this project's test machine has 2 cores, where it never binds
#: above 20 aircraft)
AUTO_AIRCRAFT_PER_WORKER = 10


def auto_workers(sc: Scenario, mavlink: bool, cores: int | None = None) -> int:
    """What ``--workers auto`` (the CLI's default) picks for this run: one worker per core
    (``cores``, default the cores this process may run on), at most one per
    :data:`AUTO_AIRCRAFT_PER_WORKER` aircraft, for
    a JSBSim batch run without MAVLink in the loop of at least
    :data:`AUTO_WORKERS_MIN_AIRCRAFT_S`; one process otherwise (the unicycle backend,
    MAVLink in the loop and SITL run in one; a short run would spend longer starting
    workers than they save). The logs are the same whatever it picks."""
    if sc.backend is not Backend.JSBSIM or mavlink or sc.mode is Mode.SITL:
        return 1
    n = sc.n
    if n * sc.duration_s < AUTO_WORKERS_MIN_AIRCRAFT_S:
        return 1
    if cores is None:
        from fdm.fleet_workers import default_workers

        cores = default_workers()
    return max(1, min(int(cores), n // AUTO_AIRCRAFT_PER_WORKER))


def make_fleet(sc: Scenario, spec: SwarmSpec, pos0: np.ndarray, course0_rad: np.ndarray,
               parked: np.ndarray | None = None, workers: int = 1):
    """An adapter around the scenario's backend, with robots at pos0 (N, 2), flying courses course0_rad (N,).

    ``parked`` (N,) bool marks aircraft that wait on a mother ship (JSBSim: not created
    until launched). ``workers`` > 1: the JSBSim aircraft fly in that many worker
    processes (fdm.fleet_workers; the same logs, bit for bit); other backends refuse it."""
    if workers < 1:
        raise ShoalError(f"workers must be at least 1, got {workers}")
    if workers > 1 and sc.backend is not Backend.JSBSIM:
        raise ShoalError(f"{sc.source}: {workers} workers: worker processes fly JSBSim aircraft; "
                         f"backend {sc.backend.value!r} runs in one process (drop --workers)")
    if sc.backend is Backend.UNICYCLE:
        return UnicycleAdapter(UnicycleFleet(pos0, course0_rad, spec.airspeed_m_s))
    if sc.backend is Backend.JSBSIM:
        from fdm.jsbsim_fleet import JsbsimFleet, Turbulence  # jsbsim is imported only when used

        ac = sc.aircraft
        if ac is None:
            raise ShoalError(f"{sc.source}: backend 'jsbsim' needs the [aircraft] options "
                             f"(scenario.parse supplies the defaults)")
        turb = (None if ac.turbulence is None else
                Turbulence(ac.turbulence.windspeed_20ft_m_s, ac.turbulence.severity, ac.turbulence.seed))
        try:
            if workers > 1:
                from fdm.fleet_workers import WorkerFleet

                fleet_cls = functools.partial(WorkerFleet, workers=workers)
            else:
                fleet_cls = JsbsimFleet
            fleet = fleet_cls(ac.origin_lat_deg, ac.origin_lon_deg, pos0, course0_rad, spec.airspeed_m_s,
                                ac.altitude_m, bank_limit_rad=ac.bank_limit_rad,
                                fdm_rate_hz=ac.fdm_rate_hz, wind_enu_m_s=ac.wind_enu_m_s,
                                turbulence=turb, origin_h_m=ac.origin_h_m,
                                controller_rate_hz=ac.controller_rate_hz, parked=parked)
        except (RuntimeError, ValueError) as exc:
            raise ShoalError(f"{sc.source}: JSBSim could not start the fleet: {exc}") from None
        return JsbsimAdapter(fleet, spec.airspeed_m_s, ac.bank_cmd_limit_rad, ac.wind_enu_m_s, sc.source)
    raise ShoalError(f"{sc.source}: backend {sc.backend.value!r} is not available in this build")


__all__ = ["Fleet", "JsbsimAdapter", "UnicycleAdapter", "make_fleet"]
