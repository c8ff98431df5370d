"""Child processes that end with the process that started them, however it ends.

``shoal swarm`` starts autopilots, vehicles and companions. If it is SIGKILLed (or
crashes) it cannot stop them, and a simulated vehicle would fly on, or a companion keep
commanding its aircraft. On Linux the kernel can do it: ``PR_SET_PDEATHSIG`` makes it send
the child a signal when its parent ends, and the setting survives ``exec``.

Setting it in the child leaves a race: if the parent ends before the child has set it, no
signal ever comes. So :func:`command` wraps a command in this module's launcher, which
sets the signal, *then* checks that its parent is still the process that started it
(after a parent's death the child is re-parented, so ``getppid`` changes), and only then
execs the command (same process, same pid). A launcher that finds its parent gone exits
with :data:`PARENT_GONE` without starting anything.

Elsewhere (not Linux, or no ``prctl`` in the C library) :func:`command` returns the command
unchanged: then only a clean end of the parent stops its children.

Usage (what :func:`command` builds): ``python -I -S .../shoal/lifeline.py PARENT_PID -- CMD
[ARG...]`` (run by its path, standard library only, so it works wherever the interpreter
does, whatever the working directory). Exit status when it starts nothing: 2 bad
arguments, 125 ``prctl`` refused, :data:`PARENT_GONE`, 126 / 127 the command cannot be run /
found.

The death signal comes when the *thread* that started the child ends: call :func:`command`
and start the child from a thread that outlives it (``shoal swarm`` starts every child
from its main thread).
"""

from __future__ import annotations

import ctypes
import functools
import os
import signal
import sys

PR_SET_PDEATHSIG = 1  # linux/prctl.h
PARENT_GONE = 143  # 128 + SIGTERM: as if the death signal had come


@functools.cache
def _prctl():
    """libc's ``prctl`` on Linux, else None."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(None, use_errno=True).prctl  # the C library already loaded
    except (OSError, AttributeError):
        return None


def supported() -> bool:
    """Whether children can be tied to their parent here (Linux ``prctl``)."""
    return _prctl() is not None


def tie_to_parent(parent_pid: int, sig: int = signal.SIGTERM) -> bool:
    """Ask the kernel for ``sig`` when this process's parent ends; True if the parent is
    still ``parent_pid`` once that is set (False: it has already ended, nothing will come).
    Raises OSError if ``prctl`` refuses."""
    prctl = _prctl()
    if prctl is None:
        raise OSError("PR_SET_PDEATHSIG needs Linux prctl, which this system lacks")
    if prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"prctl(PR_SET_PDEATHSIG): {os.strerror(err)}")
    return os.getppid() == int(parent_pid)


def command(cmd: list[str], parent_pid: int | None = None) -> list[str]:
    """``cmd`` started through the launcher, tied to ``parent_pid`` (default: this process),
    or ``cmd`` itself where that is not supported."""
    if not supported():
        return list(cmd)
    pid = os.getpid() if parent_pid is None else int(parent_pid)
    return [sys.executable, "-I", "-S", os.path.abspath(__file__), str(pid), "--", *cmd]


def main(argv: list[str]) -> int:
    if len(argv) < 3 or argv[1] != "--" or not argv[0].isdigit():
        sys.stderr.write("usage: python shoal/lifeline.py PARENT_PID -- CMD [ARG...]\n")
        return 2
    try:
        alive = tie_to_parent(int(argv[0]))
    except OSError as exc:
        sys.stderr.write(f"shoal.lifeline: cannot tie {argv[2]!r} to its parent: {exc}\n")
        return 125
    if not alive:
        sys.stderr.write(f"shoal.lifeline: parent {argv[0]} already ended: not starting {argv[2]!r}\n")
        return PARENT_GONE
    for sig in (signal.SIGPIPE, signal.SIGXFSZ):  # Python ignores these; the command gets the defaults
        signal.signal(sig, signal.SIG_DFL)
    try:
        os.execvp(argv[2], argv[2:])
    except OSError as exc:
        sys.stderr.write(f"shoal.lifeline: cannot start {argv[2]!r}: {exc}\n")
        return 127 if isinstance(exc, FileNotFoundError) else 126


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
