"""``shoal router``: the swarm's Zenoh router for a real flight, secured as ``shoal swarm``'s.

    shoal router --keys DIR --listen tls/0.0.0.0:7447 [--prefix shoal/swarm] [--aircraft N | --ids LIST]

It listens on the TLS endpoint with the launcher's identity from the key directory
(``shoal keys``), requires every session to present a certificate from the swarm's CA
(mutual TLS), and enforces the swarm's access control (:func:`comms.zenoh_acl.swarm_acl`)
for the roster: aircraft K may publish only its own neighbour keys. Companions connect
with ``shoal fly ... --zenoh tls/HOST:7447 --keys DIR``. It prints the connected sessions
every ``--report`` seconds and stops on SIGINT/SIGTERM.
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

from comms.signals import EventOnSignal
from shoal.errors import ShoalError


def main_router(keys_dir: Path, listen: str, prefix: str, ids: list[int], report_s: float = 10.0,
                duration_s: float | None = None, out=sys.stderr) -> int:
    import zenoh

    from comms.zenoh_acl import secured_router
    from shoal.keys import open_keys

    if not listen.startswith("tls/"):
        raise ShoalError(f"--listen {listen}: the secured router listens on tls/HOST:PORT")
    ks = open_keys(keys_dir)
    ks.zenoh_key("launcher")  # present and private, or a clear error before Zenoh sees it
    cfg = secured_router(prefix, listen, ks, ids)
    stop = threading.Event()
    with EventOnSignal(stop):  # SIGINT / SIGTERM stop it; a handler free of locks (comms/signals.py)
        try:
            session = zenoh.open(cfg.to_zenoh())
        except Exception as exc:  # zenoh raises its own ZError: name what failed
            raise ShoalError(f"cannot open the router on {listen}: {exc}") from None
        with session:
            out.write(f"shoal router: listening on {listen}, prefix {prefix!r}, aircraft {ids[0]}..{ids[-1]} "
                      f"({len(ids)}), mutual TLS + access control; Ctrl-C stops\n")
            t_end = None if duration_s is None else time.monotonic() + duration_s
            while not stop.wait(report_s if t_end is None else max(0.0, min(report_s, t_end - time.monotonic()))):
                if t_end is not None and time.monotonic() >= t_end:
                    break
                info = session.info
                out.write(f"shoal router: {len(list(info.peers_zid()))} peers, "
                          f"{len(list(info.routers_zid()))} routers connected\n")
                out.flush()
    out.write("shoal router: stopped\n")
    return 0
