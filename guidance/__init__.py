"""Pure guidance maths for shoal: numpy in, numpy out.

No I/O, no clocks, no globals. Modules:

* :mod:`guidance.core` -- the per-tick decision of a fleet or one companion (SwarmSpec, GuidanceCore).
* :mod:`guidance.paths` -- convex closed paths as implicit functions phi(p) = 0.
* :mod:`guidance.gvf` -- guiding vector field and the heading controller (omega_ref).
* :mod:`guidance.c3bf` -- collision-cone CBF pair terms with the adaptive radius.
* :mod:`guidance.swarm_law` -- overtaking rule and swarm law (u_safe, omega).
* :mod:`guidance.neighbours` -- pairs within a sensing range (cell list).
* :mod:`guidance.fixedwing` -- turn rate <-> bank angle.
* :mod:`guidance.units`, :mod:`guidance.angles` -- unit constants and angle wrapping (one home each).
* :mod:`guidance.wind` -- the law's control in a constant wind: heading rate, trochoid look-ahead.
"""

from guidance.types import Direction, GvfLaw, NeighbourRate, Relation, RelationCode

__all__ = ["Direction", "GvfLaw", "NeighbourRate", "Relation", "RelationCode"]
