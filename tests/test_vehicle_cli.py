"""The vehicle's own command line, ``python -m aircraft.vehicle``: defaults shown in --help,
the origin altitude and the wind reaching what the vehicle flies and reports, and the
status line each second while it flies (in place on a terminal, plain lines in a file)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time

import pytest

from aircraft import vehicle as av
from aircraft.vehicle import Vehicle, VehicleConfig, build_parser, config_from_args
from guidance.units import FT_TO_M
from mavlink_support import plain_client, wait_message

STATUS = re.compile(r"t=\s*(\d+\.\d) s  (\w+) (armed|disarmed)  lat (-?\d+\.\d{7}) lon (-?\d+\.\d{7})  "
                    r"alt (-?\d+\.\d) m \((-?\d+\.\d) m MSL\)  airspeed (\d+\.\d) m/s  bank ([+-]\d+\.\d) deg  "
                    r"peers (\d+|\?)")


def _help_blocks(capsys) -> dict[str, str]:
    """``--help`` as {option: its help on one line} (argparse wraps; a block starts at "  -")."""
    with pytest.raises(SystemExit) as e:
        av.cli(["--help"])
    assert e.value.code == 0
    blocks: dict[str, str] = {}
    key = None
    for line in capsys.readouterr().out.split("options:", 1)[1].splitlines():
        if line.startswith("  -"):
            key = line.split()[0]
            blocks[key] = " ".join(line.split())
        elif key is not None and line.strip():
            blocks[key] += " " + " ".join(line.split())
    return blocks


def test_help_shows_the_defaults(capsys):
    blocks = _help_blocks(capsys)
    d = VehicleConfig()
    for option, default in (("--lat", d.origin_lat_deg), ("--lon", d.origin_lon_deg), ("--origin-alt", d.origin_h_m),
                            ("--alt", d.alt_m), ("--airspeed", d.airspeed_m_s), ("--wind-speed", 0.0),
                            ("--wind-from-deg", 0.0), ("--sysid", d.sysid), ("--port", d.port),
                            ("--guided-timeout", d.guided_timeout_s)):
        assert f"(default: {default}" in blocks[option], f"{option}: no default {default}: {blocks[option]!r}"
    # and every option says its default, one way or another
    for option, text in blocks.items():
        if option != "-h,":
            assert "(default: " in text, f"{option}: its help shows no default: {text!r}"


def test_wind_from_the_command_line_reaches_jsbsim():
    """--wind-speed / --wind-from-deg (meteorological: where it blows from) become the
    JSBSim wind the aircraft flies in: from the west, a tailwind for a course east."""
    cfg = config_from_args(build_parser().parse_args(
        ["--port", "0", "--wind-speed", "5", "--wind-from-deg", "270", "--course-deg", "90"]))
    assert cfg.wind_enu_m_s == pytest.approx((5.0, 0.0, 0.0), abs=1e-12)
    with Vehicle(cfg) as v:
        for _ in range(120):  # 2 s, lockstep
            v.step(1.0 / 60.0)
        fdm = v.fleet.fdms[v.index]
        assert fdm["atmosphere/wind-east-fps"] * FT_TO_M == pytest.approx(5.0, abs=1e-6)
        assert fdm["atmosphere/wind-north-fps"] * FT_TO_M == pytest.approx(0.0, abs=1e-6)
        st = v.fleet.state()
        assert float(st.airspeed_m_s[0]) == pytest.approx(22.0, abs=0.2)
        assert float(st.ground_speed_m_s[0]) == pytest.approx(27.0, abs=0.3)  # airspeed + tailwind
    # from the north: blowing south
    cfg = config_from_args(build_parser().parse_args(["--port", "0", "--wind-speed", "4", "--wind-from-deg", "0"]))
    assert cfg.wind_enu_m_s == pytest.approx((0.0, -4.0, 0.0), abs=1e-12)
    with pytest.raises(SystemExit):  # a wind the aircraft cannot fly against: refused, saying why
        av.cli(["--port", "0", "--wind-speed", "30"])


def test_origin_altitude_reaches_the_reported_altitude_and_status_lines_go_to_a_file(tmp_path):
    """``python -m aircraft.vehicle --origin-alt 430 --alt 120`` reports GLOBAL_POSITION_INT
    alt 550 m above sea level and relative_alt 120 m; its standard error, a file here, has a
    plain status line each second (no carriage returns), which counts the client as a peer."""
    err_path = tmp_path / "vehicle.err"
    with open(err_path, "w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "aircraft.vehicle", "--port", "0", "--sysid", "7",
                                 "--origin-alt", "430", "--alt", "120", "--duration", "5"],
                                stdout=subprocess.DEVNULL, stderr=err, stdin=subprocess.DEVNULL,
                                env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)))
    try:
        port = None
        t_end = time.monotonic() + 20.0
        while port is None and time.monotonic() < t_end and proc.poll() is None:
            m = re.search(r"on udp 127\.0\.0\.1:(\d+)", err_path.read_text())
            port = int(m.group(1)) if m else time.sleep(0.05)
        assert port is not None, f"the vehicle did not start:\n{err_path.read_text()}"
        conn = plain_client(("127.0.0.1", port))
        try:
            gpi = wait_message(conn, "GLOBAL_POSITION_INT", 5.0)
        finally:
            conn.close()
        assert gpi is not None, "no GLOBAL_POSITION_INT from the vehicle"
        assert gpi.alt / 1000.0 == pytest.approx(550.0, abs=0.5)
        assert gpi.relative_alt / 1000.0 == pytest.approx(120.0, abs=0.5)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = err_path.read_text()
    assert "\r" not in text and "\x1b" not in text, repr(text)
    lines = [STATUS.search(s) for s in text.splitlines()]
    status = [m for m in lines if m]
    assert len(status) >= 3, text  # 5 s of flight: t = 1, 2, 3, 4 s
    for m in status:
        t, mode, armed, lat, lon, alt, msl, airspeed, bank, peers = m.groups()
        assert mode == "FLY_BY_WIRE_B" and armed == "armed"
        assert float(alt) == pytest.approx(120.0, abs=0.5) and float(msl) == pytest.approx(550.0, abs=0.5)
        assert float(airspeed) == pytest.approx(22.0, abs=0.5) and abs(float(bank)) < 1.0
        assert float(lat) == pytest.approx(47.0, abs=1e-6)
    times = [float(m.group(1)) for m in status]
    assert times == sorted(times) and times[-1] - times[0] >= 1.5, times
    assert any(m.group(10) == "1" for m in status), text  # the client's HEARTBEAT made it a peer
    assert text.rstrip().splitlines()[-1].startswith("shoal vehicle: stopped at t=")


def test_status_line_is_rewritten_in_place_on_a_terminal():
    """On a terminal (a real pseudo-terminal here) the status line is rewritten: a carriage
    return and erase-to-end-of-line each second, no new line until the vehicle stops."""
    master, slave = os.openpty()
    out = os.fdopen(slave, "w")
    try:
        assert out.isatty()
        assert av.main(VehicleConfig(port=0, sysid=9), duration_s=2.6, out=out) == 0
        out.flush()
        chunks = []
        os.set_blocking(master, False)
        while True:
            try:
                b = os.read(master, 65536)
            except (BlockingIOError, OSError):
                break
            if not b:
                break
            chunks.append(b)
    finally:
        out.close()
        os.close(master)
    text = b"".join(chunks).decode()
    shown = text.split("\rt=")
    assert len(shown) >= 3, repr(text)  # the start line, then t = 1 s and 2 s in place
    for piece in shown[1:-1]:
        assert "\n" not in piece and piece.endswith("\x1b[K"), repr(piece)
    assert STATUS.search("t=" + shown[-1].split("\x1b[K")[0]), repr(shown[-1])
    assert "shoal vehicle: stopped at t=" in shown[-1]


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_the_vehicle_stops_on_sigint_and_sigterm_even_started_with_sigint_ignored(tmp_path, sig):
    """A process started in the background of a non-interactive shell (``cmd &``, CI
    runners, service managers) inherits SIGINT ignored, and Python then raises no
    KeyboardInterrupt: the vehicle installs its own handlers, so either signal stops it at
    once, with its closing line, well before its 60 s duration."""
    import signal

    err_path = tmp_path / "vehicle.err"
    with open(err_path, "w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "aircraft.vehicle", "--port", "0", "--duration", "60"],
                                stdout=subprocess.DEVNULL, stderr=err, stdin=subprocess.DEVNULL,
                                env=dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path)),
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        t_end = time.monotonic() + 20.0
        while "on udp" not in err_path.read_text() and time.monotonic() < t_end and proc.poll() is None:
            time.sleep(0.05)
        assert "on udp" in err_path.read_text(), f"the vehicle did not start:\n{err_path.read_text()}"
        proc.send_signal(getattr(signal, sig))
        assert proc.wait(timeout=15) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert err_path.read_text().rstrip().splitlines()[-1].startswith("shoal vehicle: stopped at t=")
