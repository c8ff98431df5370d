"""The vehicle's command line, ``python -m aircraft.vehicle``: its options, the status line
while it flies, the signals that stop it.

Part of :mod:`aircraft.vehicle`.
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from pathlib import Path

from aircraft.vehicle.config import StreamLoss, VehicleConfig
from aircraft.vehicle.core import Vehicle
from comms.ardupilot import PlaneMode
from comms.errors import CommsError
from comms.frames import course_ned_to_enu
from comms.mavlink_link import parse_host_port
from comms.signals import EventOnSignal
from comms.terminal import StatusLine
from fdm.flight_controller import FlightMode

#: seconds between two status lines of the command line (``python -m aircraft.vehicle``)
STATUS_PERIOD_S = 1.0


def status_text(v: Vehicle) -> str:
    """One line of the vehicle's state for the command line: simulated time, mode, armed,
    position (lat/lon deg, altitude above home and above sea level), airspeed, bank, the
    peers its telemetry goes to. Read from another thread than the one flying the vehicle
    (each value is one read of an attribute or of :attr:`Vehicle.last_state`, which the
    flying thread replaces whole after each step: the fleet itself is never touched here)."""
    st = v.last_state
    i = v.index
    up = float(st.alt_m[i])
    try:
        peers = len(v.link.peers)
    except RuntimeError:  # the flying thread learnt a peer during the read: say so next time
        peers = -1
    return (f"t={v.time_s:7.1f} s  {v.plane_mode.name} {'armed' if v.armed else 'disarmed'}  "
            f"lat {float(st.lat_deg[i]):.7f} lon {float(st.lon_deg[i]):.7f}  "
            f"alt {up:.1f} m ({up + v.config.origin_h_m:.1f} m MSL)  airspeed {float(st.airspeed_m_s[i]):.1f} m/s  "
            f"bank {math.degrees(float(st.bank_rad[i])):+.1f} deg  peers {peers if peers >= 0 else '?'}")


def main(config: VehicleConfig, duration_s: float | None = None, stop: threading.Event | None = None,
         status_period_s: float | None = STATUS_PERIOD_S, out=None) -> int:
    """Run one vehicle in real time until ``duration_s`` passes, ``stop`` is set, or SIGINT
    (Ctrl-C) or SIGTERM arrives.

    The vehicle flies in a thread (:meth:`Vehicle.serve_realtime`); this one writes a status
    line (:func:`status_text`) to ``out`` (default standard error) every ``status_period_s``
    (None: none, and with no ``stop`` either the vehicle flies in this thread, as the
    swarm launcher's vehicles do) and takes the signals. Their handlers are installed here (main thread
    only), not left to Python's KeyboardInterrupt: a process started in the background of a
    non-interactive shell inherits SIGINT ignored, and Python then installs no handler."""
    out = sys.stderr if out is None else out
    with Vehicle(config) as v:
        host, port = v.address
        out.write(f"shoal vehicle: sysid {v.sysid} on udp {host}:{port}, mode {v.plane_mode.name}, "
                  f"{'armed' if v.armed else 'disarmed'}, "
                  f"{'MAVLink signing on' if v.signing is not None else 'no MAVLink signing'}\n")
        out.flush()
        halt = threading.Event()
        failed: list[BaseException] = []

        def fly() -> None:
            try:
                v.serve_realtime(stop=halt, duration_s=duration_s)
            except BaseException as exc:  # handed to the main thread
                failed.append(exc)
            finally:
                halt.set()

        flyer = threading.Thread(target=fly, name=f"vehicle-{v.sysid}", daemon=True)
        status = StatusLine(out)
        next_status = time.monotonic() + (status_period_s or 0.0)
        # SIGINT / SIGTERM stop the flight; the handler takes no lock (comms/signals.py): a
        # vehicle whose shoal swarm is killed outright gets a burst of SIGTERMs
        with EventOnSignal(halt):
            if status_period_s is None and stop is None:  # nothing to watch: fly in this thread
                flyer.run()
            else:
                flyer.start()
            try:
                while flyer.is_alive() and not halt.wait(0.05):
                    if stop is not None and stop.is_set():
                        break
                    if status_period_s is not None and time.monotonic() >= next_status:
                        status.show(status_text(v))
                        next_status += status_period_s
            except KeyboardInterrupt:
                pass
            finally:
                halt.set()
                if flyer.is_alive():
                    flyer.join()
                status.end()
        if failed:
            raise failed[0]
        lc = v.link_counters
        c = v.counters
        out.write(f"shoal vehicle: stopped at t={v.time_s:.1f} s; frames ok {lc.frames_rx}, "
                  f"dropped {lc.frames_dropped}, wrong target {c.wrong_target}, signing: signed "
                  f"{c.signed_rx}, unsigned refused {c.unsigned_refused}, bad signature "
                  f"{c.bad_signature}, replayed/stale {c.replayed}\n")
        out.flush()
    return 0


def wind_enu_from(speed_m_s: float, from_deg: float) -> tuple[float, float, float]:
    """A horizontal wind of ``speed_m_s`` blowing *from* ``from_deg`` (clockwise from north,
    as weather reports give it) as (east, north, up) m/s: from 270 (west) is (+speed, 0, 0)."""
    if not (math.isfinite(speed_m_s) and speed_m_s >= 0.0):
        raise ValueError(f"--wind-speed: must be a finite speed >= 0 m/s (got {speed_m_s!r})")
    if not math.isfinite(from_deg):
        raise ValueError(f"--wind-from-deg: must be finite (got {from_deg!r})")
    towards = math.radians(from_deg) + math.pi
    return (speed_m_s * math.sin(towards) + 0.0, speed_m_s * math.cos(towards) + 0.0, 0.0)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m aircraft.vehicle",
                                description="One simulated fixed-wing aircraft behind an ArduPlane-like MAVLink "
                                            "endpoint. While it flies it writes a status line each second to "
                                            "standard error (rewritten in place on a terminal, plain lines in a "
                                            "file); --quiet turns that off.")
    d = VehicleConfig()
    p.add_argument("--sysid", type=int, default=d.sysid, help="MAVLink system id (default: %(default)s)")
    p.add_argument("--host", default=d.host, help="address to bind (default: %(default)s)")
    p.add_argument("--port", type=int, default=d.port, help="UDP port to bind, 0 = any free one (default: %(default)s)")
    p.add_argument("--gcs", type=parse_host_port, action="append", default=[], metavar="HOST:PORT",
                   help="always send telemetry here too (repeatable), e.g. a QGroundControl on :14550 "
                        "(default: none; whoever sends a valid frame gets it too)")
    p.add_argument("--lat", type=float, default=d.origin_lat_deg,
                   help="origin (home) latitude, deg (default: %(default)s)")
    p.add_argument("--lon", type=float, default=d.origin_lon_deg,
                   help="origin (home) longitude, deg (default: %(default)s)")
    p.add_argument("--origin-alt", type=float, default=d.origin_h_m, metavar="M",
                   help="origin (home, the ground) altitude above sea level, m; GLOBAL_POSITION_INT's alt is "
                        "this + the height above home (default: %(default)s)")
    p.add_argument("--x", type=float, default=0.0, help="start east of the origin, m (default: %(default)s)")
    p.add_argument("--y", type=float, default=0.0, help="start north of the origin, m (default: %(default)s)")
    p.add_argument("--course-deg", type=float, default=90.0,
                   help="start course, deg clockwise from north (default: %(default)s = east)")
    p.add_argument("--alt", type=float, default=d.alt_m, help="altitude above the origin, m (default: %(default)s)")
    p.add_argument("--airspeed", type=float, default=d.airspeed_m_s,
                   help=f"true airspeed, m/s, {d.airspeed_min_m_s:g}..{d.airspeed_max_m_s:g} (default: %(default)s)")
    p.add_argument("--wind-speed", type=float, default=0.0, metavar="M_S",
                   help="constant horizontal wind speed, m/s, below the airspeed (default: %(default)s)")
    p.add_argument("--wind-from-deg", type=float, default=0.0, metavar="DEG",
                   help="direction the wind blows from, deg clockwise from north, as weather reports give it "
                        "(default: %(default)s = from the north)")
    p.add_argument("--start-mode", default=d.start_mode.name,
                   help="ArduPlane mode at start (GUIDED, LOITER, FBWB ...) (default: %(default)s)")
    p.add_argument("--stream-loss", choices=[m.value for m in StreamLoss], default=d.stream_loss.value,
                   help="what GUIDED does when attitude targets stop for --guided-timeout: guided_point (as "
                        "ArduPlane: stays in GUIDED and circles the point where GUIDED was entered, or the "
                        "last DO_REPOSITION point) or mode_change (switches to --fallback and says so) "
                        "(default: %(default)s)")
    p.add_argument("--fallback", choices=["loiter", "wings_level"], default="loiter",
                   help="the mode of --stream-loss mode_change (default: %(default)s)")
    p.add_argument("--guided-timeout", type=float, default=d.guided_timeout_s,
                   help="seconds without attitude targets in GUIDED before --stream-loss acts (default: %(default)s)")
    p.add_argument("--loiter-radius", type=float, default=d.loiter_radius_m,
                   help="radius of the circle about the guided point, m, negative = counter-clockwise "
                        "(WP_LOITER_RAD) (default: %(default)s)")
    p.add_argument("--disarmed", action="store_true", help="start disarmed, motor off (default: armed)")
    p.add_argument("--signing-key", type=Path, default=None, metavar="FILE",
                   help="MAVLink 2 signing: a file holding the passphrase (mode 0600; the key is its SHA-256, "
                        "as MAVProxy's `signing setup`); then only correctly signed frames are accepted "
                        "(default: no signing)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after this many seconds (default: run until Ctrl-C)")
    p.add_argument("--quiet", action="store_true", help="no status line while flying (default: one each second)")
    return p


def config_from_args(a: argparse.Namespace) -> VehicleConfig:
    wind_enu = wind_enu_from(a.wind_speed, a.wind_from_deg)
    if a.wind_speed > 0.0 and not a.wind_speed < a.airspeed:
        raise ValueError(f"--wind-speed: {a.wind_speed:g} m/s must be below the airspeed ({a.airspeed:g} m/s)")
    return VehicleConfig(
        sysid=a.sysid, host=a.host, port=a.port, gcs=tuple(a.gcs), origin_lat_deg=a.lat, origin_lon_deg=a.lon,
        origin_h_m=a.origin_alt,
        pos_enu_m=(a.x, a.y), course_rad=float(course_ned_to_enu(math.radians(a.course_deg))), alt_m=a.alt,
        airspeed_m_s=a.airspeed, start_mode=PlaneMode.parse(a.start_mode),
        stream_loss=StreamLoss(a.stream_loss),
        fallback_mode=FlightMode.LOITER if a.fallback == "loiter" else FlightMode.WINGS_LEVEL,
        guided_timeout_s=a.guided_timeout, loiter_radius_m=a.loiter_radius, start_armed=not a.disarmed,
        signing_key_file=a.signing_key, wind_enu_m_s=wind_enu)


def cli(argv: list[str] | None = None) -> int:
    parser = build_parser()
    a = parser.parse_args(argv)
    try:
        config = config_from_args(a)
    except (ValueError, CommsError) as exc:
        parser.error(str(exc))
    try:
        return main(config, duration_s=a.duration, status_period_s=None if a.quiet else STATUS_PERIOD_S)
    except (CommsError, ValueError) as exc:  # e.g. a port in use; JSBSim cannot trim in that wind
        sys.stderr.write(f"shoal vehicle: {exc}\n")
        return 2


