"""Scenario files: TOML loaded once into frozen, validated dataclasses.

Every key is declared with its type, unit and range. A wrong key, type or range
raises :class:`~shoal.errors.ScenarioError` naming the file, the key path and what
was expected; nothing runs on a bad file. ``docs/scenarios.md`` lists every key.
"""

from __future__ import annotations

import enum
import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path as FsPath
from typing import Any, Callable

import numpy as np

from guidance import Direction, GvfLaw, NeighbourRate, Relation
from guidance.paths import Circle, Ellipse, Path, Superellipse
from guidance.stale import LOST_RULES, PREDICTIONS, StaleSpec
from guidance.vertical import VerticalSpec
from comms import faults as fm
from comms.faults import FaultSpec
from shoal.errors import ScenarioError, quote
from shoal.modes import Backend, Mode  # noqa: F401  (re-exported: shoal.scenario.Mode, .Backend)


class InitKind(enum.Enum):
    EXPLICIT = "explicit"  # positions and headings listed
    LEVEL_SET = "level_set"  # evenly spaced on phi = level, heading along the orbit
    MOTHER_SHIP = "mother_ship"  # launched one by one from a moving ship
    BAND = "band"  # random in a band of level sets, every pair starting in its safe set


class ConstraintLog(enum.Enum):
    NONE = "none"  # no constraints.parquet
    OVERTAKING = "overtaking"  # pairs with j in N_i and Psi < 0
    ALL_NEGATIVE = "all_negative"  # every sensed pair with Psi < 0


# --------------------------------------------------------------------------- schema


@dataclass(frozen=True)
class _Key:
    kind: str  # "float", "int", "str", "bool", "vec2", "floats", "enum", "table"
    required: bool = False
    default: Any = None
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    enum: type[enum.Enum] | None = None
    unit: str = ""
    doc: str = ""

    @property
    def allows_inf(self) -> bool:
        """A number key takes +inf only where it means 'no limit' (its default is inf)."""
        return isinstance(self.default, float) and self.default == math.inf

    def expected(self) -> str:
        if self.kind == "enum":
            return "one of " + ", ".join(repr(e.value) for e in self.enum)
        text = {"float": "a number", "int": "an integer", "str": "a string", "bool": "true or false",
                "vec2": "a list of two numbers", "floats": "a list of numbers",
                "table": "a table", "vec2s": "a list of [x, y] pairs",
                "ints": "a list of integers", "pairs": "a list of [sender, receiver] id pairs",
                "tables": "a table or an array of tables", "list": "a list"}[self.kind]
        if self.lo is not None or self.hi is not None:
            lo = "-inf" if self.lo is None else f"{self.lo:g}"
            hi = "inf" if self.hi is None else f"{self.hi:g}"
            close = ")" if self.hi is None and not (self.kind == "float" and self.allows_inf) else "]"
            text += f" in {'(' if self.lo_open or self.lo is None else '['}{lo}, {hi}{close}"
        elif self.kind == "float":
            text = "a finite number"
        if self.unit:
            text += f" ({self.unit})"
        return text


class _Section:
    """Reads one TOML table against a dict of keys; reports errors with file and key."""

    def __init__(self, file: str, where: str, table: Any, keys: dict[str, _Key]) -> None:
        self.file, self.where, self.keys = file, where, keys
        if not isinstance(table, dict):
            self.fail(None, f"must be a table, got {type(table).__name__}")
        unknown = sorted(set(table) - set(keys))
        if unknown:
            self.fail(unknown[0], f"unknown key; expected one of {', '.join(sorted(keys))}")
        self.table = table

    def fail(self, key: str | None, msg: str):
        path = self.where if key is None else (f"{self.where}.{key}" if self.where else key)
        raise ScenarioError(f"{self.file}: [{path}] {msg}")

    def get(self, key: str) -> Any:
        spec = self.keys[key]
        if key not in self.table:
            if spec.required:
                self.fail(key, f"missing; expected {spec.expected()}")
            return spec.default
        value = self.table[key]
        bad = lambda: self.fail(key, f"expected {spec.expected()}, got {quote(value)}")  # noqa: E731
        k = spec.kind
        if k == "float":
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                bad()
            value = float(value)
            if math.isnan(value) or (math.isinf(value) and not (spec.allows_inf and value > 0)):
                bad()
            self._range(key, spec, value, bad)
        elif k == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                bad()
            self._range(key, spec, value, bad)
        elif k == "str":
            if not isinstance(value, str):
                bad()
        elif k == "bool":
            if not isinstance(value, bool):
                bad()
        elif k == "enum":
            if not isinstance(value, str):
                bad()
            try:
                value = spec.enum(value)
            except ValueError:
                bad()
        elif k == "vec2":
            if not (isinstance(value, list) and len(value) == 2
                    and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                            for x in value)):
                bad()
            value = (float(value[0]), float(value[1]))
        elif k == "floats":
            if not (isinstance(value, list) and value and all(
                    isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                    for x in value)):
                bad()
            value = tuple(float(x) for x in value)
            for x in value:
                self._range(key, spec, x, bad)
        elif k == "vec2s":
            if not (isinstance(value, list) and value and all(
                    isinstance(v, list) and len(v) == 2 and all(
                        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
                        for x in v) for v in value)):
                bad()
            value = tuple((float(v[0]), float(v[1])) for v in value)
        elif k == "table":
            if not isinstance(value, dict):
                bad()
        elif k == "tables":
            if isinstance(value, dict):
                value = [value]
            if not (isinstance(value, list) and all(isinstance(v, dict) for v in value)):
                bad()
        elif k == "ints":
            if not (isinstance(value, list) and value and all(
                    isinstance(x, int) and not isinstance(x, bool) for x in value)):
                bad()
            value = tuple(int(x) for x in value)
            for x in value:
                self._range(key, spec, x, bad)
        elif k == "pairs":
            if not (isinstance(value, list) and value and all(
                    isinstance(v, list) and len(v) == 2 and all(
                        isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in v) for v in value)):
                bad()
            value = tuple((int(v[0]), int(v[1])) for v in value)
        return value

    @staticmethod
    def _range(key, spec: _Key, value, bad: Callable) -> None:
        if spec.lo is not None and (value < spec.lo or (spec.lo_open and value == spec.lo)):
            bad()
        if spec.hi is not None and value > spec.hi:
            bad()


