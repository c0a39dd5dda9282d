"""Reinforcement learning for Chapters 5 (FedGen) and 6 (masked FTLPP).

Chapter 5: ``policies`` (the flax MLP and its flat-parameter view), ``es`` (antithetic NES
gradients), ``fedgen`` (Algorithm 10: learners, fusion), ``fedgen_cloud`` (its Cloud: the
lexicographic argmin and the P2P views), ``generalization`` (Theorem 5.3.1's bounds and the
stopping constants), ``nav`` (the navigation oracle in random obstacle courses) and
``synthetic`` (toy oracles with known basins for the theory checks).

Chapter 6: ``masking`` (Algorithm 12: backward sets, the inevitably-unsafe fixed point, the
masked policy), ``metaenv`` (task families and episodes under a mask, none or SAILR's shield),
``meta_tasks`` (Frozen Lake and Acrobot families), ``meta_zermelo`` (the boat family with masks
from the dSLAP safe grid), ``adapt`` (CRPO adaptation ``U``), ``ftlpp`` (Algorithm 11),
``meta_baselines`` (Meta SRL, masked FTML, SAILR + FTLPP), ``online`` (the Fig. 6.1 protocol: one
jitted training run per method) and ``soft_pi`` (exact soft policy iteration, Theorem 6.4.1);
``brax_masked_boat`` (the boat family as a ``brax.envs.Env``; import it explicitly, it loads brax).

Typical use::

    from safejax.rl import es, policies

    spec = policies.PolicySpec()
    theta = policies.init(spec, key)
    est = es.nes_gradient(loss_fn, theta, sigma, key, n_pairs=30)
"""

from safejax.rl import (
    adapt,
    es,
    fedgen,
    fedgen_cloud,
    ftlpp,
    generalization,
    masking,
    meta_baselines,
    meta_tasks,
    meta_zermelo,
    metaenv,
    nav,
    online,
    policies,
    soft_pi,
    synthetic,
)

__all__ = [
    "adapt",
    "es",
    "fedgen",
    "fedgen_cloud",
    "ftlpp",
    "generalization",
    "masking",
    "meta_baselines",
    "meta_tasks",
    "meta_zermelo",
    "metaenv",
    "nav",
    "online",
    "policies",
    "soft_pi",
    "synthetic",
]
