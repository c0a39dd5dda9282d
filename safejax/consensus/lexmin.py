"""Lexicographic min-consensus: every node keeps the best entry among its neighbours' (Ch. 5).

FedGen's peer-to-peer Cloud (Algorithm 10, line 17 over a graph) floods the best policy found so
far, "best" being the lexicographic order (score, iteration, owner): strict ``<`` on the score,
the earliest iterate and then the lowest owner on ties. Like ``max_consensus`` (Sec. 3.3.4) it is
a flooding procedure: after as many synchronous rounds as the graph's diameter every node holds
the global minimum. Here the graph is static (``adj`` with self-loops) and an entry is any
pytree, carried whole (its leaves need not be ordered).

A NaN key ranks after every number (``+inf`` included): an entry whose score is undefined never
wins a comparison with a scored one, and among NaN scores the next key decides. (A plain
``min`` would propagate the NaN, match no entry and pick an all-zero entry that then won every
later comparison.)
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from safejax import _checks

__all__ = ["first_true", "lexmin_onehot", "pick", "min_consensus"]


def first_true(m):
    """One-hot of the first True along the last axis (all False where there is none)."""
    return m & (jnp.cumsum(m.astype(jnp.int32), axis=-1) == 1)


def _top(dtype):
    dtype = jnp.dtype(dtype)
    return jnp.inf if jnp.issubdtype(dtype, jnp.inexact) else jnp.iinfo(dtype).max


def _levels(k):
    """A key as the keys it compares by: a float key ``x`` as ``(isnan(x), x with NaN -> 0)``,
    so NaN ranks after every number and ties with NaN; other keys as themselves."""
    k = jnp.asarray(k)
    if not jnp.issubdtype(k.dtype, jnp.inexact):
        return (k,)
    nan = jnp.isnan(k)
    return nan.astype(jnp.int32), jnp.where(nan, jnp.zeros((), k.dtype), k)


def lexmin_onehot(keys: Sequence[jax.Array], mask) -> jax.Array:
    """One-hot ``(..., C)`` of the lexicographic minimum of ``keys`` over the last axis among the
    entries where ``mask``; the first such entry on a full tie, all False where ``mask`` has none.
    A NaN key ranks after every number (module doc).

    Args:
      keys: the key arrays, most significant first, each broadcastable to ``mask``'s shape.
      mask: ``(..., C)`` bool, the candidates.
    """
    m = jnp.asarray(mask, bool)
    for k in keys:
        for level in _levels(k):
            v = jnp.where(m, level, _top(level.dtype))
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
      The views after the rounds: node ``i`` holds the lexmin over its ``rounds``-hop neighbours
      (NaN keys ranked last).

    Raises:
      ValueError: ``adj`` is not ``(V, V)``, or (eagerly, and in checked mode when traced) a node
        lacks its self-loop: it would drop its own entry, or with no neighbour hold an all-zero
        entry.
    """
    if isinstance(rounds, bool) or not isinstance(rounds, (int, np.integer)) or rounds < 0:
        raise ValueError(f"rounds: expected a Python int >= 0, got {rounds!r}")
    leaves = jax.tree_util.tree_leaves(views)
    if not leaves or any(jnp.ndim(x) < 1 for x in leaves):
        raise ValueError("views: expected a pytree of arrays with a leading node axis")
    n = jnp.shape(leaves[0])[0]
    if any(jnp.shape(x)[0] != n for x in leaves):
        raise ValueError(f"views: expected every leaf to have the leading node axis {n}")
    mask = jnp.asarray(adj, bool)
    if mask.shape != (n, n):
        raise ValueError(
            f"adj: expected a ({n}, {n}) adjacency (the views' {n} nodes), got shape {mask.shape}"
        )
    xp, a = _checks.values(mask)
    loops = xp.diagonal(a)
    _checks.check(
        "adj",
        xp.all(loops),
        "expected self-loops (adj[i, i] True for every node), got {} node(s) without one",
        xp.sum(~loops),
    )
    for _ in range(int(rounds)):
        views = pick(views, lexmin_onehot(key(views), mask))
    return views
