"""The fixed-wing sections of a scenario file: ``[aircraft]`` (with ``[aircraft.turbulence]``
and ``[aircraft.vertical]``) and ``[launch]``, read into frozen dataclasses by the schema
engine (:mod:`shoal.schema`); :func:`shoal.scenario.parse` calls :func:`parse_aircraft`
and :func:`parse_launch`.

Each aircraft flies its group's speed as its constant true airspeed (the "speeds" of the
group), at one common altitude, turned only by bank angle; the guidance rate is 1 / dt_s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from guidance.vertical import VerticalSpec
from shoal.errors import ScenarioError, quote
from shoal.modes import Backend
from shoal.schema import MAX_ROBOTS, MAX_SEED, Key, Section, positive

if TYPE_CHECKING:
    from shoal.scenario import GroupSpec

# --------------------------------------------------------------------------- [aircraft]

# shoal_uav's trimmable airspeeds, 1 g (aircraft/models/README.md, "Trim")
AIRFRAME_AIRSPEED_MIN_M_S = 9.5
AIRFRAME_AIRSPEED_MAX_M_S = 40.0

TURBULENCE_KEYS = {
    "windspeed_20ft_m_s": Key("float", default=5.0, lo=0.0, hi=40.0, unit="m/s",
                              doc="MIL-F-8785C wind speed 20 ft above ground (sets the intensity)"),
    "severity": Key("int", default=3, lo=0, hi=7, doc="JSBSim probability-of-exceedance index; 0 = off"),
    "seed": Key("int", default=1, lo=0, hi=MAX_SEED - MAX_ROBOTS, doc="random seed; aircraft i uses seed + i"),
}

VERTICAL_KEYS = {
    "layer_m": positive("m", required=True, doc="altitude layer spacing; must exceed every group's r"),
    "lookahead_s": Key("float", default=6.0, lo=0.0, lo_open=True, hi=60.0, unit="s",
                       doc="closest-approach horizon of the trigger"),
    "hold_s": Key("float", default=30.0, lo=0.0, lo_open=True, hi=600.0, unit="s",
                  doc="a resolution is held at least this long"),
}

AIRCRAFT_KEYS = {
    "altitude_m": positive("m", default=100.0, doc="common altitude above the origin"),
    "bank_limit_deg": Key("float", default=None, lo=0.0, lo_open=True, hi=70.0, unit="deg",
                          doc="bank limit (give this or bank_limit_rad; default 45 deg)"),
    "bank_limit_rad": Key("float", default=None, lo=0.0, lo_open=True, hi=math.radians(70.0),
                          unit="rad", doc="bank limit (give this or bank_limit_deg)"),
    "bank_cmd_margin_deg": Key("float", default=2.0, lo=0.0, hi=20.0, unit="deg",
                               doc="guidance commands at most bank_limit - this, so that the roll "
                                    "loop's overshoot stays inside the limit"),
    "fdm_rate_hz": Key("float", default=120.0, lo=10.0, hi=2000.0, unit="Hz", doc="JSBSim rate"),
    "controller_rate_hz": Key("float", default=40.0, lo=1.0, hi=2000.0, unit="Hz",
                              doc="autopilot loop rate; fdm_rate_hz must be a whole multiple"),
    "wind_enu_m_s": Key("floats", default=(0.0, 0.0, 0.0), unit="m/s",
                        doc="constant wind [east, north, up] (the direction it blows towards)"),
    "turbulence": Key("table", default=None, doc="[aircraft.turbulence]: MIL-spec turbulence"),
    "origin_lat_deg": Key("float", default=47.0, lo=-89.0, hi=89.0, unit="deg",
                          doc="geodetic latitude of the ENU origin"),
    "origin_lon_deg": Key("float", default=8.0, lo=-180.0, hi=180.0, unit="deg"),
    "origin_h_m": Key("float", default=0.0, lo=-400.0, hi=8000.0, unit="m",
                      doc="height of the origin (and the terrain) above mean sea level"),
    "r_margin_m": Key("float", default=0.0, lo=0.0, unit="m",
                      doc="the C3BF uses r + r_margin_m; safety is judged against r"),
    "group_r_margin_m": Key("table", default=None, unit="m",
                            doc="{group = margin}: a group's own r_margin_m (e.g. one that treats "
                                 "moving aircraft as static obstacles needs more)"),
    "vertical": Key("table", default=None,
                    doc="[aircraft.vertical]: last-resort vertical separation (guidance.vertical); "
                         "safety is then judged on 3D distance"),
    "turn_gain": Key("float", default=1.0, lo=0.3, hi=1.5,
                     doc="achieved course rate / g tan(bank) / V of the autopilot flown: 1 for "
                          "shoal's own vehicle, 0.745 measured on ArduPlane SITL's plane model "
                          "(../shared/ardupilot/README.md); sets the turn-rate limit and the first "
                          "bank conversion of `shoal fly`, which then measures it in flight"),
}


@dataclass(frozen=True)
class TurbulenceSpec:
    windspeed_20ft_m_s: float
    severity: int
    seed: int


@dataclass(frozen=True)
class AircraftSpec:
    """Fixed-wing options (backend 'jsbsim'); SI units and radians."""

    altitude_m: float = 100.0
    bank_limit_rad: float = math.radians(45.0)  # never to be exceeded (judged from the log)
    bank_cmd_limit_rad: float = math.radians(43.0)  # what the guidance may command
    fdm_rate_hz: float = 120.0
    controller_rate_hz: float = 40.0
    wind_enu_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    turbulence: TurbulenceSpec | None = None
    origin_lat_deg: float = 47.0
    origin_lon_deg: float = 8.0
    origin_h_m: float = 0.0
    r_margin_m: float = 0.0
    group_r_margin_m: tuple[tuple[str, float], ...] = ()  # (group name, margin) overrides
    vertical: "VerticalSpec | None" = None  # last-resort vertical separation, off by default
    turn_gain: float = 1.0  # achieved course rate / coordinated-turn rate (ArduPlane SITL: 0.745)

    def margin_for(self, group: str) -> float:
        """The C3BF radius margin of ``group`` (m)."""
        return dict(self.group_r_margin_m).get(group, self.r_margin_m)


def _whole(x: float) -> bool:
    return abs(x - round(x)) < 1e-6 and round(x) >= 1


def parse_aircraft(file: str, table, backend: Backend, dt_s: float,
                    groups: tuple[GroupSpec, ...]) -> AircraftSpec | None:
    if backend is not Backend.JSBSIM:
        if table is not None:
            raise ScenarioError(f"{file}: [aircraft] applies only to backend = 'jsbsim' "
                                f"(this scenario's backend is {backend.value!r})")
        return None
    s = Section(file, "aircraft", {} if table is None else table, AIRCRAFT_KEYS)
    vals = s.values()
    deg, rad = vals.pop("bank_limit_deg"), vals.pop("bank_limit_rad")
    if deg is not None and rad is not None:
        s.fail("bank_limit_rad", "give bank_limit_deg or bank_limit_rad, not both")
    bank_limit_rad = math.radians(deg) if deg is not None else rad if rad is not None else math.radians(45.0)
    bank_cmd_limit_rad = bank_limit_rad - math.radians(vals.pop("bank_cmd_margin_deg"))
    if bank_cmd_limit_rad < math.radians(5.0):
        s.fail("bank_cmd_margin_deg", f"leaves a bank command limit of {math.degrees(bank_cmd_limit_rad):.3g} "
                                      f"deg; at least 5 deg are needed to turn")
    fdm_hz, ctrl_hz = vals["fdm_rate_hz"], vals["controller_rate_hz"]
    if not _whole(fdm_hz / ctrl_hz):
        s.fail("controller_rate_hz", f"fdm_rate_hz ({fdm_hz:g} Hz) must be a whole multiple of it, "
                                     f"got {ctrl_hz:g} Hz")
    if not _whole(dt_s * fdm_hz):
        s.fail("fdm_rate_hz", f"the guidance step dt_s = {dt_s:g} s must be a whole number of FDM "
                              f"steps (1 / {fdm_hz:g} Hz)")
    wind = vals["wind_enu_m_s"]
    if len(wind) != 3:
        s.fail("wind_enu_m_s", f"expected [east, north, up] (3 numbers), got {len(wind)}")
    v_min = min(min(g.speeds) for g in groups)
    if math.hypot(wind[0], wind[1]) >= v_min:
        s.fail("wind_enu_m_s", f"horizontal wind {math.hypot(wind[0], wind[1]):.3g} m/s is not below the "
                               f"slowest airspeed ({v_min:g} m/s): that aircraft could not fly every course")
    # the 1 g stall speed rises by 1 / sqrt(cos(bank)) in a level turn
    v_stall = AIRFRAME_AIRSPEED_MIN_M_S / math.sqrt(math.cos(bank_limit_rad))
    for gi, g in enumerate(groups):
        lo, hi = min(g.speeds), max(g.speeds)
        if hi > AIRFRAME_AIRSPEED_MAX_M_S or lo < v_stall:
            raise ScenarioError(
                f"{file}: [group[{gi}].speeds] airspeeds {lo:g}..{hi:g} m/s outside what shoal_uav "
                f"flies at this bank limit: {v_stall:.3g} m/s (stall in a {math.degrees(bank_limit_rad):g} "
                f"deg turn) to {AIRFRAME_AIRSPEED_MAX_M_S:g} m/s")
    names = [g.name for g in groups]
    margins = []
    for name, m in (vals["group_r_margin_m"] or {}).items():
        if name not in names:
            s.fail(f"group_r_margin_m.{name}", f"no group named {quote(name)}; groups are {names}")
        if isinstance(m, bool) or not isinstance(m, (int, float)) or not (0.0 <= m < math.inf):
            s.fail(f"group_r_margin_m.{name}", f"expected a number >= 0 (m), got {quote(m)}")
        margins.append((name, float(m)))
    turb = None
    if vals["turbulence"] is not None:
        ts = Section(file, "aircraft.turbulence", vals["turbulence"], TURBULENCE_KEYS)
        turb = TurbulenceSpec(**ts.values())
        if turb.severity == 0:
            turb = None
    vertical = None
    if vals["vertical"] is not None:
        vs = Section(file, "aircraft.vertical", vals["vertical"], VERTICAL_KEYS)
        vv = vs.values()
        r_max = max(g.r for g in groups)
        if vv["layer_m"] <= r_max:
            vs.fail("layer_m", f"must exceed the largest safety radius r = {r_max:g} m (one layer apart "
                               f"must be safe), got {vv['layer_m']:g}")
        if vals["altitude_m"] - vv["layer_m"] < 20.0:
            vs.fail("layer_m", f"the lower layer would fly {vals['altitude_m'] - vv['layer_m']:g} m above the "
                               f"origin; keep at least 20 m (raise altitude_m)")
        vertical = VerticalSpec(**vv)
    return AircraftSpec(altitude_m=vals["altitude_m"], bank_limit_rad=bank_limit_rad,
                        bank_cmd_limit_rad=bank_cmd_limit_rad,
                        fdm_rate_hz=fdm_hz, controller_rate_hz=ctrl_hz,
                        wind_enu_m_s=(float(wind[0]), float(wind[1]), float(wind[2])),
                        turbulence=turb, origin_lat_deg=vals["origin_lat_deg"],
                        origin_lon_deg=vals["origin_lon_deg"], origin_h_m=vals["origin_h_m"],
                        r_margin_m=vals["r_margin_m"], group_r_margin_m=tuple(margins), vertical=vertical,
                        turn_gain=vals["turn_gain"])



# --------------------------------------------------------------------------- [launch]

HOME_LAYOUTS = ("line", "circle")

LAUNCH_KEYS = {
    "homes": Key("str", default="line", doc="line: homes spaced along a line across the runway "
                 "heading; circle: homes on a circle about center"),
    "center": Key("vec2", default=(0.0, 0.0), unit="m", doc="ENU centre of the homes"),
    "spacing_m": Key("float", default=40.0, lo=5.0, unit="m",
                     doc="distance between neighbouring homes (line) or along the circle"),
    "heading_deg": Key("float", default=0.0, lo=-360.0, hi=360.0, unit="deg",
                       doc="runway heading, clockwise from north (every aircraft takes off this way)"),
    "interval_s": Key("float", default=20.0, lo=0.0, unit="s",
                      doc="launch queue: aircraft k takes off k x interval_s after the first"),
    "takeoff_alt_m": Key("float", default=50.0, lo=10.0, hi=500.0, unit="m",
                         doc="height the autopilot's TAKEOFF climbs to (ArduPlane TKOFF_ALT)"),
    "join_alt_m": Key("float", default=40.0, lo=5.0, hi=500.0, unit="m",
                      doc="the companion takes control once the aircraft is this high"),
    "park_distance_m": Key("float", default=250.0, lo=0.0, unit="m",
                           doc="each aircraft's guided point (where ArduPlane flies if the companion "
                                "goes silent) lies this far outside the path, spread by aircraft"),
}


@dataclass(frozen=True)
class LaunchSpec:
    """Real aircraft's starts (``[launch]``): homes and a launch queue, the mother ship's
    equivalent for aircraft that take off from the ground (``shoal swarm``)."""

    homes: str = "line"
    center: tuple[float, float] = (0.0, 0.0)
    spacing_m: float = 40.0
    heading_deg: float = 0.0
    interval_s: float = 20.0
    takeoff_alt_m: float = 50.0
    join_alt_m: float = 40.0
    park_distance_m: float = 250.0

    def home_enu(self, n: int) -> np.ndarray:
        """(n, 2) ENU home of every aircraft."""
        k = np.arange(n, dtype=float)
        cx, cy = self.center
        if self.homes == "circle":
            rad = max(self.spacing_m * n / (2.0 * math.pi), self.spacing_m)
            ang = 2.0 * math.pi * k / max(n, 1)
            return np.stack((cx + rad * np.cos(ang), cy + rad * np.sin(ang)), -1)
        hdg = math.radians(self.heading_deg)
        across = np.array([math.cos(hdg), -math.sin(hdg)])  # to the right of the runway heading (ENU)
        off = (k - (n - 1) / 2.0) * self.spacing_m
        return np.stack((cx + off * across[0], cy + off * across[1]), -1)

    def launch_time_s(self, aid: int) -> float:
        return aid * self.interval_s


def parse_launch(file: str, table, aircraft) -> LaunchSpec:
    s = Section(file, "launch", table, LAUNCH_KEYS)
    vals = s.values()
    if vals["homes"] not in HOME_LAYOUTS:
        s.fail("homes", f"expected one of {', '.join(HOME_LAYOUTS)}, got {quote(vals['homes'])}")
    if vals["join_alt_m"] > vals["takeoff_alt_m"]:
        s.fail("join_alt_m", f"must not exceed takeoff_alt_m ({vals['takeoff_alt_m']:g} m): the aircraft "
                             f"would never get there in TAKEOFF, got {vals['join_alt_m']:g}")
    if aircraft is None:
        s.fail(None, "needs a fixed-wing scenario (backend = \"jsbsim\" with [aircraft])")
    vals["center"] = (float(vals["center"][0]), float(vals["center"][1]))
    return LaunchSpec(**vals)
