"""What a scenario will cost before it runs: ticks, log rows, memory and CPU time.

``shoal check`` prints the estimate and ``shoal run`` checks it before anything starts, so a
file that passes validation but would take days or more memory than the machine has is
refused with an error naming the keys that drive the cost, instead of hanging or being
killed part-way.

The estimate (deliberately on the high side; constants measured on the 2-core VM of
docs/bench_batch.md and docs/bench_jsbsim.md, rounded up):

* ticks = duration_s / dt_s (at most :data:`MAX_TICKS`), logged rows = n x (ticks /
  log_every + 1);
* memory = :data:`BASE_BYTES` (interpreter, numpy, numba, JSBSim libraries) + n x the
  per-aircraft cost (a JSBSim instance, or a SITL aircraft with its vehicle, companion
  and Zenoh link) + the logged rows as the summary's analysis holds them (every column
  as float64, twice, for the sort, plus the group name) + one tick's pair blocks;
* CPU = ticks x (per-tick overhead + n x per-agent cost + pairs x per-pair cost), with
  JSBSim's fdm_rate_hz x dt_s FDM steps per aircraft and tick, plus the analysis.

Pairs: all n (n - 1) directed pairs with an infinite sensing range; with a finite one
n x min(n - 1, (n - 1) x 2 R / perimeter) (robots spread along the path).

Available memory: Linux's MemAvailable, and at most the address-space limit
(RLIMIT_AS) less the :data:`VIRTUAL_BASE_BYTES` the libraries reserve when one is set.
"""

from __future__ import annotations

import math
import resource
from dataclasses import dataclass

from shoal.errors import ScenarioError
from shoal.scenario import Backend, Mode, Scenario
from shoal.schema import MAX_ROBOTS

#: at most this many guidance ticks per run (duration_s / dt_s)
MAX_TICKS = 10_000_000
#: at most this many aircraft / robots in one run (sum of the groups' count)
MAX_AIRCRAFT = MAX_ROBOTS
BASE_BYTES = 400e6
VIRTUAL_BASE_BYTES = 2.2e9
PER_ROBOT_BYTES = {Backend.UNICYCLE: 4e3, Backend.JSBSIM: 3e6}
PER_SITL_AIRCRAFT_BYTES = 15e6
PER_SITL_HOST_BYTES = 250e6
PER_PAIR_BYTES = 400.0  # the swarm law's per-pair blocks (terms, flags, indices), one tick
BYTES_PER_LOG_VALUE = 24.0  # float64, read, then sorted copy, then the grid
# CPU seconds
TICK_S = 2e-4
AGENT_S = {Backend.UNICYCLE: 3e-6, Backend.JSBSIM: 1e-4}
FDM_STEP_S = 4e-5
SITL_AGENT_S = 3e-3
SITL_TICK_S = 3e-2
PAIR_S = 1.5e-7
LOG_VALUE_S = 5e-8
SEPARATION_PAIR_S = 1e-8
ORBIT_STEP_S = 1.5e-4
ORBIT_AGENT_S = 2e-6
#: the share of the available memory a run may plan to use
MEMORY_SHARE = 0.8


@dataclass(frozen=True)
class Estimate:
    """The estimated cost of one run."""

    ticks: int
    robots: int
    log_rows: int
    pairs_per_tick: float
    memory_bytes: float
    cpu_s: float
    available_bytes: float

    def describe(self) -> str:
        return (f"{self.ticks:,} ticks x {self.robots:,} robots, {self.log_rows:,} log rows, "
                f"~{self.memory_bytes / 1e6:,.0f} MB of {self.available_bytes / 1e6:,.0f} MB available, "
                f"~{_duration(self.cpu_s)} of CPU")


def _duration(s: float) -> str:
    if s < 120:
        return f"{s:.1f} s"
    if s < 7200:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


def available_bytes() -> float:
    """Memory a run may use: MemAvailable (Linux; else the physical memory), capped by
    RLIMIT_AS less what the libraries reserve, when an address-space limit is set."""
    avail = math.inf
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    avail = float(line.split()[1]) * 1024.0
                    break
    except OSError:
        pass
    if not math.isfinite(avail):
        try:
            import os

            avail = float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
        except (ValueError, OSError, AttributeError):
            avail = 8e9
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        avail = min(avail, max(0.0, float(soft) - VIRTUAL_BASE_BYTES + BASE_BYTES))
    return avail


def _columns(sc: Scenario) -> int:
    cols = 13
    if sc.backend is Backend.JSBSIM:
        cols += 6 + 2  # fixed-wing columns, MAVLink ones when in the loop
    if sc.exchange:
        cols += 3
    return cols


