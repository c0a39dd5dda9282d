"""Planning under uncertainty, in two wings that share only ``safejax.geometry``.

**Second source — path safety under a GP and GP-PRM** (its Algorithms 1-3 and appendix):

=================== ===========================================================================
``path_safety``     estimators of xi(tau) = P(z > 0 along tau): Monte Carlo, tails, union bound
``adaptive``        Algorithm 1 (adaptive discretization of a path)
``orthant``         Genz's separation-of-variables orthant estimator, randomized Sobol inputs
``qmc``             randomized Sobol normals (digital shifts) for the Gaussian estimators
``sequential``      exact rank-one conditioning along a path
``screen``          exact screening of edges that Algorithm 1 ends at their end points
``path_baselines``  the bisection grid (A.4.3), refine-until-indefinite (Table A.1)
``prm``             Algorithms 2 and 3 (GP-PRM roadmap, waypoint planning), weighted planner
``paths``           arc-length polylines
``surface``         the implicit-surface GP of the workspaces
``scenarios``       the experiments' workspaces (toy, thin obstacle, exploration, runtime)
``toy``             the 1-D example of A.4.3
=================== ===========================================================================

**Ch. 4 — dSLAP for the Zermelo boats** (Algorithms 5-9; import these modules explicitly):

=================== ===========================================================================
``grid``            the multi-grid (Sec. 4.3.2), box index tables and box queries
``reach``           forward-reachability boxes (Discrete) and the OCA fixed point (Algs. 6, 7)
``dslap``           one robot-iteration SL -> Discrete -> OCA -> ICA -> AL (Alg. 5, Alg. 8)
``al``              active learning, Algorithm 9 / MPC (4.3), as an exact dynamic program
``dslap_loop``      Algorithm 5's closed loop for a team (computation and control modules)
``dslap_bounds``    Theorems 4.3.2 and 4.3.3 and their side conditions
=================== ===========================================================================

Typical use::

    from safejax.planning import path_safety, prm
    res = path_safety.path_safety(key, post, path, method="adaptive", eps=0.01)
    roadmap = prm.build(key, post, free_pool, n_vertices=100, k_nn=5, p_min=0.7)
    plan = prm.plan_waypoint(key, post, roadmap, start, goal)

Obstacles and their segment tests are ``safejax.geometry``.
"""

from safejax.planning import (
    adaptive,
    orthant,
    path_baselines,
    path_safety,
    paths,
    prm,
    qmc,
    scenarios,
    screen,
    sequential,
    surface,
    toy,
)

__all__ = [
    "adaptive",
    "orthant",
    "path_baselines",
    "path_safety",
    "paths",
    "prm",
    "qmc",
    "scenarios",
    "screen",
    "sequential",
    "surface",
    "toy",
]
