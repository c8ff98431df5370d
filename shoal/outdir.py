"""Output directories and the files shoal writes into them.

* :func:`prepare` makes ``--out`` ready for a run: it refuses a directory that already
  holds a run (one of :data:`RUN_FILES`) unless ``force``, and refuses one where any of
  the names shoal writes is a symbolic link (a link planted there would redirect a write
  to a file elsewhere), force or not.
* :func:`write_text` replaces a file atomically: the text goes to a fresh temporary file
  in the same directory (created with ``O_EXCL | O_NOFOLLOW``, so no existing file or
  link is ever opened), then ``os.replace`` puts it in place. ``rename`` replaces the
  directory entry: a symbolic link at the name is replaced, never followed.
* :func:`open_new` gives such a temporary file for a streamed output (Parquet), and
  :func:`commit` renames it into place when it is complete.
* :func:`dumps` writes JSON that is always valid: NaN and +-Infinity (which Python's
  ``json`` would write as the invalid tokens ``NaN`` / ``Infinity``) become ``null``.
* :func:`write_json` is shoal's one writer of summaries: every ``summary.json`` (``shoal
  run``, ``shoal swarm``, a sweep's runs, SITL) and every companion's ``fly_K.json`` go
  through it (atomic, indent 2, NaN as null, a final newline).
"""

from __future__ import annotations

import json
import math
import os
import stat
from pathlib import Path

from shoal.errors import ShoalError

#: files whose presence means the directory holds a run (``shoal run``, ``shoal swarm``, ``shoal sweep``)
RUN_FILES = ("summary.json", "trajectory.parquet", "telemetry.csv", "results.csv")
#: every name shoal may write at the top of an output directory (none may be a symlink)
OUTPUT_FILES = RUN_FILES + ("constraints.parquet", "report.md", "trajectories.png", "panels.png",
                            "swarm_xy.png", "swarm_separation.png", "shoal.parm")

_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)


class OutDirError(ShoalError):
    """``--out`` cannot take this run."""


def prepare(out: str | Path, *, force: bool = False, resume: tuple[str, ...] = ()) -> Path:
    """Create ``out`` (and its parents) or check an existing one; returns it as a Path.

    Refuses (:class:`OutDirError`): ``out`` existing as something other than a directory;
    any of :data:`OUTPUT_FILES` in it being a symbolic link; a file of :data:`RUN_FILES`
    in it, unless ``force`` or the name is in ``resume`` (``shoal sweep`` resumes from
    its own results.csv)."""
    out = Path(out)
    try:
        st = os.stat(out)
    except FileNotFoundError:
        st = None
    except OSError as exc:
        raise OutDirError(f"{out}: cannot use as the output directory: {exc.strerror or exc}") from None
    if st is not None and not stat.S_ISDIR(st.st_mode):
        raise OutDirError(f"{out}: exists and is not a directory")
    if st is None:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutDirError(f"{out}: cannot create the output directory: {exc.strerror or exc}") from None
        return out
    held = []
    for name in OUTPUT_FILES:
        try:
            lst = os.lstat(out / name)
        except FileNotFoundError:
            continue
        if stat.S_ISLNK(lst.st_mode):
            raise OutDirError(f"{out / name} is a symbolic link: shoal does not write through links; "
                              f"remove it or choose another --out")
        if name in RUN_FILES and name not in resume:
            held.append(name)
    if held and not force:
        raise OutDirError(f"{out} already holds a run ({', '.join(held)}): choose another --out, "
                          f"or give --force to replace it")
    return out


def open_new(path: str | Path):
    """A new temporary file next to ``path`` (binary, write): ``(file object, its path)``.

    Created with O_CREAT | O_EXCL | O_NOFOLLOW: it never opens an existing file or link."""
    path = Path(path)
    for k in range(100):
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{k}.tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW, 0o644)
        except FileExistsError:
            continue
        return os.fdopen(fd, "wb"), tmp
    raise OutDirError(f"{path}: cannot create a temporary file next to it")


def commit(tmp: str | Path, path: str | Path) -> None:
    """Rename the finished temporary file ``tmp`` to ``path`` (atomic; a link at ``path``
    is replaced, not followed)."""
    os.replace(tmp, path)


def write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (see the module's docstring)."""
    f, tmp = open_new(path)
    try:
        with f:
            f.write(text.encode("utf-8"))
        commit(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _finite(x):
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    return x


def _default(x):
    import numpy as np

    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return _finite(x.item())
    if isinstance(x, np.ndarray):
        return _finite(x.tolist())
    if isinstance(x, Path):
        return str(x)
    return str(x)


def dumps(obj, indent: int | None = 2) -> str:
    """JSON text of ``obj`` that every JSON parser accepts: non-finite floats as null
    (numpy scalars and arrays converted, other objects by ``str``)."""
    return json.dumps(_finite(obj), indent=indent, default=_default, allow_nan=False)


def write_json(path: str | Path, obj) -> None:
    """:func:`dumps` of ``obj``, written atomically to ``path``."""
    write_text(path, dumps(obj) + "\n")
