"""Compatibility of brax's trainers with the JAX this package resolves.

brax 0.14's PPO, SAC and APG trainers (``brax.training.agents.*.train``, ``brax.training.pmap``)
call ``jax.device_put_replicated``, which JAX 0.10 removed (it was deprecated in 0.8 with a
drop-in replacement: ``jax.device_put`` of the stacked value with a sharding over the devices).
No released brax avoids it, and no JAX that keeps it satisfies the rest of our dependencies, so
:func:`install` adds that documented replacement under the old name, only when JAX lacks it.
The brax Envs of :mod:`safejax.envs` call it on import, so ``ppo.train`` on them works as
written; nothing changes on a JAX that still has the function.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec

__all__ = ["device_put_replicated", "install"]


def device_put_replicated(x, devices: Sequence[jax.Device]):
    """``x`` (a pytree) stacked ``len(devices)`` times along a new leading axis, slice ``i`` on
    ``devices[i]`` (the semantics of the removed ``jax.device_put_replicated``).

    Raises:
      ValueError: ``devices`` is not a non-empty sequence of devices.
    """
    if not isinstance(devices, Sequence) or not devices:
        raise ValueError(f"devices: expected a non-empty sequence of devices, got {devices!r}")
    mesh = jax.sharding.Mesh(np.asarray(devices), ("replica",))
    sharding = NamedSharding(mesh, PartitionSpec("replica"))
    n = len(devices)

    def put(a):
        a = jnp.asarray(a)
        return jax.device_put(jnp.broadcast_to(a[None], (n, *a.shape)), sharding)

    return jax.tree.map(put, x)


def install() -> bool:
    """Provide ``jax.device_put_replicated`` when JAX lacks it; returns True if it was added."""
    try:
        getattr(jax, "device_put_replicated")  # noqa: B009 (a deprecation-aware getattr)
        return False
    except AttributeError:
        jax.device_put_replicated = device_put_replicated
        return True
