"""Small JSBSim scenarios for tests: one group of aircraft at explicit starts, as TOML text,
and the shipped mother-ship scenario cut down."""

import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def fw_mother_ship(count: int, duration_s: float, name: str):
    """scenarios/fw_mother_ship.toml with ``count`` aircraft, the last one boosted, flying
    ``duration_s`` (its settle time too): parked on the ship, launched one by one."""
    from shoal import scenario

    with open(ROOT / "scenarios" / "fw_mother_ship.toml", "rb") as f:
        doc = tomllib.load(f)
    doc["group"][0]["count"] = count
    doc["speeds"]["boost_last"] = 1
    doc["scenario"]["duration_s"] = doc["scenario"]["settle_s"] = float(duration_s)
    return scenario.parse(doc, name)



def fw_scenario(*, name: str, duration_s: float, speeds, positions, headings_rad, aircraft: str = "",
                guidance: str = "", path: str = 'kind = "circle"\nradius = 300.0', tail: str = "") -> str:
    """TOML of a fixed-wing scenario (r = 12 m, C3BF margin 6 m, 10 Hz guidance); ``aircraft``,
    ``guidance`` and ``tail`` are extra lines for those sections and after the group."""
    return f"""
[scenario]
name = "{name}"
backend = "jsbsim"
duration_s = {duration_s}
dt_s = 0.1
[aircraft]
altitude_m = 100.0
r_margin_m = 6.0
{aircraft}
[path]
{path}
[guidance]
kd = 1.0
sensing_range = 400.0
{guidance}
[[group]]
name = "a"
count = {len(speeds)}
r = 12.0
d = 0.6
gamma = 7e-5
speeds = {list(map(float, speeds))}
init = {{ kind = "explicit", positions = {[list(map(float, p)) for p in positions]}, headings_rad = {list(map(float, headings_rad))} }}
{tail}
"""
