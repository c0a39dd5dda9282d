"""Benchmarks of Sec. 3.5, with fixed shapes so they scan and vmap.

* agent-based GPR (full): full GPR (2.1) on each agent's own data, padded buffer of capacity
  ``T_max`` (O(T_max^3) per step; fine for ``T <= 100``).
* cNN-GPR: 1-NN GPR on the pooled data of all agents; the selected point's noise variance is that
  of the agent that collected it (choices A13).
* centralized full GPR: full GPR on the pooled ``n T_max`` buffer, heteroscedastic diagonal
  ``K + diag(s^2 per point)`` (choices A13).

Agent-based GPR (NN) is the ``(mu_local, var_local)`` of :func:`safejax.lidgpr.step`, and
LiDGPR (full) is ``LiDGPRConfig(local="full")``. Every ``*_step`` returns ``(state, (mu, var))``
with ``mu, var`` of shape ``(n, S)`` (agent) or ``(S,)`` (pooled); :func:`run` scans one method.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from safejax import _checks
from safejax.gp import nn
from safejax.lidgpr import agpr
from safejax.lidgpr.constants import Params

__all__ = [
    "METHODS",
    "agent_full_init",
    "agent_full_step",
    "cnn_init",
    "cnn_step",
    "central_full_init",
    "central_full_step",
    "run",
]

METHODS = ("agent_full", "cnn", "central_full")


def agent_full_init(params: Params, capacity: int) -> agpr.Buffer:
    """Per-agent buffers ``(n, T_max, 2)``."""
    n = params.noise_var.shape[0]
    return agpr.buffer_init((n,), capacity, params.ZS.shape[1], params.ZS.dtype)


def agent_full_step(buf: agpr.Buffer, z_t, y_t, params: Params):
    """Add ``z_t (n, 2)``, ``y_t (n,)`` to each agent's buffer; full GPR per agent on Z*."""
    buf = agpr.buffer_push(buf, z_t[:, None, :], y_t[:, None], params.noise_var[:, None])
    return buf, agpr.buffer_predict(buf, params)


def cnn_init(params: Params) -> nn.NNState:
    """Pooled nearest-neighbour state ``(S,)``."""
    return nn.init(params.ZS.shape[0], params.ZS.dtype, params.ZS.shape[1])


def cnn_step(state: nn.NNState, z_t, y_t, params: Params):
    """Pool the ``n`` new samples (agent order breaks ties); 1-NN GPR with the owner's noise.

    The stream index of agent ``i``'s sample at step ``t`` is ``(t - 1) n + i``, so the owner of
    the selected point is ``best_idx mod n``.
    """
    n = params.noise_var.shape[0]
    state = nn.update_many(state, params.ZS, z_t, y_t)
    owner = jnp.mod(jnp.maximum(state.best_idx, 0), n)
    return state, nn.predict(state, params.ZS, params.kernel, params.noise_var[owner])


def central_full_init(params: Params, capacity: int) -> agpr.Buffer:
    """Pooled buffer of ``n * capacity`` points."""
    n = params.noise_var.shape[0]
    return agpr.buffer_init((), n * capacity, params.ZS.shape[1], params.ZS.dtype)


def central_full_step(buf: agpr.Buffer, z_t, y_t, params: Params):
    """Add all ``n`` samples to the pooled buffer; heteroscedastic full GPR on Z*."""
    buf = agpr.buffer_push(buf, z_t, y_t, params.noise_var)
    return buf, agpr.buffer_predict(buf, params)


@functools.partial(jax.jit, static_argnames=("method", "capacity", "readout"))
def _run(params, Z_traj, Y, method, capacity, readout):
    if method == "agent_full":
        state0, step_fn = agent_full_init(params, capacity), agent_full_step
    elif method == "cnn":
        state0, step_fn = cnn_init(params), cnn_step
    else:
        state0, step_fn = central_full_init(params, capacity), central_full_step

    def body(state, xs):
        state, out = step_fn(state, xs[0], xs[1], params)
        return state, (out if readout is None else readout(out))

    return jax.lax.scan(body, state0, (Z_traj, Y))


def run(params: Params, Z_traj, Y, method: str, capacity: int | None = None, readout=None):
    """Scan one benchmark over ``T`` steps.

    Args:
      params: the problem.
      Z_traj: ``(T, n, 2)`` inputs.
      Y: ``(T, n)`` observations.
      method: one of :data:`METHODS`.
      capacity: ``T_max >= T`` for the full-GPR methods (default ``T``).
      readout: optional ``(mu, var) -> pytree`` applied to each step's output.

    Returns:
      ``(final_state, outputs)`` stacked over ``T``.
    """
    if method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {method!r}")
    if not isinstance(params, Params):
        raise ValueError(f"params: expected a lidgpr Params, got {type(params).__name__}")
    Z_traj = _checks.as_array("Z_traj", Z_traj, ndim=3)
    Y = _checks.as_array("Y", Y, ndim=2)
    if Z_traj.shape[:2] != Y.shape or Z_traj.shape[2] != params.ZS.shape[1]:
        raise ValueError(f"Z_traj: expected shape {(*Y.shape, 2)} to match Y, got {Z_traj.shape}")
    if Y.shape[1] != params.noise_var.shape[0]:
        raise ValueError(f"Y: expected {params.noise_var.shape[0]} agents, got shape {Y.shape}")
    _checks.nonempty("Y", Y)
    T = Y.shape[0]
    capacity = T if capacity is None else capacity
    if not isinstance(capacity, int) or capacity < T:
        raise ValueError(f"capacity: expected an int >= T = {T}, got {capacity!r}")
    return _run(params, Z_traj, Y, method, capacity, readout)
