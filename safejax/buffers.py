"""Fixed-capacity ring buffers: the one write rule behind every data set the algorithms keep.

A buffer of capacity ``C`` is any pytree whose leaves share a slot axis of length ``C`` (axis 0
unless a caller says otherwise), plus a count ``size`` of rows ever written. ``m`` new rows go to
the slots ``(size, ..., size + m - 1) mod C``: while ``size + m <= C`` this appends, afterwards
the oldest rows are overwritten first. Shapes stay static, so a buffer is carried through
``lax.scan`` / ``jit`` unchanged.

Bad input raises a ``ValueError`` naming the argument: a capacity below 1, a batch of more rows
than the capacity (its slots would collide), a size that is negative (eagerly, and in checked
mode when traced) or not an int, rows of another structure or shape than the fields', and rows
whose dtype a field cannot hold without loss (a float into an int or bool field).

Users: the LiDGPR data buffers (``lidgpr.agpr.Buffer``, Ch. 3 baselines (ii), (iii), (v)),
FTLPP's data set ``D`` and its past tasks (``rl.ftlpp.Buffer`` / ``PastTasks``, Ch. 6 Alg. 11),
masked FTML's task buffer (``rl.meta_baselines.ftml``) and dSLAP's exact SL data
(``dslap.plan.ExactSL``, Ch. 4 Alg. 5).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from safejax import _checks

__all__ = ["slots", "write", "push", "valid"]


def _size(size):
    """``size`` as an int32 array, checked to be an int >= 0 (the value eagerly, or in checked
    mode when traced)."""
    arr = _checks.as_array("size", size, ndim=0)
    if not jnp.issubdtype(arr.dtype, jnp.integer):
        raise ValueError(f"size: expected an int count of rows, got {arr.dtype}")
    xp, v = _checks.values(arr)
    _checks.check("size", v >= 0, "expected an int >= 0, got {}", v)
    return arr.astype(jnp.int32)


def slots(size, m: int, capacity: int) -> jax.Array:
    """``(m,)`` int32 slot indices ``(size + i) mod capacity`` of the next ``m`` rows."""
    capacity = _checks.count("capacity", capacity)
    m = _checks.count("m", m, 0)
    return ((_size(size) + jnp.arange(m, dtype=jnp.int32)) % capacity).astype(jnp.int32)


def _kind(dtype) -> int:
    """0 bool, 1 integer, 2 real float, 3 complex: a cast to a lower kind loses values."""
    for i, kind in enumerate((jnp.bool_, jnp.integer, jnp.floating)):
        if jnp.issubdtype(dtype, kind):
            return i
    return 3


def _check_rows(fields, rows, axis: int) -> int:
    """The number of rows ``m`` after checking ``rows`` against ``fields`` (module doc)."""
    leaves, tree = jax.tree_util.tree_flatten(fields)
    if not leaves:
        raise ValueError("fields: expected a pytree with at least one array")
    capacity = jnp.shape(leaves[0])[axis] if jnp.ndim(leaves[0]) > axis else 0
    if capacity < 1 or any(jnp.ndim(a) <= axis or jnp.shape(a)[axis] != capacity for a in leaves):
        shapes = [jnp.shape(a) for a in leaves]
        raise ValueError(
            f"fields: expected a slot axis {axis} of length >= 1 shared by every leaf, "
            f"got shapes {shapes}"
        )
    try:
        row_leaves = tree.flatten_up_to(rows)
    except (TypeError, ValueError) as err:
        got = jax.tree_util.tree_structure(rows)
        raise ValueError(f"rows: expected the structure of fields {tree}, got {got}") from err
    row_leaves = [jnp.asarray(r) for r in row_leaves]
    counts = {r.shape[axis] if r.ndim > axis else None for r in row_leaves}
    if len(counts) != 1 or None in counts:
        raise ValueError(
            f"rows: expected the same number of rows along axis {axis} in every leaf, "
            f"got shapes {[r.shape for r in row_leaves]}"
        )
    m = counts.pop()
    if m > capacity:
        raise ValueError(
            f"rows: expected at most {capacity} rows (the capacity) along axis {axis}, got {m}"
        )
    paths = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(fields)[0]]
    for path, a, r in zip(paths, leaves, row_leaves, strict=True):
        want = a.shape[:axis] + (m,) + a.shape[axis + 1 :]
        if r.shape != want:
            raise ValueError(
                f"rows{path}: expected shape {want} (fields{path} with {m} rows), got {r.shape}"
            )
        if _kind(r.dtype) > _kind(a.dtype):
            raise ValueError(
                f"rows{path}: expected values of the field's dtype {a.dtype} (or one it holds "
                f"without loss), got {r.dtype}"
            )
    return m


def write(fields: Any, size, rows: Any, *, axis: int = 0) -> Any:
    """``fields`` with ``rows`` written at the next slots.

    Args:
      fields: pytree of arrays sharing a slot axis ``axis`` of length ``C`` (``(..., C, ...)``).
      size: ``()`` int >= 0, rows written so far (traced is fine).
      rows: pytree matching ``fields``, each leaf ``m <= C`` rows along ``axis`` (the same other
        dims), of a dtype its field holds without loss (ints into a float field, not floats into
        an int one).
      axis: the slot axis, counted from the front (leading batch axes allowed before it).

    Returns:
      The pytree with the rows at ``slots(size, m, C)``, cast to each field's dtype.
    """
    m = _check_rows(fields, rows, axis)
    capacity = jax.tree.leaves(fields)[0].shape[axis]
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
    capacity = _checks.count("capacity", capacity)
    return jnp.arange(capacity) < _size(size)
