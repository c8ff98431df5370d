"""Processes, for the tests that check that nothing outlives what started it."""

from __future__ import annotations

import time
from pathlib import Path


def process_gone(pid: int, within_s: float = 20.0) -> bool:
    """Whether process ``pid`` has ended (or is a zombie) before the deadline."""
    deadline = time.monotonic() + within_s
    while time.monotonic() < deadline:
        try:
            with open(f"/proc/{pid}/stat") as f:
                if f.read().rsplit(")", 1)[1].split()[0] == "Z":
                    return True
        except FileNotFoundError:
            return True
        time.sleep(0.05)
    return False


def descendants(pid: int) -> dict[int, str]:
    """{pid: command line} of every process below ``pid`` (Linux /proc)."""
    out, todo = {}, [pid]
    while todo:
        p = todo.pop()
        for task in Path(f"/proc/{p}/task").glob("*"):
            try:
                kids = [int(c) for c in (task / "children").read_text().split()]
            except (FileNotFoundError, ProcessLookupError, ValueError):
                continue
            for c in kids:
                try:
                    out[c] = (Path(f"/proc/{c}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace"))
                except FileNotFoundError:
                    continue
                todo.append(c)
    return out


def describe(pid: int) -> str:
    """What /proc says of a process still running (state, parent, signal masks, where it
    waits in the kernel), for the message of a test that expected it gone."""
    try:
        status = Path(f"/proc/{pid}/status").read_text().splitlines()
        wchan = Path(f"/proc/{pid}/wchan").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return f"pid {pid}: gone"
    keep = [line.replace("\t", " ") for line in status if line.startswith(("State", "PPid", "Threads", "Sig", "Shd"))]
    return f"pid {pid}: " + "; ".join(keep) + f"; wchan {wchan or '?'}"
