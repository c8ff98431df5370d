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


# ------------------------------------------------------------ a ground station's first look
PROMPT = re.compile(r"^(?:\S*> )+")


class MavproxySession:
    """MAVProxy as a user runs it (interactive, the default modules: fence, wp, arm, param,
    ftp ...), driven through its standard input; :attr:`lines` holds what it printed, each
    without the prompt, with the (monotonic) time it arrived."""

    def __init__(self, address, home_dir: Path) -> None:
        host, port = address
        cmd = [sys.executable, str(MAVPROXY), f"--master=udpout:{host}:{port}", "--no-state"]
        env = dict(os.environ, HOME=str(home_dir))
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.PIPE,
                                     cwd=home_dir, env=env)
        self._sel = selectors.DefaultSelector()
        self._sel.register(self.proc.stdout, selectors.EVENT_READ)
        self._partial = b""
        self.lines: list[tuple[float, str]] = []

    def send(self, command: str) -> None:
        self.proc.stdin.write(command.encode() + b"\n")
        self.proc.stdin.flush()

    def _read(self, timeout_s: float) -> None:
        if self._sel.select(timeout=timeout_s):
            chunk = os.read(self.proc.stdout.fileno(), 65536)
            if not chunk:
                raise AssertionError("MAVProxy exited:\n" + self.text)
            *done, self._partial = (self._partial + chunk).split(b"\n")
            now = time.monotonic()
            for raw in done:
                line = PROMPT.sub("", raw.decode(errors="replace").strip())
                if line:
                    self.lines.append((now, line))

    def wait_for(self, pred, timeout_s: float) -> bool:
        """Read until ``pred(texts)`` holds (True) or the timeout (False); no fixed sleeps."""
        t_end = time.monotonic() + timeout_s
        while not pred(self.texts) and time.monotonic() < t_end:
            self._read(0.2)
        return pred(self.texts)

    def read_for(self, seconds: float) -> None:
        """Collect what MAVProxy prints over ``seconds`` (an observation window)."""
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            self._read(min(0.2, max(0.0, t_end - time.monotonic())))

    @property
    def texts(self) -> list[str]:
        return [s for _, s in self.lines]

    @property
    def text(self) -> str:
        return "\n".join(self.texts)

    def close(self) -> None:
        try:
            self.send("exit")
            self.proc.wait(timeout=5)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait()
        self._sel.close()


def _repeated(lines: list[str], more_than: int = 2) -> dict[str, int]:
    counts: dict[str, int] = {}
    for s in lines:
        counts[s] = counts.get(s, 0) + 1
    return {s: n for s, n in counts.items() if n > more_than}


def _assert_clean_first_look(ms: MavproxySession, v: Vehicle) -> None:
    """What the issue saw on connect must not be there: a false fence breach, "Unsupported
    command 410", an unanswered `wp list`, an FTP timeout, or the same line over and over."""
    text = ms.text
    assert "fence" not in text.lower(), text  # no fence: nothing to report, in particular no breach
    assert "Unsupported command" not in text and "FTP: request timed out" not in text, text
    assert f"Received {len(v.param_names)} parameters" in text, text
    assert not _repeated(ms.texts), _repeated(ms.texts)
    # `wp list`: one item, home (MAVProxy prints "command frame lat lon alt ...")
    assert "Requesting 1 waypoints" in text, text
    item = next(s for s in ms.texts if s.startswith("16 0 "))
    lat, lon = (float(x) for x in item.split()[2:4])
    assert lat == pytest.approx(v.home.lat_deg, abs=1e-7) and lon == pytest.approx(v.home.lon_deg, abs=1e-7)


def test_mavproxy_connects_to_a_flying_vehicle_without_false_alarms(tmp_path):
    """The default vehicle (armed, flying) and MAVProxy with its default modules, 20 s of output.

    MAVProxy (1.8.75, ``mavproxy_arm.py``) checks ARMING_CHECK when it first sees the vehicle
    armed, which for a vehicle already armed is its first HEARTBEAT, before any parameter has
    arrived; with ARMING_CHECK unknown it prints "Arming checks disabled" -- so it does for an
    ArduPlane already in the air. That one line, before the parameters, is allowed here; the
    next test arms after the parameters and sees no such line."""
    assert MAVPROXY.exists(), f"MAVProxy is not installed in this environment ({MAVPROXY}); pip install -e '.[test]'"
    with RealtimeThread(Vehicle(VehicleConfig(port=0, sysid=1))) as rt:
        v = rt.vehicle
        ms = MavproxySession(v.address, tmp_path)
        try:
            assert ms.wait_for(lambda ls: any(s.startswith("Received ") and "parameters" in s for s in ls), 20.0), \
                ms.text
            ms.send("wp list")
            assert ms.wait_for(lambda ls: any(s.startswith("16 0 ") for s in ls), 10.0), ms.text
            ms.read_for(12.0)
        finally:
            ms.close()
        print("\n[MAVProxy output]\n" + "\n".join(f"  | {s}" for s in ms.texts))
        _assert_clean_first_look(ms, v)
        i_params = next(i for i, s in enumerate(ms.texts) if s.startswith("Received "))
        warned = [i for i, s in enumerate(ms.texts) if s == "Arming checks disabled"]
        assert len(warned) <= 1 and all(i < i_params for i in warned), ms.text
        assert "ARMED" in ms.texts and "Mode FBWB" in ms.texts


def test_mavproxy_arming_after_the_parameters_sees_arming_check_and_no_warning(tmp_path):
    """A vehicle started disarmed: MAVProxy gets the parameters (ARMING_CHECK = 1, ArduPlane's
    default), lists the mission, arms: no "Arming checks disabled". Then ARMING_CHECK 0, a
    forced disarm and an arm: now MAVProxy does say it -- the parameter is what it reads."""
    assert MAVPROXY.exists(), f"MAVProxy is not installed in this environment ({MAVPROXY}); pip install -e '.[test]'"
    with RealtimeThread(Vehicle(VehicleConfig(port=0, sysid=1, start_armed=False))) as rt:
        v = rt.vehicle
        ms = MavproxySession(v.address, tmp_path)
        try:
            assert ms.wait_for(lambda ls: any(s.startswith("Received ") and "parameters" in s for s in ls), 20.0), \
                ms.text
            ms.send("wp list")
            assert ms.wait_for(lambda ls: any(s.startswith("16 0 ") for s in ls), 10.0), ms.text
            ms.send("arm throttle")
            assert ms.wait_for(lambda ls: "ARMED" in ls, 10.0), ms.text
            ms.read_for(6.0)
            n_before = len(ms.lines)
            ms.send("param set ARMING_CHECK 0")
            t_end = time.monotonic() + 5.0
            while v.arming_check != 0 and time.monotonic() < t_end:
                ms.read_for(0.1)
            assert v.arming_check == 0
            ms.send("disarm force")
            assert ms.wait_for(lambda ls: "DISARMED" in ls, 10.0), ms.text
            ms.send("arm throttle")
            assert ms.wait_for(lambda ls: ls.count("ARMED") >= 2, 10.0), ms.text
            ms.read_for(1.0)
        finally:
            ms.close()
        print("\n[MAVProxy output]\n" + "\n".join(f"  | {s}" for s in ms.texts))
        first = MavproxySession.__new__(MavproxySession)  # the part before the ARMING_CHECK change
        first.lines = ms.lines[:n_before]
        _assert_clean_first_look(first, v)
        assert "Arming checks disabled" not in first.texts
        assert "Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED" in first.texts
        after = ms.texts[n_before:]
        assert after.count("Arming checks disabled") == 1, "\n".join(after)
        assert v.armed
