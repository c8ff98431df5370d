"""shoal.lifeline: children that end with the process that started them (Linux)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from shoal import lifeline
from tests.proc_support import process_gone

pytestmark = pytest.mark.skipif(not lifeline.supported(),
                                reason="PR_SET_PDEATHSIG needs Linux prctl, which this system lacks")

# a middleman: starts CMD (JSON argv) wrapped or not, prints the child's pid, then waits
_MIDDLE = """
import json, subprocess, sys, time
from shoal import lifeline
cmd = json.loads(sys.argv[1])
if sys.argv[2] == "tied":
    cmd = lifeline.command(cmd)
p = subprocess.Popen(cmd)
print(p.pid, flush=True)
time.sleep(600)
"""


def _middleman(tmp_path, tied: bool):
    import json

    mark = tmp_path / "started"
    child = [sys.executable, "-c", f"import pathlib, time; pathlib.Path({str(mark)!r}).write_text('x'); time.sleep(120)"]
    m = subprocess.Popen([sys.executable, "-c", _MIDDLE, json.dumps(child), "tied" if tied else "plain"],
                         stdout=subprocess.PIPE, text=True)
    try:
        pid = int(m.stdout.readline())
        deadline = time.monotonic() + 30.0
        while not mark.exists() and time.monotonic() < deadline:  # the command itself runs
            time.sleep(0.02)
        assert mark.exists(), "the wrapped command never started"
    except BaseException:
        m.kill()
        raise
    return m, pid


def test_the_launcher_runs_the_command_in_its_own_process():
    cmd = lifeline.command([sys.executable, "-c", "import os; print(os.getpid())"])
    assert cmd[0] == sys.executable and cmd[3].endswith("lifeline.py") and cmd[4] == str(os.getpid())
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    # exec, not a grandchild: the pid subprocess knows is the command's
    p2 = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    assert int(p2.stdout.read()) == p2.pid
    p2.wait(timeout=60)


@pytest.mark.parametrize("tied", [True, False])
def test_a_tied_child_ends_when_its_parent_is_killed(tmp_path, tied):
    """SIGKILL the middleman: the tied child gets SIGTERM from the kernel; the untied one
    (the control: the test can fail) lives on."""
    m, pid = _middleman(tmp_path, tied)
    try:
        m.kill()
        m.wait(timeout=30)
        assert process_gone(pid, within_s=10.0 if tied else 2.0) is tied
    finally:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def test_the_command_starts_with_default_signal_dispositions(tmp_path):
    """Python ignores SIGPIPE and SIGXFSZ; the launcher must not hand that on (ArduPlane
    and other non-Python children expect the defaults, as subprocess gives them)."""
    cmd = lifeline.command(["sh", "-c", "grep SigIgn /proc/self/status"])
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=60).stdout
    ignored = int(out.split()[1], 16)
    for sig in (signal.SIGPIPE, signal.SIGXFSZ):
        assert not ignored & (1 << (sig - 1)), out


def test_the_launcher_runs_from_any_directory_without_shoal_installed(tmp_path):
    """Run by its path with -I -S: no shoal import, so a cwd elsewhere (ArduPlane's) is fine."""
    cmd = lifeline.command([sys.executable, "-c", "print('ran')"])
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=60, cwd=tmp_path, env={"PATH": os.environ["PATH"]})
    assert p.returncode == 0 and p.stdout.strip() == "ran", p.stderr


def test_a_launcher_whose_parent_has_already_ended_starts_nothing(tmp_path):
    """The race setting the signal in the child leaves open: the parent ended first. The
    launcher sees it (its parent is no longer the pid it was given) and does not exec."""
    mark = tmp_path / "ran"
    ended = subprocess.Popen([sys.executable, "-c", "pass"])
    ended.wait(timeout=30)
    cmd = lifeline.command([sys.executable, "-c", f"open({str(mark)!r}, 'w')"], parent_pid=ended.pid)
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert p.returncode == lifeline.PARENT_GONE
    assert f"parent {ended.pid} already ended" in p.stderr
    assert not mark.exists()


@pytest.mark.parametrize("argv, says, code", [([], "usage", 2), (["12", "sleep", "1"], "usage", 2),
                                              (["x", "--", "true"], "usage", 2),
                                              ([str(os.getpid()), "--", "/nonexistent/shoal-cmd"], "cannot start", 127)])
def test_bad_launcher_arguments_are_named(argv, says, code):
    p = subprocess.run([sys.executable, lifeline.__file__, *argv], capture_output=True, text=True, timeout=60)
    assert p.returncode == code and says in p.stderr
