"""The simulated comms faults (comms/faults.py) against real loss and delay on a wire.

Two Linux network namespaces joined by a veth pair (198.18.78.1 and .2, RFC 2544's
benchmarking range; tests/test_multihost_netns.py uses 198.18.77.0/24), a Zenoh
session in each (peer mode, UDP link ``udp/198.18.78.1:PORT``), one
:class:`comms.zenoh_link.NeighbourLink` per namespace: aircraft 1 (namespace b)
publishes its state at 20 Hz with ``t_s = time.time()``; aircraft 0 (namespace a)
records the sequence number and ``time.time() - t_s`` of every state it receives (the
namespaces share the kernel's clock, so that is the one-way latency).

* loss: an nftables rule in namespace a drops 30 % of the datagrams into the Zenoh port
  that are long enough to carry a state (tools/netem.NftDrop; keepalives pass, so the
  session survives), added only once both sessions have declared everything;
* delay: the sender connects through a userspace UDP relay (tools/netem.UdpRelay, a
  process in namespace b, SCHED_FIFO) that delays every datagram by 0.1 s + U(0, 0.02) s,
  first in first out: Zenoh's UDP link does not survive reordering (see tools/netem.py),
  so the model it is compared with is ``Delay(0.1, 0.02, reorder=False)``.

Each measurement is compared with the model (comms.faults.Channel with the same Loss /
Delay rule, the same number of messages). Skipped, with the reason, without root,
iproute2, network namespaces or nftables (``make test`` installs nftables when run as
root). Measured figures are in docs/wire_faults.md.
"""

from __future__ import annotations

import json
import math
import os
import queue
import subprocess
import sys
import tempfile
import threading

import numpy as np
import pytest
from netns_support import run as _run, veth_namespaces

from comms import faults as fm
from tools import netem

HZ = 20.0
PORT_LOSS, PORT_DELAY, PORT_RELAY = 7447, 7457, 7458
A_ADDR, B_ADDR = "198.18.78.1", "198.18.78.2"

HOST_SCRIPT = r"""
import json, sys, threading, time
from comms.neighbour_msg import NeighbourState, from_wire
from comms.neighbour_table import NeighbourTable
from comms.zenoh_link import NeighbourLink, ZenohConfig
spec = json.loads(sys.argv[1])
got = []
class Recording(NeighbourTable):
    def feed(self, payload, recv_s, sender=None):
        now = time.time()
        s = from_wire(bytes(payload))
        got.append((s.seq, now - s.t_s))
        return super().feed(payload, recv_s, sender)
if spec["role"] == "rx":
    cfg, aid = ZenohConfig(prefix="shoal/wire", listen=(spec["endpoint"],)), 0
else:
    cfg, aid = ZenohConfig(prefix="shoal/wire", connect=(spec["endpoint"],)), 1
link = NeighbourLink(cfg, aid, Recording(aid))
missing = link.wait_for_peers([0, 1], timeout_s=30.0)
print(json.dumps({"ready": not missing}), flush=True)
cmd = sys.stdin.readline().strip()
if spec["role"] == "tx" and cmd == "go":
    t0 = time.monotonic()
    for k in range(spec["n"]):
        delay = t0 + k / spec["hz"] - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        link.publish(NeighbourState(aid, 0, k + 1, time.time(), 0.0, 0.0, 100.0, 0.0, 20.0, 0.0, 20.0))
    print(json.dumps({"sent": spec["n"], "span_s": time.monotonic() - t0}), flush=True)
    time.sleep(spec.get("linger_s", 0.5))  # let the last datagrams leave before closing
elif spec["role"] == "rx":  # cmd == "stop"
    print(json.dumps({"recv": got}), flush=True)
link.close()
"""


@pytest.fixture(scope="module")
def netns_pair():
    if os.name != "posix" or not hasattr(os, "geteuid") or os.geteuid() != 0:
        pytest.skip("needs root to create network namespaces and nftables rules")
    # deleting a namespace deletes its veth end and any nftables table in it
    yield from veth_namespaces("shoalwf", "wf", A_ADDR, B_ADDR)


