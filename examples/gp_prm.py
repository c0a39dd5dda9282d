"""A GP-PRM on your own world: learn a safety field from implicit-surface data, build a roadmap
whose edges are checked by adaptive path safety (Algorithm 1), plan a path and score it.

    python examples/gp_prm.py

The world is two discs in the unit square; the GP sees only surface points (z = 0) and free points
(z = 1), never the geometry. The planner reports the path's joint safety probability and whether it
actually misses the discs.
"""

from __future__ import annotations

import jax
import numpy as np

from safejax import geometry, gp
from safejax.planning import path_safety, paths, prm
from safejax.planning.options import EstimatorOptions


def main(n_vertices: int = 60, seed: int = 0) -> dict:
    with jax.enable_x64(True):  # near-duplicate path points need float64
        obs = geometry.make_obstacles(centers=[[0.35, 0.5], [0.7, 0.35]], radii=[0.15, 0.12])
        rng = np.random.default_rng(seed)
        surface = geometry.surface_points(obs, 0.02)
        free = rng.uniform(0, 1, (800, 2))
        free = free[np.asarray(geometry.signed_distance(obs, free)) > 0.05][:300]
        X = np.concatenate([surface, free])
        z = np.concatenate([np.zeros(len(surface)), np.ones(len(free))])
        kernel = gp.kernels.RBF(variance=0.5, lengthscale=0.08)
        post = gp.condition(kernel, X, z, noise_var=0.1**2)

        # free configurations for the roadmap: where the GP believes it is free
        pool = rng.uniform(0, 1, (3000, 2))
        pool = pool[np.asarray(gp.predict(post, pool)[0]) > 0]
        key = jax.random.PRNGKey(seed)
        roadmap = prm.build(key, post, pool, n_vertices=n_vertices, k_nn=5, p_min=0.7)
        start, goal = np.array([0.05, 0.5]), np.array([0.95, 0.5])
        plan = prm.plan_waypoint(key, post, roadmap, start, goal)

        # the straight line start -> goal goes through the first disc
        edge = paths.segment(start, goal)
        direct = path_safety.path_safety(key, post, edge, EstimatorOptions(eps=0.01))
        return {
            "edges": len(roadmap.edges),
            "plan_p": plan.p,
            "plan_collides": bool(geometry.polyline_collides(obs, plan.path)),
            "straight_p": float(direct.prob),
            "straight_points": int(direct.n_points),
        }


if __name__ == "__main__":
    print(main())
