"""A status line on a stream, redrawn in place on a terminal and written as plain lines elsewhere.

The one home of that terminal logic for both command lines that report while they run: the
vehicle's (``python -m aircraft.vehicle``, :mod:`aircraft.vehicle.cli`) and shoal's progress
line (:class:`shoal.cli.Progress`). It lives in the bottom layer because the vehicle may not
import shoal (docs/architecture.md, "Layers"); it imports nothing but the standard library.
"""

from __future__ import annotations


def is_terminal(stream) -> bool:
    """True when ``stream`` is a terminal: its ``isatty()`` says so. A stream without a callable
    ``isatty``, or a closed one (``ValueError``), is not."""
    isatty = getattr(stream, "isatty", None)
    if not callable(isatty):
        return False
    try:
        return bool(isatty())
    except ValueError:  # a closed stream
        return False


class StatusLine:
    """Status lines on a stream: on a terminal one line rewritten in place (carriage return,
    erase to the end of the line), elsewhere (a file, a pipe, a CI log) plain lines, each ended
    by a newline, never a carriage return."""

    def __init__(self, out) -> None:
        self.out = out
        self.in_place = is_terminal(out)
        self._open = False

    @property
    def open(self) -> bool:
        """True while a line drawn in place has not been ended."""
        return self._open

    def show(self, text: str) -> None:
        if self.in_place:
            self.out.write(f"\r{text}\x1b[K")  # ESC[K: erase the rest of the old line
            self._open = True
        else:
            self.out.write(text + "\n")
        self.out.flush()

    def end(self) -> None:
        """Finish a line left open on a terminal (before any other output)."""
        if self._open:
            self.out.write("\n")
            self.out.flush()
            self._open = False
