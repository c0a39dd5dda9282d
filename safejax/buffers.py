"""Fixed-capacity ring buffers: the one write rule behind every data set the algorithms keep.

A buffer of capacity ``C`` is any pytree whose leaves share a slot axis of length ``C`` (axis 0
unless a caller says otherwise), plus a count ``size`` of rows ever written. ``m`` new rows go to
the slots ``(size, ..., size + m - 1) mod C``: while ``size + m <= C`` this appends, afterwards
the oldest rows are overwritten first. Shapes stay static, so a buffer is carried through
``lax.scan`` / ``jit`` unchanged.

Users: the LiDGPR data buffers (``lidgpr.agpr.Buffer``, Ch. 3 baselines (ii), (iii), (v)),
FTLPP's data set ``D`` and its past tasks (``rl.ftlpp.Buffer`` / ``PastTasks``, Ch. 6 Alg. 11),
masked FTML's task buffer (``rl.meta_baselines.ftml``) and dSLAP's exact SL data
(``planning.dslap.ExactSL``, Ch. 4 Alg. 5).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

__all__ = ["slots", "write", "push", "valid"]


def slots(size, m: int, capacity: int) -> jax.Array:
    """``(m,)`` int32 slot indices ``(size + i) mod capacity`` of the next ``m`` rows."""
    return ((jnp.asarray(size, jnp.int32) + jnp.arange(m, dtype=jnp.int32)) % capacity).astype(
        jnp.int32
    )


def write(fields: Any, size, rows: Any, *, axis: int = 0) -> Any:
    """``fields`` with ``rows`` written at the next slots.

    Args:
      fields: pytree of arrays sharing a slot axis ``axis`` of length ``C`` (``(..., C, ...)``).
      size: ``()`` int rows written so far (traced is fine).
      rows: pytree matching ``fields``, each leaf ``m`` rows along ``axis`` (same other dims).
      axis: the slot axis, counted from the front (leading batch axes allowed before it).

    Returns:
      The pytree with the rows at ``slots(size, m, C)``, cast to each field's dtype.
    """
    leaves = jax.tree.leaves(fields)
    capacity = leaves[0].shape[axis]
    m = jax.tree.leaves(rows)[0].shape[axis]
    idx = slots(size, m, capacity)

    def put(a, r):
        index = (slice(None),) * axis + (idx,)
        return a.at[index].set(jnp.asarray(r).astype(a.dtype))

    return jax.tree.map(put, fields, rows)


def push(fields: Any, size, row: Any) -> Any:
    """``fields`` (slot axis 0) with one ``row`` (each leaf a field's row, no slot axis) written
    at slot ``size mod C``."""
    return write(fields, size, jax.tree.map(lambda r: jnp.asarray(r)[None], row))


def valid(size, capacity: int) -> jax.Array:
    """``(capacity,)`` bool: the slots that hold a row after ``size`` writes."""
    return jnp.arange(capacity) < size
