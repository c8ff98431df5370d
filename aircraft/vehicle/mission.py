"""The mission protocol, download side: a mission holding home alone, uploads refused
(:class:`MissionMixin`, a part of :class:`aircraft.vehicle.Vehicle`).

Part of :mod:`aircraft.vehicle`.
"""

from __future__ import annotations

import dataclasses

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from comms.mavlink_messages import (
    MissionAck,
    MissionClearAll,
    MissionCount,
    MissionItem,
    MissionItemInt,
    MissionRequest,
    MissionRequestList,
    Received,
)

M = mavlink2


class MissionMixin:
    """The mission side of :class:`aircraft.vehicle.Vehicle` (its state is the vehicle's)."""

    def mission_items(self, mission_type: int = M.MAV_MISSION_TYPE_MISSION) -> tuple[MissionItemInt, ...]:
        """The vehicle's mission as it answers a download: like an ArduPlane with no mission
        loaded, the mission holds home alone (item 0: MAV_CMD_NAV_WAYPOINT at home, frame GLOBAL,
        altitude above sea level; ``AP_Mission`` keeps home as item 0); no fence, no rally points.
        The swarm's path is the companion's, not the autopilot's: it is not a mission here.
        (The items' target ids are filled in per request.)"""
        if mission_type != M.MAV_MISSION_TYPE_MISSION:
            return ()
        h = self.home
        return (MissionItemInt(0, 0, 0, M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, h.lat_deg, h.lon_deg,
                               h.alt_msl_m, current=0, autocontinue=1),)

    def _handle_mission(self, m, r: Received) -> None:
        """The mission protocol, download side (MISSION_REQUEST_LIST -> MISSION_COUNT;
        MISSION_REQUEST_INT -> MISSION_ITEM_INT; MISSION_REQUEST -> MISSION_ITEM; a sequence
        number out of range -> MISSION_ACK MAV_MISSION_INVALID_SEQUENCE). An upload
        (MISSION_COUNT) is refused with MISSION_ACK MAV_MISSION_DENIED: the vehicle flies no
        AUTO missions; an empty upload or MISSION_CLEAR_ALL leaves it as it is (home only,
        as a cleared ArduPlane mission) and is ACCEPTED."""
        src, comp, addr = r.src_system, r.src_component, r.address
        if isinstance(m, MissionRequestList):
            self.link.send(MissionCount(src, comp, len(self.mission_items(m.mission_type)), m.mission_type), addr)
            return
        if isinstance(m, MissionClearAll) or (isinstance(m, MissionCount) and m.count == 0):
            self.link.send(MissionAck(src, comp, M.MAV_MISSION_ACCEPTED, m.mission_type), addr)
            return
        if isinstance(m, MissionCount):
            self.counters.missions_refused += 1
            self.link.send(MissionAck(src, comp, M.MAV_MISSION_DENIED, m.mission_type), addr)
            self._explain_refusal("Mission upload refused: no AUTO missions here", r)
            return
        items = self.mission_items(m.mission_type)
        if not 0 <= m.seq < len(items):
            self.link.send(MissionAck(src, comp, M.MAV_MISSION_INVALID_SEQUENCE, m.mission_type), addr)
            return
        it = dataclasses.replace(items[m.seq], target_system=src, target_component=comp, seq=m.seq,
                                 mission_type=m.mission_type)
        if isinstance(m, MissionRequest):
            it = MissionItem(src, comp, it.seq, it.frame, it.command, it.lat_deg, it.lon_deg, it.z, it.params,
                             it.current, it.autocontinue, it.mission_type)
        self.link.send(it, addr)

