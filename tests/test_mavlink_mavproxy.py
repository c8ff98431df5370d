"""A third-party MAVLink program, MAVProxy (from PyPI, the ``test`` extra), connects to one
simulated aircraft, sets GUIDED, and reports its mode, position and the fallback.

MAVProxy runs as a subprocess, non-interactively: ``--cmd`` sets GUIDED and makes it print
GLOBAL_POSITION_INT once a second (its ``repeat`` and ``status`` commands); the test reads
its standard output and asserts what it printed. The vehicle runs in real time in a
background thread with a 1.5 s guided timeout and its mode-change stream-loss option
(StreamLoss.MODE_CHANGE: LOITER, announced), so the fallback shows within seconds.
"""

import math
import os
import re
import selectors
import subprocess
import sys
import time
from pathlib import Path

import pytest

from aircraft.vehicle import RealtimeThread, StreamLoss, Vehicle, VehicleConfig
from comms.frames import course_enu_to_ned
from fdm.geo import GeoOrigin, geodetic_to_enu

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")
GPI = re.compile(r"GLOBAL_POSITION_INT \{time_boot_ms : (\d+), lat : (-?\d+), lon : (-?\d+), alt : (-?\d+), "
                 r"relative_alt : (-?\d+), vx : (-?\d+), vy : (-?\d+), vz : (-?\d+), hdg : (\d+)\}")


def _read_until(proc, lines, done, timeout_s):
    """Collect MAVProxy's output lines until ``done(lines)`` or the timeout (no fixed sleeps)."""
    sel = selectors.DefaultSelector()
    sel.register(proc.stdout, selectors.EVENT_READ)
    t_end = time.monotonic() + timeout_s
    while not done(lines) and time.monotonic() < t_end:
        if sel.select(timeout=0.2):
            line = proc.stdout.readline()
            if not line:
                break
            lines.append(line.rstrip("\n"))
    sel.close()
    return done(lines)


def test_mavproxy_reads_mode_and_position_and_sees_the_fallback(tmp_path):
    assert MAVPROXY.exists(), f"MAVProxy is not installed in this environment ({MAVPROXY}); pip install -e '.[test]'"
    cfg = VehicleConfig(port=0, sysid=1, guided_timeout_s=1.5, course_rad=math.radians(30.0),
                        stream_loss=StreamLoss.MODE_CHANGE)
    origin = GeoOrigin(cfg.origin_lat_deg, cfg.origin_lon_deg, cfg.origin_h_m)
    with RealtimeThread(Vehicle(cfg)) as rt:
        host, port = rt.vehicle.address
        cmd = [sys.executable, str(MAVPROXY), f"--master=udpout:{host}:{port}", "--non-interactive", "--no-state",
               "--default-modules=misc,mode", "--cmd=mode GUIDED; repeat add 0.5 status GLOBAL_POSITION_INT"]
        env = dict(os.environ, HOME=str(tmp_path))  # MAVProxy reads/writes ~/.mavproxy
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path,
                                env=env, stdin=subprocess.DEVNULL)
        lines: list[str] = []
        try:
            ok = _read_until(proc, lines, lambda ls: any("Mode LOITER" in s for s in ls)
                             and sum(bool(GPI.search(s)) for s in ls) >= 4, 30.0)
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        text = "\n".join(lines)
        assert ok, "MAVProxy did not report what was expected:\n" + text
        print("\n[MAVProxy output]\n" + "\n".join(f"  | {s}" for s in lines if s.strip()))

        # what MAVProxy reported: the vehicle, its mode changes, the ACK and the fallback's STATUSTEXT
        assert "Detected vehicle 1:1" in text
        assert "Mode GUIDED" in text and "Got COMMAND_ACK: DO_SET_MODE: ACCEPTED" in text
        assert "Guided attitude timeout 1.5s: LOITER" in text
        assert text.index("Mode GUIDED") < text.index("Mode LOITER")
        # and the position: straight and level at 22 m/s along a 30-degree course from the origin
        # until the fallback (GUIDED without targets flies wings level). The fallback's
        # STATUSTEXT is printed at once ("Mode ..." announcements are rate-limited by MAVProxy)
        i_fb = next(i for i, s in enumerate(lines) if "Guided attitude timeout" in s)
        straight = [tuple(int(g) for g in GPI.search(s).groups()) for s in lines[:i_fb] if GPI.search(s)]
        assert len(straight) >= 2, text
        for t_ms, lat, lon, alt, rel, vx, vy, vz, hdg in straight:
            e, n, u = geodetic_to_enu(lat * 1e-7, lon * 1e-7, alt / 1000.0, origin)
            dist = 22.0 * t_ms / 1000.0
            assert math.hypot(e - dist * math.cos(math.radians(30)), n - dist * math.sin(math.radians(30))) < 3.0
            assert abs(u - 100.0) < 1.0 and abs(rel / 1000.0 - 100.0) < 1.0
            assert math.hypot(vx / 100.0, vy / 100.0) == pytest.approx(22.0, abs=0.3)
            assert abs(hdg / 100.0 - math.degrees(course_enu_to_ned(math.radians(30.0)))) < 1.0