class Host:
    """One NeighbourLink process inside a namespace, driven over stdin/stdout."""

    def __init__(self, netns: str, spec: dict) -> None:
        env = dict(os.environ, PYTHONPATH=os.getcwd())
        self._err = tempfile.TemporaryFile(mode="w+")  # a file, not a pipe: never blocks the host
        self.p = subprocess.Popen(["ip", "netns", "exec", netns, sys.executable, "-c", HOST_SCRIPT,
                                   json.dumps(spec)], env=env, stdin=subprocess.PIPE,
                                  stdout=subprocess.PIPE, stderr=self._err, text=True)
        self._lines: queue.Queue = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        self.log: list[str] = []  # anything else on stdout (e.g. Zenoh's own log)
        for out in self.p.stdout:
            if out.startswith("{"):
                self._lines.put(out)
            else:
                self.log.append(out)
        self._lines.put("")

    def line(self, timeout: float = 60.0) -> dict:
        """The host's next JSON line; generous timeout (session set-up on a loaded machine)."""
        try:
            out = self._lines.get(timeout=timeout)
        except queue.Empty:
            self.kill()
            raise AssertionError(f"host silent for {timeout} s: {self.stderr()}") from None
        if not out:
            self.p.wait(timeout=10)
            raise AssertionError(f"host exited ({self.p.returncode}): {self.stderr()}")
        return json.loads(out)

    def stderr(self) -> str:
        self._err.seek(0)
        return (self._err.read() + "".join(getattr(self, "log", [])))[-3000:]

    def send(self, text: str) -> None:
        self.p.stdin.write(text + "\n")
        self.p.stdin.flush()

    def finish(self, timeout: float = 30.0) -> None:
        try:
            self.p.wait(timeout=timeout)
        finally:
            self.kill()

    def kill(self) -> None:
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(timeout=10)


def _exchange(a: str, b: str, rx_endpoint: str, tx_endpoint: str, n: int, before_go=None):
    """Start the receiver in a and the sender in b, wait until each sees the other's
    liveliness token (every declaration done), call ``before_go``, send ``n`` states at
    HZ; returns (received [(seq, latency_s)], sent report)."""
    rx = Host(a, {"role": "rx", "endpoint": rx_endpoint})
    tx = None
    try:
        tx = Host(b, {"role": "tx", "endpoint": tx_endpoint, "n": n, "hz": HZ})
        # generous: session set-up over a 0.2 s RTT relay on a loaded 2-core machine
        assert tx.line()["ready"], f"sender never saw the receiver's liveliness token: {tx.stderr()}"
        assert rx.line()["ready"], f"receiver never saw the sender's liveliness token: {rx.stderr()}"
        if before_go is not None:
            before_go()
        tx.send("go")
        sent = tx.line()
        tx.finish()
        rx.send("stop")
        recv = rx.line()["recv"]
        rx.finish()
        return recv, sent
    finally:
        rx.kill()
        if tx is not None:
            tx.kill()


def _nft_or_skip(netns: str) -> None:
    ok, why = netem.nft_available(netns)
    if not ok:
        pytest.skip(why)


def test_wire_loss_matches_the_loss_model(netns_pair):
    a, b = netns_pair
    _nft_or_skip(a)
    p, n = 0.3, 200  # 10 s at 20 Hz
    drop = netem.NftDrop(PORT_LOSS, p, min_len=netem.DATA_MIN_UDP_LEN, netns=a, table="shoal_wire_loss")
    try:
        recv, sent = _exchange(a, b, f"udp/{A_ADDR}:{PORT_LOSS}", f"udp/{A_ADDR}:{PORT_LOSS}", n,
                               before_go=drop.add)
        wire = drop.counters()
    finally:
        drop.remove()
    seqs = sorted({s for s, _ in recv})
    assert len(seqs) == len(recv), "no state delivered twice"
    assert all(1 <= s <= n for s in seqs)
    frac = len(seqs) / n
    # binomial: sd of the received fraction sqrt(p (1 - p) / n) = 0.032 at n = 200;
    # 4 sd (false alarm ~6e-5) plus 0.01 for the nft threshold's rounding and a stray datagram
    sd = math.sqrt(p * (1 - p) / n)
    assert abs(frac - (1 - p)) < 4 * sd + 0.01, (frac, wire)
    # the kernel's decisions account for every missing state. A datagram carries one state,
    # or two when the sender, descheduled under load, publishes two within Zenoh's ~1 ms
    # batching window (seen: 198 datagrams for 200 states); so every dropped datagram lost
    # at least one state and every datagram let through delivered at least one (2 spare
    # for a stray long control datagram)
    assert 0.9 * n <= wire["matched"] <= n + 2, wire
    assert wire["matched"] - wire["dropped"] - 2 <= len(seqs) <= n - wire["dropped"] + 2, (wire, len(seqs))
    # the model over the same number of messages: two independent binomials, the
    # difference has sd sqrt(2) sd
    ch = fm.Channel(fm.FaultSpec(seed=3, rules=(fm.Loss(p),)), 2, np.array([0]), 1.0 / HZ)
    for k in range(n):
        ch.publish(k, k / HZ, np.array([False, True]))
        ch.deliver(k / HZ)
    model_frac = ch.counters.delivered / ch.counters.published
    assert ch.counters.published == n
    assert abs(frac - model_frac) < 4 * math.sqrt(2) * sd + 0.01, (frac, model_frac)
    # independent loss leaves short gaps: P(some run of >= 12 drops in 200) ~ 200 x 0.7 x 0.3^12
    # = 7e-5; a longer one would mean the session stalled (e.g. the lease expired)
    gaps = np.diff([0, *seqs, n + 1]) - 1
    assert gaps.max() < 12, gaps.max()
    print(f"\nwire loss: received {len(seqs)}/{n} = {frac:.3f} (1 - p = {1 - p:.3f}, "
          f"model {model_frac:.3f}); nft matched {wire['matched']} dropped {wire['dropped']}; "
          f"longest gap {gaps.max()} states")


