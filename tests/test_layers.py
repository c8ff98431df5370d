"""The layer order, read from the source: guidance, fdm and comms import nothing of the project
above them, aircraft imports only those (and itself), shoal imports anything, and the package
graph has no cycle (docs/architecture.md, "Layers").

Every ``import`` / ``from ... import`` of every .py file under the five packages counts, at module
level or nested (inside functions, classes, ``if TYPE_CHECKING:``, ``try:``), relative imports
resolved against the file's package, plus ``importlib.import_module("...")`` and
``__import__("...")`` with a literal name.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("guidance", "fdm", "comms", "aircraft", "shoal")
#: top-level directories of the tests' and benchmarks' tools, not installed (tools/__init__.py):
#: they may import every package, and no package may import them
NOT_INSTALLED = ("tools",)
PROJECT = PACKAGES + NOT_INSTALLED
BOTTOM = frozenset({"guidance", "fdm", "comms"})
#: the packages each package may import (its own included)
ALLOWED: dict[str, frozenset[str]] = {
    "guidance": BOTTOM,
    "fdm": BOTTOM,
    "comms": BOTTOM,
    "aircraft": BOTTOM | {"aircraft"},
    "shoal": frozenset(PACKAGES),
    "tools": frozenset(PROJECT),
}


@dataclass(frozen=True)
class ImportEdge:
    """One import of a project module: where it is written and what it names."""

    path: str  # the importing file, relative to the repository
    line: int
    text: str  # the statement as written (first line)
    source_package: str
    target_module: str  # absolute dotted name

    @property
    def target_package(self) -> str:
        return self.target_module.split(".")[0]

    def __str__(self) -> str:
        return f"{self.path}:{self.line}: {self.text}  ({self.source_package} -> {self.target_package})"


def module_name(rel_path: str) -> tuple[str, bool]:
    """(dotted module name, is a package's __init__) of a file path relative to the repository."""
    parts = list(Path(rel_path).with_suffix("").parts)
    if parts[-1] == "__init__":
        return ".".join(parts[:-1]), True
    return ".".join(parts), False


def resolve_relative(module: str, is_package: bool, level: int, name: str | None) -> str | None:
    """The absolute name ``from <level dots><name> import ...`` means in ``module`` (None when it
    climbs above the top-level package, which Python refuses too)."""
    base = module.split(".") if is_package else module.split(".")[:-1]
    if level - 1 > len(base) - 1:
        return None
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([name] if name else []))


def imports_in(source: str, rel_path: str) -> list[ImportEdge]:
    """Every import of a project package in one file's source (any nesting depth)."""
    module, is_package = module_name(rel_path)
    src_pkg = module.split(".")[0]
    lines = source.splitlines()
    found: list[ImportEdge] = []

    def add(node: ast.AST, target: str | None) -> None:
        if target and target.split(".")[0] in PROJECT:
            text = lines[node.lineno - 1].strip() if node.lineno <= len(lines) else "?"
            found.append(ImportEdge(rel_path, node.lineno, text, src_pkg, target))

    for node in ast.walk(ast.parse(source, filename=rel_path)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(node, alias.name)
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                add(node, node.module)
            else:
                base = resolve_relative(module, is_package, node.level, node.module)
                if base is None:
                    found.append(ImportEdge(rel_path, node.lineno, lines[node.lineno - 1].strip(),
                                            src_pkg, f"<above the top level>.{node.module or ''}"))
                elif node.module:
                    add(node, base)
                else:  # from . import a, b: each name may be a submodule
                    for alias in node.names:
                        add(node, f"{base}.{alias.name}" if base else alias.name)
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str):
            func = node.func
            called = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
            if called in ("import_module", "__import__"):
                add(node, node.args[0].value)
    return found


def violations(edges: list[ImportEdge]) -> list[ImportEdge]:
    """The imports the layer order forbids."""
    return [e for e in edges if e.target_package not in ALLOWED.get(e.source_package, frozenset())]


def cycle_in(edges: list[ImportEdge]) -> list[str] | None:
    """A cycle of the package graph (self-imports aside) as [a, b, ..., a], or None."""
    graph: dict[str, set[str]] = {}
    for e in edges:
        if e.source_package != e.target_package:
            graph.setdefault(e.source_package, set()).add(e.target_package)
    state: dict[str, int] = {}  # 1: on the stack, 2: done
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def project_imports() -> list[ImportEdge]:
    edges: list[ImportEdge] = []
    for pkg in PROJECT:
        files = sorted((ROOT / pkg).rglob("*.py"))
        assert files, f"no .py file under {pkg}/"
        for path in files:
            rel = path.relative_to(ROOT).as_posix()
            edges.extend(imports_in(path.read_text(encoding="utf-8"), rel))
    return edges


@pytest.fixture(scope="module")
def edges() -> list[ImportEdge]:
    return project_imports()


