"""JSBSim throughput floors for the benchmarks and the tests, and a fixed-setpoint autopilot.

:func:`bare_step_throughput`: the same trimmed model stepped with ``run()`` alone;
:func:`controlled_step_throughput`: :class:`fdm.jsbsim_fleet.JsbsimFleet` with its autopilot;
:func:`engage_fixed_autopilot`: the model's autopilot on fixed setpoints, nothing in Python
per step (benchmarks/bench_jsbsim.py). Not part of the installed packages (tools/__init__.py).
"""

from __future__ import annotations

import math
import time

import numpy as np

from fdm.flight_controller import ControllerGains, FlightController
from fdm.jsbsim_fleet import JsbsimFleet, make_trimmed_fdm
from fdm.kernels import FT_TO_M


def engage_fixed_autopilot(fdm, airspeed_m_s: float, bank_rad: float = 0.0, every: int = 1,
                           gains: ControllerGains | None = None) -> None:
    """Engage the model's autopilot system on a trimmed ``fdm`` with fixed setpoints
    (bank ``bank_rad``, the current altitude, ``airspeed_m_s``), its loops every
    ``every``-th FDM step, and let go of the Python side: afterwards ``run()`` alone flies
    the aircraft, as in :meth:`JsbsimFleet.step`."""
    ctrl = FlightController(fdm, airspeed_m_s, fdm["position/h-sl-ft"] * FT_TO_M, gains=gains, every=every)
    ctrl.bank_cmd_rad = bank_rad


def bare_step_throughput(n_aircraft: int = 10, seconds: float = 5.0, fdm_rate_hz: float = 120.0,
                         autopilot_every: int | None = 1) -> float:
    """Aircraft-FDM-steps per second of bare JSBSim: the same trimmed model, ``run()`` only.

    The model's autopilot system runs inside ``run()`` with fixed setpoints (level at
    22 m/s) every ``autopilot_every``-th step (None: left disengaged). No property
    reads or writes, no Python per step: the floor any runner built on this model and
    JSBSim's Python binding pays.  Set-up (loading and trimming) is not timed.
    """
    fdms = [
        make_trimmed_fdm(47.0, 8.0, 100.0, 0.0, 22.0, fdm_rate_hz=fdm_rate_hz)
        for _ in range(n_aircraft)
    ]
    if autopilot_every is not None:
        for f in fdms:
            engage_fixed_autopilot(f, 22.0, every=autopilot_every)
    runs = [f.run for f in fdms]
    n_steps = int(round(seconds * fdm_rate_hz))
    rng = range(n_steps)
    t0 = time.perf_counter()
    for run in runs:
        for _ in rng:
            run()
    wall = time.perf_counter() - t0
    return n_aircraft * n_steps / wall


def controlled_step_throughput(n_aircraft: int = 10, seconds: float = 5.0, fdm_rate_hz: float = 120.0) -> float:
    """Aircraft-FDM-steps per second of :class:`JsbsimFleet` (autopilot every FDM step)."""
    pos = np.stack((np.arange(n_aircraft) * 100.0, np.zeros(n_aircraft)), axis=-1)
    with JsbsimFleet(47.0, 8.0, pos, 0.0, 22.0, 100.0, fdm_rate_hz=fdm_rate_hz) as fleet:
        fleet.command(np.full(n_aircraft, math.radians(20.0)))
        for _ in range(int(round(seconds * 10))):
            fleet.step(0.1)
        return fleet.throughput_aircraft_steps_per_s
