"""``shoal swarm``: a whole swarm of real-time companions over real autopilots.

    shoal swarm SCENARIO.toml --out DIR [--arduplane BIN | --vehicles shoal] [--speedup K]
                [--duration S] [--plots] [--kill K@T] [--cut-zenoh K@T]

What it starts, all on this machine:

* one autopilot per aircraft: ArduPlane SITL (``--arduplane BIN``: aircraft i is ArduPilot
  instance ``-I i``, system id i + 1, its home on the scenario's ``[launch]`` line or
  circle; SERIAL2 tcp:5763+10i is the companion's, SERIAL1 tcp:5762+10i this recorder's,
  SERIAL0 tcp:5760+10i is not used: it is MAVLink channel 0, which ArduPilot always
  accepts unsigned, see below) or shoal's own simulated vehicle (``--vehicles shoal``: one
  process each, created in the air over its home at its launch slot, as if it had just
  taken off, with ``--signing-key`` its passphrase file);
* a Zenoh router (a session in router mode, in this process) and one ``shoal fly``
  process per aircraft, a client of the router, started at its slot of the launch queue
  (``[launch].interval_s``) with ``--takeoff`` for ArduPlane;
* a recorder: its own MAVLink connection to every autopilot, logging their telemetry
  (``telemetry.csv``, line by line) independently of the companions.

MAVLink signing (unless ``insecure``): each companion signs with its aircraft's passphrase
from the key directory and, with ArduPlane, gives the autopilot the key before arming
(``shoal fly``). ArduPilot then refuses unsigned frames on every channel but channel 0
(``accept_unsigned_callback`` in ArduPilot's ``libraries/GCS_MAVLink/GCS_Signing.cpp``:
channel 0, USB on a flight controller, SERIAL0 in SITL, always; RADIO_STATUS and RADIO
everywhere), so the companion is on SERIAL2, never on SERIAL0. The recorder stays on
SERIAL1 and signs with the same key (the launcher holds every aircraft's key), so its
stream requests are still taken once signing is on.

At the end it writes ``trajectory.parquet`` (the autopilots' telemetry), ``summary.json``
(separation recomputed from that telemetry: pair-ticks < r at 10 Hz, in 3D and in the
horizontal plane; overtakes and on which side; every companion's exit, CPU, latency and
turn-rate tracking) and, with ``--plots``, ``swarm_xy.png`` and ``swarm_separation.png``.

Faults for drills and tests: ``--kill K@T`` sends SIGKILL to companion K at T s after the
last launch (its autopilot is left to its own fallback); ``--cut-zenoh K@T`` sends it
SIGUSR1, which closes its Zenoh session (the companion must notice and hand back).
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shoal import lifeline, outdir
from shoal.errors import ShoalError

RECORD_HZ = 10.0
GRID_HZ = 10.0
JOIN_WINDOW_S = 20.0
TAIL_S = 20.0  # telemetry recorded after the last companion ended (parking / handed back), s
GAP_S = 1.0  # no report for longer than this: the aircraft is unobserved there (not interpolated)
JOIN_TOL_M = 5.0  # joined: first within 5 m of the path after taking control
PASS_WINDOW_RAD = 0.3  # abreast: within this angle about the path's centre  # "joined": median distance from the path over the last 20 s under shoal
ARDUPLANE_PORT0 = 5760
#: TCP ports of ArduPlane SITL instance i: ARDUPLANE_PORT0 + 10 i + offset (SITL's convention:
#: SERIAL0 +0, SERIAL1 +2, SERIAL2 +3). SERIAL0 is MAVLink channel 0, which ArduPilot accepts
#: unsigned regardless of the key (GCS_Signing.cpp accept_unsigned_callback), so the companion
#: must not be there; it is on SERIAL2; the recorder is on SERIAL1, where it always was.
RECORDER_PORT_OFFSET = 2
COMPANION_PORT_OFFSET = 3
BOOT_S = 30.0  # ArduPlane SITL: GPS and EKF ready 16-20 s after boot with five running (its README)
TAKEOFF_S = 25.0  # from the launch slot to flying under shoal (arming retries, climb to join height)
AIRBORNE_M = 5.0


class SwarmError(ShoalError):
    """A swarm that cannot be started as asked."""


@dataclass(frozen=True)
class Fault:
    kind: str  # "kill" or "cut_zenoh"
    aid: int
    after_s: float  # after the last launch (simulated seconds)


def parse_fault(text: str, kind: str) -> Fault:
    aid, sep, t = text.partition("@")
    if not sep or not aid.isdigit():
        raise SwarmError(f"--{kind.replace('_', '-')} expects K@T (aircraft K, T seconds after the last launch), "
                         f"got {text!r}")
    try:
        after = float(t)
    except ValueError:
        raise SwarmError(f"--{kind.replace('_', '-')} {text!r}: T must be a number of seconds") from None
    if not after >= 0:
        raise SwarmError(f"--{kind.replace('_', '-')} {text!r}: T must be >= 0")
    return Fault(kind, int(aid), after)


@dataclass
class SwarmOptions:
    vehicles: str = "arduplane"  # or "shoal"
    arduplane: str | None = None
    speedup: float = 1.0
    duration_s: float | None = None  # flight after the last launch; default: the scenario's duration
    plots: bool = False
    faults: tuple[Fault, ...] = ()
    progress: bool = True
    boot_timeout_s: float = 120.0
    keys: Path | None = None  # a key directory made by `shoal keys`; None: one is made in OUT/keys
    insecure: bool = False  # lab use: no Zenoh TLS/ACL and no MAVLink signing
    force: bool = False  # --out may hold an earlier run, replaced
    exchange: str = "all"  # each shoal fly's --exchange: "all" or "spatial" (keyed by cells)
    decide_on: str = "arrival"  # each shoal fly's --decide-on: "arrival" or "own" (own position reports only)


def _free_port(kind: int = socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _port_free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _cpu_s(pid: int) -> float | None:
    """User + system CPU seconds of a live process (Linux /proc), None if unreadable."""
    try:
        parts = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(parts[11]) + int(parts[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


class _Recorder:
    """Its own MAVLink link to every autopilot; one CSV row per position report."""

    COLUMNS = ("wall_s", "aircraft", "boot_s", "t_s", "lat_deg", "lon_deg", "x_m", "y_m", "z_m", "vx_m_s",
               "vy_m_s", "mode", "armed", "bank_rad")

    def __init__(self, sc, urls: dict[int, str], path: Path, request: bool,
                 keys: dict[int, bytes] | None = None) -> None:
        """``keys``: aircraft id -> MAVLink signing key (the recorder signs its own requests
        with it, and verifies the telemetry); None: unsigned."""
        from aircraft.companion import Companion, CompanionConfig

        ac = sc.aircraft
        self.sc = sc
        self.urls = dict(urls)
        self.request = request
        self.obs: dict[int, object] = {}
        self._f = open(path, "w", newline="")
        self._w = csv.writer(self._f)
        self._w.writerow(self.COLUMNS)
        self._last: dict[int, float] = {}
        self._flushed = time.monotonic()
        self._cfg = lambda aid: CompanionConfig(  # noqa: E731
            url=self.urls[aid], target_system=aid + 1, own_system=250, origin_lat_deg=ac.origin_lat_deg,
            origin_lon_deg=ac.origin_lon_deg, origin_h_m=ac.origin_h_m,
            telemetry_hz=((33, RECORD_HZ), (30, RECORD_HZ), (2, 1.0)) if request else (),
            signing_key=None if keys is None else keys[aid], signing_link_id=1)
        self._Companion = Companion
        self.rows = 0

    def attach(self, aid: int) -> None:
        if aid not in self.obs:
            self.obs[aid] = self._Companion(self._cfg(aid))

    def poll(self) -> None:
        now = time.monotonic()
        for aid, c in self.obs.items():
            c.step(now - getattr(c, "_rec_last", now))
            c._rec_last = now
            v = c.view
            if v.position_time_s is None or self._last.get(aid) == v.time_boot_s:
                continue
            self._last[aid] = v.time_boot_s
            t = v.time_boot_s + v.unix_offset_s if v.unix_offset_s is not None else math.nan
            x, y, z = v.pos_enu_m
            vx, vy, _ = v.vel_enu_m_s
            self._w.writerow([time.time(), aid, v.time_boot_s, t, v.lat_deg, v.lon_deg, x, y, z, vx, vy,
                              v.mode.name if v.mode is not None else v.custom_mode, int(v.armed), v.bank_rad])
            self.rows += 1
        if now - self._flushed > 1.0:
            self._f.flush()
            self._flushed = now

    def latest_time(self) -> float | None:
        """The newest autopilot time (the swarm's time base) any aircraft reported."""
        ts = [c.view.time_boot_s + c.view.unix_offset_s for c in self.obs.values()
              if c.view.unix_offset_s is not None and math.isfinite(c.view.time_boot_s)]
        return max(ts) if ts else None

    def fds(self) -> list[int]:
        return [f for c in self.obs.values() if (f := c.link.fileno()) >= 0]

    def close(self) -> None:
        for c in self.obs.values():
            c.close()
        self._f.flush()
        os.fsync(self._f.fileno())
        self._f.close()


def _write_parm(path: Path, sc) -> Path:
    lines = [f"TKOFF_ALT {sc.launch.takeoff_alt_m:g}"]
    path.write_text("\n".join(lines) + "\n")
    return path


def run_swarm(sc, out_dir: str | Path, opts: SwarmOptions) -> dict:
    """Fly scenario ``sc`` as a real-time swarm (see the module docstring); returns the summary."""
    import select

    import zenoh

    from comms.zenoh_link import ZenohConfig
    from fdm.geo import GeoOrigin, enu_to_geodetic
    from shoal.scenario import LaunchSpec

    if sc.aircraft is None:
        raise SwarmError(f"{sc.source}: shoal swarm flies fixed-wing scenarios ([aircraft])")
    if sc.launch is None:
        sc = _with_launch(sc, LaunchSpec())
    n = sum(g.count for g in sc.groups)
    if opts.vehicles == "arduplane":
        if not opts.arduplane:
            raise SwarmError("--arduplane BIN is needed (ArduPlane SITL binary), or --vehicles shoal")
        binary = Path(opts.arduplane)
        if not (binary.is_file() and os.access(binary, os.X_OK)):
            raise SwarmError(f"--arduplane {binary}: not an executable file")
        if n > 25:
            raise SwarmError(f"{n} ArduPlane instances: ports 5760 + 10 i would run past 6000; fly at most 25")
    elif opts.vehicles != "shoal":
        raise SwarmError(f"--vehicles must be arduplane or shoal, got {opts.vehicles!r}")
    if not opts.speedup > 0:
        raise SwarmError(f"--speedup must be positive, got {opts.speedup}")
    if opts.exchange not in ("all", "spatial"):
        raise SwarmError(f"--exchange must be all or spatial, got {opts.exchange!r}")
    if opts.decide_on not in ("arrival", "own"):
        raise SwarmError(f"--decide-on must be arrival or own, got {opts.decide_on!r}")
    for f in opts.faults:
        if not 0 <= f.aid < n:
            raise SwarmError(f"fault on aircraft {f.aid}: the scenario has aircraft 0..{n - 1}")
    out = outdir.prepare(out_dir, force=opts.force)  # no earlier run (unless --force), no planted links
    fly_dir = out / "fly"
    fly_dir.mkdir(exist_ok=True)
    keystore = None
    if not opts.insecure:
        from shoal.keys import create_keys, open_keys

        # the run's own keys: made afresh for every run (--force replaces an earlier run's)
        keystore = (open_keys(opts.keys, range(n)) if opts.keys is not None
                    else create_keys(out / "keys", range(n), force=(out / "keys").exists()))
    la = sc.launch
    ac = sc.aircraft
    origin = GeoOrigin(ac.origin_lat_deg, ac.origin_lon_deg, ac.origin_h_m)
    homes = la.home_enu(n)
    duration = float(opts.duration_s if opts.duration_s is not None else sc.duration_s)
    K = float(opts.speedup)
    prefix = f"shoal/swarm{os.getpid()}"
    # secured (default): TLS with mutual authentication, the launcher's identity, and the
    # swarm's access control (comms/zenoh_acl.py); --insecure: today's open tcp
    router = f"{'tcp' if keystore is None else 'tls'}/127.0.0.1:{_free_port()}"
    say = (lambda s: sys.stderr.write(f"[swarm] {s}\n")) if opts.progress else (lambda s: None)  # noqa: E731
    procs: dict[str, subprocess.Popen] = {}
    logs = []
    cpu: dict[str, float] = {}
    urls_fly: dict[int, str] = {}
    urls_rec: dict[int, str] = {}
    env = dict(os.environ)
    env.setdefault("PYTHONUNBUFFERED", "1")
    if keystore is None:
        hub_cfg = ZenohConfig(prefix=prefix, mode="router", listen=(router,))
    else:
        from comms.zenoh_acl import secured_router

        hub_cfg = secured_router(prefix, router, keystore, range(n))
    session = zenoh.open(hub_cfg.to_zenoh())
    epoch = int(time.time())  # the swarm's time base at the first launch slot is epoch + BOOT_S
    recorder = None
    summary: dict = {}
    try:
        # ---------------------------------------------------------- autopilots
        if opts.vehicles == "arduplane":
            busy = [p for i in range(n) for p in (ARDUPLANE_PORT0 + 10 * i + k for k in (0, 2, 3))
                    if not _port_free(p)]
            if busy:
                raise SwarmError(f"TCP ports {busy} are in use (another ArduPlane SITL swarm on this machine?): "
                                 f"instance i needs 5760, 5762 and 5763 + 10 i")
            parm = _write_parm(out / "shoal.parm", sc)
            # one time base for every instance: they boot together (SERIAL0 not waiting for its
            # client) from one --start-time, so their SYSTEM_TIME clocks agree (SITL's GPS time
            # is the start time plus the simulated time since boot)
            defaults = [str(p.resolve()) for p in (binary.parent / "plane.parm", parm) if p.exists()]
            for i in range(n):
                lat, lon, _ = enu_to_geodetic(homes[i, 0], homes[i, 1], 0.0, origin)
                wd = out / "ardupilot" / str(i)
                wd.mkdir(parents=True, exist_ok=True)
                cmd = [str(binary.resolve()), "--model", "plane", "--speedup", f"{K:g}", "-I", str(i),
                       "--defaults", ",".join(defaults), "--sysid", str(i + 1), "-w",
                       "--serial0", "tcp:0", "--start-time", str(epoch),
                       "--home", f"{float(lat):.7f},{float(lon):.7f},{ac.origin_h_m:g},{la.heading_deg % 360:g}"]
                lf = open(wd / "arduplane.log", "w")
                logs.append(lf)
                # every child is tied to this process (shoal.lifeline): if it is killed outright,
                # the kernel sends them SIGTERM (a companion hands back, a vehicle or ArduPlane ends)
                procs[f"arduplane{i}"] = subprocess.Popen(lifeline.command(cmd), cwd=wd, stdout=lf,
                                                          stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                                          start_new_session=True)
                urls_fly[i] = f"tcp:127.0.0.1:{ARDUPLANE_PORT0 + 10 * i + COMPANION_PORT_OFFSET}"  # SERIAL2
                urls_rec[i] = f"tcp:127.0.0.1:{ARDUPLANE_PORT0 + 10 * i + RECORDER_PORT_OFFSET}"  # SERIAL1
            say(f"{n} ArduPlane SITL instances starting (speedup {K:g})")
        else:
            for i in range(n):
                urls_fly[i] = urls_rec[i] = f"udpout:127.0.0.1:{_free_port(socket.SOCK_DGRAM)}"
        rec_keys = None
        if keystore is not None:
            from comms.mavlink_signing import key_from_passphrase

            rec_keys = {i: key_from_passphrase(keystore.passphrase(i)) for i in range(n)}
        recorder = _Recorder(sc, urls_rec, out / "telemetry.csv", request=opts.vehicles == "arduplane",
                             keys=rec_keys)
        fly_cmd = [sys.executable, "-m", "shoal.cli", "fly", str(sc.source)]
        t_last_launch = (n - 1) * la.interval_s
        pending_faults = sorted(opts.faults, key=lambda f: f.after_s)

        def start_fly(i: int) -> None:
            cmd = fly_cmd + ["--id", str(i), "--autopilot", urls_fly[i], "--zenoh", router,
                             "--zenoh-prefix", prefix, "--out", str(fly_dir), "--progress"]
            cmd += ["--age-by", "arrival"]  # SITL clocks drift apart (docs/fly.md): age by arrival
            cmd += ["--exchange", opts.exchange, "--decide-on", opts.decide_on]
            cmd += ["--insecure"] if keystore is None else ["--keys", str(keystore.root)]
            if opts.vehicles == "arduplane":  # slots and the end on the autopilots' common clock
                cmd += ["--takeoff", "--launch-at", f"{epoch + BOOT_S + la.launch_time_s(i):.3f}",
                        "--end-at", f"{epoch + BOOT_S + t_last_launch + TAKEOFF_S + duration:.3f}"]
            else:  # shoal's vehicles: created at their slot, on this machine's clock
                cmd += ["--end-at", f"{wall_epoch + t_last_launch + duration:.3f}", "--handback", "LOITER",
                        "--take-control"]
            lf = open(fly_dir / f"fly_{i}.log", "w")
            logs.append(lf)
            procs[f"fly{i}"] = subprocess.Popen(lifeline.command(cmd), stdout=lf, stderr=subprocess.STDOUT,
                                                stdin=subprocess.DEVNULL, env=env, start_new_session=True)

        def start_vehicle(i: int) -> None:
            port = int(urls_fly[i].rsplit(":", 1)[1])
            spec = {"sysid": i + 1, "port": port, "lat": ac.origin_lat_deg, "lon": ac.origin_lon_deg,
                    "h": ac.origin_h_m, "x": float(homes[i, 0]), "y": float(homes[i, 1]),
                    "course_deg": la.heading_deg, "alt": la.join_alt_m + 5.0,
                    "airspeed": float(_speeds(sc)[i]), "bank_limit_deg": math.degrees(ac.bank_limit_rad),
                    "signing_key_file": None if keystore is None else str(keystore.passphrase_file(i))}
            lf = open(fly_dir / f"vehicle_{i}.log", "w")
            logs.append(lf)
            procs[f"vehicle{i}"] = subprocess.Popen(
                lifeline.command([sys.executable, "-m", "shoal.flight_swarm", "vehicle", json.dumps(spec)]),
                stdout=lf, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env, start_new_session=True)

        # ------------------------------------------------------------ the flight
        t0 = time.monotonic()
        wall_epoch = time.time()
        if opts.vehicles == "arduplane":
            for i in range(n):  # every companion at once; each takes off at its slot
                start_fly(i)
            launched = set(range(n))
            t_ref = epoch + BOOT_S  # faults: T s after the last launch, on the autopilots' clock
            sim = lambda: recorder.latest_time() - t_ref if recorder.latest_time() else (time.monotonic() - t0) * K - BOOT_S  # noqa: E731,E501
        else:
            launched = set()
            sim = lambda: time.monotonic() - t0  # noqa: E731
        next_attach = time.monotonic() + 1.0
        died: set[str] = set()
        tail_end = None
        unreachable: set[int] = set()
        end_sim = None
        last_progress = 0.0
        while True:
            s = sim()
            for i in range(n):
                if i not in launched and s >= la.launch_time_s(i):
                    start_vehicle(i)
                    time.sleep(0.3)
                    start_fly(i)
                    launched.add(i)
                    say(f"aircraft {i} launched at t = {s:.0f} s")
            if time.monotonic() >= next_attach:
                next_attach = time.monotonic() + 1.0
                for i in launched:
                    try:
                        recorder.attach(i)
                    except Exception as exc:  # the autopilot's port is not up yet: try again in 1 s
                        if i not in unreachable:
                            unreachable.add(i)
                            say(f"recorder: aircraft {i} not reachable yet ({exc}); retrying")
            while pending_faults and s >= t_last_launch + pending_faults[0].after_s:
                f = pending_faults.pop(0)
                p = procs.get(f"fly{f.aid}")
                if p is not None and p.poll() is None:
                    cpu[f"fly{f.aid}"] = _cpu_s(p.pid) or 0.0
                    p.send_signal(signal.SIGKILL if f.kind == "kill" else signal.SIGUSR1)
                    say(f"fault: {f.kind} companion {f.aid} at t = {s:.0f} s")
            recorder.poll()
            dead = [nm for nm, p in procs.items() if not nm.startswith("fly") and p.poll() is not None
                    and nm not in died]
            for nm in dead:  # an autopilot that dies mid-run: its companion will hand back; say so now
                died.add(nm)
                say(f"{nm} exited (status {procs[nm].returncode}): see its log in {out}")
            flies = [procs[f"fly{i}"] for i in range(n) if f"fly{i}" in procs]
            if len(flies) == n and all(p.poll() is not None for p in flies):
                if tail_end is None:  # go on recording: the aircraft parking or handed back are still flying
                    tail_end = time.monotonic() + TAIL_S / K
                    say(f"every companion has ended; recording {TAIL_S:g} s more")
                elif time.monotonic() >= tail_end:
                    break
            if end_sim is None and (time.monotonic() - t0) * K > (t_last_launch + duration + TAKEOFF_S + BOOT_S
                                                                  + 60.0 + opts.boot_timeout_s):
                say("companions still running long after the end: stopping them")
                for p in flies:
                    if p.poll() is None:
                        p.send_signal(signal.SIGTERM)
                end_sim = s
            if opts.progress and time.monotonic() - last_progress > 10.0:
                last_progress = time.monotonic()
                say(f"t = {s:6.0f} / {t_last_launch + duration:.0f} s, {len(launched)} launched, "
                    f"{recorder.rows} telemetry rows")
            fds = recorder.fds()
            if fds:
                select.select(fds, [], [], 0.02)
            else:
                time.sleep(0.02)
        for name, p in procs.items():
            if p.poll() is None:
                cpu.setdefault(name, _cpu_s(p.pid) or 0.0)
        wall = time.monotonic() - t0
    finally:
        if recorder is not None:
            recorder.close()
        for name, p in procs.items():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for name, p in procs.items():
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for lf in logs:
            lf.close()
        session.close()
    summary = analyse(sc, out, n=n, wall_s=wall, cpu=cpu, opts=opts, t_last_launch=t_last_launch,
                      duration_s=duration, died=died)
    summary["zenoh_security"] = "insecure" if keystore is None else "mtls+acl"
    if opts.plots:
        summary["plots"] = [str(p) for p in plot_swarm(sc, out)]
    outdir.write_json(out / "summary.json", summary)  # atomic, never through a link; NaN as null
    return summary


def _speeds(sc) -> np.ndarray:
    return np.concatenate([np.asarray(g.speeds, dtype=float) for g in sc.groups])


def _with_launch(sc, launch):
    from dataclasses import replace

    return replace(sc, launch=launch)


# --------------------------------------------------------------------------- analysis
def load_telemetry(out: Path) -> dict[int, dict[str, np.ndarray]]:
    """telemetry.csv -> per aircraft arrays (rows in arrival order, duplicates dropped)."""
    cols: dict[int, dict[str, list]] = {}
    with open(out / "telemetry.csv", newline="") as f:
        for row in csv.DictReader(f):
            try:
                aid = int(row["aircraft"])
                vals = {k: float(row[k]) if row[k] not in ("", None) else math.nan
                        for k in ("wall_s", "boot_s", "t_s", "x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "bank_rad",
                                  "lat_deg", "lon_deg")}
            except (ValueError, KeyError, TypeError):
                continue  # a torn last line
            d = cols.setdefault(aid, {k: [] for k in list(vals) + ["mode", "armed"]})
            for k, v in vals.items():
                d[k].append(v)
            d["mode"].append(row.get("mode", ""))
            d["armed"].append(row.get("armed") == "1")
    return {a: {k: np.asarray(v) for k, v in d.items()} for a, d in cols.items()}


def _time_of(d: dict) -> np.ndarray:
    """The recorder's arrival time of each report: one clock for every aircraft (the
    autopilots' own clocks drift apart in SITL: up to 0.5 s in minutes, measured)."""
    return d["wall_s"]


def _fly_logs(out: Path, n: int) -> dict[int, dict]:
    res = {}
    for i in range(n):
        p = out / "fly" / f"fly_{i}.json"
        res[i] = json.loads(p.read_text()) if p.exists() else None
    return res


def _fly_rows(out: Path, i: int) -> list[dict]:
    p = out / "fly" / f"fly_{i}.csv"
    if not p.exists():
        return []
    with open(p, newline="") as f:
        return list(csv.DictReader(f))


def analyse(sc, out: Path, *, n: int, wall_s: float, cpu: dict, opts: SwarmOptions, t_last_launch: float,
            duration_s: float, died=()) -> dict:
    """Separation, joining, overtakes and the companions' figures, from the logs on disk."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    tel = load_telemetry(out)
    r = float(min(g.r for g in sc.groups))
    path = sc.path.build()
    # trajectory.parquet: every telemetry row, with the time base used
    rows = {k: [] for k in ("t", "id", "x", "y", "z", "course", "ground_speed", "mode", "armed", "lat_deg",
                            "lon_deg")}
    for aid, d in sorted(tel.items()):
        t = _time_of(d)
        rows["t"].extend(t)
        rows["id"].extend([aid] * t.size)
        rows["x"].extend(d["x_m"])
        rows["y"].extend(d["y_m"])
        rows["z"].extend(d["z_m"])
        rows["course"].extend(np.arctan2(d["vy_m_s"], d["vx_m_s"]))
        rows["ground_speed"].extend(np.hypot(d["vx_m_s"], d["vy_m_s"]))
        rows["mode"].extend(d["mode"])
        rows["armed"].extend(d["armed"])
        rows["lat_deg"].extend(d["lat_deg"])
        rows["lon_deg"].extend(d["lon_deg"])
    pq.write_table(pa.table({k: pa.array(v) for k, v in rows.items()}), out / "trajectory.parquet")
    # a common 10 Hz grid over the time every airborne aircraft reported
    sep = separation(tel, r)
    fly = _fly_logs(out, n)
    fly_rows = {i: _fly_rows(out, i) for i in range(n)}  # each fly_K.csv read once
    per = []
    lat_all, err_all = [], []
    for i in range(n):
        fr = fly_rows[i]
        flying = [x for x in fr if x["phase"] == "flying" and x["omega_cmd_rad_s"]]
        lat_all += [float(x["latency_s"]) for x in flying if x["latency_s"]]
        oc = np.array([float(x["omega_cmd_rad_s"]) for x in flying])
        oa = np.array([float(x["omega_ach_rad_s"]) for x in flying])
        if oc.size > 1:
            err_all += list(np.abs(oa[1:] - oc[:-1]))
        j = fly.get(i) or {}
        d = tel.get(i)
        joined = join_s = None
        ts = [float(x["wall_s"]) for x in fr if x["phase"] == "flying" and x["wall_s"]]
        if d is not None and ts:
            t = _time_of(d)
            m = t >= min(ts)
            first = _first_on_path(path, t[m], d["x_m"][m], d["y_m"][m])
            join_s = float(first - min(ts)) if first is not None else None
            # on the path? the telemetry over the last JOIN_WINDOW_S of its flight under shoal
            t = _time_of(d)
            m = (t >= max(ts) - JOIN_WINDOW_S) & (t <= max(ts))
            if m.any():
                joined = float(np.median(_path_distances(path, d["x_m"][m], d["y_m"][m])))
        flown = j.get("flown_s") or 0.0
        per.append({"aircraft": i, "exit_code": j.get("exit_code"), "reason": j.get("reason", "no fly_K.json (killed?)"),
                    "flown_s": flown, "decisions": j.get("decisions"), "turn_gain_final": j.get("turn_gain_final"),
                    "cpu_s": j.get("cpu_s", cpu.get(f"fly{i}")),
                    "cpu_per_flight_s": (j.get("cpu_s") / flown) if j.get("cpu_s") and flown else None,
                    "latency_p50_ms": j.get("latency_p50_ms"), "latency_p99_ms": j.get("latency_p99_ms"),
                    "turn_error_median_deg_s": j.get("turn_error_median_deg_s"),
                    "turn_error_p95_deg_s": j.get("turn_error_p95_deg_s"),
                    "median_path_distance_end_m": joined, "join_time_s": join_s,
                    "mavlink_signing": j.get("mavlink_signing")})
    ov = overtakes(tel, sc, fly_rows)
    # the autopilots' own clocks against the recorder's: do they keep up (speedup x real time)?
    rtf = []
    for d in tel.values():
        ok = np.isfinite(d["boot_s"]) & np.isfinite(d["wall_s"])
        b, w = d["boot_s"][ok], d["wall_s"][ok]
        if b.size > 20 and w[-1] - w[0] > 10.0:
            rtf.append(float((b[-1] - b[0]) / (w[-1] - w[0])) / opts.speedup)  # 1.0: keeps the asked pace
    lat_all = np.array(lat_all)
    err_all = np.degrees(np.array(err_all))
    cpus = [p["cpu_per_flight_s"] for p in per if p["cpu_per_flight_s"]]
    summary = {
        "scenario": sc.name, "source": str(sc.source), "vehicles": opts.vehicles, "n_aircraft": n,
        "speedup": opts.speedup, "duration_after_last_launch_s": duration_s, "launch_interval_s": sc.launch.interval_s,
        "wall_time_s": wall_s, "r": r, **sep,
        "overtakes": ov["count"], "overtakes_outside": ov["outside"], "overtake_events": ov["events"],
        "passes_while_joining": ov["while_joining"],  # order changes before both had joined: not counted
        "turn_error_median_deg_s": float(np.median(err_all)) if err_all.size else None,
        "turn_error_p95_deg_s": float(np.percentile(err_all, 95)) if err_all.size else None,
        "latency_p50_ms": float(np.percentile(lat_all, 50) * 1e3) if lat_all.size else None,
        "latency_p99_ms": float(np.percentile(lat_all, 99) * 1e3) if lat_all.size else None,
        "companion_cpu_per_flight_s_mean": float(np.mean(cpus)) if cpus else None,
        "autopilot_real_time_factor_min": min(rtf) if rtf else None,
        "autopilot_real_time_factor_median": float(np.median(rtf)) if rtf else None,
        "all_joined": all(p["join_time_s"] is not None for p in per),
        "autopilots_died": sorted(died), "process_cpu_s": cpu, "faults": [vars(f) for f in opts.faults], "aircraft": per,
        "telemetry_rows": int(sum(d["x_m"].size for d in tel.values())),
    }
    return summary


def separation(tel: dict, r: float) -> dict:
    """Pair-ticks closer than r on a 10 Hz grid (3D and horizontal), from telemetry alone.

    Each aircraft's position is interpolated linearly between its reports; an aircraft
    counts from its first report above AIRBORNE_M to its last report."""
    ids = sorted(tel)
    if len(ids) < 2:
        return {"min_separation_3d_m": None, "min_separation_xy_m": None, "pair_ticks_below_r_3d": 0,
                "pair_ticks_below_r_xy": 0, "grid_ticks": 0}
    tr = {}
    for a in ids:
        d = tel[a]
        t = _time_of(d)
        o = np.argsort(t, kind="stable")
        t, x, y, z = t[o], d["x_m"][o], d["y_m"][o], d["z_m"][o]
        up = np.flatnonzero(z > AIRBORNE_M)
        if up.size == 0:
            continue
        k0 = up[0]
        tr[a] = (t[k0:], x[k0:], y[k0:], z[k0:])
    if len(tr) < 2:
        return {"min_separation_3d_m": None, "min_separation_xy_m": None, "pair_ticks_below_r_3d": 0,
                "pair_ticks_below_r_xy": 0, "grid_ticks": 0}
    t_lo = min(v[0][0] for v in tr.values())
    t_hi = max(v[0][-1] for v in tr.values())
    grid = np.arange(t_lo, t_hi, 1.0 / GRID_HZ)
    P = np.full((len(tr), grid.size, 3), np.nan)
    unobserved = 0
    for k, (a, (t, x, y, z)) in enumerate(sorted(tr.items())):
        inside = (grid >= t[0]) & (grid <= t[-1])
        # a grid point between two reports more than GAP_S apart is not interpolated: unobserved
        nxt = np.clip(np.searchsorted(t, grid), 1, t.size - 1)
        inside &= (t[nxt] - t[nxt - 1]) <= GAP_S
        unobserved += int(((grid >= t[0]) & (grid <= t[-1])).sum() - inside.sum())
        for c, v in enumerate((x, y, z)):
            P[k, inside, c] = np.interp(grid[inside], t, v)
    min3 = minxy = math.inf
    n3 = nxy = 0
    worst = None
    keys = sorted(tr)
    for i in range(len(keys)):
        for j in range(i + 1, len(keys)):
            d = P[i] - P[j]
            ok = np.isfinite(d).all(-1)
            if not ok.any():
                continue
            d3 = np.sqrt((d[ok] ** 2).sum(-1))
            dxy = np.hypot(d[ok, 0], d[ok, 1])
            n3 += int((d3 < r).sum())
            nxy += int((dxy < r).sum())
            if d3.min() < min3:
                min3 = float(d3.min())
                worst = (keys[i], keys[j], float(grid[ok][np.argmin(d3)] - t_lo))
            minxy = min(minxy, float(dxy.min()))
    return {"min_separation_3d_m": min3 if math.isfinite(min3) else None,
            "min_separation_xy_m": minxy if math.isfinite(minxy) else None,
            "pair_ticks_below_r_3d": n3, "pair_ticks_below_r_xy": nxy, "grid_ticks": int(grid.size),
            "unobserved_aircraft_ticks": unobserved, "closest_pair": worst}


def overtakes(tel: dict, sc, fly_rows: dict[int, list[dict]]) -> dict:
    """Passes between aircraft that both fly under shoal (their companions' logs, the rows
    of each fly_K.csv by aircraft, say so): a pass is a change of order in the angle about
    the path's centre; the overtaker is outside if its path distance (phi / |grad phi|)
    exceeds the overtaken one's then. Only passes that begin once both aircraft have joined
    the path (first within JOIN_TOL_M of it under shoal) count: while one still converges
    from inside or outside, a change of order says nothing about the C3BF's side, and such
    passes are counted apart ("while_joining")."""
    path = sc.path.build()
    cx, cy = sc.path.center
    flying = {}
    for i, rows in sorted(fly_rows.items()):
        ts = [float(x["wall_s"]) for x in rows if x["phase"] == "flying" and x["wall_s"]]
        if ts:
            flying[i] = (min(ts), max(ts))
    tracks, joined_at = {}, {}
    for a, d in tel.items():
        if a not in flying:
            continue
        t = _time_of(d)
        m = (t >= flying[a][0]) & (t <= flying[a][1])
        if m.sum() < 10:
            continue
        tracks[a] = (t[m], d["x_m"][m], d["y_m"][m])
        first = _first_on_path(path, t[m], d["x_m"][m], d["y_m"][m])
        joined_at[a] = np.inf if first is None else first
    events, while_joining = [], 0
    keys = sorted(tracks)
    for ii in range(len(keys)):
        for jj in range(ii + 1, len(keys)):
            a, b = keys[ii], keys[jj]
            ta, xa, ya = tracks[a]
            tb, xb, yb = tracks[b]
            lo, hi = max(ta[0], tb[0]), min(ta[-1], tb[-1])
            if hi - lo < 2.0:
                continue
            g = np.arange(lo, hi, 0.2)
            pa_ = np.stack((np.interp(g, ta, xa), np.interp(g, ta, ya)), -1)
            pb_ = np.stack((np.interp(g, tb, xb), np.interp(g, tb, yb)), -1)
            th_a = np.arctan2(pa_[:, 1] - cy, pa_[:, 0] - cx)
            th_b = np.arctan2(pb_[:, 1] - cy, pb_[:, 0] - cx)
            dth = (th_a - th_b + np.pi) % (2 * np.pi) - np.pi
            near = np.abs(dth) < PASS_WINDOW_RAD
            # an episode of being abreast; a pass if the order differs on leaving it from entering it
            edges = np.flatnonzero(np.diff(near.astype(np.int8)))
            starts = list(edges[near[edges + 1]] + 1) + ([0] if near[0] else [])
            for k0 in sorted(starts):
                k1 = k0
                while k1 + 1 < near.size and near[k1 + 1]:
                    k1 += 1
                if k0 == 0 or k1 == near.size - 1 or np.sign(dth[k0]) == np.sign(dth[k1]):
                    continue  # began or ended abreast, or fell back behind: no pass
                km = k0 + int(np.argmin(np.abs(dth[k0:k1 + 1])))
                la, lb = _path_distance(path, pa_[km]), _path_distance(path, pb_[km])
                # who came out ahead: clockwise (the seed's sigma = +1) means a decreasing angle
                sigma = int(sc.groups[0].direction)
                a_ahead_after = sigma * dth[k1] < 0
                over, under, lo_, lu = (a, b, la, lb) if a_ahead_after else (b, a, lb, la)
                if g[k0] < max(joined_at[a], joined_at[b]):
                    while_joining += 1
                    continue
                events.append({"t_s": float(g[km] - min(v[0] for v in flying.values())),
                               "overtaker": over, "overtaken": under, "overtaker_path_m": lo_,
                               "overtaken_path_m": lu, "outside": bool(lo_ > lu)})
    return {"count": len(events), "outside": sum(e["outside"] for e in events), "events": events,
            "while_joining": while_joining}


def _path_distances(path, x, y) -> np.ndarray:
    """Unsigned distance from the path to first order, |phi| / |grad phi|, at each (x, y)."""
    p = np.stack((x, y), -1)
    return np.abs(path.phi(p)) / np.maximum(np.hypot(*path.grad(p).T), 1e-9)


def _first_on_path(path, t, x, y) -> float | None:
    """The first time t (s) the track is within JOIN_TOL_M of the path (joined), or None."""
    on = np.flatnonzero(_path_distances(path, x, y) < JOIN_TOL_M)
    return float(t[on[0]]) if on.size else None


def _path_distance(path, p) -> float:
    """Signed distance from the path to first order, phi / |grad phi| (positive outside)."""
    q = np.asarray(p, dtype=float).reshape(1, 2)
    return float(path.phi(q)[0] / max(float(np.hypot(*np.asarray(path.grad(q)).reshape(2))), 1e-9))


# ------------------------------------------------------------------------------ plots
def plot_swarm(sc, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tel = load_telemetry(out)
    path = sc.path.build()
    th = np.linspace(0, 2 * np.pi, 400)
    ring = np.asarray(path.point_at(th))
    fig, ax = plt.subplots(figsize=(7, 6))
    ax.plot(ring[:, 0], ring[:, 1], "k--", lw=1, label="path")
    for a, d in sorted(tel.items()):
        up = d["z_m"] > AIRBORNE_M
        ax.plot(d["x_m"][up], d["y_m"][up], lw=0.8, label=f"aircraft {a}")
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(f"{sc.name}: autopilot telemetry")
    ax.legend(fontsize=7, loc="upper right")
    p1 = out / "swarm_xy.png"
    fig.savefig(p1, dpi=110, bbox_inches="tight")
    plt.close(fig)
    # closest neighbour over time (3D)
    ids = sorted(tel)
    fig, ax = plt.subplots(figsize=(8, 3.5))
    if len(ids) >= 2:
        t0 = min(_time_of(tel[a]).min() for a in ids)
        grid = np.arange(t0, max(_time_of(tel[a]).max() for a in ids), 0.5)
        P = []
        for a in ids:
            d = tel[a]
            t = _time_of(d)
            o = np.argsort(t)
            q = np.stack([np.interp(grid, t[o], d[c][o], left=np.nan, right=np.nan) for c in ("x_m", "y_m", "z_m")], -1)
            q[q[:, 2] < AIRBORNE_M] = np.nan
            P.append(q)
        P = np.array(P)
        dmin = np.full(grid.size, np.inf)
        for i in range(len(ids)):
            for j in range(i + 1, len(ids)):
                dd = np.sqrt(((P[i] - P[j]) ** 2).sum(-1))
                dmin = np.fmin(dmin, dd)
        dmin[~np.isfinite(dmin)] = np.nan
        ax.plot(grid - t0, dmin, lw=1, label="closest pair (3D)")
    r = min(g.r for g in sc.groups)
    ax.axhline(r, color="r", lw=1, ls="--", label=f"r = {r:g} m")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance (m)")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    p2 = out / "swarm_separation.png"
    fig.savefig(p2, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return [p1, p2]


# ------------------------------------------------------------- one simulated vehicle
def vehicle_main(spec: dict) -> int:
    """One of shoal's simulated vehicles in real time (``--vehicles shoal``), in the air."""
    from aircraft.vehicle import VehicleConfig, main
    from comms.ardupilot import PlaneMode
    from comms.frames import course_ned_to_enu

    cfg = VehicleConfig(sysid=int(spec["sysid"]), port=int(spec["port"]), origin_lat_deg=spec["lat"],
                        origin_lon_deg=spec["lon"], origin_h_m=spec["h"], pos_enu_m=(spec["x"], spec["y"]),
                        course_rad=float(course_ned_to_enu(math.radians(spec["course_deg"]))), alt_m=spec["alt"],
                        airspeed_m_s=spec["airspeed"], bank_limit_rad=math.radians(spec["bank_limit_deg"]),
                        airspeed_min_m_s=min(16.0, spec["airspeed"]), airspeed_max_m_s=max(28.0, spec["airspeed"]),
                        start_mode=PlaneMode.FLY_BY_WIRE_B,
                        signing_key_file=Path(spec["signing_key_file"]) if spec.get("signing_key_file") else None)
    return main(cfg, status_period_s=None)  # flies in this thread; SIGTERM/SIGINT end it (main)


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "vehicle":
        sys.exit(vehicle_main(json.loads(sys.argv[2])))
    sys.stderr.write("usage: python -m shoal.flight_swarm vehicle SPEC_JSON (started by shoal swarm)\n")
    sys.exit(2)
