"""Every command in README.md's code blocks is run by a test.

README.md's code blocks are ```sh blocks of commands, one a line (a trailing ``# ...`` is a
comment). HOW below says, for each command, how it is tested:

* RUN: run as written, from a scratch directory holding the repository's scenarios/ and
  sweeps/ (so its runs/ and keys/ land there), with ``shoal`` as ``python -m shoal.cli``
  and ``python`` as this interpreter, the checkout first on PYTHONPATH. ``extra`` is a
  stated shortening appended to the command (``--duration`` for long flights);
* MAPPED: a command that cannot run here as written (it runs the whole suite, waits for an
  autopilot on a serial port, or flies minutes of real time) names the tests that run it or
  the same code path; they are checked to exist;
* ARDUPLANE: needs the ArduPlane SITL binary; skipped, saying so, unless SHOAL_ARDUPLANE is set.

A README command without an entry in HOW fails test_every_readme_command_has_a_test, and so
does an entry no README command has.
"""

from __future__ import annotations

import ast
import json
import os
import re
import shlex
import socket
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"


@dataclass(frozen=True)
class Run:
    extra: str = ""  # appended to the command: a stated shortening
    expect: str = ""  # a regular expression its stdout + stderr must match
    files: tuple[str, ...] = ()  # files it must write, relative to the scratch directory


@dataclass(frozen=True)
class Mapped:
    tests: tuple[str, ...]  # "tests/test_x.py::test_name"
    why: str


@dataclass(frozen=True)
class Arduplane:
    extra: str


HOW = {
    "make demo": Run("--duration 5", r"min_separation",
                     ("runs/mother_ship/summary.json", "runs/mother_ship/trajectories.png")),  # the recipe: below
    "make test": Mapped(("tests/test_readme.py::test_the_ci_runs_the_readme_test_command",),
                        "the whole suite: CI's .ci/run runs exactly this command"),
    "shoal check scenarios/fw_mother_ship.toml": Run("", r"ok: scenario 'fw-mother-ship'.*\n(.*\n)*.*design margin"),
    "shoal run scenarios/pair_overtaking.toml --out runs/pair --plots":
        Run("", r"min_separation", ("runs/pair/trajectory.parquet", "runs/pair/panels.png")),
    "shoal run scenarios/fw_mother_ship.toml --out runs/fw_ms --plots":
        Run("--duration 5", r"min_separation", ("runs/fw_ms/trajectory.parquet", "runs/fw_ms/trajectories.png")),
    "shoal run scenarios/fw_mother_ship.toml --out runs/fw_ms2 --workers 2":
        Run("--duration 5", r"min_separation", ("runs/fw_ms2/trajectory.parquet",)),
    "shoal run scenarios/fw_mother_ship.toml --out runs/fw_mav --mavlink --tlog":
        Run("--duration 5", r"min_separation", ("runs/fw_mav/tlogs/aircraft_000.tlog",)),
    "shoal run scenarios/fw_counter_rotating.toml --out runs/sitl --mode sitl --hosts 2":
        Run("--duration 3", r"min_separation", ("runs/sitl/trajectory.parquet",)),
    "python -m aircraft.vehicle --sysid 1 --port 14561 --gcs 127.0.0.1:14550":
        Mapped(("tests/test_readme.py::test_the_vehicle_and_the_companion_commands_fly_together",),
               "runs until stopped: run with the companion, on a free port, for a few seconds"),
    "python -m aircraft.companion --vehicle 127.0.0.1:14561 --sysid 1 --bank-deg 10 --duration 5":
        Mapped(("tests/test_readme.py::test_the_vehicle_and_the_companion_commands_fly_together",),
               "needs the vehicle above"),
    "shoal keys keys/ --aircraft 5 --host 192.168.1.10": Run("", "", ("keys/mavlink/aircraft-4.passphrase",)),
    "shoal router --keys keys/ --listen tls/0.0.0.0:7447":
        Mapped(("tests/test_zenoh_security.py::test_shoal_router_as_a_process_admits_the_roster_and_enforces_the_acl",),
               "runs until stopped; the test runs the command on a free port with its own keys"),
    "shoal fly scenarios/arduplane_ellipse.toml --id 2 --autopilot /dev/ttyUSB0,57600 "
    "--zenoh tls/192.168.1.10:7447 --keys keys/":
        Mapped(("tests/test_fly.py::test_sigterm_makes_shoal_fly_hand_the_aircraft_back",
                "tests/test_fly.py::test_fly_joins_the_path_then_hands_back_when_its_telemetry_stops",
                "tests/test_keys.py::test_shoal_fly_without_keys_or_insecure_is_refused_before_it_touches_anything"),
               "needs an autopilot on a serial port: the tests fly `shoal fly` against shoal's vehicle over UDP"),
    'shoal swarm scenarios/arduplane_ellipse.toml --arduplane "$SHOAL_ARDUPLANE" --out runs/ap --plots':
        Arduplane("--duration 60"),
    "shoal run scenarios/fw_link_cut.toml --out runs/fw_link_cut --mavlink --plots":
        Mapped(("tests/test_link_cut.py::test_it_falls_back_to_loiter_after_the_guided_timeout",
                "tests/test_link_cut.py::test_no_two_aircraft_come_closer_than_r"),
               "the cut comes at t = 40 s: the tests fly the whole scenario with MAVLink in the loop"),
    "shoal sweep sweeps/mother_ship_gains.toml --out runs/gains":
        Run("--duration 2 --seeds 1", r"\[18/18\]", ("runs/gains/results.csv", "runs/gains/report.md")),
    "shoal sweep sweeps/mother_ship_gains.toml --out runs/gains_dask --scheduler local --workers 2":
        Run("--duration 2 --seeds 1", r"\[18/18\](.*\n)*.*dashboard|dashboard(.*\n)*.*\[18/18\]",
            ("runs/gains_dask/results.csv", "runs/gains_dask/report.md")),
}


