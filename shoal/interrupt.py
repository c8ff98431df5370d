"""Stopping a run on SIGINT or SIGTERM at a tick boundary.

A run loop holds a :class:`StopOnSignal` while it runs: the first SIGINT or SIGTERM only
records the signal, the loop looks at :attr:`StopOnSignal.signal` once per tick and ends
after the tick it is on, so every finished tick is logged, the logs are closed whole and
the summary says the run was interrupted (and by what). Nothing is raised in the middle of
a write. A second signal of either kind raises :class:`KeyboardInterrupt` at once (the
impatient user's way out; the logs' ``finally`` clauses still close them).

Exit status of an interrupted command: 128 + the signal's number (130 for SIGINT,
143 for SIGTERM), as a shell reports a process killed by it.
"""

from __future__ import annotations

import signal
import threading

from comms.signals import STOP_SIGNALS as SIGNALS  # the stops' one list (SIGINT, SIGTERM)


def exit_status(signal_name: str) -> int:
    """128 + the number of the signal named (``"SIGINT"`` -> 130, ``"SIGTERM"`` -> 143)."""
    return 128 + int(signal.Signals[signal_name])


class StopOnSignal:
    """Context manager: while inside, SIGINT / SIGTERM set :attr:`signal` (its name).

    Outside the main thread (where Python cannot install handlers) it does nothing and
    :attr:`signal` stays None. The previous handlers are restored on exit."""

    def __init__(self) -> None:
        self.signal: str | None = None
        self._previous: dict[int, object] = {}

    def _handle(self, signum, frame) -> None:
        if self.signal is not None:
            raise KeyboardInterrupt(f"second signal ({signal.Signals(signum).name}) while stopping")
        self.signal = signal.Signals(signum).name

    def __enter__(self) -> "StopOnSignal":
        if threading.current_thread() is threading.main_thread():
            for s in SIGNALS:
                self._previous[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        for s, h in self._previous.items():
            signal.signal(s, h)
        self._previous.clear()
