"""shoal: fixed-wing swarms on a convex closed path, GVF + C3BF overtaking.

Orchestration lives here: scenario files (:mod:`shoal.scenario`), the batch runner
(:mod:`shoal.batch`), logs (:mod:`shoal.log`), analysis (:mod:`shoal.analysis`),
plots (:mod:`shoal.plots`) and the command line (:mod:`shoal.cli`).
"""

__version__ = "0.1.0"