def _pos(unit: str = "", doc: str = "", **kw) -> _Key:
    return _Key("float", lo=0.0, lo_open=True, unit=unit, doc=doc, **kw)


#: bounds of the run's clock: the shortest guidance step and the longest run
MIN_DT_S = 1e-4
MAX_DURATION_S = 1e6
#: the path's sizes (a, b, radius): from a millimetre to 10,000 km, in the path's unit
MIN_LENGTH = 1e-3
MAX_LENGTH = 1e7
#: at most this many robots in a scenario (every group's count summed)
MAX_ROBOTS = 100_000
#: random seeds are 32-bit (numpy's generators)
MAX_SEED = 2**32 - 1

SCENARIO_KEYS = {
    "name": _Key("str", required=True, doc="scenario name, copied into summary.json"),
    "description": _Key("str", default=""),
    "duration_s": _pos("s", required=True, hi=MAX_DURATION_S,
                       doc="with dt_s at most 10,000,000 ticks (shoal.resources, also checked for memory)"),
    "dt_s": _Key("float", required=True, lo=MIN_DT_S, hi=1.0, unit="s",
                 doc="guidance (and unicycle) step"),
    "log_every": _Key("int", default=1, lo=1, doc="log one tick out of this many"),
    "settle_s": _Key("float", default=None, lo=0.0, unit="s",
                     doc="path-error metrics count from here; default half the duration"),
    "final_window_s": _Key("float", default=1.0, lo=0.0, unit="s",
                           doc="'ends within the band' metrics use the last this many seconds"),
    "backend": _Key("enum", default=Backend.UNICYCLE, enum=Backend),
    "mode": _Key("enum", default=Mode.BATCH, enum=Mode),
    "constraint_log": _Key("enum", default=ConstraintLog.OVERTAKING, enum=ConstraintLog),
    "max_path_error": _Key("float", default=None, lo=0.0,
                           doc="documented band |phi| after settling (correct GVF law)"),
    "max_orbit_error": _Key("float", default=None, lo=0.0,
                            doc="documented band around each robot's own lone orbit"),
    "max_path_error_free": _Key("float", default=None, lo=0.0,
                                doc="band |phi| at the end for robots not overtaking then"),
    "max_orbit_error_free": _Key("float", default=None, lo=0.0,
                                 doc="lone-orbit band at the end for robots not overtaking then"),
}

PATH_KEYS = {
    "kind": _Key("str", required=True, doc="ellipse, circle or superellipse"),
    "a": _Key("float", lo=MIN_LENGTH, hi=MAX_LENGTH, unit="L or m"),
    "b": _Key("float", lo=MIN_LENGTH, hi=MAX_LENGTH, unit="L or m"),
    "radius": _Key("float", lo=MIN_LENGTH, hi=MAX_LENGTH, unit="L or m"),
    "n": _Key("float", default=4.0, lo=2.0, doc="superellipse exponent"),
    "center": _Key("vec2", default=(0.0, 0.0), unit="L or m"),
    "rotation_rad": _Key("float", default=0.0, unit="rad, counter-clockwise"),
}

GUIDANCE_KEYS = {
    "ke": _pos(required=True, doc="GVF convergence gain"),
    "kd": _pos(required=True, doc="heading gain"),
    "gvf_law": _Key("enum", default=GvfLaw.CORRECT, enum=GvfLaw),
    "sensing_range": _Key("float", default=math.inf, lo=0.0, lo_open=True, unit="L or m"),
    "lg_guard": _Key("float", default=0.1, lo=0.0, doc="ignore a constraint while |Lg h^i| < this"),
    "neighbour_rate": _Key("enum", default=NeighbourRate.KNOWN, enum=NeighbourRate),
    "max_outward_deg": _Key("float", default=180.0, lo=0.0, lo_open=True, hi=180.0, unit="deg",
                            doc="U-turn guard: no outward C3BF push on a robot already heading more "
                                "than this far outward from the field direction (180: the seed's law)"),
    "verlet_skin": _Key("float", default=None, lo=0.0, unit="L or m",
                        doc="neighbour-list reuse margin; default 0.25 x sensing range"),
    "lead_s": _Key("float", default=0.0, lo=0.0, hi=5.0, unit="s or T",
                   doc="the C3BF acts on the pair's states predicted this far ahead along each robot's "
                       "measured turn (compensates the roll response's delay; 0: the seed's law)"),
    "step_margin": _Key("bool", default=True,
                        doc="kinematic backend: widen the C3BF radius by v_max dt min(omega_max dt, 4), the most one "
                            "held step moves a pair off straight-line motion (guidance.margins.step_margin; "
                            "false: the seed's law)"),
}

