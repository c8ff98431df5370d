"""The scenario's backend and run mode, apart from :mod:`shoal.scenario` so that the command
line's parser (``shoal --help``) names them without importing numpy and the path kernels.
:mod:`shoal.scenario` re-exports both; import them from either."""

from __future__ import annotations

import enum


class Backend(enum.Enum):
    UNICYCLE = "unicycle"
    JSBSIM = "jsbsim"


class Mode(enum.Enum):
    BATCH = "batch"
    SITL = "sitl"
