"""Polyline paths parameterised by arc length (seed 2: a path tau : [0, L] -> X).

A path is a (P, d) array of vertices, optionally with a (P,) bool mask so that paths with
different numbers of vertices share one padded shape (valid vertices first). Everything here is
pure jnp and vmaps over paths.
"""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["arc_lengths", "length", "points_at", "uniform", "segment"]


def _mask(path, mask):
    return jnp.ones(path.shape[:1], bool) if mask is None else mask


def arc_lengths(path, mask=None):
    """(P,) cumulative arc length at each vertex (0 at the first; padding repeats the total)."""
    m = _mask(path, mask)
    seg = jnp.linalg.norm(jnp.diff(path, axis=0), axis=-1) * m[1:]
    return jnp.concatenate([jnp.zeros((1,), path.dtype), jnp.cumsum(seg)])


def length(path, mask=None):
    """Total arc length L of the (masked) polyline."""
    return arc_lengths(path, mask)[-1]


def points_at(path, s, mask=None):
    """Points (k, d) at arc-length positions ``s`` (k,) of the polyline (s clipped to [0, L])."""
    cum = arc_lengths(path, mask)
    m = _mask(path, mask)
    n_valid = jnp.sum(m)
    s = jnp.clip(s, 0.0, cum[-1])
    # segment i joins vertices i and i + 1; only valid segments are searched
    last = jnp.maximum(n_valid - 2, 0)
    i = jnp.clip(jnp.searchsorted(cum, s, side="right") - 1, 0, last)
    seg_len = cum[i + 1] - cum[i]
    frac = jnp.where(seg_len > 0, (s - cum[i]) / jnp.where(seg_len > 0, seg_len, 1.0), 0.0)
    return path[i] + frac[:, None] * (path[i + 1] - path[i])


def uniform(path, num: int, mask=None):
    """``num`` points equally spaced in arc length, end points included.

    Returns:
      ``(s (num,), points (num, d))``.
    """
    s = jnp.linspace(0.0, 1.0, num, dtype=path.dtype) * length(path, mask)
    return s, points_at(path, s, mask)


def segment(a, b):
    """The straight path from ``a`` (d,) to ``b`` (d,) as a (2, d) polyline."""
    return jnp.stack([jnp.asarray(a), jnp.asarray(b)])
