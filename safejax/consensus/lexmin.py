"""Lexicographic min-consensus: every node keeps the best entry among its neighbours' (Ch. 5).

FedGen's peer-to-peer Cloud (Algorithm 10, line 17 over a graph) floods the best policy found so
far, "best" being the lexicographic order (score, iteration, owner): strict ``<`` on the score,
the earliest iterate and then the lowest owner on ties. Like ``max_consensus`` (Sec. 3.3.4) it is
a flooding procedure: after as many synchronous rounds as the graph's diameter every node holds
the global minimum. Here the graph is static (``adj`` with self-loops) and an entry is any
pytree, carried whole (its leaves need not be ordered).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["first_true", "lexmin_onehot", "pick", "min_consensus"]


def first_true(m):
    """One-hot of the first True along the last axis (all False where there is none)."""
    return m & (jnp.cumsum(m.astype(jnp.int32), axis=-1) == 1)


def _top(dtype):
    dtype = jnp.dtype(dtype)
    return jnp.inf if jnp.issubdtype(dtype, jnp.inexact) else jnp.iinfo(dtype).max


def lexmin_onehot(keys: Sequence[jax.Array], mask) -> jax.Array:
    """One-hot ``(..., C)`` of the lexicographic minimum of ``keys`` over the last axis among the
    entries where ``mask``; the first such entry on a full tie, all False where ``mask`` has none.

    Args:
      keys: the key arrays, most significant first, each broadcastable to ``mask``'s shape.
      mask: ``(..., C)`` bool, the candidates.
    """
    m = jnp.asarray(mask, bool)
    for k in keys:
        v = jnp.where(m, k, _top(jnp.result_type(k)))
        m = m & (v == jnp.min(v, -1, keepdims=True))
    return first_true(m)


def pick(entries: Any, onehot) -> Any:
    """The entry (of ``C``, leading axis of every leaf) flagged by ``onehot`` ``(..., C)``, as an
    exact masked sum (cheaper to compile than a batched gather); leaves get shape ``(..., *)``."""

    def one(a):
        oh = onehot.reshape(onehot.shape + (1,) * (a.ndim - 1))
        zero = jnp.zeros((), a.dtype)
        return jnp.sum(jnp.where(oh, a, zero), axis=onehot.ndim - 1, dtype=a.dtype)

    return jax.tree_util.tree_map(one, entries)


def min_consensus(views: Any, adj, rounds: int, key: Callable[[Any], Sequence[jax.Array]]) -> Any:
    """``rounds`` synchronous rounds of lexicographic min-consensus.

    Args:
      views: pytree, leading axis ``V``: node ``i``'s current entry.
      adj: ``(V, V)`` bool adjacency with self-loops (``adj[i, j]``: ``i`` hears ``j``).
      rounds: number of rounds (Python int >= 0; the graph's diameter floods everything).
      key: ``views -> (k_1, k_2, ...)`` the ``(V,)`` key arrays, most significant first.

    Returns:
      The views after the rounds: node ``i`` holds the lexmin over its ``rounds``-hop neighbours.
    """
    if isinstance(rounds, bool) or not isinstance(rounds, (int, np.integer)) or rounds < 0:
        raise ValueError(f"rounds: expected a Python int >= 0, got {rounds!r}")
    mask = jnp.asarray(adj, bool)
    for _ in range(int(rounds)):
        views = pick(views, lexmin_onehot(key(views), mask))
    return views
