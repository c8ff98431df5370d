"""The exceptions :mod:`comms` raises on purpose."""

from __future__ import annotations

from shoal.errors import ShoalError


class CommsError(ShoalError):
    """Base class of the communication errors."""


class WireError(CommsError):
    """A value cannot be put on the wire or read from it (the message says which and why)."""
