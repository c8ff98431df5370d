"""The ``shoal`` command line.

    shoal run SCENARIO.toml --out DIR [--force] [--mode batch] [--gvf-law correct|published]
              [--duration S] [--max-cpu-s S] [--plots] [--quiet]
              exit status: 0, 1 (a SITL host lost), 2 (refused), 130 / 143 (SIGINT / SIGTERM:
              stopped at a tick, every finished tick logged, summary "interrupted")
    shoal check SCENARIO.toml [--max-cpu-s S]   validate a scenario file, print what it holds
              and what it will cost (shoal.resources)
    shoal sweep SWEEP.toml --out DIR [--jobs N] [--duration S] [--seeds N] [--keep-logs]
                [--report-only] [--quiet]   a parameter grid x seeds in parallel (shoal.sweep)
                [--scheduler local|tcp://HOST:8786 [--workers N] [--shared-dir DIR]]   on Dask
    shoal fly SCENARIO.toml --id K --autopilot URL [--zenoh ENDPOINT ...] [--takeoff]
              one aircraft's real-time companion (shoal.fly)
    shoal swarm SCENARIO.toml --out DIR (--arduplane BIN | --vehicles shoal) [--speedup K]
              a real-time swarm of autopilots and companions (shoal.flight_swarm)
    shoal keys DIR --aircraft N | --ids LIST [--host NAME] [--force]
              MAVLink signing passphrases and Zenoh TLS identities for a swarm (shoal.keys)
    shoal router --keys DIR [--listen tls/HOST:PORT]   the swarm's secured Zenoh router (shoal.router)

Argument parsing is kept apart from :func:`main_run`, which tests call directly.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path
from typing import TYPE_CHECKING

from comms.terminal import StatusLine
from guidance import GvfLaw
from shoal.errors import ShoalError
from shoal.modes import Mode
from shoal.outdir import write_json

if TYPE_CHECKING:
    from shoal.scenario import Scenario

# Start-up: this module imports only the standard library and small shoal modules, so that
# `shoal --help` and `shoal check` start in a fraction of a second (benchmarks/bench_cli.py).
# numpy, numba's compiled kernels, JSBSim, Zenoh, pyarrow, matplotlib and pymavlink are
# imported inside the command that needs them.


class Progress:
    """A run's progress on ``stream`` (default stderr), called as ``progress(t_s, duration_s,
    wall_s)`` (simulated time, its end and wall time so far, s).

    On a terminal: one line redrawn in place (carriage return) with a bar; :meth:`finish`
    ends it with a newline. Anywhere else (a file, a pipe, a CI log): one plain line per
    report, each ended by a newline, never a carriage return."""

    BAR_CHARS = 24

    def __init__(self, stream=None) -> None:
        self.stream = sys.stderr if stream is None else stream
        self._status = StatusLine(self.stream)  # the terminal logic (comms/terminal.py)
        self.tty = self._status.in_place

    def line(self, t_s: float, duration_s: float, wall_s: float) -> str:
        """The report without line control: fraction, simulated and wall time, speed."""
        frac = min(1.0, max(0.0, t_s / duration_s)) if duration_s > 0 else 1.0
        rtf = f"x{t_s / wall_s:.1f}" if wall_s > 0 else "x-"
        text = (f"t = {t_s:7.2f} / {duration_s:.2f} s ({100 * frac:5.1f} %)  wall {wall_s:6.1f} s  "
                f"{rtf} real time")
        if not self.tty:
            return "  " + text
        full = int(round(frac * self.BAR_CHARS))
        return f"  [{'#' * full}{'.' * (self.BAR_CHARS - full)}] {text}"

    def __call__(self, t_s: float, duration_s: float, wall_s: float) -> None:
        self._status.show(self.line(t_s, duration_s, wall_s))

    def finish(self) -> None:
        """End the redrawn line (terminal only; plain lines are already whole)."""
        self._status.end()


def main_run(sc: Scenario, out_dir: Path, *, plots: bool = False, quiet: bool = False,
             mavlink=None, hosts: int = 2, realtime: bool = False, keys: Path | None = None,
             insecure: bool = False, stop=None, tick_timeout_s: float = 60.0,
             workers: int | str = 1) -> dict:
    """Run a loaded scenario, write its outputs, return the summary.

    ``mavlink``: :class:`shoal.mavlink_loop.MavlinkOptions` for MAVLink in the loop.
    ``workers``: JSBSim worker processes of a batch run (``shoal run --workers``), or
    ``"auto"`` (``shoal.fleets.auto_workers``: one per core where they pay, else one).
    ``stop``: a :class:`shoal.interrupt.StopOnSignal` (SIGINT / SIGTERM end the run at a
    tick, logs whole, summary ``interrupted``)."""
    from shoal import batch

    if workers == "auto":
        from shoal.fleets import auto_workers

        workers = auto_workers(sc, mavlink is not None)

    progress = None if quiet else Progress()
    try:
        if sc.mode is Mode.SITL:
            if workers > 1:
                raise ShoalError(f"{sc.source}: --workers splits a batch run's JSBSim fleet; SITL spreads its "
                                 f"aircraft over host processes with --hosts (drop --workers)")
            from shoal.sitl import run_sitl

            return run_sitl(sc, out_dir, hosts=hosts, progress=progress, realtime=realtime, keys=keys,
                            insecure=insecure, stop=stop, tick_timeout_s=tick_timeout_s)
        res = batch.run(sc, out_dir, progress=progress, mavlink=mavlink, stop=stop, workers=workers)
    finally:
        if progress is not None:
            progress.finish()
    if plots:
        from shoal.plots import plot_run

        res.summary["plots"] = [str(p) for p in plot_run(out_dir, sc)]
        write_json(Path(out_dir) / "summary.json", res.summary)
    return res.summary


def _brief(s: dict) -> str:
    keys = ["scenario", "n_robots", "n_launched", "min_separation", "separation_violations",
            "max_abs_path_error", "final_max_abs_path_error", "final_max_abs_orbit_error",
            "max_abs_omega", "omega_limit", "wall_time_s", "real_time_factor"]
    lines = []
    for k in keys:
        v = s.get(k)
        if v is None:
            continue
        lines.append(f"  {k:28s} {v:.4g}" if isinstance(v, float) else f"  {k:28s} {v}")
    return "\n".join(lines)


def _workers(text: str) -> int | str:
    """``--workers``: a whole number >= 1, or ``auto`` (kept as "auto": main_run decides)."""
    if text == "auto":
        return "auto"  # resolved per run by main_run (shoal.fleets.auto_workers)
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1 or 'auto', got {text!r}")
    return n


def _utc_time(text: str) -> float:
    """``--tlog-start``: an ISO-8601 time (no offset = UTC) as Unix seconds."""
    from datetime import datetime, timezone

    try:
        when = datetime.fromisoformat(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an ISO-8601 time: {text!r} (e.g. 2026-05-01T12:00:00Z)") from None
    if when.tzinfo is None:
        when = when.replace(tzinfo=timezone.utc)
    return when.timestamp()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="shoal", description="Fixed-wing swarm flight on a convex "
                                "closed path: GVF path following and C3BF overtaking.")
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run a scenario and write trajectory.parquet and summary.json")
    r.add_argument("scenario", type=Path, help="scenario TOML file")
    r.add_argument("--out", type=Path, required=True,
                   help="output directory (created; refused if it holds a run, unless --force)")
    r.add_argument("--force", action="store_true", help="replace the run already in --out")
    r.add_argument("--max-cpu-s", type=float, default=None, metavar="S",
                   help="refuse a scenario whose estimated CPU time exceeds S seconds (shoal check shows it)")
    r.add_argument("--tick-timeout", type=float, default=60.0, metavar="S",
                   help="--mode sitl: a host that has not finished a tick in S seconds is dropped (lost)")
    r.add_argument("--mode", choices=[m.value for m in Mode], default=None,
                   help="override the scenario's mode")
    r.add_argument("--gvf-law", choices=[g.value for g in GvfLaw], default=None,
                   help="override the GVF feed-forward law (correct = along p_dot, default; "
                        "published = along m_d, as in the seed's simulations)")
    r.add_argument("--duration", type=float, default=None, help="override duration_s (s)")
    r.add_argument("--plots", action="store_true", help="also write trajectories.png and panels.png")
    r.add_argument("--mavlink", action="store_true",
                   help="fly every aircraft through its own MAVLink endpoint (JSBSim scenarios)")
    r.add_argument("--tlog", action="store_true",
                   help="with --mavlink (refused without it): record each aircraft's link as "
                        "DIR/tlogs/aircraft_NNN.tlog")
    r.add_argument("--tlog-start", type=_utc_time, default=None, metavar="ISO-8601",
                   help="UTC time of the run's start in the .tlogs and the vehicles' SYSTEM_TIME, e.g. "
                        "2026-05-01T12:00:00Z (no offset = UTC; default: the wall clock at the start)")
    r.add_argument("--quiet", action="store_true", help="no progress line")
    r.add_argument("--workers", type=_workers, default="auto", metavar="N|auto",
                   help="fly the JSBSim aircraft in N worker processes, the guidance in this one in "
                        "lockstep; the logs are bit-identical whatever N. Default auto: one per core (at most "
                        "one per 10 aircraft) for a JSBSim batch run of at least 3000 aircraft-seconds (aircraft x simulated s), one "
                        "process for shorter runs, other backends, --mavlink and --mode sitl (which refuse "
                        "an N > 1)")
    r.add_argument("--hosts", type=int, default=2,
                   help="--mode sitl: number of host processes the aircraft are spread over")
    r.add_argument("--realtime", action="store_true",
                   help="--mode sitl: pace the lockstep clock by the wall clock")
    r.add_argument("--keys", type=Path, default=None, metavar="DIR",
                   help="--mode sitl: key directory made by `shoal keys` (default: a new one in OUT/keys)")
    r.add_argument("--insecure", action="store_true",
                   help="--mode sitl, lab use only: plain TCP Zenoh without authentication or access control")
    c = sub.add_parser("check", help="validate a scenario file")
    c.add_argument("scenario", type=Path)
    c.add_argument("--max-cpu-s", type=float, default=None, metavar="S",
                   help="also refuse the scenario if its estimated CPU time exceeds S seconds")
    w = sub.add_parser("sweep", help="run a grid of scenario parameters x seeds in parallel; "
                       "results.csv and report.md")
    w.add_argument("sweep", type=Path, help="sweep TOML file (see README, 'Sweeps')")
    w.add_argument("--out", type=Path, required=True,
                   help="output directory: results.csv, report.md, plots, runs/ (resumed if present)")
    w.add_argument("--force", action="store_true",
                   help="use --out even if it holds a single run (summary.json, trajectory.parquet, telemetry.csv)")
    w.add_argument("--jobs", type=int, default=None, help="worker processes (default: os.cpu_count())")
    w.add_argument("--duration", type=float, default=None, help="override every run's duration_s (s)")
    w.add_argument("--seeds", type=int, default=None, help="override the number of seeds (0..N-1)")
    w.add_argument("--keep-logs", action="store_true",
                   help="keep each run's trajectory.parquet and constraints.parquet in runs/<run_id>/")
    w.add_argument("--report-only", action="store_true",
                   help="run nothing; rewrite report.md and the plots from results.csv")
    w.add_argument("--scheduler", default=None, metavar="ADDR",
                   help="run on Dask (pip install -e '.[dask]' from the checkout): 'local' starts a LocalCluster here, "
                        "tcp://HOST:8786 uses a running cluster (default: local worker processes)")
    w.add_argument("--workers", type=int, default=None, metavar="N",
                   help="--scheduler local: worker processes (default: os.cpu_count())")
    w.add_argument("--shared-dir", type=Path, default=None, metavar="DIR",
                   help="--scheduler: workers write runs/<run_id>/ under DIR, a path every worker and this "
                        "machine see (default: --out for local; else the run directories are sent back)")
    w.add_argument("--quiet", action="store_true", help="no progress lines")
    f = sub.add_parser("fly", help="one aircraft's companion in real time: its autopilot over MAVLink, "
                       "its neighbours over Zenoh")
    f.add_argument("scenario", type=Path, help="scenario TOML file (fixed-wing, with [aircraft])")
    f.add_argument("--id", type=int, required=True, dest="aid", help="this aircraft's index in the scenario")
    f.add_argument("--autopilot", required=True, metavar="URL",
                   help="udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or DEVICE,BAUD (e.g. /dev/ttyUSB0,57600)")
    f.add_argument("--sysid", type=int, default=None, help="the autopilot's system id (default: id + 1; 0 = first heard)")
    f.add_argument("--zenoh", action="append", default=[], metavar="ENDPOINT",
                   help="Zenoh endpoint to connect to, e.g. tcp/192.168.1.10:7447 (repeatable); none: "
                        "peer mode with multicast scouting on the local network")
    f.add_argument("--zenoh-prefix", default="shoal/swarm", help="key prefix of this swarm (default %(default)s)")
    f.add_argument("--duration", type=float, default=None, help="hand back after this many seconds of guidance")
    f.add_argument("--launch-at", type=float, default=None, metavar="UNIX_S",
                   help="with --takeoff: take off at this time of the autopilot's clock (a launch queue)")
    f.add_argument("--end-at", type=float, default=None, metavar="UNIX_S",
                   help="hand back at this time of the autopilot's clock")
    f.add_argument("--take-control", action="store_true",
                   help="once airborne, switch to GUIDED itself (default: wait for the pilot to select GUIDED)")
    f.add_argument("--age-by", choices=["sender", "arrival"], default="sender",
                   help="age neighbour states by the sender's autopilot clock (GPS time, default) or by their "
                        "arrival on this computer's clock (SITL, whose clocks drift apart)")
    f.add_argument("--at-end", choices=["park", "handback"], default="park",
                   help="at the planned end: stop the targets so GUIDED flies to the park point (default), "
                        "or set the --handback mode")
    f.add_argument("--takeoff", action="store_true",
                   help="SITL: set TAKEOFF and arm an aircraft on the ground (never done otherwise)")
    f.add_argument("--handback", choices=["RTL", "LOITER"], default="RTL",
                   help="mode set when the companion hands the aircraft back (default %(default)s)")
    f.add_argument("--rate", type=float, default=20.0, help="attitude target rate, Hz (10-25)")
    f.add_argument("--decide-on", choices=["arrival", "own"], default="arrival",
                   help="decide on each own position report and as soon as a neighbour state within "
                        "sensing range arrives (arrival, the default), or on own reports only (own)")
    f.add_argument("--exchange", choices=["all", "spatial"], default="all",
                   help="neighbour states: to every companion (all, the default) or keyed by cells of the "
                        "sensing range, each companion hearing the 3 x 3 cells around it (spatial: fewer "
                        "deliveries in a large swarm; companions of either kind hear each other)")
    f.add_argument("--max-decision-hz", type=float, default=100.0,
                   help="at most this many decisions (bank targets) a second on arrivals (default 100; "
                        "on a serial autopilot link it is lowered so that targets take at most half the line: "
                        "45 at 57600 baud, signed)")
    f.add_argument("--out", type=Path, default=None, help="directory for fly_K.csv and fly_K.json")
    f.add_argument("--progress", action="store_true", help="print phases and a line every 5 s")
    f.add_argument("--keys", type=Path, default=None, metavar="DIR",
                   help="the swarm's key directory (made by `shoal keys`): this aircraft's Zenoh TLS identity "
                        "and MAVLink signing passphrase")
    f.add_argument("--signing-key", type=Path, default=None, metavar="FILE",
                   help="MAVLink signing passphrase file (default: DIR/mavlink/aircraft-K.passphrase of --keys)")
    f.add_argument("--insecure", action="store_true",
                   help="lab use only: plain TCP Zenoh without authentication or access control, unsigned MAVLink")
    s = sub.add_parser("swarm", help="a real-time swarm: N autopilots (ArduPlane SITL or shoal's own "
                       "vehicles), a Zenoh router and N shoal fly companions")
    s.add_argument("scenario", type=Path, help="scenario TOML file (fixed-wing, with [aircraft] and [launch])")
    s.add_argument("--out", type=Path, required=True, help="output directory (must not hold a run)")
    s.add_argument("--arduplane", default=None, metavar="BIN",
                   help="ArduPlane SITL binary (default: $SHOAL_ARDUPLANE)")
    s.add_argument("--vehicles", choices=["arduplane", "shoal"], default="arduplane",
                   help="autopilots to fly: ArduPlane SITL or shoal's own simulated vehicle")
    s.add_argument("--speedup", type=float, default=1.0, help="ArduPlane SITL --speedup (default 1)")
    s.add_argument("--duration", type=float, default=None,
                   help="seconds of flight after the last launch (default: the scenario's duration_s)")
    s.add_argument("--plots", action="store_true", help="also write swarm_xy.png and swarm_separation.png")
    s.add_argument("--kill", action="append", default=[], metavar="K@T",
                   help="SIGKILL companion K at T s after the last launch (repeatable)")
    s.add_argument("--cut-zenoh", action="append", default=[], metavar="K@T",
                   help="close companion K's Zenoh session at T s after the last launch (repeatable)")
    s.add_argument("--keys", type=Path, default=None, metavar="DIR",
                   help="key directory made by `shoal keys` (default: a new one in OUT/keys)")
    s.add_argument("--insecure", action="store_true",
                   help="lab use only: plain TCP Zenoh without authentication or access control, unsigned MAVLink")
    s.add_argument("--force", action="store_true", help="replace an earlier run in --out")
    s.add_argument("--exchange", choices=["all", "spatial"], default="all",
                   help="every companion's neighbour exchange (shoal fly --exchange; default all)")
    s.add_argument("--decide-on", choices=["arrival", "own"], default="arrival",
                   help="every companion's decision rule (shoal fly --decide-on; default arrival)")
    s.add_argument("--quiet", action="store_true", help="no progress lines")
    k = sub.add_parser("keys", help="make a swarm's key directory: MAVLink signing passphrases and Zenoh "
                       "TLS identities (one per aircraft and one for the launcher)")
    k.add_argument("dir", type=Path, help="key directory to create (mode 0700)")
    g = k.add_mutually_exclusive_group(required=True)
    g.add_argument("--aircraft", type=int, default=None, metavar="N", help="aircraft ids 0..N-1")
    g.add_argument("--ids", default=None, metavar="LIST", help="aircraft ids, e.g. 0,2,5 or 0-9")
    k.add_argument("--host", action="append", default=[], metavar="NAME",
                   help="a host name or address the Zenoh router is reached by, besides localhost/127.0.0.1 "
                        "(repeatable)")
    k.add_argument("--force", action="store_true", help="replace the keys in DIR")
    o = sub.add_parser("router", help="the swarm's Zenoh router for a real flight: mutual TLS with the "
                       "launcher's identity and the swarm's access control")
    o.add_argument("--keys", type=Path, required=True, metavar="DIR", help="key directory made by `shoal keys`")
    o.add_argument("--listen", default="tls/0.0.0.0:7447", metavar="ENDPOINT",
                   help="TLS endpoint to listen on (default %(default)s)")
    o.add_argument("--prefix", default="shoal/swarm", help="the swarm's key prefix (default %(default)s; "
                   "the companions' --zenoh-prefix)")
    og = o.add_mutually_exclusive_group()
    og.add_argument("--aircraft", type=int, default=None, metavar="N", help="roster: aircraft 0..N-1")
    og.add_argument("--ids", default=None, metavar="LIST", help="roster, e.g. 0,2,5 or 0-9 (default: every "
                    "aircraft in the key directory)")
    o.add_argument("--report", type=float, default=10.0, metavar="S", help="print connections every S seconds")
    o.add_argument("--duration", type=float, default=None, metavar="S", help="stop after S seconds")
    return p


_INSECURE_WARNING = ("WARNING: --insecure: Zenoh without TLS or access control and MAVLink unsigned; anyone "
                     "who reaches the network or the radio can forge neighbours or command the aircraft. "
                     "Lab use only.")


def main_router(args: argparse.Namespace) -> int:
    """``shoal router``."""
    from shoal.keys import open_keys, parse_ids
    from shoal.router import main_router as router

    try:
        if args.aircraft is not None:
            ids = list(range(args.aircraft))
        elif args.ids is not None:
            ids = parse_ids(args.ids)
        else:
            ids = open_keys(args.keys).aircraft_ids()
        if not ids:
            raise ShoalError(f"{args.keys}: no aircraft in the roster")
        if not args.report > 0:
            raise ShoalError(f"--report must be positive, got {args.report}")
        return router(args.keys, args.listen, args.prefix, ids, report_s=args.report, duration_s=args.duration)
    except ShoalError as exc:
        print(f"shoal: error: {exc}", file=sys.stderr)
        return 2


def main_keys(args: argparse.Namespace) -> int:
    """``shoal keys``."""
    from shoal.keys import main_keys as keys, parse_ids

    try:
        if args.aircraft is not None:
            if not 1 <= args.aircraft <= 10000:
                raise ShoalError(f"--aircraft must be 1..10000, got {args.aircraft}")
            ids = list(range(args.aircraft))
        else:
            ids = parse_ids(args.ids)
        return keys(args.dir, ids, hosts=tuple(args.host), force=args.force)
    except ShoalError as exc:
        print(f"shoal: error: {exc}", file=sys.stderr)
        return 2


def main_fly(args: argparse.Namespace) -> int:
    """``shoal fly``."""
    from comms.ardupilot import PlaneMode
    from comms.zenoh_link import ZenohConfig
    from shoal.fly import FlyConfig, main_fly as fly

    from shoal.keys import open_keys

    try:
        if args.insecure:
            if args.keys is not None or args.signing_key is not None:
                raise ShoalError("--insecure with --keys/--signing-key: choose one")
            print(_INSECURE_WARNING, file=sys.stderr)
            keys = None
        elif args.keys is None:
            raise ShoalError("no key material: give --keys DIR (made by `shoal keys DIR --aircraft N`), "
                             "or --insecure for an open lab network")
        else:
            keys = open_keys(args.keys)
        z = (ZenohConfig(prefix=args.zenoh_prefix, mode="client", connect=tuple(args.zenoh)) if args.zenoh
             else ZenohConfig(prefix=args.zenoh_prefix, mode="peer", multicast_scouting=True))
        cfg = FlyConfig(aid=args.aid, autopilot=args.autopilot, zenoh=z, duration_s=args.duration,
                        takeoff=args.takeoff, handback=PlaneMode[args.handback], out=args.out,
                        target_system=args.sysid, rate_hz=args.rate, progress=args.progress,
                        launch_at_unix_s=args.launch_at, end_at_unix_s=args.end_at,
                        take_control=args.take_control, age_by=args.age_by, at_end=args.at_end,
                        keys=keys, signing_key_file=args.signing_key, insecure=args.insecure,
                        decide_on=args.decide_on, max_decision_hz=args.max_decision_hz,
                        exchange=args.exchange)
        return fly(args.scenario, cfg)
    except (ShoalError, ValueError) as exc:
        print(f"shoal: error: {exc}", file=sys.stderr)
        return 2


def main_swarm(args: argparse.Namespace) -> int:
    """``shoal swarm``."""
    import os

    from shoal.flight_swarm import SwarmOptions, parse_fault, run_swarm

    previous = _interrupt_on_sigterm()
    try:
        faults = tuple(parse_fault(x, "kill") for x in args.kill) + tuple(
            parse_fault(x, "cut_zenoh") for x in args.cut_zenoh)
        opts = SwarmOptions(vehicles=args.vehicles, arduplane=args.arduplane or os.environ.get("SHOAL_ARDUPLANE"),
                            speedup=args.speedup, duration_s=args.duration, plots=args.plots, faults=faults,
                            progress=not args.quiet, keys=args.keys, insecure=args.insecure,
                            force=args.force, exchange=args.exchange, decide_on=args.decide_on)
        if args.insecure:
            if args.keys is not None:
                raise ShoalError("--insecure with --keys: choose one")
            print(_INSECURE_WARNING, file=sys.stderr)
        from shoal.scenario import load

        sc = load(args.scenario)
        s = run_swarm(sc, args.out, opts)
    except ShoalError as exc:
        print(f"shoal: error: {exc}", file=sys.stderr)  # the shape of every shoal run / sweep error
        return 2
    except KeyboardInterrupt as exc:
        print(f"\nshoal: {'terminated' if isinstance(exc, _Terminated) else 'interrupted'}; autopilots "
              f"and companions stopped, logs so far in {args.out}", file=sys.stderr)
        return 143 if isinstance(exc, _Terminated) else 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    print(f"{sc.name}: {s['n_aircraft']} aircraft ({s['vehicles']}), min separation {s['min_separation_3d_m']} m "
          f"(3D), {s['pair_ticks_below_r_3d']} pair-ticks < r = {s['r']:g} m; {s['overtakes']} overtakes, "
          f"{s['overtakes_outside']} on the outside -> {args.out}/summary.json")
    bad = [a for a in s["aircraft"] if a["exit_code"] not in (0,)]
    for a in bad:
        print(f"  aircraft {a['aircraft']}: {a['reason']} (exit {a['exit_code']})")
    return 0 if s["pair_ticks_below_r_3d"] == 0 else 1


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the main thread stands."""


