"""The least "inevitably unsafe" fixed point shared by Ch. 4 and Ch. 6.

dSLAP's UnsafeUpdate (Algorithm 7: a cell becomes unsafe when every control's forward-reachable
box meets the unsafe set) and Algorithm 12 of masked FTLPP ((C2)-(C3): a state becomes
inevitably unsafe when every action can reach the unsafe set with more than the threshold
probability) are the same iteration ``W <- seed | all_a hits(W)[., a]`` over a monotone
``hits``. ``dslap.reach`` supplies ``hits`` by box queries on the multi-grid and
``rl.masking`` by the backward sets of a transition tensor.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from safejax import _checks

__all__ = ["FixedPoint", "unsafe_fixed_point"]


class FixedPoint(NamedTuple):
    """Result of ``unsafe_fixed_point``.

    Attributes:
      unsafe: (*X) bool, the least fixed point ``W``.
      hits: (*X, A) bool, ``hits(W)``: control a at x can reach ``W``.
      passes: int32 scalar, whole-set passes run (the last one changes nothing).
      converged: bool scalar, the last pass changed nothing (False when ``max_passes`` stopped
        the loop first: ``unsafe`` is then a subset of the least fixed point).
    """

    unsafe: jax.Array
    hits: jax.Array
    passes: jax.Array
    converged: jax.Array


def unsafe_fixed_point(
    hits: Callable, seed, *, start=None, max_passes: int | None = None
) -> FixedPoint:
    """Ch. 4, Alg. 7; Ch. 6, Alg. 12 (C2)-(C3): least ``W ⊇ seed`` with
    ``W = seed ∪ {x : hits(W)[x, a] for every a}`` (while_loop).

    The generic core of Alg. 12 lines 13-23 ((C2) then (C3)) and of dSLAP's UnsafeUpdate:
    a state joins ``W`` when every control can reach ``W``. ``hits`` must be monotone in its
    argument. Each pass evaluates ``hits`` once on the whole set; pure, ``jit``/``vmap``-able
    (call it inside the caller's jit; ``hits`` is a Python callable).

    Args:
      hits: ``(W (*X) bool) -> (*X, A) bool``, "control a at x can reach W".
      seed: (*X) bool, the initial unsafe set (C1).
      start: optional (*X) bool to iterate from, with ``seed ⊆ start ⊆`` the least fixed point
        (e.g. the fixed point of a subset of the seeds united with the rest); default ``seed``.
      max_passes: cap on the passes (static); default ``seed.size + 1``, which never binds.

    Returns:
      ``FixedPoint(unsafe, hits, passes, converged)``; ``hits`` is ``hits(unsafe)`` (of the
      previous iterate if ``max_passes`` stopped the loop before convergence).
    """
    seed = jnp.asarray(seed, dtype=bool)
    cur = seed if start is None else seed | jnp.asarray(start, dtype=bool)
    cap = int(seed.size + 1 if max_passes is None else max_passes)
    hit0 = jnp.zeros(jax.eval_shape(hits, cur).shape, bool)

    def body(c):
        w, _, _, it = c
        h = hits(w)
        new = seed | jnp.all(h, axis=-1)
        return new, h, jnp.any(new != w), it + 1

    init = (cur, hit0, jnp.asarray(True), jnp.asarray(0, jnp.int32))
    w, h, changed, it = _checks.while_loop(lambda c: c[2] & (c[3] < cap), body, init, max_iter=cap)
    return FixedPoint(w, h, it, ~changed)
