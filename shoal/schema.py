"""The schema engine behind scenario files and sweep files: typed keys read from TOML.

A section of a file is declared as a dict of :class:`Key` (type, default, range, unit,
meaning). :class:`Section` reads one TOML table against it: an unknown key, a missing
required key, a value of the wrong type or out of range raises the caller's error class
(a :class:`~shoal.errors.ShoalError`) with one message shape::

    FILE: [section.key] expected a number in (0, inf], got -3.0

:func:`read_toml` reads a file into a TOML document with the same shape of message for a
file that cannot be read or is not TOML, and :func:`check_sections` refuses an unknown
section. The same :class:`Key` tables generate the reference (``python -m
shoal.schema_doc`` writes docs/scenarios.md from them).
"""

from __future__ import annotations

from enum import Enum
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, NoReturn

from shoal.errors import ScenarioError, ShoalError, quote

# the bounds shared by scenario and sweep files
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

#: what each kind of key expects, in the messages and the reference
KIND_TEXT = {"float": "a number", "int": "an integer", "str": "a string", "bool": "true or false",
             "vec2": "a list of two numbers", "floats": "a list of numbers",
             "table": "a table", "vec2s": "a list of [x, y] pairs",
             "ints": "a list of integers", "pairs": "a list of [sender, receiver] id pairs",
             "tables": "a table or an array of tables", "list": "a list", "value": "a value"}


@dataclass(frozen=True)
class Key:
    """One key of a section: its kind (one of :data:`KIND_TEXT`), whether it is required,
    its default, its range [lo, hi] (``lo_open``: lo itself excluded), the enum it takes
    (kind "enum"), its unit and meaning (for the reference). ``what`` replaces the kind's
    text in messages ("the path of a scenario file" instead of "a string")."""

    kind: str
    required: bool = False
    default: Any = None
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    enum: type[Enum] | None = None
    unit: str = ""
    doc: str = ""
    what: str = ""

    @property
    def allows_inf(self) -> bool:
        """A number key takes +inf only where it means 'no limit' (its default is inf)."""
        return isinstance(self.default, float) and self.default == math.inf

    def expected(self) -> str:
        """What the key takes, as the messages and the reference say it."""
        if self.what:
            return self.what
        if self.kind == "enum":
            return "one of " + ", ".join(repr(e.value) for e in self.enum)
        text = KIND_TEXT[self.kind]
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


def positive(unit: str = "", doc: str = "", **kw) -> Key:
    """A number key > 0 (the most common kind)."""
    return Key("float", lo=0.0, lo_open=True, unit=unit, doc=doc, **kw)


def _number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _finite(x) -> bool:
    return _number(x) and math.isfinite(x)


class Section:
    """Reads one TOML table against a dict of keys; reports errors with file and key.

    ``where`` is the section's dotted path in the file ("guidance", "group[0].init");
    every failure raises ``error`` (default :class:`~shoal.errors.ScenarioError`) as
    ``FILE: [where.key] message``."""

    def __init__(self, file: str, where: str, table: Any, keys: dict[str, Key],
                 error: type[ShoalError] = ScenarioError) -> None:
        self.file, self.where, self.keys, self.error = file, where, keys, error
        if not isinstance(table, dict):
            self.fail(None, f"must be a table, got {type(table).__name__}")
        unknown = sorted(set(table) - set(keys))
        if unknown:
            self.fail(unknown[0], f"unknown key; expected one of {', '.join(sorted(keys))}")
        self.table = table

    def fail(self, key: str | None, msg: str) -> NoReturn:
        path = self.where if key is None else (f"{self.where}.{key}" if self.where else key)
        raise self.error(f"{self.file}: [{path}] {msg}")

    def values(self) -> dict[str, Any]:
        """Every key of the section, read (defaults filled in), in declaration order."""
        return {k: self.get(k) for k in self.keys}

    def get(self, key: str) -> Any:
        """The value of ``key``, checked and converted (floats, tuples, enum members)."""
        spec = self.keys[key]
        if key not in self.table:
            if spec.required:
                self.fail(key, f"missing; expected {spec.expected()}")
            return spec.default
        value = self.table[key]
        bad = lambda: self.fail(key, f"expected {spec.expected()}, got {quote(value)}")  # noqa: E731
        k = spec.kind
        if k == "float":
            if not _number(value):
                bad()
            value = float(value)
            if math.isnan(value) or (math.isinf(value) and not (spec.allows_inf and value > 0)):
                bad()
            self._range(spec, value, bad)
        elif k == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                bad()
            self._range(spec, value, bad)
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
            if not (isinstance(value, list) and len(value) == 2 and all(_finite(x) for x in value)):
                bad()
            value = (float(value[0]), float(value[1]))
        elif k == "floats":
            if not (isinstance(value, list) and value and all(_finite(x) for x in value)):
                bad()
            value = tuple(float(x) for x in value)
            for x in value:
                self._range(spec, x, bad)
        elif k == "vec2s":
            if not (isinstance(value, list) and value and all(
                    isinstance(v, list) and len(v) == 2 and all(_finite(x) for x in v) for v in value)):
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
                self._range(spec, x, bad)
        elif k == "pairs":
            if not (isinstance(value, list) and value and all(
                    isinstance(v, list) and len(v) == 2 and all(
                        isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in v) for v in value)):
                bad()
            value = tuple((int(v[0]), int(v[1])) for v in value)
        # "list" and "value": taken as they are; the section's own code checks them
        return value

    @staticmethod
    def _range(spec: Key, value, bad: Callable) -> None:
        if spec.lo is not None and (value < spec.lo or (spec.lo_open and value == spec.lo)):
            bad()
        if spec.hi is not None and value > spec.hi:
            bad()


def check_sections(file: str, data: dict, allowed, error: type[ShoalError] = ScenarioError) -> None:
    """Refuse the first top-level section of ``data`` not in ``allowed``, naming it."""
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise error(f"{file}: [{unknown[0]}] unknown section; expected one of {', '.join(sorted(allowed))}")


def read_toml(path: str | Path, what: str, error: type[ShoalError] = ScenarioError) -> dict:
    """The TOML document in ``path`` (``what``: "scenario", "sweep", for the messages).

    A file that cannot be read, is not UTF-8, is not TOML or nests too deeply for the
    parser raises ``error`` naming the file."""
    file = str(path)
    try:
        text = Path(path).read_bytes()
    except OSError as exc:
        raise error(f"{file}: cannot read {what} file: {exc.strerror or exc}") from None
    try:
        return tomllib.loads(text.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise error(f"{file}: not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{file}: not valid TOML: {exc}") from None
    except RecursionError:
        raise error(f"{file}: not a {what}: arrays or tables nested too deeply") from None


def reference_rows(keys: dict[str, Key]) -> list[str]:
    """A markdown table of ``keys``: key, what it takes, its default, its meaning."""
    out = ["| key | expected | default | meaning |", "|---|---|---|---|"]
    for key, spec in keys.items():
        default = "required" if spec.required else ("-" if spec.default is None else _fmt(spec.default))
        doc = spec.doc.replace("|", "\\|")
        out.append(f"| `{key}` | {spec.expected()} | {default} | {doc} |")
    return out


def _fmt(v) -> str:
    if hasattr(v, "value"):
        return f"`{v.value!r}`"
    return f"`{v!r}`"
