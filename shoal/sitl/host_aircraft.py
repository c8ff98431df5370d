"""One aircraft of a SITL host (:class:`HostAircraft`): its JSBSim fleet, MAVLink vehicle and
companion, Zenoh link and neighbour table, and what it logs as its heading.

Part of :mod:`shoal.sitl`.
"""

from __future__ import annotations

import math
import os
import select
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from aircraft.companion import Companion
from aircraft.vehicle import Vehicle
from comms.mavlink_signing import key_from_file
from comms.neighbour_msg import NeighbourState
from comms.neighbour_table import NeighbourTable
from comms.zenoh_link import NeighbourLink, ZenohConfig, cell_of
from fdm.base import FleetState
from fdm.jsbsim_fleet import JsbsimFleet, Turbulence
from shoal.errors import ShoalError
from shoal.fleets import JsbsimAdapter
from shoal.mavlink_loop import attach_guided, companion_config, telemetry_rates, vehicle_config
from shoal.scenario import Scenario
from shoal.sitl.decision import OwnState
from shoal.swarm import core_from_scenario

#: how a host's links hand samples over: "poll" (the host's loop drains Zenoh's queues:
#: no Python on Zenoh's threads, no interpreter-lock contention with 25+ links in one
#: process) or "callback"
DELIVER = os.environ.get("SHOAL_SITL_DELIVER", "poll")


def airframe_heading(a, own: OwnState) -> float:
    """The trajectory's ``heading`` of one aircraft: its ATTITUDE yaw (NED, clockwise from
    north) as ENU, counter-clockwise from east; the course while parked or before any ATTITUDE."""
    h = a.companion.view.heading_ned_rad if not a.parked and a.companion is not None else math.nan
    if not math.isfinite(h):
        return float(own.course)
    return math.atan2(math.cos(h), math.sin(h))  # pi/2 - h, wrapped to (-pi, pi]


class Arrivals(threading.Condition):
    """A condition that counts notifications, so a waiter misses none."""

    def __init__(self) -> None:
        super().__init__()
        self.count = 0

    def notify_all(self) -> None:
        self.count += 1
        super().notify_all()


