"""Every script in examples/ runs as a newcomer would run it (a fresh process, from the
repository root) and prints what its docstring says it shows."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"


def _run(name: str, timeout_s: float = 180.0) -> str:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    p = subprocess.run([sys.executable, str(EXAMPLES / name)], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=timeout_s)
    assert p.returncode == 0, f"examples/{name} exited {p.returncode}:\n{p.stdout}\n{p.stderr}"
    return p.stdout


def _number(pattern: str, text: str) -> float:
    m = re.search(pattern, text)
    assert m, f"no match for {pattern!r} in:\n{text}"
    return float(m.group(1))


def test_every_example_is_tested_and_short():
    tested = {"pair_terms.py", "batch_run.py", "companion_vehicle.py", "zenoh_pair.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested
    for name in tested:
        text = (EXAMPLES / name).read_text()
        assert len(text.splitlines()) <= 60, f"examples/{name} is longer than 60 lines"
        assert text.startswith('"""') and "Run:  python examples/" in text, f"examples/{name}: no docstring"


def test_pair_terms_says_only_a_right_turn_keeps_the_barrier():
    out = _run("pair_terms.py")
    assert _number(r"\|p\| =\s+([\d.]+) m", out) == pytest.approx((60**2 + 8**2) ** 0.5, abs=1e-3)
    assert _number(r"h =\s+(-?[\d.]+)", out) < 0
    assert re.search(r"omega_i = -0\.2 rad/s -> Psi = +\+[\d.]+\s+ok", out)
    assert re.search(r"omega_i = \+0\.2 rad/s -> Psi = +-[\d.]+\s+violates", out)


def test_batch_run_flies_the_pair_without_a_violation():
    out = _run("batch_run.py")
    assert "scenario 'pair-overtaking': 2 robots" in out
    assert _number(r"\n(\d+) ticks", out) == 800  # 8 s at dt 0.01
    assert _number(r"separation violations (\d+)", out) == 0
    assert _number(r"min separation\s+([\d.]+)", out) > _number(r"\(r = ([\d.]+)\)", out)
    assert len(re.findall(r"robot \d at the end", out)) == 2


def test_companion_flies_the_bank_it_streams_over_udp():
    out = _run("companion_vehicle.py")
    assert "arm accepted True, GUIDED accepted True" in out
    assert _number(r"bank flown ([\d.]+) deg", out) == pytest.approx(20.0, abs=1.0)
    rate, expected = (float(x) for x in re.search(r"course rate ([-+][\d.]+) rad/s \(coordinated turn: "
                                                  r"([-+][\d.]+)\)", out).groups())
    assert rate < 0 and rate == pytest.approx(expected, rel=0.05)
    sent = _number(r"attitude targets sent (\d+)", out)
    assert sent >= 100 and _number(r"applied (\d+)", out) >= sent - 1


def test_two_zenoh_companions_see_each_other():
    out = _run("zenoh_pair.py")
    assert "companion 1: peer 2 alive" in out and "companion 2: peer 1 alive" in out
    for me, other in ((1, 2), (2, 1)):
        m = re.search(rf"companion {me} sees aircraft {other}: seq (\d+), .* (\d+) states received", out)
        assert m, out
        assert int(m.group(1)) >= 15 and int(m.group(2)) >= 15  # of 20 published, on loopback
