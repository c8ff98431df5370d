"""Real packet loss and delay on the wire, to check the simulated faults (comms/faults.py).

A test tool (tests/test_wire_faults_netns.py), not part of the installed packages (tools/__init__.py).

The kernel's netem qdisc is not always there (``tc qdisc ... netem`` needs
CONFIG_NET_SCH_NETEM), so shoal impairs a link with two tools that need nothing but
nftables and Python:

* :class:`NftDrop` — an nftables rule that drops a random fraction ``p`` of the UDP
  datagrams of one port (``numgen random mod 10000 < round(10000 p)``, so p has a
  resolution of 1e-4), **only those at least ``min_len`` bytes long** (the UDP length
  field: 8-byte header plus payload). Zenoh over UDP carries one batch per datagram; a
  neighbour state (48-byte payload + 16-byte wall-clock attachment + key + framing) is
  never shorter than 64 bytes, while Zenoh keepalives are 1-2 bytes of payload (UDP
  length 9-10). Dropping only the long ones drops data and spares the keepalives, so
  the session (lease) survives the loss the way a radio link that loses data frames
  but keeps its association would. Caveats: the handshake and the declarations
  (subscribers, liveliness, queryables: 30-140 bytes) are long too, so add the rule
  once the sessions are up and have declared everything; and a Zenoh session sends
  keepalives only when it has sent nothing else for a while, so at p close to 1 with
  data flowing the receiver hears nothing and the lease expires (at p = 0.3 and 20 Hz
  the chance of a 2 s silence is 0.3^40). Every decision is the kernel's random
  generator: not seedable, which is why the tests compare statistics, not messages.
  Two counters come with the rule: datagrams that matched (port and length), and
  datagrams dropped.

* :class:`UdpRelay` — a userspace UDP relay: datagrams arriving at ``listen`` go to
  ``target`` (from one upstream socket per client address) and the replies go back to
  that client, each direction delayed by ``delay_s + U(0, jitter_s)`` drawn from a
  seeded generator (the same law as ``faults.Delay(delay_s, jitter_s, "uniform")``).
  The delay counts from the kernel's arrival timestamp (SO_TIMESTAMPNS), so a relay
  that was descheduled when a datagram came in still releases it on time.
  ``fifo=True`` never lets a datagram overtake an earlier one of the same direction
  (``Delay(reorder=False)``): **use it in front of Zenoh**. Zenoh's UDP link assumes
  in-order delivery: with jitter larger than the gap between two datagrams, a
  declaration (a liveliness token, a subscriber) overtakes the key-expression
  declaration it refers to, the receiver rejects it ("Unknown wire expr") and the
  session never sees its peer; and a data frame overtaken by a newer one is discarded
  (seen: 4 of 100 states lost at 20 Hz with 20 ms jitter when the sender bunched
  publications under load). It runs in a thread (:meth:`UdpRelay.start`) or as its own
  process, typically inside a network namespace::

      ip netns exec NS python -m tools.netem relay --listen 198.18.78.2:7458 \\
          --target 198.18.78.1:7457 --delay 0.1 --jitter 0.02 --seed 7 --fifo --realtime

  which prints ``ready`` once bound and, on SIGTERM / SIGINT, one JSON line of
  statistics (datagrams per direction, drawn delays, how late the relay actually sent
  them). ``--realtime`` runs it SCHED_FIFO (root; else nice -10): at normal priority
  on a loaded 2-core machine (load average 17) it sent up to 88 ms late (p99 86 ms),
  SCHED_FIFO kept that to p99 2 ms (the event loop's timer is in whole milliseconds).

Both need root (CAP_NET_ADMIN for nftables) only for the namespace work; the relay
alone runs anywhere.
"""

from __future__ import annotations

import argparse
import heapq
import json
import os
import random
import selectors
import shutil
import socket
import struct
import subprocess
import sys
import threading
import time

from comms.signals import EventOnSignal

# --------------------------------------------------------------------------- nftables

#: smallest UDP length (header included) of a datagram carrying one neighbour state
DATA_MIN_UDP_LEN = 64


