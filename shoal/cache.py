"""Answers worth remembering between commands: deterministic, costly, asked again and again.

``shoal check`` measures the airframe's roll response on JSBSim (fdm.roll_response), and
every run's summary flies each robot's lone orbit (shoal.analysis.lone_orbit_band); both
cost about a second whatever the scenario's length, and both are the same answer to the
same question on the same code. :func:`remember` keeps such an answer in a small JSON file
named by a sha256 of

* the question (every argument, floats by their exact ``repr``);
* the versions of the packages the answer depends on (numpy, numba, JSBSim);
* the bytes of the source and data files it depends on (e.g. ``fdm/*.py`` and the airframe).

Any change to one of them asks afresh, so a remembered answer is bit for bit the computed
one. An unreadable or foreign file is computed over; a cache that cannot be written is not
an error (the answer is returned all the same). Files are replaced atomically, so processes
sharing the directory (sweep workers) read the old file or the new one.

Where: ``$SHOAL_CACHE_DIR``, else ``$XDG_CACHE_HOME/shoal``, else ``~/.cache/shoal``;
``SHOAL_CACHE_DIR=`` (empty) computes every time.
"""

from __future__ import annotations

import hashlib
import json
import os
from importlib import metadata
from pathlib import Path
from typing import Callable

ROOT = Path(__file__).resolve().parent.parent  # the checkout: guidance/, fdm/, aircraft/, shoal/


def cache_dir() -> Path | None:
    """The cache directory (module docstring); None: caching off."""
    env = os.environ.get("SHOAL_CACHE_DIR")
    if env is not None:
        return Path(env) if env else None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "shoal"


def fingerprint(files: tuple[str, ...], dists: tuple[str, ...]) -> str:
    """sha256 over the versions of ``dists`` and the bytes of ``files`` (glob patterns
    relative to the checkout, ``**`` for every depth), names included."""
    h = hashlib.sha256()
    for dist in dists:
        try:
            h.update(f"{dist}={metadata.version(dist)};".encode())
        except metadata.PackageNotFoundError:
            h.update(f"{dist}=?;".encode())
    found = sorted({p for pattern in files for p in ROOT.glob(pattern) if p.is_file()})
    if not found:
        raise ValueError(f"cache fingerprint: no file matches {files}")
    for f in found:
        h.update(f.relative_to(ROOT).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def remember(kind: str, question: dict, files: tuple[str, ...], dists: tuple[str, ...],
             compute: Callable[[], dict], directory: Path | None | str = "default") -> dict:
    """``compute()`` (a JSON-able dict), or the answer remembered for the same ``question``
    (a JSON-able dict) on the same ``files`` and ``dists`` (see :func:`fingerprint`).

    ``kind`` names the file (``KIND_<hash>.json``); ``directory``: the cache directory
    (default :func:`cache_dir`; None computes every time)."""
    where = cache_dir() if directory == "default" else directory
    if where is None:
        return compute()
    q = json.dumps(question, sort_keys=True)
    try:
        code = fingerprint(files, dists)
    except (OSError, ValueError):  # not a checkout or an install with its files: nothing to key on
        return compute()
    key = hashlib.sha256((kind + "\0" + q + "\0" + code).encode()).hexdigest()
    file = Path(where) / f"{kind}_{key[:32]}.json"
    try:
        got = json.loads(file.read_text())
        if isinstance(got, dict) and got.get("question") == q and isinstance(got.get("answer"), dict):
            return got["answer"]
    except (OSError, ValueError):
        pass
    answer = compute()
    try:
        Path(where).mkdir(parents=True, exist_ok=True)
        tmp = file.with_name(f"{file.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps({"question": q, "answer": answer}))
        os.replace(tmp, file)
    except OSError:
        pass
    return answer


def exact(x: float) -> str:
    """A float as its exact ``repr`` (a question's key: 0.1 and 0.1000000000000001 differ)."""
    return repr(float(x))