def _raise_terminated(signum, frame) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a second SIGTERM during the clean-up kills
    raise _Terminated()


def _interrupt_on_sigterm():
    """SIGTERM stops a long command like Ctrl-C does (workers stopped, files closed), instead
    of killing the process where it stands. Returns the previous handler (None: not set)."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGTERM, _raise_terminated)


def main_sweep(args: argparse.Namespace) -> int:
    """``shoal sweep``: run (or resume) a sweep, then write its report."""
    from shoal.report import write_report
    from shoal.sweep import load_sweep, run_sweep

    if args.jobs is not None and args.jobs < 1:
        print(f"shoal: error: --jobs must be >= 1, got {args.jobs}", file=sys.stderr)
        return 2
    dask_flags = [f for f, v in (("--workers", args.workers), ("--shared-dir", args.shared_dir)) if v is not None]
    if args.scheduler is None and dask_flags:
        print(f"shoal: error: {dask_flags[0]} is for --scheduler (a Dask cluster)", file=sys.stderr)
        return 2
    if args.scheduler is not None and args.jobs is not None:
        print("shoal: error: --jobs is for the local worker processes; with --scheduler local give --workers",
              file=sys.stderr)
        return 2
    if args.workers is not None and args.workers < 1:
        print(f"shoal: error: --workers must be >= 1, got {args.workers}", file=sys.stderr)
        return 2
    previous = _interrupt_on_sigterm()
    try:
        sw = load_sweep(args.sweep, seeds=args.seeds, duration_s=args.duration)
        failed = 0
        if not args.report_only:
            from shoal.outdir import prepare

            prepare(args.out, force=args.force, resume=("results.csv",))  # a sweep resumes its own results
            if args.scheduler is None:
                res = run_sweep(sw, args.out, jobs=args.jobs, keep_logs=args.keep_logs,
                                progress=None if args.quiet else _sweep_progress)
            else:
                from shoal.sweep_dask import DaskEngine  # imported only here: distributed is slow to import

                with DaskEngine(args.scheduler, workers=args.workers, shared_dir=args.shared_dir) as engine:
                    res = run_sweep(sw, args.out, keep_logs=args.keep_logs, engine=engine,
                                    progress=None if args.quiet else _sweep_progress)
            failed = res.errors
            print(f"{sw.name}: {res.total} runs: {res.skipped} already done, {res.ok} ok, "
                  f"{res.errors} failed in {res.wall_time_s:.1f} s -> {res.results}")
        elif not (Path(args.out) / "results.csv").exists():
            print(f"shoal: error: {args.out}/results.csv: not found (nothing to report)", file=sys.stderr)
            return 2
        print(f"{sw.name}: wrote {write_report(sw, args.out)}")
    except ShoalError as exc:
        print(f"shoal: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        print(f"\nshoal: {'terminated' if isinstance(exc, _Terminated) else 'interrupted'}; finished runs "
              f"are in {args.out}/results.csv, the same command resumes", file=sys.stderr)
        return 143 if isinstance(exc, _Terminated) else 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return 1 if failed else 0


def _sweep_progress(line: str) -> None:
    sys.stderr.write(line + "\n")
    sys.stderr.flush()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.cmd == "sweep":
        return main_sweep(args)
    if args.cmd == "fly":
        return main_fly(args)
    if args.cmd == "swarm":
        return main_swarm(args)
    if args.cmd == "keys":
        return main_keys(args)
    if args.cmd == "router":
        return main_router(args)
    from shoal import resources
    from shoal.interrupt import StopOnSignal
    from shoal.outdir import prepare
    from shoal.scenario import load

    if args.cmd == "run" and args.tlog and not args.mavlink:
        # a .tlog records the MAVLink links that --mavlink opens; without them there is nothing to
        # record, and turning MAVLink on behind the user's back changes what is simulated
        print("shoal: error: --tlog needs --mavlink: a .tlog records each aircraft's MAVLink link, which "
              "only --mavlink opens (add --mavlink, or drop --tlog)", file=sys.stderr)
        return 2
    if args.cmd == "run" and args.tlog_start is not None and not args.mavlink:
        print("shoal: error: --tlog-start needs --mavlink: it sets the start time of the .tlogs and of the "
              "vehicles' SYSTEM_TIME, which only --mavlink runs have", file=sys.stderr)
        return 2
    try:
        sc = load(args.scenario)
        if args.cmd == "check":
            est = resources.check(sc, max_cpu_s=args.max_cpu_s)
            print(f"{args.scenario}: ok: scenario {sc.name!r}, {sc.n} robots in "
                  f"{len(sc.groups)} group(s), {sc.duration_s:g} s at dt {sc.dt_s:g} s")
            print(f"  estimate: {est.describe()}")
            from shoal.guarantee import assess, format_report

            a = assess(sc)
            if a is not None:
                print(format_report(a))
            return 0
        if args.mode is not None:
            from dataclasses import replace

            sc = replace(sc, mode=Mode(args.mode))
        if args.gvf_law is not None:
            sc = sc.with_gvf_law(GvfLaw(args.gvf_law))
        if args.duration is not None:
            sc = sc.with_duration(args.duration)
        resources.check(sc, max_cpu_s=args.max_cpu_s, hosts=args.hosts if sc.mode is Mode.SITL else 1)
        mav = None
        if args.mavlink:
            from shoal.mavlink_loop import MavlinkOptions

            mav = MavlinkOptions(tlog=args.tlog, start_unix_s=args.tlog_start)
        if args.insecure and sc.mode is Mode.SITL:
            print(_INSECURE_WARNING, file=sys.stderr)
        prepare(args.out, force=args.force)
        with StopOnSignal() as stop:
            summary = main_run(sc, args.out, plots=args.plots, quiet=args.quiet, mavlink=mav,
                               hosts=args.hosts, realtime=args.realtime, keys=args.keys,
                               insecure=args.insecure, stop=stop, tick_timeout_s=args.tick_timeout,
                               workers=args.workers)
    except ShoalError as exc:
        print(f"shoal: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\nshoal: interrupted; logs written so far are kept", file=sys.stderr)
        return 130
    print(f"{sc.name}: wrote {args.out}/trajectory.parquet, summary.json"
          + (", plots" if args.plots else ""))
    print(_brief(summary))
    return run_status(summary)


def run_status(summary: dict) -> int:
    """The exit status of ``shoal run`` from its summary: 128 + the signal that interrupted
    it (130 SIGINT, 143 SIGTERM), 1 when a SITL host was lost (its aircraft's log ends
    early), else 0."""
    from shoal.interrupt import exit_status

    if summary.get("interrupted"):
        print(f"shoal: interrupted by {summary['interrupted']} after tick {summary.get('ticks_done')}; "
              f"every finished tick is in the log", file=sys.stderr)
        return exit_status(summary["interrupted"])
    if summary.get("lost_hosts"):
        print(f"shoal: SITL hosts lost: {', '.join(summary['lost_hosts'])}; the run is incomplete",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
