"""Write docs/scenarios.md from the scenario schema, so the reference never drifts.

Each section's table is rendered from its :class:`~shoal.schema.Key` table in
shoal/scenario.py, shoal/scenario_aircraft.py or shoal/scenario_comms.py.

    python -m shoal.schema_doc > docs/scenarios.md

tests/test_scenario_files.py checks the committed file equals this output.
"""

from __future__ import annotations

import sys

from shoal import scenario as s, scenario_aircraft as air, scenario_comms as comms
from shoal.schema import MAX_DURATION_S, MIN_DT_S, reference_rows

SECTIONS = [
    ("[scenario]", s.SCENARIO_KEYS, "run length, step, logging, documented bands"),
    ("[path]", s.PATH_KEYS, "the closed convex path (phi = 0)"),
    ("[guidance]", s.GUIDANCE_KEYS, "GVF gains and law, sensing, neighbour model"),
    ("[speeds]", s.SPEED_KEYS, "optional generator of every robot's speed, in group order"),
    ("[[group]]", s.GROUP_KEYS, "one table per group of robots"),
    ("[group.init]", s.INIT_KEYS, "how a group starts: explicit, level_set, band or mother_ship"),
    ("[aircraft]", air.AIRCRAFT_KEYS, "fixed-wing (JSBSim) runs only"),
    ("[aircraft.turbulence]", air.TURBULENCE_KEYS, "fixed-wing turbulence"),
    ("[aircraft.vertical]", air.VERTICAL_KEYS, "last-resort vertical separation (guidance.vertical); "
     "safety is then judged on 3D distance"),
    ("[faults]", comms.FAULT_KEYS, "comms faults on the neighbour-state exchange (docs/dropout.md); "
     "each fault is a table or an array of tables"),
    ("scope keys", comms.SCOPE_KEYS, "which links and when: allowed in loss, burst_loss, delay and rate_limit"),
    ("[faults.loss]", comms.LOSS_KEYS, "independent loss"),
    ("[faults.burst_loss]", comms.BURST_KEYS, "Gilbert-Elliott bursty loss, one chain per link"),
    ("[faults.delay]", comms.DELAY_KEYS, "delay and jitter; several delay rules add up"),
    ("[faults.rate_limit]", comms.RATE_KEYS, "at most hz messages per second per link"),
    ("[faults.partition]", comms.PARTITION_KEYS, "no message between sides"),
    ("[faults.silent]", comms.SILENT_KEYS, "aircraft that publish nothing"),
    ("[faults.mavlink_cut]", comms.CUT_KEYS, "companion-autopilot link cut (MAVLink in the loop)"),
    ("[launch]", air.LAUNCH_KEYS, "real aircraft's homes and launch queue (shoal swarm, shoal fly)"),
    ("[stale]", comms.STALE_KEYS, "guidance on stale neighbour states (docs/dropout.md); "
     "giving [faults] or [stale] routes neighbour states through the modelled exchange"),
]


def render() -> str:
    out = ["# Scenario file reference", "",
           "Generated from the scenario schema (`shoal/scenario*.py`) by `python -m shoal.schema_doc`; "
           "do not edit by hand.",
           "A key not listed here is an error; so is a value of the wrong type or out of range.",
           "Lengths are in the path's unit (the seed's L, or metres for fixed-wing runs).", ""]
    for title, keys, what in SECTIONS:
        out += [f"## {title}", "", what, ""] + reference_rows(keys) + [""]
    out += _limits()
    return "\n".join(out)


def _limits() -> list[str]:
    from shoal import resources as r

    return ["## Limits of a run", "",
            f"Checked by `shoal check` (which prints the estimate) and before `shoal run` starts "
            f"(`shoal.resources`); a file beyond them is refused with the keys named:", "",
            f"* `dt_s` >= {MIN_DT_S:g} s, `duration_s` <= {MAX_DURATION_S:g} s, and at most "
            f"{r.MAX_TICKS:,} ticks (`duration_s / dt_s`);",
            f"* at most {r.MAX_AIRCRAFT:,} robots (the groups' `count` summed);",
            f"* the estimated memory (robots x logged ticks x columns, the aircraft's simulators, one "
            f"tick's pairs) at most {r.MEMORY_SHARE:.0%} of the memory available (MemAvailable, and the "
            f"address-space limit when one is set);",
            "* with `--max-cpu-s S`, the estimated CPU time at most S seconds.", "",
            "## summary.json", "",
            "Always valid JSON: a number that is not finite (an infinite real-time factor, the minimum "
            "separation of a run with fewer than two robots in the air, a NaN) is written as `null`. "
            "A run stopped by SIGINT or SIGTERM has `\"interrupted\": \"SIGINT\"` (or `\"SIGTERM\"`) "
            "and `ticks_done`, the last tick logged; otherwise `interrupted` is `null`. Its metrics "
            "cover every row of trajectory.parquet.", ""]


if __name__ == "__main__":
    sys.stdout.write(render())
