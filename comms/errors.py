"""The project's root exception, and the exceptions :mod:`comms` raises on purpose.

:class:`ShoalError` is the base of every error shoal raises on purpose, in any layer. It lives
here, in the lowest layer that raises one (comms: guidance and fdm raise Python's own
exceptions, ``ValueError`` and its kin), so that no layer imports one above it; :mod:`shoal.errors`
re-exports it under its public name ``shoal.errors.ShoalError``.

Every message is bounded (:data:`MAX_MESSAGE`): a bad value quoted from a file is cut to
:data:`MAX_QUOTE` characters by :func:`quote`, and any message longer than the bound keeps
its beginning and end with the middle elided, so an error never floods a terminal or a log.
"""

from __future__ import annotations


#: the longest message a ShoalError carries (characters)
MAX_MESSAGE = 2000
#: the longest quotation of a bad value (characters of its repr)
MAX_QUOTE = 200


def quote(value) -> str:
    """``repr(value)``, cut to :data:`MAX_QUOTE` characters (``...`` and the full length
    after a cut); a value whose repr fails, or is itself huge to build, is described."""
    if isinstance(value, (list, tuple, dict)) and len(value) > 64:
        head = list(value.items())[:8] if isinstance(value, dict) else list(value[:8])
        text = repr(head)
        return f"{text[:MAX_QUOTE]}... ({type(value).__name__} of {len(value):,} entries)"
    try:
        text = repr(value)
    except Exception:  # noqa: BLE001 - a value's repr is never worth a traceback
        return f"<{type(value).__name__}>"
    if len(text) <= MAX_QUOTE:
        return text
    return f"{text[:MAX_QUOTE]}... ({len(text):,} characters)"


def _bounded(msg: str) -> str:
    if len(msg) <= MAX_MESSAGE:
        return msg
    half = MAX_MESSAGE // 2 - 20
    return f"{msg[:half]} ...[{len(msg) - 2 * half:,} characters]... {msg[-half:]}"


class ShoalError(Exception):
    """Base class of every error shoal raises on purpose (its message bounded in length)."""

    def __init__(self, *args) -> None:
        if len(args) == 1 and isinstance(args[0], str):
            args = (_bounded(args[0]),)
        super().__init__(*args)


class CommsError(ShoalError):
    """Base class of the communication errors."""


class WireError(CommsError):
    """A value cannot be put on the wire or read from it (the message says which and why)."""
