"""Two Linux network namespaces joined by a veth pair, for the multi-host tests.

:func:`veth_namespaces` is a generator for a pytest fixture: it skips (with the reason)
where namespaces cannot be made, yields the two namespace names with ``addr_a`` /
``addr_b`` (CIDR /24) on the veth ends and loopback up, and deletes both namespaces
afterwards (which deletes the veth pair and anything configured inside them).
"""

from __future__ import annotations

import shutil
import subprocess
import uuid

import pytest


def run(cmd, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, **kw)


def veth_namespaces(prefix: str, link_prefix: str, addr_a: str, addr_b: str):
    if shutil.which("ip") is None:
        pytest.skip("iproute2 ('ip') is not installed: cannot create network namespaces")
    tag = uuid.uuid4().hex[:6]
    ns = [f"{prefix}_{tag}_a", f"{prefix}_{tag}_b"]
    va, vb = f"{link_prefix}{tag}a", f"{link_prefix}{tag}b"
    probe = run(["ip", "netns", "add", ns[0]])
    if probe.returncode != 0:
        pytest.skip(f"network namespaces not allowed here: {probe.stderr.strip()}")
    try:
        steps = [
            ["ip", "netns", "add", ns[1]],
            ["ip", "link", "add", va, "type", "veth", "peer", "name", vb],
            ["ip", "link", "set", va, "netns", ns[0]],
            ["ip", "link", "set", vb, "netns", ns[1]],
            ["ip", "-n", ns[0], "addr", "add", f"{addr_a}/24", "dev", va],
            ["ip", "-n", ns[1], "addr", "add", f"{addr_b}/24", "dev", vb],
            ["ip", "-n", ns[0], "link", "set", va, "up"],
            ["ip", "-n", ns[1], "link", "set", vb, "up"],
            ["ip", "-n", ns[0], "link", "set", "lo", "up"],
            ["ip", "-n", ns[1], "link", "set", "lo", "up"],
        ]
        for cmd in steps:
            r = run(cmd)
            if r.returncode != 0:
                pytest.skip(f"cannot build the two-namespace network ({' '.join(cmd)}): {r.stderr.strip()}")
        yield ns
    finally:
        for n in ns:
            run(["ip", "netns", "del", n])
