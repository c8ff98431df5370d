"""What a fixed-wing scenario's safety rests on: the assumptions, and the margins computed for them.

``shoal check`` prints :func:`format_report`; ``shoal.analysis`` counts, from a run's log,
the ticks where an assumption was void (infeasible combined constraint, neighbour state
older than the age the stale measures cover). The margins are guidance.margins' formula
on figures taken from the scenario and measured on the airframe (fdm.roll_response):

* design correction: a bank step 0 -> half the command limit at the slowest airspeed.
  The scenario's ``r_margin_m`` must cover this margin, else ``shoal check`` warns;
* full reversal: -limit -> +limit at the slowest airspeed, the worst the roll loop does.
  Printed for reference: the lead and the adaptive radius's early start are what keep
  the rare reversal while closing at full speed safe, not the margin (docs/fixed_wing.md).

It also places the scenario on the measured envelope (shoal/envelope.json, written by
sweeps/envelope_report.py from held-out sweeps; docs/envelope.md) and warns where held-out
swarms at a condition no more disturbed than the scenario's had violations.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from guidance.margins import Margin, closing_speed, radius_margin, relative_gust_bound, stale_age_bound
from shoal.errors import ShoalError
from shoal.scenario import Scenario

ENVELOPE_FILE = Path(__file__).with_name("envelope.json")
# the measured envelope's axes (sweeps/envelope_report.py writes them): how far a condition
# departs from still air, perfect comms; name, unit and scale for the messages
ENVELOPE_AXES = {"wind_m_s": ("mean wind", "m/s", 1.0), "turbulence_w20_m_s": ("turbulence W20", "m/s", 1.0),
                 "delay_s": ("delay", "s", 1.0), "loss_p": ("loss", "%", 100.0)}
MIN_COVER_SWARMS = 20  # a clean point flown on fewer swarms covers nothing


@dataclass(frozen=True)
class Assessment:
    """The figures and warnings of one scenario (SI)."""

    v_min_m_s: float
    v_max_m_s: float
    design_bank_rad: float
    design_delay_s: float
    reversal_delay_s: float
    design: Margin
    reversal: Margin
    configured_margin_m: dict  # group -> r_margin_m
    wind_m_s: float
    gust_rel_m_s: float
    comm_delay_s: float  # worst fixed + jitter delay of the scenario's faults
    stale_on: bool
    age_bound_s: float | None  # the age the stale widening covers (None: measures off)
    warnings: list = field(default_factory=list)
    disturbance: dict = field(default_factory=dict)  # this scenario on the measured envelope's axes
    envelope_source: str | None = None  # what the measured envelope is (None: no envelope file)


#: what a roll-response measurement depends on besides its arguments (shoal.cache)
ROLL_RESPONSE_FILES = ("fdm/*.py", "guidance/*.py", "aircraft/models/**/*")  # guidance: units, bank, wind
ROLL_RESPONSE_DISTS = ("jsbsim", "numba", "numpy")


def roll_delay_s(airspeed_m_s: float, bank_from_rad: float, bank_to_rad: float, **rates) -> float:
    """T_d (s) of fdm.roll_response.measure_step, remembered between commands (shoal.cache):
    ``shoal check`` starts neither JSBSim nor numba for an airframe and speed it has measured."""
    from shoal.cache import exact, remember

    def measure() -> dict:
        from fdm.roll_response import measure_step

        return {"delay_s": measure_step(airspeed_m_s, bank_from_rad, bank_to_rad, **rates).delay_s}

    question = {"airspeed_m_s": exact(airspeed_m_s), "bank_from_rad": exact(bank_from_rad),
                "bank_to_rad": exact(bank_to_rad), **{k: exact(v) for k, v in rates.items()}}
    return remember("roll_step", question, ROLL_RESPONSE_FILES, ROLL_RESPONSE_DISTS, measure)["delay_s"]


def assess(sc: Scenario) -> Assessment | None:
    """The assessment of a JSBSim scenario (None for the kinematic backend: the seed's
    theorem applies as published there, up to the turn-rate limit)."""
    ac = sc.aircraft
    if ac is None:
        return None
    speeds = [v for g in sc.groups for v in g.speeds]
    v_min, v_max = float(min(speeds)), float(max(speeds))
    wind = math.hypot(ac.wind_enu_m_s[0], ac.wind_enu_m_s[1])
    # closing speed of two aircraft on the same orbit: the fastest behind the slowest of one
    # sense, on a ground track with all of the wind across it (guidance.margins.closing_speed)
    v_close = 0.0
    for sense in {g.direction for g in sc.groups}:
        same = [v for g in sc.groups if g.direction == sense for v in g.speeds]
        v_close = max(v_close, closing_speed(float(min(same)), float(max(same)), wind))
    lim = ac.bank_cmd_limit_rad
    design_bank = 0.5 * lim
    rates = dict(fdm_rate_hz=ac.fdm_rate_hz, controller_rate_hz=ac.controller_rate_hz,
                 bank_limit_rad=ac.bank_limit_rad, altitude_m=ac.altitude_m, origin_lat_deg=ac.origin_lat_deg,
                 origin_lon_deg=ac.origin_lon_deg, origin_h_m=ac.origin_h_m)
    try:
        t_design = roll_delay_s(v_min, 0.0, design_bank, **rates)
        t_rev = roll_delay_s(v_min, -lim, lim, **rates)
    except (RuntimeError, ValueError) as exc:
        raise ShoalError(f"{sc.source}: could not measure the airframe's roll response at {v_min:g} m/s "
                         f"on JSBSim: {exc}") from None
    gust = 0.0
    if ac.turbulence is not None:
        gust = relative_gust_bound(ac.turbulence.windspeed_20ft_m_s, ac.altitude_m)
    stale_on = sc.stale is not None and sc.stale.enabled
    comm = sc.faults.max_delay_s if sc.faults is not None else 0.0
    tau_c = 0.0 if stale_on else comm
    lead = sc.guidance.lead_s
    design = radius_margin(v_close, t_design, sc.dt_s, lead, tau_c, gust)
    reversal = radius_margin(v_close, t_rev, sc.dt_s, lead, tau_c, gust)
    configured = {g.name: ac.margin_for(g.name) for g in sc.groups}
    age_bound = age_bound_s(sc)
    warnings = []
    if age_bound is not None:
        if comm > age_bound:
            warnings.append(f"the neighbour-state delay ({comm:g} s) exceeds the {age_bound:.2f} s the stale "
                            f"measures' widened radius covers (margin_cap_r x r): the guarantee is void "
                            f"for every pair")
    elif comm > 0.0:
        warnings.append(f"a {comm:g} s neighbour-state delay with the stale measures off: the margin "
                        f"must also cover it ([stale] enabled = true predicts it away)")
    for name, have in configured.items():
        if have + 1e-9 < design.total_m:
            warnings.append(f"group {name!r}: r_margin_m = {have:g} m is below the computed design margin "
                            f"{design.total_m:.1f} m")
    names = {g.name: g for g in sc.groups}
    for g in sc.groups:
        for other, rel in g.avoid.items():
            if names[other].direction != g.direction and rel.value != "ignore":
                warnings.append(f"group {g.name!r} avoids {other!r}, which orbits the other way: head-on "
                                f"encounters close at up to {max(g.speeds) + max(names[other].speeds):.1f} m/s, "
                                f"which the margin does not bound (docs/fixed_wing.md, item 5)")
    turb_w20 = ac.turbulence.windspeed_20ft_m_s if ac.turbulence is not None else 0.0
    disturbance = {"wind_m_s": wind, "turbulence_w20_m_s": turb_w20, "delay_s": comm,
                   "loss_p": sc.faults.link_loss_p if sc.faults is not None else 0.0}
    env = load_envelope()
    if env is not None:
        setup = {"n_aircraft": sc.n,
                 "vertical_layer_m": ac.vertical.layer_m if ac.vertical is not None else None}
        warnings += envelope_warnings(disturbance, env, setup)
    if wind + gust / math.sqrt(2.0) >= v_min:
        warnings.append(f"mean wind {wind:.1f} m/s plus gusts reaches the slowest airspeed {v_min:g} m/s: "
                        f"an aircraft can be blown backwards and the heading-rate conversion breaks down")
    return Assessment(v_min, v_max, design_bank, t_design, t_rev, design, reversal, configured, wind, gust,
                      comm, stale_on, age_bound, warnings, disturbance,
                      None if env is None else f"{env['scenario']}, {len(env['points'])} conditions, {env['date']}")


def load_envelope(path: Path = ENVELOPE_FILE) -> dict | None:
    """The measured envelope written by sweeps/envelope_report.py (None if there is none),
    checked: every point has finite, non-negative axes and at least one swarm."""
    try:
        env = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        raise ShoalError(f"{path}: the measured envelope cannot be read ({exc}); rerun sweeps/envelope_report.py") \
            from None
    if not isinstance(env, dict) or not isinstance(env.get("points"), list):
        raise ShoalError(f"{path}: not an envelope file (no 'points' list); rerun sweeps/envelope_report.py")

    def bad(what: str):
        return ShoalError(f"{path}: {what}; rerun sweeps/envelope_report.py")

    if env.get("axes") != list(ENVELOPE_AXES):
        raise bad(f"axes {env.get('axes')!r}, expected {list(ENVELOPE_AXES)}")
    for key in ("r_m", "scenario", "date", "settings"):
        if key not in env:
            raise bad(f"no {key!r}")
    for k, p in enumerate(env["points"]):
        try:
            vals = [float(p[a]) for a in ENVELOPE_AXES] + [float(p["min_separation_m"])]
            counts = [p["swarms"], p["with_violation"], p["pair_ticks"]]
        except (KeyError, TypeError, ValueError) as exc:
            raise bad(f"point {k} is incomplete ({exc!r})") from None
        if not all(math.isfinite(v) and v >= 0 for v in vals) or not all(
                isinstance(c, int) and c >= 0 for c in counts) or counts[0] < 1 or counts[1] > counts[0]:
            raise bad(f"point {k} has an invalid value: {p}")
    return env


def _describe(point: dict) -> str:
    parts = [f"{name} {point[k] * scale:g} {unit}" for k, (name, unit, scale) in ENVELOPE_AXES.items() if point[k] > 0]
    return ", ".join(parts) or "still air, perfect comms"


def envelope_warnings(disturbance: dict, env: dict, settings: dict | None = None) -> list[str]:
    """Warnings for a scenario on the measured envelope's axes (wind, turbulence, delay, loss).

    More disturbance is taken as never safer: a measured condition the scenario meets or
    exceeds on every axis, and at which held-out swarms had a violation, is cited (the worst
    such by rate); if no clean measured condition flown on at least MIN_COVER_SWARMS swarms
    is at least as disturbed on every axis, the scenario lies outside what was measured.
    ``settings`` (n_aircraft, vertical_layer_m) are compared with the envelope's: a scenario
    with more aircraft, or without the vertical layer the envelope was flown with, is not
    covered by its clean points either."""
    axes = list(ENVELOPE_AXES)
    tol = 1e-9
    out = []
    same_setup = True
    have = env.get("settings") or {}
    if settings is not None:
        if settings.get("n_aircraft", 0) > have.get("n_aircraft", math.inf):
            same_setup = False
            out.append(f"measured envelope (docs/envelope.md): flown with {have['n_aircraft']} aircraft, this "
                       f"scenario has {settings['n_aircraft']}: its clean figures do not cover it")
        if have.get("vertical_layer_m") is not None and settings.get("vertical_layer_m") is None:
            same_setup = False
            out.append(f"measured envelope (docs/envelope.md): flown with the vertical layer on "
                       f"([aircraft.vertical] layer_m = {have['vertical_layer_m']:g}); this scenario has it "
                       f"off, so its clean figures do not cover it")
    covered = [p for p in env["points"] if all(disturbance[a] >= p[a] - tol for a in axes)]
    failing = [p for p in covered if p["with_violation"] > 0]
    if failing:
        p = max(failing, key=lambda q: q["with_violation"] / q["swarms"])
        out.append(f"measured envelope (docs/envelope.md): at {_describe(p)}, {p['with_violation']} of "
                   f"{p['swarms']} held-out fixed-wing mother-ship swarms had a pair closer than r "
                   f"(worst {p['min_separation_m']:.2f} m for r = {env['r_m']:g} m); this scenario "
                   f"({_describe(disturbance)}) is at least as disturbed: collisions are to be expected")
    elif same_setup and not any(p["with_violation"] == 0 and p["swarms"] >= MIN_COVER_SWARMS
                                and all(p[a] >= disturbance[a] - tol for a in axes) for p in env["points"]):
        out.append(f"measured envelope (docs/envelope.md): no clean measured condition covers this "
                   f"scenario ({_describe(disturbance)}); its safety is not measured")
    return out


def age_bound_s(sc: Scenario) -> float | None:
    """The neighbour-state age the stale measures' widened radius covers (None: no bound,
    the measures or their margin being off, or a kinematic scenario without a bank limit)."""
    if sc.aircraft is None or sc.stale is None or not (sc.stale.enabled and sc.stale.margin):
        return None
    if sc.stale.predict != "constant_turn":  # the bound is derived for the constant-turn prediction only
        return None
    ac = sc.aircraft
    v_min = min(min(g.speeds) for g in sc.groups)
    wind = math.hypot(ac.wind_enu_m_s[0], ac.wind_enu_m_s[1])
    # the cap in force is margin_cap_r x r_c3bf (r plus the margin); the bound takes the smallest
    # declared r instead, a smaller cap and so a shorter age it covers: conservative
    return stale_age_bound(sc.stale.margin_cap_r * min(g.r for g in sc.groups), ac.bank_cmd_limit_rad,
                           (v_min + wind) / v_min)


def format_report(a: Assessment) -> str:
    """The assumptions and margins, for ``shoal check``."""
    d, rv = a.design, a.reversal
    lines = [
        "safety rests on (docs/fixed_wing.md, 'What the guarantee assumes'):",
        f"  airspeeds {a.v_min_m_s:.1f}-{a.v_max_m_s:.1f} m/s: same-orbit closing speed up to "
        f"{d.v_close_m_s:.1f} m/s",
        f"  roll response measured on JSBSim at {a.v_min_m_s:.1f} m/s: T_d = {a.design_delay_s:.2f} s for "
        f"0 -> {math.degrees(a.design_bank_rad):.1f} deg, {a.reversal_delay_s:.2f} s for a full reversal",
        f"  guidance hold {d.hold_s:g} s, look-ahead {d.lead_s:g} s, uncompensated comms delay {d.comm_delay_s:g} s",
        f"  mean wind {a.wind_m_s:.1f} m/s (known to the guidance), relative gusts up to {a.gust_rel_m_s:.2f} m/s",
        f"  design margin  = {d.v_close_m_s:.1f} m/s x {d.lag_s:.2f} s + {d.gust_rel_m_s:.2f} m/s x "
        f"{d.roll_delay_s + d.hold_s:.2f} s = {d.total_m:.1f} m",
        f"  reversal margin = {rv.v_close_m_s:.1f} m/s x {rv.lag_s:.2f} s + {rv.gust_rel_m_s:.2f} m/s x "
        f"{rv.roll_delay_s + rv.hold_s:.2f} s = {rv.total_m:.1f} m (not required; reference)",
        "  configured r_margin_m: " + ", ".join(f"{g} {m:g} m" for g, m in a.configured_margin_m.items()),
    ]
    if a.stale_on:
        lines.append(f"  neighbour delay {a.comm_delay_s:g} s, stale measures on"
                     + (f": ages up to {a.age_bound_s:.2f} s covered" if a.age_bound_s is not None else ""))
    if a.envelope_source is not None:
        lines.append(f"  measured envelope: {a.envelope_source}; this scenario: {_describe(a.disturbance)}")
    lines.append("  a run's summary counts the robot-ticks where the combined constraint was infeasible "
                 "under the turn-rate limit (infeasible_robot_ticks) and where a neighbour state was older "
                 "than that bound (stale_beyond_bound_robot_ticks)")
    for w in a.warnings:
        lines.append(f"warning: {w}")
    return "\n".join(lines)
