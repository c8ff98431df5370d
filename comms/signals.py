"""Signals that stop a process through a :class:`threading.Event`, however many come.

A Python signal handler runs in the main thread between two bytecodes, wherever that
thread happens to be: inside another run of the same handler, or inside ``Event.set``
called by the main thread itself. ``Event.set`` takes the event's lock, so a handler that
calls it can wait forever for a lock its own thread already holds. This is not
theoretical here: a child tied to its parent with ``PR_SET_PDEATHSIG`` (:mod:`shoal.lifeline`)
gets the death signal again each time the parent's next thread ends (the kernel re-parents
the child to a sibling thread, then signals it again), so a companion whose ``shoal swarm``
is SIGKILLed gets a burst of SIGTERMs within microseconds. With ``Event.set`` in the
handler, 4 of 23 such kills left a companion or a vehicle hung, still running 30 s later
(docs/architecture.md, "Signals").

:class:`EventOnSignal` keeps the handler free of locks. The handler records the first
signal, counts the others, and writes one byte to a pipe. A helper thread reads that byte
and does the rest: it calls ``then(signal)`` and sets the event. Later signals are counted
and otherwise ignored, so a burst is handled as one.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
from collections.abc import Callable, Iterable

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class EventOnSignal:
    """Context manager: while inside, the first of ``signals`` calls ``then(signal)`` (if
    given) and sets ``event`` (if given), both from a helper thread.

    :attr:`first` is the first signal handled (None: none yet; of several pending at once,
    Python handles the lowest-numbered first), :attr:`count` about how many came (a count
    in a re-entered handler can be lost). If ``then`` raises, the event is set all the same,
    the error is reported by :func:`threading.excepthook`, and the next signal calls ``then``
    again. Outside the main thread (where Python cannot install handlers) it does nothing.
    The previous handlers are restored on exit."""

    def __init__(self, event: threading.Event | None = None, signals: Iterable[int] = STOP_SIGNALS,
                 then: Callable[[signal.Signals], None] | None = None) -> None:
        if event is None and then is None:
            raise ValueError("EventOnSignal needs an event to set or a function to call")
        self.event, self.then = event, then
        self.signals = tuple(signal.Signals(s) for s in signals)
        self.count = 0
        self._first_num: int | None = None
        self._woken = False  # a byte is in the pipe for the watcher (cleared if ``then`` failed)
        self._previous: dict[int, object] = {}
        self._r = self._w = -1
        self._thread: threading.Thread | None = None

    @property
    def first(self) -> signal.Signals | None:
        return None if self._first_num is None else signal.Signals(self._first_num)

    def _handle(self, signum, frame) -> None:
        # runs in the main thread wherever it stands: attribute stores and one write only
        self.count += 1
        if self._first_num is None:
            self._first_num = signum
        if not self._woken:
            self._woken = True
            try:
                os.write(self._w, b"!")
            except OSError:  # the pipe is full or closed: a byte is already there, or we are leaving
                pass

    def _watch(self, r: int) -> None:
        try:
            while os.read(r, 1):  # empty: __exit__ closed the write end
                try:
                    if self.then is not None:
                        self.then(self.first)
                except Exception:
                    threading.excepthook(threading.ExceptHookArgs((*sys.exc_info(), threading.current_thread())))
                    self._woken = False  # the next signal tries again
                    continue
                finally:
                    if self.event is not None:
                        self.event.set()
                return
        finally:
            os.close(r)  # here, not in __exit__: no fd number is closed under a thread still reading it

    def __enter__(self) -> "EventOnSignal":
        if threading.current_thread() is not threading.main_thread():
            return self
        try:
            self._r, self._w = os.pipe()  # not inherited by children (PEP 446)
            os.set_blocking(self._w, False)
            self._thread = threading.Thread(target=self._watch, args=(self._r,), name="signal-watch", daemon=True)
            self._thread.start()
            for s in self.signals:
                self._previous[s] = signal.signal(s, self._handle)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc) -> None:
        for s, h in self._previous.items():  # first: no handler of ours runs after this
            signal.signal(s, h)
        self._previous.clear()
        if self._w >= 0:
            os.close(self._w)  # the watcher reads the byte if one came, else the end of the pipe
            self._w = -1
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        elif self._r >= 0:  # the pipe was made but its watcher never started
            os.close(self._r)
        self._r = -1
