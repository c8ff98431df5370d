"""comms.terminal.StatusLine, the one home of the status line's terminal logic (the vehicle's
command line and shoal's progress line): redrawn in place on a terminal, plain whole lines
anywhere else, and a stream that cannot say is not a terminal."""

from __future__ import annotations

import io

from comms.terminal import StatusLine, is_terminal
from shoal.cli import Progress


class Tty(io.StringIO):
    def isatty(self):
        return True


def test_on_a_terminal_the_line_is_redrawn_in_place_and_ended_once():
    out = Tty()
    s = StatusLine(out)
    s.show("one")
    s.show("two")
    assert s.open
    s.end()
    s.end()  # already ended: nothing more
    assert out.getvalue() == "\rone\x1b[K\rtwo\x1b[K\n"


def test_elsewhere_each_line_is_whole_and_there_is_nothing_to_end():
    out = io.StringIO()
    s = StatusLine(out)
    s.show("one")
    s.show("two")
    s.end()
    assert out.getvalue() == "one\ntwo\n" and "\r" not in out.getvalue()


def test_a_stream_without_isatty_or_a_closed_one_is_not_a_terminal():
    class Bare:
        def write(self, text):
            pass

    closed = io.StringIO()
    closed.close()  # isatty() on a closed stream raises ValueError
    assert not is_terminal(Bare()) and not is_terminal(closed) and is_terminal(Tty())


def test_shoal_progress_draws_through_the_same_status_line():
    out = Tty()
    p = Progress(out)
    p(1.0, 2.0, 1.0)
    p.finish()
    text = out.getvalue()
    assert text.startswith("\r  [") and text.endswith("\x1b[K\n") and p.tty
