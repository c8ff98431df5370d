"""Enumerations shared by the guidance modules."""

from __future__ import annotations

import enum


class Direction(enum.IntEnum):
    """Orbit direction sigma. The seed paper's convention: +1 is clockwise."""

    CLOCKWISE = 1
    COUNTER_CLOCKWISE = -1

    @classmethod
    def parse(cls, text: str) -> "Direction":
        names = {"clockwise": cls.CLOCKWISE, "cw": cls.CLOCKWISE,
                 "counter_clockwise": cls.COUNTER_CLOCKWISE,
                 "counterclockwise": cls.COUNTER_CLOCKWISE, "ccw": cls.COUNTER_CLOCKWISE}
        try:
            return names[text.lower().replace("-", "_")]
        except KeyError:
            raise ValueError(f"unknown direction {text!r}; expected one of {sorted(names)}") from None


class GvfLaw(enum.Enum):
    """Which velocity the heading controller's feed-forward differentiates along.

    CORRECT: the aircraft's actual velocity p_dot (Kapitanyuk et al. 2017; Paparazzi gvf.c).
    PUBLISHED: the field vector m_d itself, as in the seed's published simulations; with
    it the feed-forward does not scale with speed, so faster robots settle on orbits
    further outside the path.
    """

    CORRECT = "correct"
    PUBLISHED = "published"


class NeighbourRate(enum.Enum):
    """How robot i models a neighbour's turn rate omega_j in Psi."""

    KNOWN = "known"  # the neighbour's last applied turn rate
    WORST_CASE = "worst_case"  # -|Lg h^j| omega_max (seed, Remark on local information)


class Relation(enum.Enum):
    """How a robot of one group treats a robot of another (or its own) group."""

    OVERTAKE = "overtake"  # full C3BF with the overtaking rule, j's motion known
    STATIC = "static"  # j as a fixed obstacle: v_j = 0, omega_j = 0 (seed, counter-rotating)
    OBSTACLE = "obstacle"  # j moves but does not cooperate: its velocity, worst-case omega_j
    IGNORE = "ignore"  # no constraint at all

    @property
    def code(self) -> "RelationCode":
        """The relation as the int the per-tick arrays hold (guidance.core.SwarmSpec.relation)."""
        return RelationCode[self.name]


class RelationCode(enum.IntEnum):
    """A :class:`Relation` as an int: the entries of ``SwarmSpec.relation`` and of the arrays
    gathered from it, compared against these members (numba kernels: their ``.value``)."""

    OVERTAKE = 0
    STATIC = 1
    IGNORE = 2
    OBSTACLE = 3