SPEED_KEYS = {
    "linspace": _Key("vec2", required=True, doc="[lo, hi] speeds over all robots in group order"),
    "shuffle_seed": _Key("int", default=None, lo=0, hi=MAX_SEED),
    "boost_last": _Key("int", default=0, lo=0, doc="add `boost` to the last this many after shuffling"),
    "boost": _Key("float", default=0.0),
}

GROUP_KEYS = {
    "name": _Key("str", required=True),
    "count": _Key("int", required=True, lo=1, hi=MAX_ROBOTS),
    "direction": _Key("str", default="clockwise", doc="clockwise or counter_clockwise"),
    "r": _pos("L or m", required=True, doc="safety radius"),
    "d": _Key("float", required=True, lo=0.0, hi=1.0, doc="adaptive-radius exponent"),
    "gamma": _pos(required=True, doc="class-K gain in gamma h^3"),
    "omega_max_rad_s": _pos("rad/s", default=math.inf, doc="turn-rate limit"),
    "speeds": _Key("floats", default=None, lo=0.0, lo_open=True, unit="L/T or m/s"),
    "avoid": _Key("table", default=None, doc="{group = 'overtake' | 'static' | 'ignore'}"),
    "init": _Key("table", required=True),
}

INIT_KEYS = {
    "kind": _Key("enum", required=True, enum=InitKind),
    "positions": _Key("vec2s", default=None),
    "headings_rad": _Key("floats", default=None, unit="rad"),
    "level": _Key("float", default=0.0, lo=-0.99, doc="phi level for level_set"),
    "phase_rad": _Key("float", default=0.0, unit="rad"),
    "ship_position": _Key("vec2", default=None),
    "ship_heading_rad": _Key("float", default=None),
    "ship_speed": _pos("L/T or m/s"),
    "clearance_r": _Key("float", default=2.0, lo=0.0, lo_open=True,
                        doc="launch when farther than this many r from every launched robot"),
    "level_min": _Key("float", default=None, lo=-0.99, doc="band: lowest phi level"),
    "level_max": _Key("float", default=None, lo=-0.99, doc="band: highest phi level"),
    "seed": _Key("int", default=0, lo=0, hi=MAX_SEED, doc="band: placement seed"),
    "require_safe_set": _Key("bool", default=True,
                             doc="also wait until h >= 0 with every launched robot, both ways"),
}


# --------------------------------------------------------------------------- model


@dataclass(frozen=True)
class PathSpec:
    kind: str
    a: float | None
    b: float | None
    radius: float | None
    n: float
    center: tuple[float, float]
    rotation_rad: float

    def build(self) -> Path:
        if self.kind == "circle":
            return Circle(self.radius, center=self.center)
        if self.kind == "ellipse":
            return Ellipse(self.a, self.b, center=self.center, rotation=self.rotation_rad)
        return Superellipse(self.a, self.b, self.n, center=self.center, rotation=self.rotation_rad)


@dataclass(frozen=True)
class GuidanceSpec:
    ke: float
    kd: float
    gvf_law: GvfLaw
    sensing_range: float
    lg_guard: float
    neighbour_rate: NeighbourRate
    verlet_skin: float
    max_outward_deg: float = 180.0
    lead_s: float = 0.0
    step_margin: bool = True


@dataclass(frozen=True)
class InitSpec:
    kind: InitKind
    positions: tuple[tuple[float, float], ...] | None = None
    headings_rad: tuple[float, ...] | None = None
    level: float = 0.0
    phase_rad: float = 0.0
    ship_position: tuple[float, float] | None = None
    ship_heading_rad: float | None = None
    ship_speed: float | None = None
    clearance_r: float = 2.0
    require_safe_set: bool = True
    level_min: float | None = None
    level_max: float | None = None
    seed: int = 0


@dataclass(frozen=True)
class GroupSpec:
    name: str
    count: int
    direction: Direction
    r: float
    d: float
    gamma: float
    omega_max_rad_s: float
    speeds: tuple[float, ...]
    avoid: dict[str, Relation]
    init: InitSpec


@dataclass(frozen=True)
class Scenario:
    """A whole scenario; ``source`` is the file it came from (for messages)."""

    name: str
    description: str
    duration_s: float
    dt_s: float
    log_every: int
    settle_s: float
    final_window_s: float
    backend: Backend
    mode: Mode
    constraint_log: ConstraintLog
    max_path_error: float | None
    max_orbit_error: float | None
    max_path_error_free: float | None
    max_orbit_error_free: float | None
    path: PathSpec
    guidance: GuidanceSpec
    groups: tuple[GroupSpec, ...]
    source: str = "<memory>"
    aircraft: AircraftSpec | None = None  # fixed-wing options, backend 'jsbsim' only
    faults: FaultSpec | None = None  # [faults]: comms faults on the neighbour exchange
    stale: StaleSpec | None = None  # [stale]: guidance on stale neighbour states
    launch: "LaunchSpec | None" = None  # [launch]: where real aircraft take off (shoal swarm / fly)

    @property
    def exchange(self) -> bool:
        """Neighbour states go through the modelled exchange ([faults] or [stale] given)."""
        return self.faults is not None or self.stale is not None

    @property
    def n(self) -> int:
        return sum(g.count for g in self.groups)

    def with_gvf_law(self, law: GvfLaw) -> "Scenario":
        return replace(self, guidance=replace(self.guidance, gvf_law=law))

    def with_duration(self, duration_s: float) -> "Scenario":
        if not 0 < duration_s <= MAX_DURATION_S:
            raise ScenarioError(f"{self.source}: duration override must be in (0, {MAX_DURATION_S:g}] s, "
                                f"got {quote(duration_s)}")
        return replace(self, duration_s=float(duration_s), settle_s=min(self.settle_s, duration_s))


