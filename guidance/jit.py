"""numba for shoal's compiled kernels, with a cache that follows their source.

numba's own cache (``cache=True``, beside the source in ``__pycache__``) is invalidated
only by the file of the cached function itself. A compiled function that calls or inlines
one from another file (``decide_all`` calls the pair terms, the fused tick inlines the
bank conversion) keeps its cached machine code when that other file changes, and then
calls through a stale address: a segfault (seen here: after guidance/kernels.py was
edited, every run of a two-process sweep died with a segfault at address 0). So every module that compiles imports numba
from here, and the cache lives in a directory named by a hash of every project file that
uses numba: any edit to one of them starts a fresh cache, and nothing stale is loaded.

A generalized ufunc (``guvectorize``) is cached as two files, the function's and the
ufunc's, which numba writes one after the other (numba issue #10128): two processes
building the same ufunc into a cold cache at once can leave a mismatched pair, and every
later call of it, in every process, segfaults (seen here: SITL hosts and JSBSim workers
starting together after an edit). :func:`guvectorize` here builds under an exclusive lock
on a file in the cache directory (``fcntl.flock``), so one process builds while the others
wait and then load what it wrote.

The directory is ``$NUMBA_CACHE_DIR`` when the user sets it (then theirs to manage), else
``~/.cache/shoal/numba/<hash>`` (``$XDG_CACHE_HOME`` respected; not ``$SHOAL_CACHE_DIR``, which
tests point at a fresh directory: compiled code is safe to share, answers need not be); when
that cannot be created, numba's default is left as it is.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("guidance", "fdm", "comms", "aircraft", "shoal")


def source_fingerprint() -> str:
    """sha256 (16 hex digits) over the names and bytes of the project's files that use numba
    (that compile with njit, or name numba)."""
    h = hashlib.sha256()
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            data = f.read_bytes()
            if b"numba" in data or b"njit" in data:  # compiles (through this module) or names numba
                h.update(f.relative_to(ROOT).as_posix().encode() + b"\0" + data + b"\0")
    return h.hexdigest()[:16]


def _use_keyed_cache() -> None:
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    where = Path(base) / "shoal" / "numba" / source_fingerprint()
    try:
        where.mkdir(parents=True, exist_ok=True)
    except OSError:
        return  # numba's default (beside the source)
    os.environ["NUMBA_CACHE_DIR"] = str(where)
    if "numba" in sys.modules:  # imported before shoal: have it read the directory again
        from numba.core import config

        config.reload_config()


_use_keyed_cache()

from numba import guvectorize as _numba_guvectorize  # noqa: E402
from numba import njit  # noqa: E402

#: the lock file in the cache directory that every ufunc build holds (see the module's text)
LOCK_NAME = ".shoal-build.lock"


class _BuildLock:
    """An exclusive ``flock`` on the cache directory's lock file while held; nothing where
    there is no cache directory or no ``fcntl`` (then numba's own behaviour)."""

    def __enter__(self):
        self._f = None
        where = os.environ.get("NUMBA_CACHE_DIR")
        try:
            import fcntl
        except ImportError:  # not POSIX
            return self
        if where:
            try:
                self._f = open(os.path.join(where, LOCK_NAME), "a")
                fcntl.flock(self._f, fcntl.LOCK_EX)
            except OSError:
                if self._f is not None:
                    self._f.close()
                self._f = None
        return self

    def __exit__(self, *exc) -> None:
        if self._f is not None:
            self._f.close()  # closing the file releases the lock


def guvectorize(*args, **kwargs):
    """numba's ``guvectorize``, built (compiled, or loaded from the cache) under the cache
    directory's lock: the signatures must be given, so that the build happens here."""
    make = _numba_guvectorize(*args, **kwargs)

    def build(fn):
        with _BuildLock():
            return make(fn)
    return build


__all__ = ["LOCK_NAME", "guvectorize", "njit", "source_fingerprint"]
