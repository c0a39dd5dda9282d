"""First-order dynamic average consensus (FODAC).

Zhu & Martinez, "Discrete-time dynamic average consensus", Automatica 46 (2010), used as
Algorithm 3 (lines 4, 6, 8) of the dissertation's Chapter 3. Every agent ``i`` holds an estimate
``x_i`` of the network average of time-varying reference signals ``r_j(t)`` and updates

    x_i(t) = sum_j a_ij(t-1) x_j(t-1) + r_i(t) - r_i(t-1),        X(0) = R(0),

i.e. ``X(t) = A(t-1) X(t-1) + R(t) - R(t-1)`` in matrix form (row ``i`` of ``A`` holds the weights
agent ``i`` puts on what it receives). With a doubly stochastic ``A`` the sum is invariant,
``sum_i x_i(t) = sum_i r_i(t)``, and under periodic strong connectivity the estimates track the
average with an error of the order of the signals' increments.

The one-step-delayed form printed in Algorithm 3 (``+ r(t-1) - r(t-2)``, ``X(0) = 0``) is the same
update fed the delayed signal ``r'(t) = r(t-1)`` with ``r'(0) = 0``; no separate code path exists.

Usage (optax-style pair)::

    state = fodac.init(r0)                 # r0: (n_agents, ...) any trailing shape
    state = fodac.update(state, r_t, W_t)  # W_t: (n_agents, n_agents)
    state.estimate                         # (n_agents, ...)
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from safejax._checks import as_array
from safejax.consensus import graphs


class FodacState(NamedTuple):
    """State of FODAC.

    Attributes:
      estimate: ``(n_agents, ...)`` the agents' estimates ``x_i(t)`` of the average signal.
      reference: ``(n_agents, ...)`` the last reference signals ``r_i(t)`` (for the increment).
    """

    estimate: jax.Array
    reference: jax.Array


def init(r0) -> FodacState:
    """Ch. 3, Alg. 3: start FODAC from the initial references, ``X(0) = R(0)``.

    Args:
      r0: ``(n_agents, ...)`` initial reference signals.

    Returns:
      A :class:`FodacState` with ``estimate = reference = r0``.
    """
    r0 = as_array("r0", r0)
    if r0.ndim < 1:
        raise ValueError(f"r0: expected agents on axis 0, got a scalar of shape {r0.shape}")
    return FodacState(estimate=r0, reference=r0)


def mix(weights, x, axis_name: str | None = None):
    """One consensus round ``A @ X`` over the agent axis (axis 0), any trailing shape.

    With ``axis_name`` (inside ``shard_map`` over agents) ``x`` is this device's block of agents and
    ``weights`` the matching block of rows ``(n_local, n_agents)``; the block of every other
    device is collected with ``all_gather`` -- the consensus round is a collective.
    """
    if axis_name is not None:
        x = jax.lax.all_gather(x, axis_name, tiled=True)
    return jnp.tensordot(weights, x, axes=(1, 0))


def update(state: FodacState, r, weights, *, axis_name: str | None = None) -> FodacState:
    """Ch. 3, Alg. 3: one FODAC step ``X(t) = W X(t-1) + R(t) - R(t-1)``.

    Args:
      state: the state after step ``t-1``.
      r: ``(n_agents, ...)`` the new references ``R(t)``, same shape as ``state.estimate``.
      weights: ``(n_agents, n_agents)`` the weight matrix ``A(t-1)`` used to mix the previous
        estimates (rows = receivers), doubly stochastic (Assumption 3.2.2; the sum of the
        estimates is then invariant); with ``axis_name`` this device's block of rows
        ``(n_local, n_agents)``, whose rows are checked to be stochastic.
      axis_name: name of the mapped agent axis when run inside ``shard_map``.

    Returns:
      The state after step ``t``.

    Raises:
      ValueError: naming ``state``, ``r`` or ``weights`` for a wrong shape, non-finite values or
        weights that are not (doubly) stochastic (eagerly; under ``jit`` in checked mode,
        ``safejax.checked``, for the values).
    """
    if not isinstance(state, FodacState):
        raise ValueError(f"state: expected a FodacState, got {type(state).__name__}")
    if state.estimate.shape != state.reference.shape or state.estimate.ndim < 1:
        raise ValueError(
            f"state: expected estimate and reference of one shape (n_agents, ...), got "
            f"{state.estimate.shape} and {state.reference.shape}"
        )
    as_array("state.estimate", state.estimate)
    r = as_array("r", r)
    if r.shape != state.reference.shape:
        raise ValueError(
            f"r: expected shape {state.reference.shape} (the shape given to init), got {r.shape}"
        )
    weights = as_array("weights", weights)
    n_local = state.estimate.shape[0]
    n_agents = n_local if axis_name is None else weights.shape[-1]
    if weights.ndim != 2 or weights.shape[0] != n_local:
        want = f"({n_local}, {n_local})" if axis_name is None else f"({n_local}, n_agents)"
        raise ValueError(f"weights: expected a {want} matrix, got shape {weights.shape}")
    if weights.shape[1] != n_agents:
        raise ValueError(
            f"weights: expected a ({n_local}, {n_local}) matrix (the {n_local} agents of the "
            f"state), got shape {weights.shape}"
        )
    graphs.check_stochastic(weights, columns=axis_name is None, name="weights")
    estimate = mix(weights, state.estimate, axis_name) + r - state.reference
    return FodacState(estimate=estimate, reference=r)
