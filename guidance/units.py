"""Unit constants: the one home of each conversion factor and physical constant shoal uses.

JSBSim speaks feet (its properties end in -ft, -fps); everything in shoal is SI inside.
"""

from __future__ import annotations

FT_TO_M = 0.3048  # international foot, m per ft (exact)
M_TO_FT = 1.0 / FT_TO_M  # ft per m
G0_M_S2 = 9.80665  # standard gravity, m/s^2 (ISO 80000-3)