def estimate(sc: Scenario, hosts: int = 1) -> Estimate:
    """The cost of running ``sc`` (see the module's docstring)."""
    ticks_f = sc.duration_s / sc.dt_s
    ticks = int(min(round(ticks_f), 2**62))
    n = sc.n
    log_rows = n * (ticks // sc.log_every + 1)
    rng = sc.guidance.sensing_range
    if math.isfinite(rng):
        try:
            perimeter = _perimeter(sc)
            share = min(1.0, 2.0 * rng / perimeter) if perimeter > 0 else 1.0
        except (ValueError, ZeroDivisionError, OverflowError):
            share = 1.0
        pairs = n * (n - 1) * share
    else:
        pairs = float(n) * (n - 1)
    cols = _columns(sc)
    sitl = sc.mode is Mode.SITL
    mem = BASE_BYTES + log_rows * (cols * BYTES_PER_LOG_VALUE + 16.0) + pairs * PER_PAIR_BYTES
    # the analysis' separation pass works on chunks of ticks of at most 4e6 pairs
    mem += min(pairs / 2 * 256, 4e6) * 8.0 * 6
    if sitl:
        mem += n * PER_SITL_AIRCRAFT_BYTES + max(1, hosts) * PER_SITL_HOST_BYTES
    else:
        mem += n * PER_ROBOT_BYTES[sc.backend]
    if sitl:
        per_tick = SITL_TICK_S + n * SITL_AGENT_S / max(1, min(hosts, 2))
    else:
        per_tick = TICK_S + n * AGENT_S[sc.backend] + pairs * PAIR_S
    if sc.backend is Backend.JSBSIM and sc.aircraft is not None:
        per_tick += n * sc.aircraft.fdm_rate_hz * sc.dt_s * FDM_STEP_S
    cpu = ticks * per_tick + log_rows * cols * LOG_VALUE_S + (ticks // sc.log_every + 1) * pairs / 2 * SEPARATION_PAIR_S
    # the summary's lone-orbit band (shoal.analysis.lone_orbit_band): at most 5e4 steps
    cpu += min(5e4, _lone_orbit_steps(sc)) * (ORBIT_STEP_S + n * ORBIT_AGENT_S)
    return Estimate(ticks=ticks, robots=n, log_rows=log_rows, pairs_per_tick=pairs, memory_bytes=mem,
                    cpu_s=cpu, available_bytes=available_bytes())


def _lone_orbit_steps(sc: Scenario) -> float:
    try:
        speeds = [v for g in sc.groups for v in g.speeds]
        return 3.0 * _perimeter(sc) / min(speeds) / sc.dt_s
    except (ValueError, ZeroDivisionError, OverflowError):
        return math.inf


def _perimeter(sc: Scenario) -> float:
    p = sc.path
    if p.kind == "circle":
        return 2.0 * math.pi * p.radius
    a, b = p.a, p.b
    # Ramanujan's approximation (an ellipse; a superellipse's is within a few per cent)
    h = ((a - b) / (a + b)) ** 2
    return math.pi * (a + b) * (1.0 + 3.0 * h / (10.0 + math.sqrt(4.0 - 3.0 * h)))


def check(sc: Scenario, *, max_cpu_s: float | None = None, hosts: int = 1) -> Estimate:
    """Refuse (:class:`ScenarioError`, naming the keys) a scenario beyond the bounds:
    more than :data:`MAX_TICKS` ticks or :data:`MAX_AIRCRAFT` robots, an estimated memory
    above :data:`MEMORY_SHARE` of what is available, or (with ``max_cpu_s``) an
    estimated CPU time above it. Returns the estimate."""
    f = sc.source
    ticks_f = sc.duration_s / sc.dt_s
    if not ticks_f <= MAX_TICKS:
        raise ScenarioError(f"{f}: [scenario.duration_s] / [scenario.dt_s] = {sc.duration_s:g} s / {sc.dt_s:g} s "
                            f"= {ticks_f:.3g} ticks: at most {MAX_TICKS:,} ticks per run (a longer step or a "
                            f"shorter run)")
    if sc.n > MAX_AIRCRAFT:
        raise ScenarioError(f"{f}: [group.count] the groups hold {sc.n:,} robots: at most {MAX_AIRCRAFT:,}")
    est = estimate(sc, hosts)
    if est.memory_bytes > MEMORY_SHARE * est.available_bytes:
        raise ScenarioError(f"{f}: [group.count] x [scenario.duration_s] / [scenario.dt_s] / "
                            f"[scenario.log_every] = {est.robots:,} robots x {est.ticks:,} ticks: the run "
                            f"would need about {est.memory_bytes / 1e6:,.0f} MB, more than "
                            f"{MEMORY_SHARE:.0%} of the {est.available_bytes / 1e6:,.0f} MB available "
                            f"(fewer robots, a shorter run, a longer step or a larger log_every)")
    if max_cpu_s is not None and not est.cpu_s <= max_cpu_s:
        raise ScenarioError(f"{f}: [group.count] x [scenario.duration_s] / [scenario.dt_s] = {est.robots:,} "
                            f"robots x {est.ticks:,} ticks: estimated {_duration(est.cpu_s)} of CPU, above "
                            f"the limit of {_duration(max_cpu_s)} (--max-cpu-s)")
    return est
