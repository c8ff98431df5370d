"""The compiled kernels' cache follows their source (guidance.jit): any edit to a file that
uses numba names a new cache directory, an edit elsewhere does not, and every process (the
sweep's workers included) uses the directory of the code it runs."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import guidance.jit as jit

ROOT = Path(__file__).resolve().parent.parent


def _tree(tmp_path: Path) -> Path:
    for pkg in jit.PACKAGES:
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    return tmp_path


def test_an_edit_to_a_compiled_module_names_a_new_cache_and_other_edits_do_not(tmp_path, monkeypatch):
    monkeypatch.setattr(jit, "ROOT", _tree(tmp_path))
    before = jit.source_fingerprint()
    (tmp_path / "guidance" / "angles.py").write_text((tmp_path / "guidance" / "angles.py").read_text() + "\n# edit\n")
    assert jit.source_fingerprint() == before  # angles.py compiles nothing (nor names numba)
    for f in ("guidance/kernels.py", "guidance/fixedwing.py", "shoal/fast_tick.py", "fdm/kernels.py"):
        p = tmp_path / f
        p.write_text(p.read_text() + "\n# a docstring-only edit still invalidates the callers\n")
        after = jit.source_fingerprint()
        assert after != before, f
        before = after


def test_a_process_uses_the_cache_directory_of_its_code(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(XDG_CACHE_HOME=str(tmp_path), PYTHONPATH=str(ROOT))
    code = "import os, guidance.kernels, numba; print(os.environ['NUMBA_CACHE_DIR']); print(numba.config.CACHE_DIR)"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, check=True)
    seen, numba_dir = out.stdout.split()
    assert seen == numba_dir == str(tmp_path / "shoal" / "numba" / jit.source_fingerprint())
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "mine")  # the user's own choice is left alone
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == [str(tmp_path / "mine")] * 2


def test_a_ufunc_is_built_under_the_cache_directory_lock(tmp_path):
    """While another process holds the cache directory's build lock, a process that builds a
    generalized ufunc waits (numba writes a ufunc's two cache files one after the other: two
    builders at once can leave a mismatched pair, after which every call segfaults), and it
    finishes once the lock is let go."""
    import fcntl
    import time

    cache = tmp_path / "cache"
    cache.mkdir()
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT))
    code = ("import numpy as np, guidance.kernels as k; print('building', flush=True); "
            "k.gvf_field; print('built', flush=True)")
    with open(cache / jit.LOCK_NAME, "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        p = subprocess.Popen([sys.executable, "-c", code], env=env, stdout=subprocess.PIPE, text=True)
        try:
            assert p.stdout.readline().strip() == "building"
            time.sleep(3.0)
            assert p.poll() is None, "the ufunc was built while the lock was held"
            assert not list(cache.rglob("*.nbc")), "cache files were written while the lock was held"
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
    out, _ = p.communicate(timeout=300)
    assert p.returncode == 0 and out.strip() == "built"
    assert list(cache.rglob("guf-*.nbc")), "the ufunc's cache files were not written"