class HostAircraft:
    """One aircraft of a host: its one-aircraft JSBSim fleet, MAVLink vehicle and
    companion (from launch on), Zenoh link and table, and its own guidance core."""

    def __init__(self, aid: int, sc: Scenario, sspec, pos0, head0, parked: bool, ship, client: ZenohConfig,
                 cell_m: float | None, arrivals: Arrivals, clock=time.monotonic, plausibility=None,
                 signing_file: str | None = None) -> None:
        ac = sc.aircraft
        self.aid, self.sc, self.ac = aid, sc, ac
        self.group = int(sspec.group[aid])
        self.speed_sp = float(sspec.airspeed_m_s[aid])
        self.ship = ship
        self.parked = parked
        turb = None
        if ac.turbulence is not None:  # the seed batch gives aircraft i: seed + i
            turb = Turbulence(ac.turbulence.windspeed_20ft_m_s, ac.turbulence.severity,
                              ac.turbulence.seed + aid)
        self.fleet = JsbsimFleet(ac.origin_lat_deg, ac.origin_lon_deg, np.asarray(pos0, float).reshape(1, 2),
                                 [float(head0)], [self.speed_sp], ac.altitude_m,
                                 bank_limit_rad=ac.bank_limit_rad, fdm_rate_hz=ac.fdm_rate_hz,
                                 wind_enu_m_s=ac.wind_enu_m_s, turbulence=turb, origin_h_m=ac.origin_h_m,
                                 controller_rate_hz=ac.controller_rate_hz, parked=[parked])
        self.adapter = JsbsimAdapter(self.fleet, np.array([self.speed_sp]), ac.bank_cmd_limit_rad,
                                     ac.wind_enu_m_s, sc.source)
        self.core = core_from_scenario(sc, sspec)  # read only (decide_companion)
        self.rates = telemetry_rates(min(50.0, 1.0 / sc.dt_s))
        self.fresh_every_tick = 1.0 / sc.dt_s <= 50.0 + 1e-9  # telemetry at least once per tick
        self.table = NeighbourTable(aid, notify=arrivals, plausibility=plausibility)
        cell0 = None if cell_m is None else cell_of(float(np.float32(pos0[0])), float(np.float32(pos0[1])), cell_m)
        self.link = NeighbourLink(client, aid, self.table, cell_m=cell_m, initial_cell=cell0,
                                  deliver=DELIVER, clock=clock)
        self.vehicle = self.companion = None
        self.signing_file = signing_file  # MAVLink signing passphrase of this aircraft (None: unsigned)
        self.omega_last = 0.0
        self.stale_telemetry = 0
        self._gpi = 0
        self._fresh = False
        #: when this aircraft's latest telemetry went out (wall ns): its vehicle's send, over
        #: loopback UDP at the companion's socket at once (the end-to-end latency's start)
        self.telemetry_ns = time.time_ns()
        if not parked:
            self._attach(0.0)

    def _attach(self, t_s: float) -> None:
        sysid = self.aid + 1
        if sysid > 255:
            raise ShoalError(f"MAVLink system ids run to 255: aircraft {self.aid} has none")
        vcfg = vehicle_config(self.ac, sysid, self.speed_sp, self.rates)
        key = None
        if self.signing_file is not None:  # vehicle and companion sign, and accept only signed frames
            vcfg = replace(vcfg, signing_key_file=Path(self.signing_file))
            key = key_from_file(self.signing_file)
        self.vehicle = Vehicle(vcfg, fleet=self.fleet, index=0)
        ccfg = companion_config(self.ac, self.vehicle.address, sysid, self.rates)
        if key is not None:
            ccfg = replace(ccfg, signing_key=key)
        self.companion = Companion(ccfg)
        attach_guided(self.companion, self.vehicle, t_s, 50, f"aircraft {self.aid}")
        self.telemetry_ns = time.time_ns()
        self._gpi = self.companion.counters.rx_by_type.get("GlobalPositionInt", 0)
        self._fresh = True  # the handshake just brought the launch state in

    def launch(self, t_s: float) -> None:
        """Leave the ship at tick time ``t_s``: JSBSim instance trimmed at the ship, MAVLink up."""
        try:
            self.fleet.launch([0])
        except (RuntimeError, ValueError) as exc:
            raise ShoalError(f"JSBSim could not launch aircraft {self.aid}: {exc}") from None
        self.parked = False
        self._attach(t_s)

    def own_state(self) -> OwnState:
        if self.parked:
            st = self.fleet.state()
            return OwnState(float(st.pos_m[0, 0]), float(st.pos_m[0, 1]), float(st.alt_m[0]),
                            float(st.course_rad[0]), float(st.ground_speed_m_s[0]), float(st.airspeed_m_s[0]),
                            float(st.bank_rad[0]), float(st.lat_deg[0]), float(st.lon_deg[0]), 0.0, True)
        c = self.companion
        c.pump()
        if self.fresh_every_tick and not self._fresh:
            # the vehicle sent this tick's telemetry over loopback UDP: make sure it is in
            # (the vehicle is in this process and has sent it: normally already read above)
            deadline = time.monotonic() + 2.0
            fd = c.link.fileno()
            while c.counters.rx_by_type.get("GlobalPositionInt", 0) == self._gpi:
                left = deadline - time.monotonic()
                if left <= 0:
                    self.stale_telemetry += 1
                    break
                if fd >= 0:
                    select.select([fd], [], [], left)  # wakes as the datagram comes
                else:
                    time.sleep(min(left, 0.0002))
                c.pump()
        self._gpi = c.counters.rx_by_type.get("GlobalPositionInt", 0)
        self._fresh = False
        v = c.view
        ve, vn = v.vel_enu_m_s[:2]
        return OwnState(v.pos_enu_m[0], v.pos_enu_m[1], v.pos_enu_m[2], math.atan2(vn, ve), math.hypot(ve, vn),
                        v.airspeed_m_s, v.bank_rad, v.lat_deg, v.lon_deg, self.omega_last, False)

    def publish(self, seq: int, t_s: float, own: OwnState) -> bytes:
        tas = own.airspeed if math.isfinite(own.airspeed) else own.speed
        return self.link.publish(NeighbourState(self.aid, self.group, seq, t_s, own.x, own.y, own.z, own.course,
                                                own.speed, self.omega_last, tas, parked=own.parked),
                                 telemetry_ns=self.telemetry_ns)

    def bank_for(self, omega: float, own: OwnState) -> float:
        if own.parked:
            return 0.0
        fs = FleetState(pos_m=np.array([[own.x, own.y]]), course_rad=np.array([own.course]),
                        ground_speed_m_s=np.array([own.speed]), turn_rate_rad_s=np.array([own.omega_last]),
                        airspeed_m_s=np.array([own.airspeed]))
        return float(self.adapter.bank_for(np.array([omega]), fs)[0])

    def step(self, t_s: float, dt_s: float, bank: float) -> None:
        """Send the bank target, fly one tick, read the aircraft's telemetry of t + dt."""
        if self.parked:
            self.fleet.step(dt_s)  # keeps the fleet's clock with the swarm's
            self.fleet.park([0], self.ship.position(t_s + dt_s), self.ship.course_rad)
            self.omega_last = 0.0
            self.telemetry_ns = time.time_ns()
            return
        c, v = self.companion, self.vehicle
        c.set_bank(bank)
        c.step(t_s - c.time_s)
        v.service(t_s)
        self.fleet.step(dt_s)
        v.publish(t_s + dt_s)
        self.telemetry_ns = time.time_ns()
        self.omega_last = float(self.fleet.turn_rate_rad_s[0])

    def close(self) -> None:
        for obj in (self.companion, self.vehicle, self.link):
            if obj is not None:
                obj.close()
        self.fleet.close()