def _ns_prefix(netns: str | None) -> list[str]:
    return [] if netns is None else ["ip", "netns", "exec", netns]


def nft_available(netns: str | None = None) -> tuple[bool, str]:
    """Can nftables rules be added here (in ``netns``)? Returns (ok, reason if not)."""
    if shutil.which("nft") is None:
        return False, "nftables ('nft') is not installed (make test installs it when run as root)"
    name = f"shoal_probe_{random.getrandbits(24):06x}"
    add = subprocess.run(_ns_prefix(netns) + ["nft", "add", "table", "inet", name],
                         capture_output=True, text=True)
    if add.returncode != 0:
        return False, f"cannot add an nftables table{'' if netns is None else ' in ' + netns}: " \
                      f"{add.stderr.strip() or add.stdout.strip()}"
    subprocess.run(_ns_prefix(netns) + ["nft", "delete", "table", "inet", name], capture_output=True)
    return True, ""


class NftDrop:
    """Randomly drop a fraction ``p`` of the UDP datagrams of ``port`` that are at least
    ``min_len`` bytes long (UDP length, header included), in namespace ``netns``
    (None: the current one).

    ``match`` : "dport" (datagrams to the port, e.g. into a listener) or "sport" (from
    it); ``hook`` : "input" (on arrival, in the receiver's namespace) or "output". The
    rule lives in its own table ``inet {table}``, created by :meth:`add` and deleted by
    :meth:`remove` (also as a context manager), so nothing else is touched.
    """

    def __init__(self, port: int, p: float, min_len: int = DATA_MIN_UDP_LEN, netns: str | None = None,
                 match: str = "dport", hook: str = "input", table: str | None = None) -> None:
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"p must be in [0, 1], got {p!r}")
        if match not in ("dport", "sport") or hook not in ("input", "output"):
            raise ValueError(f"match must be dport|sport and hook input|output, got {match!r}, {hook!r}")
        if not (0 < int(port) < 65536) or not (0 <= int(min_len) <= 65535):
            raise ValueError(f"bad port {port!r} or min_len {min_len!r}")
        self.port, self.p, self.min_len = int(port), float(p), int(min_len)
        self.netns, self.match, self.hook = netns, match, hook
        self.table = table or f"shoal_drop_{self.port}"
        self.threshold = round(self.p * 10000)  # numgen random mod 10000 < threshold
        self.added = False

    @property
    def ruleset(self) -> str:
        sel = f"udp {self.match} {self.port} udp length >= {self.min_len}"
        return (f"table inet {self.table} {{\n"
                f"  chain {self.hook} {{\n"
                f"    type filter hook {self.hook} priority 0; policy accept;\n"
                f"    {sel} counter comment \"matched\"\n"
                f"    {sel} numgen random mod 10000 < {self.threshold} counter drop comment \"dropped\"\n"
                f"  }}\n}}\n")

    def _nft(self, *args: str, stdin: str | None = None) -> str:
        r = subprocess.run(_ns_prefix(self.netns) + ["nft", *args], input=stdin,
                           capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"nft {' '.join(args)} failed: {r.stderr.strip()}")
        return r.stdout

    def add(self) -> "NftDrop":
        self._nft("-f", "-", stdin=self.ruleset)
        self.added = True
        return self

    def counters(self) -> dict:
        """{"matched": datagrams of the port and length, "dropped": of those, dropped}."""
        out = json.loads(self._nft("-j", "list", "table", "inet", self.table))
        res = {"matched": 0, "dropped": 0}
        for item in out.get("nftables", []):
            rule = item.get("rule")
            if not rule:
                continue
            for expr in rule.get("expr", []):
                if "counter" in expr and rule.get("comment") in res:
                    res[rule["comment"]] = int(expr["counter"]["packets"])
        return res

    def remove(self) -> None:
        if self.added:
            subprocess.run(_ns_prefix(self.netns) + ["nft", "delete", "table", "inet", self.table],
                           capture_output=True)
            self.added = False

    def __enter__(self) -> "NftDrop":
        return self.add()

    def __exit__(self, *exc) -> None:
        self.remove()