TOP_KEYS = {"scenario", "path", "guidance", "speeds", "group", "aircraft", "faults", "stale", "launch"}


def load(path: str | FsPath) -> Scenario:
    """Read and validate a scenario TOML file."""
    file = str(path)
    try:
        text = FsPath(path).read_bytes()
    except OSError as exc:
        raise ScenarioError(f"{file}: cannot read scenario file: {exc.strerror or exc}") from None
    try:
        data = tomllib.loads(text.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{file}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{file}: not valid TOML: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"{file}: not a scenario: arrays or tables nested too deeply") from None
    try:
        return parse(data, file)
    except RecursionError:
        raise ScenarioError(f"{file}: not a scenario: values nested too deeply") from None


def parse(data: dict, file: str = "<memory>") -> Scenario:
    """Validate an already parsed TOML document (see :func:`load`)."""
    unknown = sorted(set(data) - TOP_KEYS)
    if unknown:
        raise ScenarioError(f"{file}: [{unknown[0]}] unknown section; expected one of "
                            f"{', '.join(sorted(TOP_KEYS))}")
    for sec in ("scenario", "path", "guidance", "group"):
        if sec not in data:
            raise ScenarioError(f"{file}: [{sec}] missing section")
    s = _Section(file, "scenario", data["scenario"], SCENARIO_KEYS)
    vals = {k: s.get(k) for k in SCENARIO_KEYS}
    if vals["dt_s"] > vals["duration_s"]:
        s.fail("dt_s", f"must not exceed duration_s ({vals['duration_s']:g} s)")
    if vals["settle_s"] is None:
        vals["settle_s"] = 0.5 * vals["duration_s"]
    elif vals["settle_s"] > vals["duration_s"]:
        s.fail("settle_s", f"must not exceed duration_s ({vals['duration_s']:g} s)")

    path = _parse_path(file, data["path"])
    guidance = _parse_guidance(file, data["guidance"])
    groups_raw = data["group"]
    if not isinstance(groups_raw, list) or not groups_raw:
        raise ScenarioError(f"{file}: [group] must be an array of tables ([[group]]), at least one")
    speeds_all = None
    total = 0
    for g in groups_raw:
        c = g.get("count") if isinstance(g, dict) else None
        if isinstance(c, int) and not isinstance(c, bool) and 1 <= c <= MAX_ROBOTS:
            total += c
    if total > MAX_ROBOTS:
        raise ScenarioError(f"{file}: [group.count] the groups hold {total:,} robots: at most {MAX_ROBOTS:,}")
    if "speeds" in data and total > 0:
        sp = _Section(file, "speeds", data["speeds"], SPEED_KEYS)
        lo, hi = sp.get("linspace")
        if not (0 < lo <= hi):
            sp.fail("linspace", f"expected 0 < lo <= hi, got [{lo:g}, {hi:g}]")
        speeds_all = np.linspace(lo, hi, total)
        seed = sp.get("shuffle_seed")
        if seed is not None:
            # legacy RandomState keeps the seed's published shuffles reproducible
            np.random.RandomState(seed).shuffle(speeds_all)
        k = sp.get("boost_last")
        if k > total:
            sp.fail("boost_last", f"exceeds the number of robots ({total})")
        if k:
            speeds_all[total - k:] += sp.get("boost")
        if np.any(speeds_all <= 0):
            sp.fail("boost", "makes a speed <= 0")
    groups = []
    offset = 0
    names = [g.get("name") if isinstance(g, dict) and isinstance(g.get("name"), str) else None for g in groups_raw]
    for gi, g in enumerate(groups_raw):
        groups.append(_parse_group(file, f"group[{gi}]", g, names, speeds_all, offset, path))
        offset += groups[-1].count
    if len(set(names)) != len(names):
        raise ScenarioError(f"{file}: [group] names must be unique, got {names}")
    aircraft = _parse_aircraft(file, data.get("aircraft"), vals["backend"], vals["dt_s"], tuple(groups))
    faults = _parse_faults(file, data["faults"], tuple(groups)) if "faults" in data else None
    stale = _parse_stale(file, data["stale"]) if "stale" in data else None
    launch = _parse_launch(file, data["launch"], aircraft) if "launch" in data else None
    return Scenario(path=path, guidance=guidance, groups=tuple(groups), source=file, aircraft=aircraft,
                    faults=faults, stale=stale, launch=launch, **vals)


def _parse_path(file: str, table) -> PathSpec:
    s = _Section(file, "path", table, PATH_KEYS)
    kind = s.get("kind")
    need = {"circle": ("radius",), "ellipse": ("a", "b"), "superellipse": ("a", "b")}
    if kind not in need:
        s.fail("kind", f"expected one of 'circle', 'ellipse', 'superellipse', got {quote(kind)}")
    vals = {k: s.get(k) for k in PATH_KEYS}
    for k in need[kind]:
        if vals[k] is None:
            s.fail(k, f"missing; a {kind} needs {' and '.join(need[kind])}")
    for k in ("a", "b", "radius", "n"):
        if k in table and k not in need[kind] and not (k == "n" and kind == "superellipse"):
            s.fail(k, f"does not apply to a {kind}")
    return PathSpec(**vals)