def readme_blocks() -> list[tuple[str, list[str]]]:
    """(language, lines) of every fenced code block of README.md."""
    blocks, lang, lines = [], None, []
    for line in README.read_text().splitlines():
        if line.startswith("```"):
            if lang is None:
                lang, lines = line[3:].strip(), []
            else:
                blocks.append((lang, lines))
                lang = None
        elif lang is not None:
            lines.append(line)
    assert lang is None, "README.md: a code block is not closed"
    return blocks


def readme_commands() -> list[str]:
    cmds = []
    for lang, lines in readme_blocks():
        for line in lines:
            cmd = re.sub(r"\s+#.*$", "", line).strip()
            if cmd and not cmd.startswith("#"):
                cmds.append(cmd)
    return cmds


def _argv(cmd: str) -> list[str]:
    argv = shlex.split(os.path.expandvars(cmd))
    if argv[0] == "shoal":
        return [sys.executable, "-m", "shoal.cli", *argv[1:]]
    if argv[0] == "python":
        return [sys.executable, *argv[1:]]
    raise AssertionError(f"README command {cmd!r}: the test runs `shoal ...` and `python ...` only")


def _env() -> dict:
    return dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p))


def _scratch(tmp_path: Path) -> Path:
    for d in ("scenarios", "sweeps"):
        (tmp_path / d).symlink_to(ROOT / d, target_is_directory=True)
    return tmp_path


def _demo_command() -> str:
    """The shoal command of the Makefile's demo recipe, as a README command."""
    lines = (ROOT / "Makefile").read_text().splitlines()
    recipe = lines[lines.index(next(x for x in lines if x.startswith("demo:"))) + 1]
    assert recipe.startswith("\t$(VENV)/bin/shoal "), recipe
    return recipe.strip().replace("$(VENV)/bin/shoal", "shoal", 1)


# --------------------------------------------------------------------------- the table


def test_readme_is_short_and_its_blocks_are_commands():
    n = len(README.read_text().splitlines())
    assert n <= 260, f"README.md has {n} lines; it is meant to be at most about 250"
    langs = {lang for lang, _ in readme_blocks()}
    assert langs == {"sh"}, f"README.md code blocks must be ```sh (commands): found {langs}"