# --------------------------------------------------------------------------- relay

_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)  # Linux values
_SCM_TIMESTAMPNS = getattr(socket, "SCM_TIMESTAMPNS", _SO_TIMESTAMPNS)
_ANC_SPACE = socket.CMSG_SPACE(16)


def parse_addr(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(f"expected HOST:PORT, got {text!r}")
    return host.strip("[]"), int(port)


class UdpRelay:
    """Forward UDP datagrams between ``listen`` and ``target``, both ways, each delayed by
    ``delay_s + U(0, jitter_s)`` (seeded: direction "up" = client -> target uses
    ``Random(f"{seed}:up")``, "down" ``Random(f"{seed}:down")``)."""

    def __init__(self, listen: tuple[str, int], target: tuple[str, int], delay_s: float = 0.0,
                 jitter_s: float = 0.0, seed: int = 0, fifo: bool = False,
                 source_host: str = "") -> None:
        if not (delay_s >= 0 and jitter_s >= 0):
            raise ValueError(f"delay and jitter must be >= 0, got {delay_s!r}, {jitter_s!r}")
        self.listen, self.target = listen, target
        self.delay_s, self.jitter_s, self.fifo = float(delay_s), float(jitter_s), bool(fifo)
        self.source_host = source_host
        self._rng = {"up": random.Random(f"{seed}:up"), "down": random.Random(f"{seed}:down")}
        self._last_due = {"up": -1.0, "down": -1.0}
        self._sel = selectors.DefaultSelector()
        self._down = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._down.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._down.bind(listen)
        self._timestamp(self._down)
        self._down.setblocking(False)
        self._sel.register(self._down, selectors.EVENT_READ, None)
        self._up: dict[tuple[str, int], socket.socket] = {}  # client address -> upstream socket
        self._heap: list = []
        self._n = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.count = {"up": 0, "down": 0}
        self.delays_s: dict[str, list[float]] = {"up": [], "down": []}  # drawn (before FIFO)
        self.fifo_held = {"up": 0, "down": 0}  # datagrams held back so as not to overtake
        self.late_s: list[float] = []  # actual send time - due time
        self.recv_late_s: list[float] = []  # relay read time - kernel arrival time
        self.priority = "normal"

    @property
    def address(self) -> tuple[str, int]:
        return self._down.getsockname()

    @staticmethod
    def _timestamp(sock: socket.socket) -> None:
        try:
            sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
        except OSError:
            pass  # no kernel timestamps: the read time stands in

    def raise_priority(self) -> str:
        """Try SCHED_FIFO (root), else a lower nice value: the relay's timers then
        keep to the drawn delays on a loaded machine. Returns what was obtained."""
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
            self.priority = "SCHED_FIFO 10"
        except (AttributeError, OSError):
            try:
                os.nice(-10)
                self.priority = "nice -10"
            except OSError:
                self.priority = "normal"
        return self.priority

    def _upstream(self, client: tuple[str, int]) -> socket.socket:
        s = self._up.get(client)
        if s is None:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((self.source_host, 0))
            self._timestamp(s)
            s.connect(self.target)
            s.setblocking(False)
            self._sel.register(s, selectors.EVENT_READ, client)
            self._up[client] = s
        return s

    def _schedule(self, direction: str, now: float, sock: socket.socket, data: bytes, addr) -> None:
        d = self.delay_s + (self.jitter_s * self._rng[direction].random() if self.jitter_s > 0 else 0.0)
        due = now + d
        if self.fifo and due < self._last_due[direction]:
            due = self._last_due[direction]  # would overtake the previous one: held back
            self.fifo_held[direction] += 1
        self._last_due[direction] = due
        self.delays_s[direction].append(d)
        self._n += 1
        heapq.heappush(self._heap, (due, self._n, direction, sock, data, addr))

    def _recv(self, sock: socket.socket):
        """One datagram and its kernel arrival time (SO_TIMESTAMPNS, wall clock), so a
        relay descheduled for a while still delays each datagram from when it arrived."""
        data, anc, _, addr = sock.recvmsg(65535, _ANC_SPACE)
        for level, kind, raw in anc:
            if level == socket.SOL_SOCKET and kind == _SCM_TIMESTAMPNS and len(raw) >= 16:
                sec, nsec = struct.unpack("qq", raw[:16])
                return data, addr, sec + nsec * 1e-9
        return data, addr, time.time()

    def _drain(self, sock: socket.socket, client) -> None:
        while True:
            try:
                data, addr, t_arr = self._recv(sock)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionRefusedError:  # ICMP port unreachable from the target: keep going
                continue
            self.recv_late_s.append(time.time() - t_arr)
            if client is None:  # from a client at the listen address: up to the target
                self._schedule("up", t_arr, self._upstream(addr), data, None)
            else:  # from the target: down to that client
                self._schedule("down", t_arr, self._down, data, client)

    def _send_due(self) -> float | None:
        """Send everything due; returns seconds until the next datagram is due."""
        while self._heap:
            due = self._heap[0][0]
            now = time.time()
            if due > now:
                return due - now
            _, _, direction, sock, data, addr = heapq.heappop(self._heap)
            try:
                if addr is None:
                    sock.send(data)
                else:
                    sock.sendto(data, addr)
                self.count[direction] += 1
                self.late_s.append(now - due)
            except OSError:
                pass  # like a lost datagram
        return None

    def run(self) -> None:
        """Relay until :meth:`stop` (blocking)."""
        while not self._stop.is_set():
            wait = self._send_due()
            timeout = 0.05 if wait is None else min(wait, 0.05)
            for key, _ in self._sel.select(timeout):
                self._drain(key.fileobj, key.data)
            self._send_due()

    def start(self) -> "UdpRelay":
        self._thread = threading.Thread(target=self.run, name="udp-relay", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for s in [self._down, *self._up.values()]:
            try:
                self._sel.unregister(s)
            except (KeyError, ValueError):
                pass
            s.close()

    def stats(self) -> dict:
        late, rlate = sorted(self.late_s), sorted(self.recv_late_s)

        def q(v, f):
            return v[min(len(v) - 1, int(f * len(v)))] if v else None

        return {"forwarded": dict(self.count), "clients": len(self._up), "fifo_held": dict(self.fifo_held),
                "delay_s": {k: {"n": len(v), "min": min(v, default=None), "max": max(v, default=None),
                                "mean": (sum(v) / len(v)) if v else None}
                            for k, v in self.delays_s.items()},
                "late_s": {"median": q(late, 0.5), "p99": q(late, 0.99), "max": late[-1] if late else None},
                "recv_late_s": {"median": q(rlate, 0.5), "p99": q(rlate, 0.99),
                                "max": rlate[-1] if rlate else None},
                "priority": self.priority}

    def __enter__(self) -> "UdpRelay":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tools.netem", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("relay", help="delaying UDP relay (until SIGTERM/SIGINT)")
    r.add_argument("--listen", required=True, help="HOST:PORT the clients send to")
    r.add_argument("--target", required=True, help="HOST:PORT the datagrams go to")
    r.add_argument("--delay", type=float, default=0.0, help="fixed delay, s")
    r.add_argument("--jitter", type=float, default=0.0, help="uniform jitter U(0, J) added, s")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--fifo", action="store_true", help="never reorder within a direction")
    r.add_argument("--realtime", action="store_true",
                   help="run the relay SCHED_FIFO (root) or at nice -10, for precise timers")
    args = ap.parse_args(argv)
    relay = UdpRelay(parse_addr(args.listen), parse_addr(args.target), args.delay, args.jitter,
                     args.seed, args.fifo)
    if args.realtime:
        relay.raise_priority()
    with EventOnSignal(relay._stop):  # SIGTERM / SIGINT stop it (a handler free of locks)
        print("ready", flush=True)
        try:
            relay.run()
        finally:
            stats = relay.stats()
            relay.stop()
            print(json.dumps(stats), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
