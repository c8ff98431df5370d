"""One swarm's neighbour exchange split across two hosts: Linux network namespaces joined
by a veth pair, each host with its own address, Zenoh over TCP between them.

Skipped, with the reason, where the machine does not allow network namespaces (needs
root and iproute2). Addresses are the project's own test hosts inside namespaces this
test creates and deletes (198.18.77.0/24, the benchmarking range of RFC 2544).
"""

import json
import os
import subprocess
import sys

import pytest
from netns_support import run as _run, veth_namespaces

HOST_SCRIPT = r"""
import json, sys, time
from comms.neighbour_msg import NeighbourState
from comms.neighbour_table import NeighbourTable
from comms.zenoh_link import NeighbourLink, ZenohConfig
spec = json.loads(sys.argv[1])
links, tables = {}, {}
for k, aid in enumerate(spec["ids"]):
    if k == 0 and spec.get("router"):
        cfg = ZenohConfig(prefix="shoal/netns", mode="router", listen=(spec["router"],))
    else:
        cfg = ZenohConfig(prefix="shoal/netns", mode="client", connect=(spec["connect"],))
    tables[aid] = NeighbourTable(aid)
    links[aid] = NeighbourLink(cfg, aid, tables[aid])
print("ready", flush=True)
seq, t_end, linger = 0, time.monotonic() + spec["seconds"], None
expect = set(spec["expect"])
heard = {a: set() for a in tables}  # ever heard (a neighbour that leaves is forgotten by its table)
while time.monotonic() < t_end:
    for a, t in tables.items():
        heard[a] |= set(t.known_ids())
    if linger is None and all(heard[a] | {a} >= expect for a in tables):
        linger = time.monotonic() + 1.0  # heard everyone: keep publishing a little for the others
    if linger is not None and time.monotonic() > linger:
        break
    seq += 1
    for aid, link in links.items():
        link.publish(NeighbourState(aid, 0, seq, 0.1 * seq, 10.0 * aid, 0.0, 100.0, 0.0, 20.0, 0.0, 20.0))
    time.sleep(0.05)
print(json.dumps({str(a): sorted(h) for a, h in heard.items()}), flush=True)
for link in links.values():
    link.close()
"""


@pytest.fixture
def two_hosts():
    yield from veth_namespaces("shoal", "v", "198.18.77.1", "198.18.77.2")


def test_a_swarm_split_across_two_hosts_exchanges_states(two_hosts):
    a, b = two_hosts
    env = dict(os.environ, PYTHONPATH=os.getcwd())
    router = "tcp/198.18.77.1:7447"
    host_a = {"ids": [0, 1], "router": router, "connect": router, "seconds": 20.0, "expect": [0, 1, 2, 3]}
    host_b = {"ids": [2, 3], "connect": router, "seconds": 20.0, "expect": [0, 1, 2, 3]}
    pa = subprocess.Popen(["ip", "netns", "exec", a, sys.executable, "-c", HOST_SCRIPT, json.dumps(host_a)],
                          env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert pa.stdout.readline().strip() == "ready", "host a's router is listening"  # then host b connects
    pb = subprocess.Popen(["ip", "netns", "exec", b, sys.executable, "-c", HOST_SCRIPT, json.dumps(host_b)],
                          env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out_a, err_a = pa.communicate(timeout=60)
    out_b, err_b = pb.communicate(timeout=60)
    assert pa.returncode == 0, err_a
    assert pb.returncode == 0, err_b
    known = {**json.loads(out_a.strip().splitlines()[-1]), **json.loads(out_b.strip().splitlines()[-1])}
    # every aircraft, on either host, has heard every other aircraft
    for aid in range(4):
        assert known[str(aid)] == sorted(set(range(4)) - {aid}), known
    # and the two hosts really are apart: host b cannot reach host a's loopback
    r = _run(["ip", "netns", "exec", b, "ip", "-4", "addr", "show"])
    assert "198.18.77.2" in r.stdout and "198.18.77.1" not in r.stdout


SITL_SCRIPT = r"""
import json, sys
from shoal import scenario
from shoal.sitl import run_sitl
ns_b, out = sys.argv[1], sys.argv[2]
sc = scenario.load("scenarios/fw_counter_rotating.toml").with_duration(5.0)
s = run_sitl(sc, out, hosts=2, router_endpoint="tls/198.18.77.1:7448",
             host_prefixes=[[], ["ip", "netns", "exec", ns_b]])
print(json.dumps({k: s.get(k) for k in ("lost_hosts", "separation_violations", "min_separation", "n")}))
"""


def test_a_sitl_swarm_flies_split_across_two_hosts(two_hosts, tmp_path):
    """The launcher, its router and host 0 run on host a; host 1 runs on host b and
    reaches the router over the veth link: one swarm, two hosts, one lockstep clock."""
    a, b = two_hosts
    env = dict(os.environ, PYTHONPATH=os.getcwd())
    r = subprocess.run(["ip", "netns", "exec", a, sys.executable, "-c", SITL_SCRIPT, b, str(tmp_path)],
                       env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads(r.stdout.strip().splitlines()[-1])
    assert s["lost_hosts"] == [] and s["separation_violations"] == 0 and s["n"] == 50
    import pyarrow.parquet as pq

    t = pq.read_table(tmp_path / "trajectory.parquet")
    assert sorted(set(t.column("id").to_pylist())) == list(range(50))
