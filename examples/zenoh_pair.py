"""Two companions over Zenoh: each publishes its aircraft's state, each sees the other.

Every companion in a swarm owns a NeighbourLink (its Zenoh session: it publishes its own
48-byte neighbour state under shoal/example/state/<id> and subscribes to everyone else's)
and a NeighbourTable (the latest state of each neighbour, with bad or stale input
dropped). Here both live in one process, peer to peer on loopback: A listens on a free
TCP port, B connects to it. Two aircraft fly a 200 m circle in opposite directions.

Run:  python examples/zenoh_pair.py
"""

import math
import socket
import time

from comms.neighbour_msg import NeighbourState
from comms.neighbour_table import NeighbourTable
from comms.zenoh_link import NeighbourLink, ZenohConfig

RADIUS_M, SPEED_M_S, RATE_HZ = 200.0, 20.0, 10.0

with socket.socket() as s:  # a free TCP port for A to listen on
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]

tables = {1: NeighbourTable(own_id=1), 2: NeighbourTable(own_id=2)}
links = {1: NeighbourLink(ZenohConfig(prefix="shoal/example", listen=(f"tcp/127.0.0.1:{port}",)), 1, tables[1]),
         2: NeighbourLink(ZenohConfig(prefix="shoal/example", connect=(f"tcp/127.0.0.1:{port}",)), 2, tables[2])}
try:
    # liveliness: each waits until the other's subscriptions exist before publishing
    for me, other in ((1, 2), (2, 1)):
        missing = links[me].wait_for_peers([other], timeout_s=5.0)  # the ids still missing
        print(f"companion {me}: peer {other} {'missing' if missing else 'alive'}")

    for seq in range(1, 21):  # 2 s of flight, states at 10 Hz
        t_s = seq / RATE_HZ
        for aid, turn in ((1, +1.0), (2, -1.0)):  # 1 counter-clockwise, 2 clockwise
            angle = turn * SPEED_M_S / RADIUS_M * t_s + (0.0 if aid == 1 else math.pi)
            links[aid].publish(NeighbourState(
                aircraft_id=aid, group=0, seq=seq, t_s=t_s,
                x_m=RADIUS_M * math.cos(angle), y_m=RADIUS_M * math.sin(angle), z_m=100.0,
                course_rad=angle + turn * math.pi / 2, ground_speed_m_s=SPEED_M_S,
                omega_rad_s=turn * SPEED_M_S / RADIUS_M, airspeed_m_s=SPEED_M_S))
        time.sleep(1.0 / RATE_HZ)
    time.sleep(0.2)  # the last states in flight

    for me, other in ((1, 2), (2, 1)):
        n = tables[me].get(other)
        print(f"companion {me} sees aircraft {n.aircraft_id}: seq {n.seq}, at ({n.x_m:+.1f}, {n.y_m:+.1f}) m, "
              f"omega {n.omega_rad_s:+.3f} rad/s; {links[me].received} states received")
finally:
    for link in links.values():
        link.close()
