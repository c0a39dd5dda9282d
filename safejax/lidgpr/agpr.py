"""Agent-based GPR (aGPR), Algorithm 2 of the dissertation, for all agents at once.

* ``"nn"`` (Algorithm 2 / eq. 3.5): 1-nearest-neighbour GPR, kept as a streaming nearest-neighbour
  state on the fixed test set Z* (:mod:`safejax.gp.nn`): O(|Z*|) memory and compute per step.
* ``"full"`` (baseline (ii) of Sec. 3.5): full GPR (eq. 2.1) on all local data, kept in a padded
  buffer of static capacity ``T_max``; O(T_max^3) per step.

The per-agent functions are written for one agent and ``vmap``-ed over the agent axis (axis 0).
Variances are latent (no ``+ s_i^2``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from safejax import buffers
from safejax.gp import exact, nn
from safejax.lidgpr.constants import Params

__all__ = [
    "Buffer",
    "nn_init",
    "nn_update",
    "nn_predict",
    "buffer_init",
    "buffer_push",
    "buffer_predict",
]


# ---------------------------------------------------------------------------------------------
# nearest neighbour (Algorithm 2)


def nn_init(n_agents: int, num_test: int, dtype) -> nn.NNState:
    """``n_agents`` empty nearest-neighbour states stacked on axis 0: fields ``(n, S, ...)``."""
    one = nn.init(num_test, dtype)
    return jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (n_agents, *a.shape)), one)


def nn_update(state: nn.NNState, ZS, z_t, y_t) -> nn.NNState:
    """Ch. 3, Alg. 2: every agent adds its sample (Alg. 1 line 6): ``z_t (n, 2)``, ``y_t (n,)``."""
    return jax.vmap(nn.update, in_axes=(0, None, 0, 0))(state, ZS, z_t, y_t)


def nn_predict(state: nn.NNState, params: Params, noise_var):
    """Ch. 3, Alg. 2: lines 4-5 for every agent and test point.

    Args:
      state: stacked nearest-neighbour states ``(n, S, ...)``.
      params: the problem (Z* and the kernel).
      noise_var: ``(n,)`` noise variance of each agent.

    Returns:
      ``(mu (n, S), var (n, S))``.
    """
    kernel = params.kernel
    return jax.vmap(lambda s, nv: nn.predict(s, params.ZS, kernel, nv))(state, noise_var)


# ---------------------------------------------------------------------------------------------
# padded data buffer and full GPR (baselines (ii), (iii), (v))


class Buffer(NamedTuple):
    """Data buffer of static capacity ``T_max`` (leading batch axes allowed on X, y, noise_var).

    Attributes:
      X: ``(..., T_max, d)`` inputs (zeros where unused).
      y: ``(..., T_max)`` observations.
      noise_var: ``(..., T_max)`` per-point noise variance (1 where unused).
      count: ``()`` int32 number of valid leading rows (the same for every batch element).
    """

    X: jax.Array
    y: jax.Array
    noise_var: jax.Array
    count: jax.Array


def buffer_init(batch_shape: tuple, capacity: int, dim: int, dtype) -> Buffer:
    """Empty buffer with batch shape ``batch_shape`` (e.g. ``(n,)`` per agent or ``()`` pooled)."""
    if not isinstance(capacity, int) or capacity <= 0:
        raise ValueError(f"capacity: expected a positive int, got {capacity!r}")
    dtype = jnp.zeros((), dtype).dtype
    return Buffer(
        X=jnp.zeros((*batch_shape, capacity, dim), dtype),
        y=jnp.zeros((*batch_shape, capacity), dtype),
        noise_var=jnp.ones((*batch_shape, capacity), dtype),
        count=jnp.zeros((), jnp.int32),
    )


def buffer_push(buf: Buffer, X_new, y_new, noise_var_new) -> Buffer:
    """Write ``m`` rows at positions ``count .. count + m - 1`` (along the buffer axis).

    Args:
      buf: the buffer.
      X_new: ``(..., m, d)`` new inputs (batch shape as the buffer's).
      y_new: ``(..., m)`` observations.
      noise_var_new: ``(..., m)`` noise variances.

    Returns:
      The buffer with ``count + m`` rows (``safejax.buffers.write``: past the capacity the
      oldest rows are overwritten; the Ch. 3 baselines keep ``T <= T_max``).
    """
    X, y, noise_var = buffers.write(
        (buf.X, buf.y, buf.noise_var), buf.count, (X_new, y_new, noise_var_new), axis=buf.y.ndim - 1
    )
    return Buffer(X=X, y=y, noise_var=noise_var, count=buf.count + y_new.shape[-1])


def _masked_gpr(kernel, X, y, noise_var, count, Xs):
    mask = jnp.arange(y.shape[0]) < count
    return exact.predict(exact.condition(kernel, X, y, noise_var, mask=mask), Xs)


def buffer_predict(buf: Buffer, params: Params):
    """Full GPR (2.1) on the valid rows of the buffer, predicted on Z*.

    Args:
      buf: a buffer with batch shape ``(n,)`` (one GP per agent) or ``()`` (one pooled GP).
      params: the problem (Z* and the kernel).

    Returns:
      ``(mu, var)`` of shape ``(*batch, S)``.
    """
    kernel = params.kernel
    fn = lambda X, y, s: _masked_gpr(kernel, X, y, s, buf.count, params.ZS)  # noqa: E731
    for _ in range(buf.y.ndim - 1):
        fn = jax.vmap(fn)
    return fn(buf.X, buf.y, buf.noise_var)
