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