def test_no_package_imports_a_layer_above_it(edges):
    bad = violations(edges)
    assert not bad, "imports against the layer order (guidance, fdm, comms < aircraft < shoal):\n" + \
        "\n".join(str(e) for e in bad)


def test_the_package_graph_has_no_cycle(edges):
    cycle = cycle_in(edges)
    if cycle:
        example = {(e.source_package, e.target_package): e for e in edges}
        hops = "\n".join(str(example[a, b]) for a, b in zip(cycle, cycle[1:]))
        pytest.fail(f"the packages import each other in a cycle {' -> '.join(cycle)}:\n{hops}")


def test_the_scan_sees_the_imports_it_should(edges):
    """Against a vacuous pass: the reader finds imports known to exist, nested ones included."""
    pairs = {(e.source_package, e.target_package) for e in edges}
    assert {("aircraft", "fdm"), ("aircraft", "comms"), ("shoal", "guidance"), ("shoal", "aircraft")} <= pairs
    nested = [e for e in edges if e.path == "shoal/guarantee.py" and e.target_module == "fdm.roll_response"]
    assert nested, "the function-local import in shoal/guarantee.py was not seen"


@pytest.mark.parametrize("path, source, line, text", [
    ("comms/errors.py", "from shoal.errors import ShoalError\n", 1, "from shoal.errors import ShoalError"),
    ("fdm/jsbsim_fleet.py", "import numpy\n\ndef f():\n    import aircraft.vehicle as v\n", 4,
     "import aircraft.vehicle as v"),
    ("guidance/gvf.py", "class A:\n    if True:\n        from shoal import cli\n", 3, "from shoal import cli"),
    ("aircraft/vehicle.py", "from shoal.errors import ShoalError\n", 1, "from shoal.errors import ShoalError"),
    ("aircraft/vehicle.py", "try:\n    pass\nexcept ImportError:\n    from ..shoal import log\n", 4,
     "from ..shoal import log"),
    ("comms/tlog.py", "import importlib\nm = importlib.import_module('aircraft.companion')\n", 2,
     "m = importlib.import_module('aircraft.companion')"),
    ("shoal/sitl/host.py", "from tools.netem import UdpRelay\n", 1, "from tools.netem import UdpRelay"),
])
def test_an_upward_import_is_caught_with_file_line_and_text(path, source, line, text):
    bad = violations(imports_in(source, path))
    assert len(bad) == 1, bad
    assert str(bad[0]).startswith(f"{path}:{line}: {text}  (")


def test_relative_imports_resolve_against_the_files_package():
    assert resolve_relative("aircraft.companion", False, 1, "vehicle") == "aircraft.vehicle"
    assert resolve_relative("aircraft", True, 1, "vehicle") == "aircraft.vehicle"
    assert resolve_relative("comms.errors", False, 2, None) is None
    ok = imports_in("from .vehicle import Vehicle\nfrom . import param_ranges\n", "aircraft/companion.py")
    assert [e.target_module for e in ok] == ["aircraft.vehicle", "aircraft.param_ranges"]
    assert not violations(ok)


def test_a_cycle_between_bottom_layers_is_caught():
    edges = imports_in("from fdm.geo import GeoOrigin\n", "comms/frames.py") + \
        imports_in("def f():\n    from comms.frames import wrap_pi\n", "fdm/geo.py")
    assert not violations(edges)  # each edge alone is allowed
    assert cycle_in(edges) in (["comms", "fdm", "comms"], ["fdm", "comms", "fdm"])
    assert cycle_in(edges[:1]) is None


def test_the_wheel_ships_every_package_and_no_tool():
    """pyproject's package list is every directory with an ``__init__.py`` under the five packages
    (subpackages such as aircraft.vehicle included: setuptools installs only what it names), every
    directory of the JSBSim model files (data only: setuptools warns that it will stop shipping
    data directories it is not told of) and none of the tools' directories."""
    import tomllib

    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    listed = set(pyproject["tool"]["setuptools"]["packages"])
    code = {init.parent.relative_to(ROOT).as_posix().replace("/", ".")
            for pkg in PACKAGES for init in (ROOT / pkg).rglob("__init__.py")}
    models = ROOT / "aircraft" / "models"
    data = {d.relative_to(ROOT).as_posix().replace("/", ".") for d in [models, *models.rglob("*")]
            if d.is_dir() and "__pycache__" not in d.parts}
    assert not any(name.startswith("aircraft.models") for name in code)  # the models stay data only
    on_disk = code | data
    assert listed == on_disk, f"pyproject lists {sorted(listed - on_disk)} not on disk, misses {sorted(on_disk - listed)}"
    for tool in NOT_INSTALLED:
        assert (ROOT / tool / "__init__.py").is_file()
        assert not any(name == tool or name.startswith(tool + ".") for name in listed)
