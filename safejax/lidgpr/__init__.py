"""Chapter 3: lightweight distributed GP regression (LiDGPR) with dynamic average consensus.

* :mod:`~safejax.lidgpr.agpr` -- agent-based GPR (Algorithm 2; full-GPR variant),
* :mod:`~safejax.lidgpr.dgpr` -- distributed GPR by FODAC on Z_agg (Algorithm 3),
* :mod:`~safejax.lidgpr.fgpr` -- fused GPR (Algorithm 4),
* :mod:`~safejax.lidgpr.lidgpr` -- LiDGPR (Algorithm 1): config, init, step, run,
* :mod:`~safejax.lidgpr.sharded` -- :func:`run_sharded`, the agents split over devices,
* :mod:`~safejax.lidgpr.gpr_baselines` -- agent full GPR, cNN-GPR, centralized full GPR (Sec. 3.5),
* :mod:`~safejax.lidgpr.bounds` -- Theorems 3.3.3 and 3.3.8 and the steady-state closed form,
* :mod:`~safejax.lidgpr.constants` -- problem parameters, derived constants, signal-variance rules,
* :mod:`~safejax.lidgpr.scenarios` -- the Sec. 3.5 signals, trajectories and grids (eq. 3.1).
"""

from safejax.lidgpr import agpr, bounds, dgpr, fgpr, gpr_baselines, scenarios
from safejax.lidgpr.constants import (
    Constants,
    Params,
    choose_variance,
    constants,
    make_params,
)
from safejax.lidgpr.lidgpr import LiDGPRConfig, LiDGPRState, StepOutput, init, run, step
from safejax.lidgpr.sharded import run_sharded

__all__ = [
    "Constants",
    "LiDGPRConfig",
    "LiDGPRState",
    "Params",
    "StepOutput",
    "agpr",
    "gpr_baselines",
    "bounds",
    "choose_variance",
    "constants",
    "dgpr",
    "fgpr",
    "init",
    "make_params",
    "run",
    "run_sharded",
    "scenarios",
    "step",
]
