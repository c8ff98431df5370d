"""Test-session set-up: shoal's answer cache (shoal/cache.py) goes into a directory of this
session's own, not the user's ~/.cache/shoal, unless SHOAL_CACHE_DIR is already set;
subprocesses the tests start inherit it."""

import os
import tempfile

if "SHOAL_CACHE_DIR" not in os.environ:
    os.environ["SHOAL_CACHE_DIR"] = tempfile.mkdtemp(prefix="shoal-test-cache-")
