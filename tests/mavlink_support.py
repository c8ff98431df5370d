"""Helpers shared by the tests/test_mavlink_*.py files: plain pymavlink clients and waits.

The clients here use nothing of shoal: pymavlink's ``mavutil`` only, as any ground
station script would.
"""

from __future__ import annotations

import contextlib
import math
import time

from pymavlink import mavutil

#: the 30-degree bank the done-when tests command
BANK_30_RAD = math.radians(30.0)
#: ArduPlane's reading of this mask: roll from q only (comms.ardupilot.ATTITUDE_TARGET_ROLL_ONLY)
ROLL_ONLY_MASK = 0b11000110


def plain_client(address, source_system: int = 255, source_component: int = 250):
    """A pymavlink ``udpout`` connection to a vehicle's UDP port; says hello with a HEARTBEAT."""
    host, port = address
    conn = mavutil.mavlink_connection(f"udpout:{host}:{port}", source_system=source_system,
                                      source_component=source_component)
    conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    return conn


def roll_quaternion(roll_rad: float) -> list[float]:
    """Quaternion (w, x, y, z) of a pure roll (written out here, independent of comms.frames)."""
    return [math.cos(roll_rad / 2.0), math.sin(roll_rad / 2.0), 0.0, 0.0]


def send_bank(conn, target_system: int, roll_rad: float, time_boot_ms: int = 0) -> None:
    conn.mav.set_attitude_target_send(time_boot_ms, target_system, 1, ROLL_ONLY_MASK, roll_quaternion(roll_rad),
                                      0.0, 0.0, 0.0, 0.0)


def wait_message(conn, mtype, timeout_s: float, condition=None):
    """Block (wall clock) until a message of type ``mtype`` (str or list) satisfying ``condition``
    arrives; returns it, or None after ``timeout_s``."""
    t_end = time.monotonic() + timeout_s
    while True:
        left = t_end - time.monotonic()
        if left <= 0:
            return None
        m = conn.recv_match(type=mtype, blocking=True, timeout=min(left, 0.2))
        if m is not None and (condition is None or condition(m)):
            return m


class Lockstep:
    """A vehicle and a plain pymavlink client stepped together on the simulated clock.

    Each :meth:`step` advances the vehicle by ``dt_s`` (it reads what the client sent,
    flies, sends its telemetry) and then drains every message the client has received
    into :attr:`received` as ``(vehicle time, message)``.
    """

    def __init__(self, vehicle, conn, dt_s: float = 1.0 / 60.0) -> None:
        self.vehicle = vehicle
        self.conn = conn
        self.dt_s = dt_s
        self.received: list = []

    def step(self, n: int = 1) -> list:
        new = []
        for _ in range(n):
            self.vehicle.step(self.dt_s)
            while True:
                m = self.conn.recv_match(blocking=False)
                if m is None:
                    break
                new.append((self.vehicle.time_s, m))
        self.received.extend(new)
        return new

    def run_until(self, condition, max_sim_s: float, every_step=None):
        """Step until a received message satisfies ``condition``; returns ``(t, msg)`` or None."""
        for _ in range(int(math.ceil(max_sim_s / self.dt_s))):
            if every_step is not None:
                every_step(self.vehicle.time_s)
            for t, m in self.step():
                if condition(m):
                    return t, m
        return None

    def of_type(self, mtype: str) -> list:
        return [(t, m) for t, m in self.received if m.get_type() == mtype]


@contextlib.contextmanager
def lockstep_vehicle(sysid: int = 3, dt_s: float = 1.0 / 60.0, **config):
    """A simulated vehicle (system id ``sysid``, any free port, ``config`` on top) and a
    plain client in lockstep (:class:`Lockstep`), closed on exit."""
    from aircraft.vehicle import Vehicle, VehicleConfig

    with Vehicle(VehicleConfig(port=0, sysid=sysid, **config)) as v:
        conn = plain_client(v.address)
        try:
            yield Lockstep(v, conn, dt_s)
        finally:
            conn.close()