def test_every_readme_command_has_a_test():
    cmds = readme_commands()
    missing = [c for c in cmds if c not in HOW]
    assert not missing, "README commands no test runs (add them to HOW in tests/test_readme.py): " + repr(missing)
    stale = [c for c in HOW if c not in cmds]
    assert not stale, f"HOW entries no README command has: {stale!r}"


def test_mapped_tests_exist():
    for cmd, how in HOW.items():
        if not isinstance(how, Mapped):
            continue
        for node in how.tests:
            file, name = node.split("::")
            tree = ast.parse((ROOT / file).read_text())
            names = {f.name for f in ast.walk(tree) if isinstance(f, ast.FunctionDef)}
            assert name in names, f"{cmd!r} is mapped to {node}, which does not exist"


def test_readme_links_exist():
    text = README.read_text()
    for target in re.findall(r"\]\(([^)#]+)\)", text):
        assert (ROOT / target).exists(), f"README.md links to {target}, which does not exist"


def test_the_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text().strip().splitlines()
    assert ci[-1] == "make test"
    lines = (ROOT / "Makefile").read_text().splitlines()
    test_recipe = lines[lines.index(next(x for x in lines if x.startswith("test:"))) + 1]
    assert test_recipe.strip() == "$(PY) -m pytest -q"


# --------------------------------------------------------------------------- the commands


@pytest.mark.parametrize("cmd", [c for c, h in HOW.items() if isinstance(h, Run)])
def test_readme_command_runs(cmd, tmp_path):
    how = HOW[cmd]
    real = _demo_command() if cmd == "make demo" else cmd
    argv = _argv(real) + shlex.split(how.extra)
    cwd = _scratch(tmp_path)
    p = subprocess.run(argv, cwd=cwd, env=_env(), capture_output=True, text=True, timeout=600)
    out = p.stdout + p.stderr
    assert p.returncode == 0, f"{real} {how.extra} exited {p.returncode}:\n{out[-3000:]}"
    assert "Traceback" not in out, out[-3000:]
    if how.expect:
        assert re.search(how.expect, out), f"{real}: no {how.expect!r} in:\n{out[-3000:]}"
    for f in how.files:
        assert (cwd / f).is_file(), f"{real} {how.extra} did not write {f}"
    for summary in cwd.glob("runs/*/summary.json"):
        s = json.loads(summary.read_text())
        if "separation_violations" in s:
            assert s["separation_violations"] == 0, f"{real}: {summary} has violations"


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_the_vehicle_and_the_companion_commands_fly_together(tmp_path):
    """The two commands of the vehicle section, as written, except a free port for 14561 and
    the vehicle's --duration (it runs until stopped)."""
    vehicle, companion = (c for c in HOW if c.startswith(("python -m aircraft.vehicle", "python -m aircraft.companion")))
    port = str(_free_udp_port())
    v = subprocess.Popen(_argv(vehicle.replace("14561", port)) + ["--duration", "30", "--quiet"], cwd=tmp_path,
                         env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        c = subprocess.run(_argv(companion.replace("14561", port)), cwd=tmp_path, env=_env(), capture_output=True,
                           text=True, timeout=120)
    finally:
        v.terminate()
        v_out, _ = v.communicate(timeout=30)
    out = c.stdout + c.stderr
    assert c.returncode == 0, f"companion exited {c.returncode}:\n{out}\nvehicle:\n{v_out}"
    assert "mode GUIDED" in out, out
    assert "Traceback" not in v_out, v_out


def test_the_arduplane_swarm_command(tmp_path):
    cmd = next(c for c, h in HOW.items() if isinstance(h, Arduplane))
    if not os.environ.get("SHOAL_ARDUPLANE"):
        pytest.skip("SHOAL_ARDUPLANE is not set: the README's ArduPlane swarm command needs the SITL binary")
    argv = _argv(cmd) + shlex.split(HOW[cmd].extra) + ["--quiet"]
    cwd = _scratch(tmp_path)
    p = subprocess.run(argv, cwd=cwd, env=_env(), capture_output=True, text=True, timeout=1800)
    assert p.returncode == 0, (p.stdout + p.stderr)[-3000:]
    s = json.loads((cwd / "runs/ap/summary.json").read_text())
    assert s["pair_ticks_below_r_3d"] == 0, s.get("closest_pair")
