"""Ch. 4 — dSLAP: distributed safe learning and planning for the Zermelo boats (Algorithms 5-9).

=================== ===========================================================================
``config``          the constants (``Config``), the grid schedule and levels, FR half widths,
                    the broadcast radii beta_1 and beta_2
``knowledge``       ``Truth`` (the simulator's wind) and ``Belief`` (what a method may know: its
                    GP prior as a kernel object, noise variance, rate bound m, Known's wind)
``grid``            the multi-grid (Sec. 4.3.2), box index tables and box queries
``reach``           forward-reachability boxes (Discrete) and the OCA fixed point (Algs. 6, 7)
``al``              active learning, Algorithm 9 / MPC (4.3), as an exact dynamic program
``plan``            one robot-iteration SL -> Discrete -> OCA -> ICA -> AL (Alg. 5, Alg. 8)
``loop``            Algorithm 5's closed loop for a team (computation and control modules)
``bounds``          Theorems 4.3.2 and 4.3.3 and their side conditions
=================== ===========================================================================

Typical use::

    from safejax import dslap
    cfg = dslap.config.Config(method="dslap", k_max=60)
    truth = dslap.knowledge.Truth(fields)              # a batch of S wind fields
    belief = dslap.knowledge.belief(cfg, params, truth)  # the thesis's prior and bound m
    result = dslap.loop.run(cfg, params, starts, goals, truth, belief, key)

The grid and the fixed points work on boolean grids of any shape; the boats are
``safejax.envs.zermelo``, the wind ``safejax.envs.wind``.
"""

from safejax.dslap import al, bounds, config, grid, knowledge, loop, plan, reach

__all__ = ["al", "bounds", "config", "grid", "knowledge", "loop", "plan", "reach"]
