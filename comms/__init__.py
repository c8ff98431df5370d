"""Communication between aircraft: MAVLink and Zenoh (see docs/architecture.md).

Batch runs today pass neighbour states in memory through :class:`guidance.core.GuidanceCore`;
the MAVLink and Zenoh transports plug in here.
"""
