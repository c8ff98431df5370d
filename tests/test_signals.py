"""comms.signals.EventOnSignal: a stop signal sets an event without the handler taking a
lock, however many signals come and wherever the main thread stands.

Signals go to child processes (real ``os.kill`` and real ``PR_SET_PDEATHSIG``), so a
mistake cannot take pytest itself down; the in-process tests use SIGUSR2 only."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from comms.signals import EventOnSignal

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}

# The main thread holds the event's own lock (as it does inside Event.set or Event.wait)
# when SIGTERM comes: a handler that calls Event.set waits for that lock forever.
_INSIDE_THE_LOCK = """
import contextlib, os, signal, sys, threading
from comms.signals import EventOnSignal
ev = threading.Event()
calls = []
if sys.argv[1] == "naive":
    signal.signal(signal.SIGTERM, lambda *_: ev.set())
    latch = contextlib.nullcontext()
else:
    latch = EventOnSignal(ev, then=calls.append)
with latch:
    with ev._cond:  # CPython's Event: a Condition over a plain (non-reentrant) Lock
        os.kill(os.getpid(), signal.SIGTERM)  # the handler runs here, at the next bytecode
        pass
    print("set" if ev.wait(5.0) else "not set", calls, flush=True)
"""


def _run(code: str, *args: str, timeout: float = 20.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code, *args], cwd=ROOT, env=ENV, capture_output=True, text=True,
                          timeout=timeout)


def test_the_hazard_is_real_a_handler_that_sets_an_event_can_hang_its_own_process():
    """Why the module exists: the naive handler deadlocks (if this ever passes through,
    CPython's Event changed and the reason for comms.signals with it)."""
    with pytest.raises(subprocess.TimeoutExpired):
        _run(_INSIDE_THE_LOCK, "naive", timeout=4.0)


def test_a_signal_inside_the_events_own_lock_still_sets_it():
    r = _run(_INSIDE_THE_LOCK, "latch")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "set [<Signals.SIGTERM: 15>]", r.stdout


# Another process sends SIGTERM as fast as it can while this one runs Python: handlers
# run back to back and one can start inside another (how often is up to the scheduler).
_STORM = """
import os, signal, subprocess, sys, threading, time
from comms.signals import EventOnSignal
ev = threading.Event()
calls = []
with EventOnSignal(ev, then=calls.append) as latch:
    storm = subprocess.Popen([sys.executable, "-c", "import os, signal, sys, time\\n"
                              "end = time.monotonic() + 1.0\\n"
                              "while time.monotonic() < end: os.kill(int(sys.argv[1]), signal.SIGTERM)",
                              str(os.getpid())])
    x = 0
    while storm.poll() is None:
        x += 1
    assert ev.wait(5.0)
    time.sleep(0.2)  # a second call would have come by now
print(len(calls), calls[0].name, latch.first.name, latch.count, flush=True)
"""


def test_a_storm_of_signals_from_another_process_is_one_stop():
    r = _run(_STORM)
    assert r.returncode == 0, r.stderr
    n_calls, first_call, first, count = r.stdout.split()
    assert n_calls == "1" and first_call == first == "SIGTERM", r.stdout
    assert int(count) >= 1, r.stdout


def test_a_function_that_fails_is_reported_the_event_set_and_the_next_signal_tries_again():
    ev = threading.Event()
    calls = []

    def then(sig):
        calls.append(sig)
        if len(calls) == 1:
            raise RuntimeError("the first call fails")

    seen = []
    old_hook = threading.excepthook
    threading.excepthook = lambda args: seen.append(args.exc_value)
    try:
        with EventOnSignal(ev, signals=(signal.SIGUSR2,), then=then):
            os.kill(os.getpid(), signal.SIGUSR2)
            assert ev.wait(5.0)
            deadline = time.monotonic() + 5.0
            while not seen and time.monotonic() < deadline:
                time.sleep(0.01)
            os.kill(os.getpid(), signal.SIGUSR2)
            while len(calls) < 2 and time.monotonic() < deadline:
                time.sleep(0.01)
    finally:
        threading.excepthook = old_hook
    assert calls == [signal.SIGUSR2, signal.SIGUSR2]
    assert len(seen) == 1 and "the first call fails" in str(seen[0])


def test_in_process_it_sets_the_event_and_restores_the_handler_it_replaced():
    before = signal.getsignal(signal.SIGUSR2)
    ev = threading.Event()
    with EventOnSignal(ev, signals=(signal.SIGUSR2,)) as latch:
        assert signal.getsignal(signal.SIGUSR2) != before
        os.kill(os.getpid(), signal.SIGUSR2)
        assert ev.wait(5.0)
        assert latch.first is signal.SIGUSR2 and latch.count == 1
    assert signal.getsignal(signal.SIGUSR2) == before
    assert not any(t.name == "signal-watch" for t in threading.enumerate())


def test_with_no_signal_it_leaves_nothing_behind():
    before = signal.getsignal(signal.SIGUSR2)
    fds = set(os.listdir("/proc/self/fd")) if os.path.isdir("/proc/self/fd") else None
    ev = threading.Event()
    with EventOnSignal(ev, signals=(signal.SIGUSR2,)) as latch:
        pass
    assert latch.first is None and latch.count == 0 and not ev.is_set()
    assert signal.getsignal(signal.SIGUSR2) == before
    assert not any(t.name == "signal-watch" for t in threading.enumerate())
    if fds is not None:
        assert set(os.listdir("/proc/self/fd")) == fds  # both ends of its pipe closed


def test_outside_the_main_thread_it_installs_nothing():
    before = signal.getsignal(signal.SIGUSR2)
    seen = []

    def other() -> None:
        with EventOnSignal(threading.Event(), signals=(signal.SIGUSR2,)):
            seen.append(signal.getsignal(signal.SIGUSR2))

    t = threading.Thread(target=other)
    t.start()
    t.join()
    assert seen == [before]


def test_it_needs_something_to_do():
    with pytest.raises(ValueError, match="an event to set or a function to call"):
        EventOnSignal()


# A parent with many threads starts a child tied to it (shoal.lifeline) and is SIGKILLed:
# the kernel re-parents the child to each next thread as the threads end, and signals it
# each time. The child must stop cleanly, once.
_CHILD = """
import os, sys, threading
from comms.signals import EventOnSignal
ev = threading.Event()
calls = []
with EventOnSignal(ev, then=calls.append) as latch:
    with open(sys.argv[1] + ".ready", "w") as f:
        f.write(str(os.getpid()))
    ok = ev.wait(60.0)
    threading.Event().wait(0.3)  # any second call would come by now
with open(sys.argv[1] + ".tmp", "w") as f:
    f.write(f"{'stopped' if ok else 'timed out'} {latch.first.name if latch.first else None} {latch.count} "
            f"{len(calls)}")
os.replace(sys.argv[1] + ".tmp", sys.argv[1])  # whole or not at all
"""

_PARENT = """
import os, signal, subprocess, sys, threading, time
from shoal import lifeline
hold = threading.Event()
threads = [threading.Thread(target=hold.wait, daemon=True) for _ in range(24)]
for t in threads:
    t.start()
subprocess.Popen(lifeline.command([sys.executable, "-c", sys.argv[1], sys.argv[2]]))
deadline = time.monotonic() + 30.0
while not os.path.exists(sys.argv[2] + ".ready") and time.monotonic() < deadline:
    time.sleep(0.02)
time.sleep(0.1)  # its pid written
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_a_child_tied_to_a_many_threaded_parent_that_is_killed_stops_once(tmp_path):
    from shoal import lifeline
    from tests.proc_support import describe

    if not lifeline.supported():
        pytest.skip("PR_SET_PDEATHSIG needs Linux prctl: children cannot be tied to their parent here")
    result = tmp_path / "child.txt"
    p = subprocess.run([sys.executable, "-c", _PARENT, _CHILD, str(result)], cwd=ROOT, env=ENV, timeout=60)
    assert p.returncode == -signal.SIGKILL
    pid = int((tmp_path / "child.txt.ready").read_text())
    deadline = time.monotonic() + 20.0
    while not result.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    if not result.exists():
        why = describe(pid)
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        pytest.fail(f"the tied child did not stop within 20 s of its parent's death: {why}")
    state, first, count, calls = result.read_text().split()
    assert state == "stopped" and first == "SIGTERM" and calls == "1", (state, first, count, calls)
    assert int(count) >= 1