def _parse_guidance(file: str, table) -> GuidanceSpec:
    s = _Section(file, "guidance", table, GUIDANCE_KEYS)
    vals = {k: s.get(k) for k in GUIDANCE_KEYS}
    if vals["verlet_skin"] is None:
        vals["verlet_skin"] = 0.25 * vals["sensing_range"] if math.isfinite(vals["sensing_range"]) else 0.0
    return GuidanceSpec(**vals)


def _parse_group(file, where, table, names, speeds_all, offset, path_spec) -> GroupSpec:
    s = _Section(file, where, table, GROUP_KEYS)
    vals = {k: s.get(k) for k in GROUP_KEYS}
    try:
        direction = Direction.parse(vals["direction"])
    except ValueError as exc:
        s.fail("direction", str(exc))
    count = vals["count"]
    if vals["speeds"] is not None:
        speeds = vals["speeds"]
        if len(speeds) != count:
            s.fail("speeds", f"has {len(speeds)} values for count = {count}")
    elif speeds_all is not None:
        speeds = tuple(float(x) for x in speeds_all[offset:offset + count])
    else:
        s.fail("speeds", "missing; give speeds here or a [speeds] section")
    avoid: dict[str, Relation] = {n: Relation.OVERTAKE for n in names}
    for other, rel in (vals["avoid"] or {}).items():
        if other not in names:
            s.fail(f"avoid.{other}", f"no group named {quote(other)}; groups are {names}")
        try:
            avoid[other] = Relation(rel)
        except ValueError:
            s.fail(f"avoid.{other}", f"expected one of 'overtake', 'static', 'ignore', got {quote(rel)}")
    init = _parse_init(file, f"{where}.init", vals["init"], count)
    return GroupSpec(name=vals["name"], count=count, direction=direction, r=vals["r"], d=vals["d"],
                     gamma=vals["gamma"], omega_max_rad_s=vals["omega_max_rad_s"], speeds=speeds,
                     avoid=avoid, init=init)


def _parse_init(file, where, table, count) -> InitSpec:
    s = _Section(file, where, table, INIT_KEYS)
    vals = {k: s.get(k) for k in INIT_KEYS}
    kind = vals["kind"]
    allowed = {
        InitKind.EXPLICIT: {"kind", "positions", "headings_rad"},
        InitKind.LEVEL_SET: {"kind", "level", "phase_rad"},
        InitKind.MOTHER_SHIP: {"kind", "ship_position", "ship_heading_rad", "ship_speed", "clearance_r",
                               "require_safe_set"},
        InitKind.BAND: {"kind", "level_min", "level_max", "seed", "clearance_r"},
    }[kind]
    for k in table:
        if k not in allowed:
            s.fail(k, f"does not apply to init kind {kind.value!r} (allowed: {', '.join(sorted(allowed))})")
    if kind is InitKind.EXPLICIT:
        for k in ("positions", "headings_rad"):
            if vals[k] is None:
                s.fail(k, "missing for init kind 'explicit'")
            if len(vals[k]) != count:
                s.fail(k, f"has {len(vals[k])} entries for count = {count}")
    if kind is InitKind.BAND:
        for k in ("level_min", "level_max"):
            if vals[k] is None:
                s.fail(k, "missing for init kind 'band'")
        if vals["level_min"] > vals["level_max"]:
            s.fail("level_min", f"must not exceed level_max ({vals['level_max']:g})")
    if kind is InitKind.MOTHER_SHIP:
        for k in ("ship_position", "ship_heading_rad", "ship_speed"):
            if vals[k] is None:
                s.fail(k, "missing for init kind 'mother_ship'")
    return InitSpec(**vals)


# --------------------------------------------------------------------------- [aircraft]
# The fixed-wing (JSBSim) options. Each aircraft flies its group's speed as its
# constant true airspeed (the "speeds" of the group), at one common altitude, turned
# only by bank angle; the guidance rate is 1 / dt_s.

# shoal_uav's trimmable airspeeds, 1 g (aircraft/models/README.md, "Trim")
AIRFRAME_AIRSPEED_MIN_M_S = 9.5
AIRFRAME_AIRSPEED_MAX_M_S = 40.0

TURBULENCE_KEYS = {
    "windspeed_20ft_m_s": _Key("float", default=5.0, lo=0.0, hi=40.0, unit="m/s",
                               doc="MIL-F-8785C wind speed 20 ft above ground (sets the intensity)"),
    "severity": _Key("int", default=3, lo=0, hi=7, doc="JSBSim probability-of-exceedance index; 0 = off"),
    "seed": _Key("int", default=1, lo=0, hi=MAX_SEED - MAX_ROBOTS, doc="random seed; aircraft i uses seed + i"),
}

VERTICAL_KEYS = {
    "layer_m": _pos("m", required=True, doc="altitude layer spacing; must exceed every group's r"),
    "lookahead_s": _Key("float", default=6.0, lo=0.0, lo_open=True, hi=60.0, unit="s",
                        doc="closest-approach horizon of the trigger"),
    "hold_s": _Key("float", default=30.0, lo=0.0, lo_open=True, hi=600.0, unit="s",
                   doc="a resolution is held at least this long"),
}

