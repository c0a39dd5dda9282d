"""The Cloud of FedGen (Algorithm 10, line 17, Chapter 5): the running argmin of the (T1) upper
bound ``y + b`` over all learners and all past iterates, and its peer-to-peer views.

An entry is ``(score = y + b, theta, sigma, y, b, owner, it)``; entries are ordered
lexicographically by ``(score, it, owner)`` (the thesis's "strict <, earliest iterate first,
then the lowest learner index"; a NaN score ranks last, ``consensus.lexmin``'s rule). The star
and isolated topologies keep one Cloud (scalar fields); the graph topology keeps one view per
learner (leading axis V), each merging its own learner's candidate and then running diam(G)
rounds of min-consensus over the static adjacency, so on a connected graph every view equals
the star Cloud. ``rl.fedgen`` runs the loop around it.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from safejax.consensus import graphs, lexmin

__all__ = ["Cloud", "empty", "where", "merge", "min_consensus"]


class Cloud(NamedTuple):
    """Best entry (star/isolated: scalar fields; graph: one view per learner, leading V)."""

    score: jax.Array  # y + b of the entry (+inf: none yet)
    theta: jax.Array  # (..., n)
    sigma: jax.Array  # (..., n)
    y: jax.Array  # (+inf: none yet)
    b: jax.Array
    owner: jax.Array  # int32 learner position (-1: none yet)
    it: jax.Array  # int32 iteration l of theta_l (-1: none yet)


def _key(c: Cloud):
    return c.score, c.it, c.owner


def empty(v: int, n: int, dtype, graph: bool) -> Cloud:
    """The empty Cloud (line 2) for ``v`` learners of ``n`` parameters: scalar fields, or one
    view per learner (leading axis ``v``) when ``graph``."""
    lead = (v,) if graph else ()
    inf, none = jnp.full(lead, jnp.inf, dtype), jnp.full(lead, -1, jnp.int32)
    zeros = jnp.zeros(lead + (n,), dtype)
    return Cloud(inf, zeros, zeros, inf, jnp.zeros(lead, dtype), none, none)


def where(cond, new: Cloud, old: Cloud) -> Cloud:
    """``new`` where ``cond`` (a bool of the Cloud's leading shape), else ``old``, per field."""

    def sel(a, b):
        return jnp.where(cond.reshape(cond.shape + (1,) * (a.ndim - cond.ndim)), a, b)

    return jax.tree_util.tree_map(sel, new, old)


def min_consensus(views: Cloud, adj: np.ndarray, rounds: int) -> Cloud:
    """``rounds`` synchronous rounds of min-consensus: each node keeps the lexicographic min
    of (score, it, owner) over its neighbours (adj (V, V) bool with self-loops);
    ``safejax.consensus.lexmin.min_consensus`` with the Cloud's key."""
    return lexmin.min_consensus(views, adj, rounds, _key)


def merge(cloud: Cloud, cand: Cloud, adj: np.ndarray | None = None) -> Cloud:
    """Cloud update (line 17) with the candidates ``cand`` (leading axis V, one per learner).

    Star / isolated (``adj`` None): the best candidate replaces the Cloud when its score is
    strictly smaller. Graph (``adj`` (V, V) bool with self-loops): each view merges its own
    learner's candidate, then diam(G) rounds of :func:`min_consensus`. The candidates all carry
    iteration k-1, later than any stored entry, so "strict <, first index on ties" is the
    lexicographic rule.
    """
    if adj is None:
        # the smallest score, first index on ties; a NaN score ranks last (lexmin's rule)
        best = lexmin.pick(
            cand, lexmin.lexmin_onehot((cand.score,), jnp.ones_like(cand.score, bool))
        )
        return where(best.score < cloud.score, best, cloud)
    views = where(cand.score < cloud.score, cand, cloud)  # each node merges its own candidate
    return min_consensus(views, adj, graphs.diameter(adj))
