"""Second source: path safety under a GP and GP-PRM (its Algorithms 1-3 and appendix).

=================== ===========================================================================
``path_safety``     estimators of xi(tau) = P(z > 0 along tau): Monte Carlo, tails, union bound
``adaptive``        Algorithm 1 (adaptive discretization of a path)
``orthant``         Genz's separation-of-variables orthant estimator, randomized Sobol inputs
``qmc``             randomized Sobol normals (digital shifts) for the Gaussian estimators
``sequential``      exact rank-one conditioning along a path
``screen``          exact screening of edges that Algorithm 1 ends at their end points
``path_baselines``  the bisection grid (A.4.3), refine-until-indefinite (Table A.1)
``options``         ``EstimatorOptions``: the options of every estimator, one record
``prm``             Algorithms 2 and 3 (GP-PRM roadmap, waypoint planning), weighted planner
``prm_graph``       the roadmap as a graph: neighbour pairs, weights, shortest paths, networkx
``paths``           arc-length polylines
``surface``         the implicit-surface GP of the workspaces
``scenarios``       the experiments' workspaces (toy, thin obstacle, exploration, runtime)
``toy``             the 1-D example of A.4.3
=================== ===========================================================================

Typical use::

    from safejax.planning import path_safety, prm
    from safejax.planning.options import EstimatorOptions
    res = path_safety.path_safety(key, post, path, EstimatorOptions(eps=0.01))
    roadmap = prm.build(key, post, free_pool, n_vertices=100, k_nn=5, p_min=0.7)
    plan = prm.plan_waypoint(key, post, roadmap, start, goal)

Obstacles and their segment tests are ``safejax.geometry``.
"""

from safejax.planning import (
    adaptive,
    options,
    orthant,
    path_baselines,
    path_safety,
    paths,
    prm,
    prm_graph,
    qmc,
    scenarios,
    screen,
    sequential,
    surface,
    toy,
)

__all__ = [
    "adaptive",
    "options",
    "orthant",
    "path_baselines",
    "path_safety",
    "paths",
    "prm",
    "prm_graph",
    "qmc",
    "scenarios",
    "screen",
    "sequential",
    "surface",
    "toy",
]
