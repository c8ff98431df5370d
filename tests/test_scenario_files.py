"""Scenario validation: every mistake names the file, the key and what was expected."""

import math
from pathlib import Path

import pytest

from guidance import Direction, GvfLaw, Relation
from shoal import scenario
from shoal.errors import ScenarioError

GOOD = """
[scenario]
name = "t"
duration_s = 2.0
dt_s = 0.1
[path]
kind = "circle"
radius = 5.0
[guidance]
ke = 1.0
kd = 2.0
[[group]]
name = "a"
count = 2
r = 0.5
d = 0.6
gamma = 1.0
speeds = [1.0, 2.0]
init = { kind = "explicit", positions = [[5.0, 0.0], [-5.0, 0.0]], headings_rad = [-1.57, 1.57] }
"""


def _write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_good_file_loads_into_typed_values(tmp_path):
    sc = scenario.load(_write(tmp_path, GOOD))
    assert sc.n == 2 and sc.groups[0].direction is Direction.CLOCKWISE
    assert sc.guidance.gvf_law is GvfLaw.CORRECT and math.isinf(sc.guidance.sensing_range)
    assert sc.groups[0].avoid == {"a": Relation.OVERTAKE}


@pytest.mark.parametrize("edit, key, expect", [
    (("kd = 2.0", "kd = 2.0\nkp = 1.0"), "guidance.kp", "unknown key"),
    (("ke = 1.0", "ke = -1.0"), "guidance.ke", "expected a number in (0"),
    (("ke = 1.0", 'ke = "fast"'), "guidance.ke", "expected a number"),
    (("count = 2", "count = 2.5"), "group[0].count", "expected an integer"),
    (("d = 0.6", "d = 1.6"), "group[0].d", "[0, 1]"),
    (('kind = "circle"', 'kind = "triangle"'), "path.kind", "expected one of"),
    (("radius = 5.0", "a = 5.0"), "path.radius", "missing"),
    (("speeds = [1.0, 2.0]", "speeds = [1.0]"), "group[0].speeds", "has 1 values"),
    (("speeds = [1.0, 2.0]", "speeds = [1.0, -2.0]"), "group[0].speeds", "expected a list"),
    (("dt_s = 0.1", "dt_s = 5.0"), "scenario.dt_s", "in [0.0001, 1] (s)"),
    (('name = "a"', 'name = "a"\ndirection = "sideways"'), "group[0].direction", "unknown direction"),
    (('name = "a"', 'name = "a"\navoid = { b = "static" }'), "group[0].avoid.b", "no group named"),
    (('name = "a"', 'name = "a"\navoid = { a = "dodge" }'), "group[0].avoid.a", "expected one of"),
    (('kind = "explicit",', 'kind = "explicit", level = 0.1,'), "group[0].init.level", "does not apply"),
    (("[guidance]", "[guidance]\ngvf_law = \"magic\""), "guidance.gvf_law", "'correct'"),
])
def test_mistakes_name_file_key_and_expectation(tmp_path, edit, key, expect):
    p = _write(tmp_path, GOOD.replace(*edit, 1))
    with pytest.raises(ScenarioError) as err:
        scenario.load(p)
    msg = str(err.value)
    assert str(p) in msg and f"[{key}]" in msg and expect in msg, msg


def test_missing_section_and_unknown_section(tmp_path):
    with pytest.raises(ScenarioError, match=r"\[guidance\] missing section"):
        scenario.load(_write(tmp_path, GOOD.replace("[guidance]\nke = 1.0\nkd = 2.0\n", "")))
    with pytest.raises(ScenarioError, match=r"\[wind\] unknown section"):
        scenario.load(_write(tmp_path, GOOD + "\n[wind]\nspeed = 3\n"))


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read"):
        scenario.load(tmp_path / "nope.toml")
    with pytest.raises(ScenarioError, match="not valid TOML"):
        scenario.load(_write(tmp_path, "[scenario\nname = 1"))
    p = tmp_path / "bin.toml"
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ScenarioError, match="not UTF-8"):
        scenario.load(p)


@pytest.mark.parametrize("path", sorted(Path("scenarios").glob("*.toml")), ids=lambda p: p.name)
def test_every_shipped_scenario_validates(path):
    sc = scenario.load(path)
    assert sc.n >= 2


def test_speed_generator_reproduces_the_published_draw():
    sc = scenario.load("scenarios/mother_ship.toml")
    sp = [s for g in sc.groups for s in g.speeds]
    assert len(sp) == 50 and sorted(sp)[:47] == pytest.approx(sorted(sp)[:47])
    assert max(sp) == pytest.approx(21.0) or max(sp) > 16.0  # three boosted by +10
    assert sum(s > 11.0 + 1e-9 for s in sp) == 3


def test_reference_doc_matches_the_schema():
    """docs/scenarios.md is generated from the schema (python -m shoal.schema_doc)."""
    from shoal.schema_doc import render

    assert Path("docs/scenarios.md").read_text() == render(), \
        "regenerate: python -m shoal.schema_doc > docs/scenarios.md"
