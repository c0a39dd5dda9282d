"""Max-consensus [82] and Floodset ([79], p. 103) over time-varying graphs (Sec. 3.3.4).

Both are flooding procedures: at step ``t`` agent ``i`` combines what it holds with what it
receives from its in-neighbours ``{j : a_ij(t-1) != 0}`` (and always from itself). Time
indexing follows FODAC: the state at time ``t`` uses ``A(t-1) = weights_at(W_seq, t - 1)``,
and a run of ``steps`` steps from time ``t0`` applies ``A(t0), ..., A(t0 + steps - 1)``.

Under Assumption 3.2.1 with window ``b`` the set of agents holding a given value grows by at
least one agent in every window of ``b`` steps, so every agent holds every value after at most
``(n - 1) b`` steps. (Sec. 3.3.4 states ``n (b - 1)``; that coincides with or exceeds
``(n - 1) b`` only for ``b >= n``, and is 0 for ``b = 1``; e.g. a constant ring of 8 agents
needs 4 steps. For the Sec. 3.5 graph, ``n = 4``, ``b = 2``, two steps suffice.)

Inside ``shard_map`` over agents (``axis_name``) the state is this device's block of agents and
``W_seq`` holds the matching block of rows, ``(P, n_local, n)``; the other blocks are collected
with ``all_gather``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from safejax._checks import as_array
from safejax.consensus.graphs import weights_at


def _steps(steps) -> int:
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
        raise ValueError(f"steps: expected a Python integer >= 0 (static), got {steps!r}")
    return steps


def _check_inputs(name: str, x, W_seq, steps):
    """The agents' values ``x`` (``n_local`` on axis 0, named ``name`` in errors), ``W_seq``
    for those agents and ``steps``, checked: ``(x, W_seq, steps)``."""
    x = as_array(name, x)
    if x.ndim < 1:
        raise ValueError(f"{name}: expected agents on axis 0, got shape {x.shape}")
    steps = _steps(steps)
    return x, _seq(W_seq, x.shape[0]), steps


def _seq(W_seq, n_local: int):
    W = as_array("W_seq", W_seq, ndim=(2, 3))
    if W.shape[-2] != n_local:
        raise ValueError(
            f"W_seq: expected (P, {n_local}, n) or ({n_local}, n) weights matching the "
            f"{n_local} agents of the state, got shape {W.shape}"
        )
    return W


def _receives(W, n_local: int, axis_name):
    """Boolean ``(n_local, n)``: row ``i`` receives from ``j`` (nonzero weight or ``j = i``)."""
    n = W.shape[-1]
    offset = 0 if axis_name is None else jax.lax.axis_index(axis_name) * n_local
    rows = offset + jnp.arange(n_local)
    return (W != 0) | (rows[:, None] == jnp.arange(n)[None, :])


def _gather(x, axis_name):
    return x if axis_name is None else jax.lax.all_gather(x, axis_name, tiled=True)


def _lowest(dtype):
    if jnp.issubdtype(dtype, jnp.inexact):
        return -jnp.inf
    if jnp.issubdtype(dtype, jnp.bool_):
        return False
    return jnp.iinfo(dtype).min


def max_consensus(x0, W_seq, steps: int, *, t0=0, axis_name: str | None = None):
    """Run max-consensus: ``x_i(t) = max_{j in N_i(t-1) U {i}} x_j(t-1)`` (lax.scan over t).

    Args:
      x0: ``(n, ...)`` the agents' initial values (any trailing shape; the max is elementwise).
      W_seq: ``(P, n, n)`` periodic weights or one ``(n, n)`` matrix; only the sparsity
        (``a_ij != 0``) is used.
      steps: number of rounds (static Python int).
      t0: start time (int or traced); the rounds use ``A(t0), ..., A(t0 + steps - 1)``.
      axis_name: mapped agent axis when run inside ``shard_map``.

    Returns:
      ``(n, ...)`` the values after ``steps`` rounds; equal to ``max_i x0_i`` at every agent
      once the union graph of the rounds used has let every value reach every agent.
    """
    x0, W_seq, steps = _check_inputs("x0", x0, W_seq, steps)
    n_local = x0.shape[0]
    low = _lowest(x0.dtype)

    def body(x, t):
        recv = _receives(weights_at(W_seq, t - 1), n_local, axis_name)
        recv = recv.reshape(recv.shape + (1,) * (x.ndim - 1))
        x_all = _gather(x, axis_name)
        return jnp.max(jnp.where(recv, x_all[None], low), axis=1), None

    ts = jnp.asarray(t0) + 1 + jnp.arange(steps)
    x, _ = jax.lax.scan(body, x0, ts)
    return x


def floodset(values, W_seq, steps: int, *, t0=0, fill_value=0, axis_name: str | None = None):
    """Floodset: every agent forwards all values it knows; ``known`` grows by flooding.

    ``known_i(t) = OR_{j in N_i(t-1) U {i}} known_j(t-1)``, ``known(t0) = I``.

    Args:
      values: ``(n, ...)`` one value per agent (e.g. the noise variances ``sigma_i^2``).
      W_seq: ``(P, n, n)`` periodic weights or one ``(n, n)`` matrix; only the sparsity is used.
      steps: number of rounds (static Python int).
      t0: start time; the rounds use ``A(t0), ..., A(t0 + steps - 1)``.
      fill_value: entry of ``known_values`` for values not yet known.
      axis_name: mapped agent axis when run inside ``shard_map`` (``values`` is then the local
        block ``(n_local, ...)``).

    Returns:
      ``(known, known_values)``: ``known`` boolean ``(n, n)`` with ``known[i, j]`` = agent ``i``
      holds ``values[j]``; ``known_values`` ``(n, n, ...)`` equal to ``values[j]`` where known,
      ``fill_value`` elsewhere.
    """
    values, W_seq, steps = _check_inputs("values", values, W_seq, steps)
    n_local = values.shape[0]
    n = W_seq.shape[-1]
    known0 = _receives(jnp.zeros((n_local, n), W_seq.dtype), n_local, axis_name)

    def body(known, t):
        recv = _receives(weights_at(W_seq, t - 1), n_local, axis_name)
        k_all = _gather(known, axis_name)
        return jnp.any(recv[:, :, None] & k_all[None, :, :], axis=1), None

    ts = jnp.asarray(t0) + 1 + jnp.arange(steps)
    known, _ = jax.lax.scan(body, known0, ts)
    v_all = _gather(values, axis_name)
    mask = known.reshape(known.shape + (1,) * (values.ndim - 1))
    known_values = jnp.where(mask, v_all[None], jnp.asarray(fill_value, values.dtype))
    return known, known_values
