"""Which values of each vehicle parameter fly: every parameter swept in short JSBSim flights.

For each parameter of :mod:`aircraft.param_ranges` (the controller gains, the roll limit, the
airspeed envelope), each value is flown once in a fresh :class:`aircraft.vehicle.Vehicle`
(in process, no MAVLink: the value is written straight into the controller, past the
vehicle's range check, so values outside the range are flown too). The flight, 40 s of
simulated time at 120 Hz from level flight at 100 m and 22 m/s:

* t = 1 s: GUIDED, bank +45 deg (clipped to the roll limit) for 8 s, then -45 deg for 8 s;
* t = 17 s: wings level, climb to 140 m; t = 22 s: airspeed 28 m/s; t = 27 s: back to
  100 m, bank +30 deg; t = 32 s: airspeed 16 m/s, bank -30 deg.

A value *flies* when, all the way: the state is finite, the aircraft stays above 40 m
(ground impact), its airspeed above 12 m/s (stall: 0.75 of the 16 m/s minimum it is tuned
for) and below 36 m/s (overspeed: 1.25 of the 28 m/s maximum), its bank within 75 deg and its pitch within 45 deg; and it does what it is told: the
bank within 10 deg of the (clipped) command on average over the last 2 s of each bank
command, the height at least 5 m up at t = 27 s (climbing) and at least 5 m below that at
the end (descending again). ``--mode range`` flies each
parameter's range ends and three values between, and the corners below (all must fly);
(the roll loop's low corner with FF raised to the P + FF rule's least); ``--mode probe`` flies a
wide grid around it, to find where flight ends; ``--mode corners`` flies, for each loop,
all its gains at their low ends and all at their high ends together.

Run on demand: ``.venv/bin/python benchmarks/sweep_params.py [--mode range] [--doc docs/vehicle_params.md]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _doc import load, write_doc  # noqa: E402

from aircraft import param_ranges as pr  # noqa: E402
from aircraft.vehicle import CONTROLLER_GAIN_PARAMS, Vehicle, VehicleConfig  # noqa: E402
from comms.ardupilot import PlaneMode  # noqa: E402

DT_S = 1.0 / 60.0
DURATION_S = 40.0
MIN_ALT_M = 40.0
MIN_AIRSPEED_M_S = 12.0
MAX_AIRSPEED_M_S = 36.0
MAX_BANK_RAD = math.radians(75.0)
MAX_PITCH_RAD = math.radians(45.0)

#: loops whose gains are flown together at their ends (--mode corners)
LOOPS = {
    "roll": ("roll_angle_p_1_s", "roll_rate_max_rad_s", "roll_rate_p_norm_per_rad_s",
             "roll_rate_ff_norm_per_rad_s", "roll_rate_i_norm_per_rad", "roll_i_max_norm"),
    "yaw": ("yaw_rate_p_norm_per_rad_s", "lat_accel_p_norm_per_g", "lat_accel_i_norm_per_g_s", "yaw_i_max_norm"),
    "height": ("alt_p_1_s", "climb_rate_max_m_s", "climb_p_rad_per_m_s", "climb_i_rad_per_m", "pitch_i_max_rad",
               "pitch_max_rad", "pitch_min_rad"),
    "pitch": ("pitch_angle_p_1_s", "pitch_rate_max_rad_s", "pitch_rate_p_norm_per_rad_s",
              "pitch_rate_i_norm_per_rad", "elevator_i_max_norm"),
    "speed": ("speed_p_norm_per_m_s", "speed_i_norm_per_m", "throttle_min_norm", "throttle_max_norm"),
    "scaling": ("scaling_speed_m_s", "scaler_min", "scaler_max"),
}


def fly(gains: dict | None = None, roll_limit_deg: float = 45.0, airspeed_lo_m_s: float = 16.0,
        airspeed_hi_m_s: float = 28.0) -> tuple[bool, str]:
    """One flight (see the module docstring); returns (flew, why not)."""
    cfg = VehicleConfig(port=0, sysid=1, epoch_unix_s=0.0, airspeed_min_m_s=min(14.0, airspeed_lo_m_s),
                        airspeed_max_m_s=max(32.0, airspeed_hi_m_s))
    with Vehicle(cfg) as v:
        if gains:
            v._user_gains = dataclasses.replace(v._user_gains, **gains)
            v._set_armed(True, announce=False)
        ctrl = v._ctrl
        ctrl.bank_limit_rad = math.radians(roll_limit_deg)
        fleet = v.fleet
        n = int(round(DURATION_S / DT_S))
        h0 = v.hold_altitude_m
        bank_err = []  # |bank - command| over the last 2 s of each bank command
        for k in range(n):
            t = k * DT_S
            if k in (int(9.0 / DT_S), int(17.0 / DT_S), int(32.0 / DT_S)) and bank_err:
                e = float(np.mean(bank_err))
                if e > math.radians(10.0):
                    return False, f"bank off the command by {math.degrees(e):.0f} deg (mean) before {t:.0f} s"
                bank_err = []
            if k == int(27.0 / DT_S):
                h_peak = float(v.fleet.state().alt_m[0])
                if h_peak < h0 + 5.0:
                    return False, f"height {h_peak:.0f} m at 27 s: not climbing to {h0 + 40:.0f} m"
            if k == int(1.0 / DT_S):
                v._enter_mode(PlaneMode.GUIDED, failsafe=False, announce=False)
                v.navigating = False
                ctrl.set_bank_command(math.radians(45.0))
            elif k == int(9.0 / DT_S):
                ctrl.set_bank_command(math.radians(-45.0))
            elif k == int(17.0 / DT_S):
                ctrl.set_bank_command(0.0)
                v._set_hold_altitude(h0 + 40.0)
            elif k == int(22.0 / DT_S):
                ctrl.airspeed_sp_m_s = airspeed_hi_m_s
            elif k == int(27.0 / DT_S):
                v._set_hold_altitude(h0)
                ctrl.set_bank_command(math.radians(30.0))
            elif k == int(32.0 / DT_S):
                ctrl.airspeed_sp_m_s = airspeed_lo_m_s
                ctrl.set_bank_command(math.radians(-30.0))
            fleet.step(DT_S)
            col = fleet.block[:, 0]
            st = fleet.state()
            theta = v._rd_theta()
            if not (np.isfinite(col).all() and math.isfinite(theta)):
                return False, f"non-finite at {t:.1f} s"
            if st.alt_m[0] < MIN_ALT_M:
                return False, f"below {MIN_ALT_M:g} m at {t:.1f} s"
            if not MIN_AIRSPEED_M_S <= st.airspeed_m_s[0] <= MAX_AIRSPEED_M_S:
                return False, f"airspeed {st.airspeed_m_s[0]:.1f} m/s at {t:.1f} s"
            if abs(st.bank_rad[0]) > MAX_BANK_RAD:
                return False, f"bank {math.degrees(st.bank_rad[0]):.0f} deg at {t:.1f} s"
            if abs(theta) > MAX_PITCH_RAD:
                return False, f"pitch {math.degrees(theta):.0f} deg at {t:.1f} s"
            tk = t + DT_S
            if (7.0 <= tk < 9.0) or (15.0 <= tk < 17.0) or (30.0 <= tk < 32.0):
                cmd = max(-ctrl.bank_limit_rad, min(ctrl.bank_limit_rad, ctrl.bank_cmd_rad))
                bank_err.append(abs(st.bank_rad[0] - cmd))
        if fleet.state().alt_m[0] > h_peak - 5.0:
            return False, f"height {fleet.state().alt_m[0]:.0f} m at the end: not descending to {h0:.0f} m"
    return True, ""


def range_values(r: pr.ParamRange) -> list[float]:
    return [float(x) for x in np.linspace(r.lo, r.hi, 5)]


def probe_values(r: pr.ParamRange, default: float) -> list[float]:
    span = max(r.hi - r.lo, abs(default), 1e-3)
    vals = {r.lo - 0.5 * span, r.lo - 0.1 * span, r.hi + 0.1 * span, r.hi + 0.5 * span, r.hi + 2 * span,
            3 * r.hi, 10 * r.hi, -abs(default), 0.0, default, *range_values(r)}
    return sorted(vals)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mode", choices=["range", "probe", "corners"], default="range")
    ap.add_argument("--only", nargs="*", default=None, help="gain field names to sweep")
    ap.add_argument("--doc", type=Path, default=None, help="write the results as a markdown page here")
    args = ap.parse_args()
    load0 = load()
    t0 = time.perf_counter()
    defaults = pr.ControllerGains()
    rows = []  # (parameter, value, flew, why)
    if args.mode in ("corners", "range") and not args.only:
        for loop, fields in LOOPS.items():
            for end in ("lo", "hi"):
                g = {f: getattr(pr.GAIN_RANGES[f], end) for f in fields}
                if loop == "roll" and end == "lo":  # the lowest the P + FF rule allows
                    g["roll_rate_ff_norm_per_rad_s"] = 0.3 - g["roll_rate_p_norm_per_rad_s"]
                gains = dataclasses.replace(defaults, **g)
                if pr.gain_combination_error(gains) is not None:
                    rows.append((f"{loop} at {end}", float("nan"), None, pr.gain_combination_error(gains)))
                    continue
                ok, why = fly(g)
                rows.append((f"{loop} at {end}", float("nan"), ok, why))
                print(f"{loop:8s} {end}: {'flies' if ok else why}", flush=True)
    if args.mode != "corners":
        for f, r in pr.GAIN_RANGES.items():
            if args.only and f not in args.only:
                continue
            vals = range_values(r) if args.mode == "range" else probe_values(r, getattr(defaults, f))
            for x in vals:
                g = dataclasses.replace(defaults, **{f: x}) if math.isfinite(x) else None
                if args.mode == "range" and pr.gain_combination_error(g) is not None:
                    continue  # refused by the combination rules: not flown
                ok, why = fly({f: x})
                rows.append((CONTROLLER_GAIN_PARAMS[f], x, ok, why))
                print(f"{CONTROLLER_GAIN_PARAMS[f]:16s} {x:10.4g} {'in ' if r.error(x) is None else 'OUT'} "
                      f"{'flies' if ok else why}", flush=True)
        if not args.only:
            for x in (range_values(pr.ROLL_LIMIT_DEG) if args.mode == "range" else [5, 20, 45, 60, 75, 80, 85]):
                ok, why = fly(roll_limit_deg=x)
                rows.append(("ROLL_LIMIT_DEG", x, ok, why))
                print(f"{'ROLL_LIMIT_DEG':16s} {x:10.4g} {'flies' if ok else why}", flush=True)
            env = pr.AIRSPEED_ENVELOPE
            for lo, hi in ([(env.lo, env.hi), (env.lo, env.lo + 2), (env.hi - 2, env.hi)] if args.mode == "range"
                           else [(12, 28), (13, 28), (16, 34), (16, 36)]):
                ok, why = fly(airspeed_lo_m_s=lo, airspeed_hi_m_s=hi)
                rows.append(("AIRSPEED_MIN..MAX", f"{lo:g}..{hi:g}", ok, why))
                print(f"{'AIRSPEED':16s} {lo:g}..{hi:g} {'flies' if ok else why}", flush=True)
    wall = time.perf_counter() - t0
    flown = [r for r in rows if r[2] is not None]
    failed = [r for r in flown if not r[2]]
    print(f"{len(flown)} flights, {len(failed)} did not fly, {wall:.0f} s")
    if args.doc is not None:
        body = [f"`--mode {args.mode}`: {len(flown)} flights of {DURATION_S:g} s (profile and criteria: "
                "the script's docstring), "
                f"{len(failed)} did not fly; {wall:.0f} s of wall time.", "",
                "| parameter | value | flies | why not |", "| --- | --- | --- | --- |"]
        for name, x, ok, why in rows:
            xs = x if isinstance(x, str) else ("" if not math.isfinite(x) else f"{x:.4g}")
            body.append(f"| {name} | {xs} | {'yes' if ok else 'no' if ok is not None else 'refused'} | {why} |")
        body += ["", "The ranges and their sources:", "", "| parameter | range | unit | source |",
                 "| --- | --- | --- | --- |"]
        for f, r in pr.GAIN_RANGES.items():
            body.append(f"| {CONTROLLER_GAIN_PARAMS[f]} | {r.lo:.4g}..{r.hi:.4g} | {r.unit} | {r.source} |")
        for name, r in (("ROLL_LIMIT_DEG", pr.ROLL_LIMIT_DEG), ("AIRSPEED_MIN/MAX/CRUISE", pr.AIRSPEED_ENVELOPE),
                        ("WP_LOITER_RAD", pr.WP_LOITER_RAD), ("MAV_GCS_SYSID", pr.GCS_SYSID),
                        ("SH_GUIDED_TMO", pr.GUIDED_TIMEOUT_S)):
            body.append(f"| {name} | {r.lo:.4g}..{r.hi:.4g} | {r.unit} | {r.source} |")
        write_doc(args.doc, "Vehicle parameters: safe ranges, measured", body, load0)
    return 1 if (args.mode != "probe" and failed) else 0


if __name__ == "__main__":
    sys.exit(main())
