"""safejax: JAX-native functional library for safe learning in multi-robot systems.

Subpackages (imported on first use, so ``import safejax`` stays cheap):

* ``safejax.gp`` — exact GP posteriors, kernels, fitting, streaming / nearest-neighbour GPs.
* ``safejax.consensus`` — weight matrices, FODAC dynamic average consensus, max-consensus.
* ``safejax.lidgpr`` — Ch. 3: agent-based, distributed (LiDGPR) and fused GP regression.
* ``safejax.envs`` — the environments: gymnax MDPs (Frozen Lake, Acrobot), the Zermelo boats and
  wind fields, the wheeled robot's obstacle course, their brax Envs.
* ``safejax.dslap`` — Ch. 4: dSLAP's multi-grid, FR boxes, OCA / ICA / AL, the closed loop and
  its bounds.
* ``safejax.planning`` — second source: path safety under a GP, adaptive discretization, GP-PRM.
* ``safejax.rl`` — Ch. 5: FedGen; Ch. 6: masked FTLPP, policy masking and the baselines.
* ``safejax.geometry``, ``safejax.fixpoint``, ``safejax.buffers``, ``safejax.distributed`` —
  shared ground: 2-d geometry, least fixed points, ring buffers, device meshes.

``safejax.checked(fn)`` runs ``fn`` with the library's value checks active under ``jit``
(``jax.experimental.checkify``); ``safejax.checking()`` turns them on for your own ``checkify``
transformations. See ``safejax._checks`` for what is checked eagerly and how.
"""

import importlib

from safejax._checks import checked, checking

__version__ = "0.1.0"

SUBPACKAGES = (
    "buffers",
    "consensus",
    "distributed",
    "dslap",
    "envs",
    "fixpoint",
    "geometry",
    "gp",
    "lidgpr",
    "planning",
    "rl",
)

__all__ = ["checked", "checking", *SUBPACKAGES]


def __getattr__(name):
    if name in SUBPACKAGES:
        module = importlib.import_module(f"safejax.{name}")
        globals()[name] = module
        return module
    raise AttributeError(f"module 'safejax' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(SUBPACKAGES))
