"""Reinforcement learning for Chapter 5 (FedGen): policies, NES, Algorithm 10 and its bounds.

Modules: ``policies`` (the flax MLP and its flat-parameter view), ``es`` (antithetic NES
gradients), ``fedgen`` (Algorithm 10: learners, Cloud, fusion), ``generalization`` (Theorem
5.3.1's bounds and the stopping constants), ``nav`` (the navigation oracle in random obstacle
courses) and ``synthetic`` (toy oracles with known basins for the theory checks).

Typical use::

    from safejax.rl import es, policies

    spec = policies.PolicySpec()
    theta = policies.init(spec, key)
    est = es.nes_gradient(loss_fn, theta, sigma, key, n_pairs=30)
"""

from safejax.rl import es, fedgen, generalization, nav, policies, synthetic

__all__ = ["es", "fedgen", "generalization", "nav", "policies", "synthetic"]
