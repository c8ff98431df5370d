"""Files only their owner may read (mode 0600): the one writer of the swarm's secrets.

Used for the MAVLink signing passphrases (:func:`comms.mavlink_signing.write_passphrase_file`,
``shoal keys``) and the Zenoh TLS private keys (:mod:`shoal.keys`). The file is created with
mode 0600 and set to it on the open descriptor (an existing file's wider mode included), never
through a symbolic link (``O_NOFOLLOW``). Standard library only.
"""

from __future__ import annotations

import os
from pathlib import Path


def write_private_file(path: Path | str, data: bytes, *, replace: bool) -> Path:
    """Write ``data`` to ``path``, mode 0600; returns the path.

    ``replace``: an existing file is truncated and rewritten; otherwise it is left alone and
    :class:`FileExistsError` raised. A symbolic link at ``path`` is refused (``OSError``, ELOOP)."""
    p = Path(path)
    flags = os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW | (os.O_TRUNC if replace else os.O_EXCL)
    fd = os.open(p, flags, 0o600)
    try:
        os.fchmod(fd, 0o600)
        view = memoryview(data)
        while view:
            view = view[os.write(fd, view):]
    finally:
        os.close(fd)
    return p
