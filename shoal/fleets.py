"""Build the flight-dynamics fleet a scenario asks for, and drive it by turn rate.

The runner speaks turn rate (rad/s, counter-clockwise) everywhere; an adapter turns
that into the fleet's own command (the unicycle takes it as is; a fixed wing takes a
bank angle) and supplies the backend's extra log columns.
"""

from __future__ import annotations

import numpy as np

from fdm.base import Fleet, FleetState
from fdm.unicycle import UnicycleFleet
from shoal.errors import ShoalError
from shoal.scenario import Backend, Scenario
from shoal.swarm import SwarmSpec


class UnicycleAdapter:
    """The seed's kinematic unicycles: the turn rate is the command."""

    fixed_wing = False

    def __init__(self, fleet: UnicycleFleet) -> None:
        self.fleet = fleet

    def command_turn_rate(self, omega: np.ndarray, state: FleetState) -> np.ndarray:
        self.fleet.command(omega)
        return omega

    def place(self, ids: np.ndarray, pos: np.ndarray, heading_rad: float) -> None:
        self.fleet.place(ids, pos, heading_rad)

    def extra_columns(self, state: FleetState, command: np.ndarray) -> dict[str, np.ndarray]:
        return {}

    def close(self) -> None:
        self.fleet.close()


def make_fleet(sc: Scenario, spec: SwarmSpec, pos0: np.ndarray, heading0: np.ndarray):
    """An adapter around the scenario's backend, with robots at pos0 (N, 2), heading0 (N,)."""
    if sc.backend is Backend.UNICYCLE:
        return UnicycleAdapter(UnicycleFleet(pos0, heading0, spec.speed))
    raise ShoalError(f"{sc.source}: backend {sc.backend.value!r} is not available in this build")


__all__ = ["Fleet", "UnicycleAdapter", "make_fleet"]
