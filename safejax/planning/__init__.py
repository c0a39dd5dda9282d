"""Planning under GP uncertainty: path safety (seed 2), GP-PRM, workspaces.

Typical use::

    from safejax.planning import path_safety, prm
    res = path_safety.path_safety(key, post, path, method="adaptive", eps=0.01)
    roadmap = prm.build(key, post, free_pool, n_vertices=100, k_nn=5, p_min=0.7)
    plan = prm.plan_waypoint(key, post, roadmap, start, goal)

Modules: ``path_safety`` (estimators of xi(tau) = P(z > 0 along tau)), ``orthant`` (Genz's
separation-of-variables orthant estimator with randomized Sobol inputs), ``adaptive``
(Algorithm 1), ``sequential`` (exact rank-one conditioning), ``baselines`` (bisection grid,
refine-until-indefinite), ``prm`` (Algorithms 2 and 3, weighted planner), ``paths`` (arc-length
polylines), ``surface`` / ``scenarios`` (the implicit-surface GP, the experiments' workspaces),
``toy`` (the 1-D example of A.4.3). Obstacles and their segment tests are ``safejax.geometry``
(``safejax.planning.geometry`` is a deprecated alias of it).
"""

from safejax.planning import (
    adaptive,
    baselines,
    orthant,
    path_safety,
    paths,
    prm,
    scenarios,
    sequential,
    surface,
    toy,
)

__all__ = [
    "adaptive",
    "baselines",
    "orthant",
    "path_safety",
    "paths",
    "prm",
    "scenarios",
    "sequential",
    "surface",
    "toy",
]
