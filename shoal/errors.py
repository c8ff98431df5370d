"""shoal's own exceptions.

The root class :class:`ShoalError` (every message bounded to :data:`MAX_MESSAGE` characters,
bad values quoted by :func:`quote`) is defined in :mod:`comms.errors`, the lowest layer that
raises one, and exported here under its public name; ``except ShoalError`` catches the errors
of every layer (comms, aircraft and shoal).
"""

from __future__ import annotations

from comms.errors import MAX_MESSAGE, MAX_QUOTE, ShoalError, quote

__all__ = ["MAX_MESSAGE", "MAX_QUOTE", "ScenarioError", "ShoalError", "quote"]


class ScenarioError(ShoalError):
    """A scenario file is wrong: the message names the file, the key and what was expected."""