AIRCRAFT_KEYS = {
    "altitude_m": _pos("m", default=100.0, doc="common altitude above the origin"),
    "bank_limit_deg": _Key("float", default=None, lo=0.0, lo_open=True, hi=70.0, unit="deg",
                           doc="bank limit (give this or bank_limit_rad; default 45 deg)"),
    "bank_limit_rad": _Key("float", default=None, lo=0.0, lo_open=True, hi=math.radians(70.0),
                           unit="rad", doc="bank limit (give this or bank_limit_deg)"),
    "bank_cmd_margin_deg": _Key("float", default=2.0, lo=0.0, hi=20.0, unit="deg",
                                doc="guidance commands at most bank_limit - this, so that the roll "
                                    "loop's overshoot stays inside the limit"),
    "fdm_rate_hz": _Key("float", default=120.0, lo=10.0, hi=2000.0, unit="Hz", doc="JSBSim rate"),
    "controller_rate_hz": _Key("float", default=40.0, lo=1.0, hi=2000.0, unit="Hz",
                               doc="autopilot loop rate; fdm_rate_hz must be a whole multiple"),
    "wind_enu_m_s": _Key("floats", default=(0.0, 0.0, 0.0), unit="m/s",
                         doc="constant wind [east, north, up] (the direction it blows towards)"),
    "turbulence": _Key("table", default=None, doc="[aircraft.turbulence]: MIL-spec turbulence"),
    "origin_lat_deg": _Key("float", default=47.0, lo=-89.0, hi=89.0, unit="deg",
                           doc="geodetic latitude of the ENU origin"),
    "origin_lon_deg": _Key("float", default=8.0, lo=-180.0, hi=180.0, unit="deg"),
    "origin_h_m": _Key("float", default=0.0, lo=-400.0, hi=8000.0, unit="m",
                       doc="height of the origin (and the terrain) above mean sea level"),
    "r_margin_m": _Key("float", default=0.0, lo=0.0, unit="m",
                       doc="the C3BF uses r + r_margin_m; safety is judged against r"),
    "group_r_margin_m": _Key("table", default=None, unit="m",
                             doc="{group = margin}: a group's own r_margin_m (e.g. one that treats "
                                 "moving aircraft as static obstacles needs more)"),
    "vertical": _Key("table", default=None,
                     doc="[aircraft.vertical]: last-resort vertical separation (guidance.vertical); "
                         "safety is then judged on 3D distance"),
    "turn_gain": _Key("float", default=1.0, lo=0.3, hi=1.5,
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


def _parse_aircraft(file: str, table, backend: Backend, dt_s: float,
                    groups: tuple[GroupSpec, ...]) -> AircraftSpec | None:
    if backend is not Backend.JSBSIM:
        if table is not None:
            raise ScenarioError(f"{file}: [aircraft] applies only to backend = 'jsbsim' "
                                f"(this scenario's backend is {backend.value!r})")
        return None
    s = _Section(file, "aircraft", {} if table is None else table, AIRCRAFT_KEYS)
    vals = {k: s.get(k) for k in AIRCRAFT_KEYS}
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
        ts = _Section(file, "aircraft.turbulence", vals["turbulence"], TURBULENCE_KEYS)
        turb = TurbulenceSpec(**{k: ts.get(k) for k in TURBULENCE_KEYS})
        if turb.severity == 0:
            turb = None
    vertical = None
    if vals["vertical"] is not None:
        vs = _Section(file, "aircraft.vertical", vals["vertical"], VERTICAL_KEYS)
        vv = {k: vs.get(k) for k in VERTICAL_KEYS}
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


# --------------------------------------------------------------------------- faults

SCOPE_KEYS = {
    "senders": _Key("ints", default=None, lo=0, doc="aircraft ids whose messages this rule hits (default all)"),
    "receivers": _Key("ints", default=None, lo=0, doc="aircraft ids receiving (default all)"),
    "pairs": _Key("pairs", default=None, doc="only these [sender, receiver] links"),
    "from_s": _Key("float", default=0.0, lo=0.0, unit="s", doc="window start (message send time)"),
    "until_s": _Key("float", default=math.inf, lo=0.0, unit="s", doc="window end"),
}

FAULT_KEYS = {
    "seed": _Key("int", default=0, lo=0, hi=MAX_SEED, doc="seed of every fault decision (the sweep's seed key)"),
    "loss": _Key("tables", default=None, doc="independent loss: p, plus scope keys"),
    "burst_loss": _Key("tables", default=None,
                       doc="Gilbert-Elliott loss: p_enter, p_exit, loss_good, loss_bad, plus scope keys"),
    "delay": _Key("tables", default=None,
                  doc="delay_s, jitter_s, distribution ('uniform' or 'normal'), reorder, plus scope keys"),
    "rate_limit": _Key("tables", default=None, doc="hz, plus scope keys"),
    "partition": _Key("tables", default=None,
                      doc="groups (names) or sides (lists of ids) that hear nothing from each other; from_s, until_s"),
    "silent": _Key("tables", default=None, doc="aircraft (ids) that publish nothing; from_s, until_s"),
    "mavlink_cut": _Key("tables", default=None,
                        doc="aircraft (ids) whose companion-autopilot link is cut at at_s (until until_s); "
                            "MAVLink in the loop only"),
}

LOSS_KEYS = {"p": _Key("float", required=True, lo=0.0, hi=1.0, doc="loss probability per message")} | SCOPE_KEYS
BURST_KEYS = {
    "p_enter": _Key("float", required=True, lo=0.0, hi=1.0, doc="P(good -> bad) per message"),
    "p_exit": _Key("float", required=True, lo=0.0, lo_open=True, hi=1.0,
                   doc="P(bad -> good) per message; mean burst 1 / p_exit"),
    "loss_good": _Key("float", default=0.0, lo=0.0, hi=1.0),
    "loss_bad": _Key("float", default=1.0, lo=0.0, hi=1.0),
} | SCOPE_KEYS
DELAY_KEYS = {
    "delay_s": _Key("float", default=0.0, lo=0.0, hi=60.0, unit="s", doc="fixed delay"),
    "jitter_s": _Key("float", default=0.0, lo=0.0, hi=60.0, unit="s",
                     doc="uniform: + U(0, jitter); normal: + |N(0, jitter)| clipped at 3 jitter"),
    "distribution": _Key("str", default="uniform", doc="'uniform' or 'normal'"),
    "reorder": _Key("bool", default=True, doc="false: FIFO per link"),
} | SCOPE_KEYS
RATE_KEYS = {"hz": _pos("Hz", required=True, doc="at most this many messages per second per link")} | SCOPE_KEYS
PARTITION_KEYS = {
    "groups": _Key("list", default=None, doc="group names, each group one side"),
    "sides": _Key("list", default=None, doc="lists of aircraft ids, each list one side"),
    "from_s": SCOPE_KEYS["from_s"], "until_s": SCOPE_KEYS["until_s"],
}
SILENT_KEYS = {"aircraft": _Key("ints", required=True, lo=0),
               "from_s": SCOPE_KEYS["from_s"], "until_s": SCOPE_KEYS["until_s"]}
CUT_KEYS = {"aircraft": _Key("ints", required=True, lo=0),
            "at_s": _Key("float", required=True, lo=0.0, unit="s"),
            "until_s": SCOPE_KEYS["until_s"]}

STALE_KEYS = {
    "enabled": _Key("bool", default=True,
                    doc="false: fly on the last received states as if current (the naive baseline)"),
    "predict": _Key("str", default="constant_turn", doc="constant_turn, constant_course or none"),
    "rate_trust_s": _Key("float", default=0.5, lo=0.0, unit="s",
                         doc="an older neighbour turn rate is replaced by the worst case"),
    "rate_change_max": _Key("float", default=math.inf, lo=0.0, lo_open=True, unit="rad/s^2",
                            doc="finite: a neighbour's turn rate is within this x age of its last "
                                "value (roll-limited airframes); replaces rate_trust_s"),
    "margin": _Key("bool", default=True, doc="widen r by the prediction's error bound"),
    "margin_cap_r": _Key("float", default=2.0, lo=0.0, doc="the widening is at most this many r"),
    "margin_rise": _Key("float", default=0.5, lo=0.0, unit="s/s",
                        doc="the margin uses a persistent age that rises at most this fast "
                            "(a fixed delay gets its margin, independent loss almost none)"),
    "lost_after_s": _pos("s", default=1.0, doc="a neighbour silent this long is lost"),
    "lost": _Key("str", default="obstacle",
                 doc="obstacle: keep a lost neighbour as a non-cooperating obstacle; forget: drop it"),
    "forget_after_s": _pos("s", default=10.0, doc="a neighbour silent this long is dropped"),
}


def _parse_stale(file: str, table) -> StaleSpec:
    s = _Section(file, "stale", table, STALE_KEYS)
    vals = {k: s.get(k) for k in STALE_KEYS}
    if vals["predict"] not in PREDICTIONS:
        s.fail("predict", f"expected one of {', '.join(PREDICTIONS)}, got {quote(vals['predict'])}")
    if vals["lost"] not in LOST_RULES:
        s.fail("lost", f"expected one of {', '.join(LOST_RULES)}, got {quote(vals['lost'])}")
    if vals["forget_after_s"] < vals["lost_after_s"]:
        s.fail("forget_after_s", f"must not be below lost_after_s ({vals['lost_after_s']:g} s)")
    return StaleSpec(**vals)


def _parse_faults(file: str, table, groups: tuple[GroupSpec, ...]) -> FaultSpec:
    s = _Section(file, "faults", table, FAULT_KEYS)
    n = sum(g.count for g in groups)
    names = {g.name: g for g in groups}
    rules: list = []
    cuts: list = []

    def ids_ok(sec: _Section, key: str, ids) -> None:
        if ids is not None and max(ids) >= n:
            sec.fail(key, f"aircraft id {max(ids)} does not exist (ids run 0..{n - 1})")

    def window(sec: _Section, lo_key: str) -> tuple[float, float]:
        lo, hi = sec.get(lo_key), sec.get("until_s")
        if hi <= lo:
            sec.fail("until_s", f"must be after {lo_key} ({lo:g} s), got {hi:g}")
        return lo, hi

    def scope(sec: _Section) -> fm.Scope:
        for key in ("senders", "receivers"):
            ids_ok(sec, key, sec.get(key))
        pairs = sec.get("pairs")
        if pairs is not None:
            for a, b in pairs:
                if a >= n or b >= n:
                    sec.fail("pairs", f"[{a}, {b}] names an aircraft that does not exist (ids 0..{n - 1})")
        lo, hi = window(sec, "from_s")
        return fm.Scope(senders=sec.get("senders"), receivers=sec.get("receivers"), pairs=pairs,
                        from_s=lo, until_s=hi)

    for kind in ("silent", "partition", "rate_limit", "loss", "burst_loss", "delay", "mavlink_cut"):
        entries = s.get(kind)
        for k, entry in enumerate(entries or ()):
            where = f"faults.{kind}" + (f"[{k}]" if len(entries) > 1 else "")
            if kind == "loss":
                sec = _Section(file, where, entry, LOSS_KEYS)
                rules.append(fm.Loss(p=sec.get("p"), scope=scope(sec)))
            elif kind == "burst_loss":
                sec = _Section(file, where, entry, BURST_KEYS)
                rules.append(fm.BurstLoss(p_enter=sec.get("p_enter"), p_exit=sec.get("p_exit"),
                                          loss_good=sec.get("loss_good"), loss_bad=sec.get("loss_bad"),
                                          scope=scope(sec)))
            elif kind == "delay":
                sec = _Section(file, where, entry, DELAY_KEYS)
                dist = sec.get("distribution")
                if dist not in ("uniform", "normal"):
                    sec.fail("distribution", f"expected 'uniform' or 'normal', got {quote(dist)}")
                rules.append(fm.Delay(delay_s=sec.get("delay_s"), jitter_s=sec.get("jitter_s"),
                                      distribution=dist, reorder=sec.get("reorder"), scope=scope(sec)))
            elif kind == "rate_limit":
                sec = _Section(file, where, entry, RATE_KEYS)
                rules.append(fm.RateLimit(hz=sec.get("hz"), scope=scope(sec)))
            elif kind == "partition":
                sec = _Section(file, where, entry, PARTITION_KEYS)
                lo, hi = window(sec, "from_s")
                gr, sides = entry.get("groups"), entry.get("sides")
                if (gr is None) == (sides is None):
                    sec.fail(None, "give either groups (group names) or sides (lists of aircraft ids)")
                if gr is not None:
                    if not (isinstance(gr, list) and len(gr) >= 2 and all(isinstance(g, str) for g in gr)):
                        sec.fail("groups", f"expected a list of at least two group names, got {quote(gr)}")
                    for g in gr:
                        if g not in names:
                            sec.fail("groups", f"no group named {quote(g)}; groups are {sorted(names)}")
                    offs = {}
                    off = 0
                    for g in groups:
                        offs[g.name] = tuple(range(off, off + g.count))
                        off += g.count
                    side_ids = tuple(offs[g] for g in gr)
                else:
                    if not (isinstance(sides, list) and len(sides) >= 2 and all(
                            isinstance(x, list) and x and all(isinstance(i, int) and not isinstance(i, bool)
                                                              for i in x) for x in sides)):
                        sec.fail("sides", f"expected a list of at least two lists of aircraft ids, got {quote(sides)}")
                    side_ids = tuple(tuple(int(i) for i in x) for x in sides)
                    flat = [i for x in side_ids for i in x]
                    if len(set(flat)) != len(flat):
                        sec.fail("sides", "an aircraft is on two sides")
                    if min(flat) < 0 or max(flat) >= n:
                        sec.fail("sides", f"aircraft ids run 0..{n - 1}")
                rules.append(fm.Partition(sides=side_ids, from_s=lo, until_s=hi))
            elif kind == "silent":
                sec = _Section(file, where, entry, SILENT_KEYS)
                ids_ok(sec, "aircraft", sec.get("aircraft"))
                lo, hi = window(sec, "from_s")
                rules.append(fm.Silent(aircraft=sec.get("aircraft"), from_s=lo, until_s=hi))
            else:
                sec = _Section(file, where, entry, CUT_KEYS)
                ids_ok(sec, "aircraft", sec.get("aircraft"))
                lo, hi = window(sec, "at_s")
                cuts.append(fm.MavlinkCut(aircraft=sec.get("aircraft"), at_s=lo, until_s=hi))
    return FaultSpec(seed=s.get("seed"), rules=tuple(rules), mavlink_cuts=tuple(cuts))


# --------------------------------------------------------------------------- launch
HOME_LAYOUTS = ("line", "circle")

LAUNCH_KEYS = {
    "homes": _Key("str", default="line", doc="line: homes spaced along a line across the runway "
                  "heading; circle: homes on a circle about center"),
    "center": _Key("vec2", default=(0.0, 0.0), unit="m", doc="ENU centre of the homes"),
    "spacing_m": _Key("float", default=40.0, lo=5.0, unit="m",
                      doc="distance between neighbouring homes (line) or along the circle"),
    "heading_deg": _Key("float", default=0.0, lo=-360.0, hi=360.0, unit="deg",
                        doc="runway heading, clockwise from north (every aircraft takes off this way)"),
    "interval_s": _Key("float", default=20.0, lo=0.0, unit="s",
                       doc="launch queue: aircraft k takes off k x interval_s after the first"),
    "takeoff_alt_m": _Key("float", default=50.0, lo=10.0, hi=500.0, unit="m",
                          doc="height the autopilot's TAKEOFF climbs to (ArduPlane TKOFF_ALT)"),
    "join_alt_m": _Key("float", default=40.0, lo=5.0, hi=500.0, unit="m",
                       doc="the companion takes control once the aircraft is this high"),
    "park_distance_m": _Key("float", default=250.0, lo=0.0, unit="m",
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


def _parse_launch(file: str, table, aircraft) -> LaunchSpec:
    s = _Section(file, "launch", table, LAUNCH_KEYS)
    vals = {k: s.get(k) for k in LAUNCH_KEYS}
    if vals["homes"] not in HOME_LAYOUTS:
        s.fail("homes", f"expected one of {', '.join(HOME_LAYOUTS)}, got {quote(vals['homes'])}")
    if vals["join_alt_m"] > vals["takeoff_alt_m"]:
        s.fail("join_alt_m", f"must not exceed takeoff_alt_m ({vals['takeoff_alt_m']:g} m): the aircraft "
                             f"would never get there in TAKEOFF, got {vals['join_alt_m']:g}")
    if aircraft is None:
        s.fail(None, "needs a fixed-wing scenario (backend = \"jsbsim\" with [aircraft])")
    vals["center"] = (float(vals["center"][0]), float(vals["center"][1]))
    return LaunchSpec(**vals)
