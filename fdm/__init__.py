"""Flight dynamics behind one small interface.

Every backend follows the same step order, ``command(...) -> step(dt_s) -> state()``:

* :class:`fdm.unicycle.UnicycleFleet` -- the seed paper's constant-speed unicycle,
  commanded by turn rate, vectorised over the whole fleet.
* :mod:`fdm.jsbsim_fleet` -- one JSBSim instance per aircraft, commanded by bank angle.
"""

from fdm.base import CommandKind, FleetState, Fleet

__all__ = ["CommandKind", "FleetState", "Fleet"]