def test_wire_delay_matches_the_delay_model(netns_pair):
    a, b = netns_pair
    delay, jitter, n = 0.1, 0.02, 100  # 5 s at 20 Hz
    env = dict(os.environ, PYTHONPATH=os.getcwd())
    relay = subprocess.Popen(["ip", "netns", "exec", b, sys.executable, "-m", "tools.netem", "relay",
                              "--listen", f"{B_ADDR}:{PORT_RELAY}", "--target", f"{A_ADDR}:{PORT_DELAY}",
                              "--delay", str(delay), "--jitter", str(jitter), "--seed", "7",
                              "--fifo", "--realtime"],
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert relay.stdout.readline().strip() == "ready", relay.stderr.read()
        recv, _ = _exchange(a, b, f"udp/{A_ADDR}:{PORT_DELAY}", f"udp/{B_ADDR}:{PORT_RELAY}", n)
        relay.terminate()
        out, err = relay.communicate(timeout=10)
        rstats = json.loads(out.strip().splitlines()[-1])
    finally:
        if relay.poll() is None:
            relay.kill()
            relay.wait(timeout=10)
    lat = np.array(sorted(l for _, l in recv))
    # no loss on this link: every state arrives (allow 1 for a datagram the relay could not send)
    assert len(lat) >= n - 1, (len(lat), rstats)
    med, p01, p99 = np.median(lat), np.quantile(lat, 0.01), np.quantile(lat, 0.99)
    # the model: the same rule through comms.faults.Channel, its drawn delays
    ch = fm.Channel(fm.FaultSpec(seed=7, rules=(fm.Delay(delay, jitter, reorder=False),)), 2, np.array([0]),
                    1.0 / HZ,
                    record=True)
    for k in range(n):
        ch.publish(k, k / HZ, np.array([False, True]))
        ch.deliver(k / HZ)
    model = np.asarray(ch.counters.delays_s)
    assert len(model) == n and model.min() >= delay and model.max() <= delay + jitter
    # median: the model's is delay + jitter / 2 = 0.11 s (+- 0.002 s sampling); the wire adds
    # Zenoh's own latency (~1 ms here) and the relay's timer lateness: within 15 ms
    assert abs(med - (delay + jitter / 2)) < 0.015, (med, rstats)
    assert abs(med - np.median(model)) < 0.015, (med, np.median(model))
    # never earlier than the fixed delay (the relay never forwards early; 1 ms for float time)
    assert lat.min() >= delay - 0.001, lat.min()
    # the spread: the model's delays fill [0.10, 0.12] (uniform); the middle half of the wire's
    # must lie there too, give or take 15 ms for the Zenoh processes' scheduling on a loaded
    # machine (the upper tail, reported below, is that scheduling: not asserted)
    q25, q75 = np.quantile(lat, [0.25, 0.75])
    assert delay - 0.001 <= q25 and q75 <= delay + jitter + 0.015, (q25, q75)
    # the up direction (sender -> receiver) of the relay drew delays in [delay, delay + jitter]
    up = rstats["delay_s"]["up"]
    assert up["min"] >= delay and up["max"] <= delay + jitter
    print(f"\nwire delay: n {len(lat)} median {med * 1e3:.1f} ms p01 {p01 * 1e3:.1f} p99 {p99 * 1e3:.1f} "
          f"min {lat.min() * 1e3:.1f} max {lat.max() * 1e3:.1f} mean {lat.mean() * 1e3:.1f}; "
          f"model median {np.median(model) * 1e3:.1f} mean {model.mean() * 1e3:.1f} min {model.min() * 1e3:.1f} max {model.max() * 1e3:.1f}; "
          f"relay late median {rstats['late_s']['median'] * 1e3:.2f} p99 {rstats['late_s']['p99'] * 1e3:.2f} ms")
