"""Zenoh transport of neighbour states: keys, session configuration, liveliness.

Key layout under one configurable prefix (two swarms with different prefixes never
see each other)::

    {prefix}/state/{id}              all-to-all: every companion subscribes {prefix}/state/*
    {prefix}/cell/{cx}/{cy}/{id}     spatially keyed: a companion publishes in its own
                                     grid cell and subscribes to the 3 x 3 cells around it
    {prefix}/alive/{id}              liveliness token of each companion

Cells are ``cell_m`` on a side (at least the sensing range), with integer indices
floor(x / cell_m), floor(y / cell_m); negative indices are written as e.g. ``m3``.
Sessions default to peer mode with multicast scouting off and explicit endpoints
(``tcp/127.0.0.1:PORT`` on one host, any reachable address across hosts). A peer does
not relay between two other peers: a star of peers around one listener delivers only
to the listener. Put a router in the middle (one session with ``mode = "router"``, or
``zenohd``) with the companions as clients or peers, or give every peer a listen
endpoint and the others' endpoints to connect to.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from typing import Callable

from comms.neighbour_msg import NeighbourState, to_wire
from comms.neighbour_table import NeighbourTable


@dataclass(frozen=True)
class ZenohConfig:
    """How a companion joins the swarm's Zenoh network."""

    prefix: str = "shoal/swarm"
    mode: str = "peer"  # "peer" or "client" (through a router)
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    lease_ms: int = 2000  # liveliness: a silent session is declared lost after this

    def __post_init__(self) -> None:
        if self.mode not in ("peer", "client", "router"):
            raise ValueError(f"zenoh mode must be peer, client or router, got {self.mode!r}")
        if not self.prefix or any(c in self.prefix for c in "*$#?") or self.prefix.endswith("/"):
            raise ValueError(f"zenoh prefix {self.prefix!r} must be a plain key expression")
        if self.lease_ms < 100:
            raise ValueError(f"lease_ms must be >= 100, got {self.lease_ms}")

    def to_zenoh(self):
        import zenoh

        c = zenoh.Config()
        c.insert_json5("mode", json.dumps(self.mode))
        c.insert_json5("scouting/multicast/enabled", json.dumps(self.multicast_scouting))
        c.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        c.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        c.insert_json5("transport/link/tx/lease", json.dumps(self.lease_ms))
        return c


def _idx(k: int) -> str:
    return f"m{-k}" if k < 0 else str(k)


@dataclass(frozen=True)
class Keys:
    prefix: str

    def state(self, aid: int) -> str:
        return f"{self.prefix}/state/{aid}"

    def all_states(self) -> str:
        return f"{self.prefix}/state/*"

    def cell(self, cx: int, cy: int, aid: int) -> str:
        return f"{self.prefix}/cell/{_idx(cx)}/{_idx(cy)}/{aid}"

    def cell_sub(self, cx: int, cy: int) -> str:
        return f"{self.prefix}/cell/{_idx(cx)}/{_idx(cy)}/*"

    def alive(self, aid: int) -> str:
        return f"{self.prefix}/alive/{aid}"

    def all_alive(self) -> str:
        return f"{self.prefix}/alive/*"

    @staticmethod
    def id_of(key: str) -> int | None:
        tail = key.rsplit("/", 1)[-1]
        return int(tail) if tail.isdigit() else None


class NeighbourLink:
    """One companion's Zenoh identity: publishes its state, feeds its table.

    Parameters
    ----------
    config : session configuration; aircraft_id : this companion's id;
    table : where received neighbour states go;
    cell_m : None for all-to-all exchange, else the spatial cell size (m);
    clock : receive-time source for the table (simulated clock in lockstep runs).
    """

    def __init__(self, config: ZenohConfig, aircraft_id: int, table: NeighbourTable,
                 cell_m: float | None = None, clock: Callable[[], float] = time.monotonic,
                 on_lost: Callable[[int], None] | None = None) -> None:
        import zenoh

        if cell_m is not None and not (cell_m > 0 and math.isfinite(cell_m)):
            raise ValueError(f"cell_m must be a finite length > 0, got {cell_m!r}")
        self.config, self.aircraft_id, self.table = config, aircraft_id, table
        self.keys = Keys(config.prefix)
        self.cell_m = cell_m
        self._clock = clock
        self._on_lost = on_lost
        self.received = 0
        self._session = zenoh.open(config.to_zenoh())
        try:
            self._token = self._session.liveliness().declare_token(self.keys.alive(aircraft_id))
            self._alive_sub = self._session.liveliness().declare_subscriber(
                self.keys.all_alive(), self._on_alive, history=True)
            self._subs: dict[str, object] = {}
            self._cell: tuple[int, int] | None = None
            self._pub_key: str | None = None
            self._pub = None
            if cell_m is None:
                self._subs[self.keys.all_states()] = self._session.declare_subscriber(
                    self.keys.all_states(), self._on_sample)
        except Exception:
            self._session.close()
            raise

    # -- receive ---------------------------------------------------------------
    def _on_sample(self, sample) -> None:
        if Keys.id_of(str(sample.key_expr)) == self.aircraft_id:
            return  # our own publication echoed back
        self.received += 1
        self.table.feed(sample.payload.to_bytes(), self._clock())

    def _on_alive(self, sample) -> None:
        aid = Keys.id_of(str(sample.key_expr))
        if aid is None or aid == self.aircraft_id:
            return
        if str(sample.kind).endswith("DELETE"):
            self.table.mark_lost(aid)
            if self._on_lost is not None:
                self._on_lost(aid)

    # -- send ------------------------------------------------------------------
    def publish(self, state: NeighbourState) -> None:
        """Publish this aircraft's state (in its current cell when spatially keyed)."""
        if self.cell_m is None:
            key = self.keys.state(self.aircraft_id)
        else:
            cell = (math.floor(state.x_m / self.cell_m), math.floor(state.y_m / self.cell_m))
            if cell != self._cell:
                self._move_to(cell)
            key = self.keys.cell(*cell, self.aircraft_id)
        if key != self._pub_key:
            if self._pub is not None:
                self._pub.undeclare()
            self._pub = self._session.declare_publisher(key)
            self._pub_key = key
        self._pub.put(to_wire(state))

    def _move_to(self, cell: tuple[int, int]) -> None:
        want = {self.keys.cell_sub(cell[0] + dx, cell[1] + dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)}
        for key in list(self._subs):
            if key not in want:
                self._subs.pop(key).undeclare()
        for key in want - set(self._subs):
            self._subs[key] = self._session.declare_subscriber(key, self._on_sample)
        self._cell = cell

    def close(self) -> None:
        if self._session is None:
            return
        try:
            for s in self._subs.values():
                s.undeclare()
            if self._pub is not None:
                self._pub.undeclare()
            self._alive_sub.undeclare()
            self._token.undeclare()
        finally:
            self._session.close()
            self._session = None

    def __enter__(self) -> "NeighbourLink":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
