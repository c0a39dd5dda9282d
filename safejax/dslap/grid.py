"""The multi-grid of dSLAP (dissertation Sec. 4.3.2) and box queries on boolean grids.

States are scaled (spec ch4 §6 A2): ``s = (x_q1 / 100, x_q2 / 100, x_r / pi)`` in
``[0, 1]^2 x [-1, 1)``. Level p has spacing ``h_p = 2^-p`` in every scaled coordinate, so the
position axes have ``2^p + 1`` points (both borders included) and the periodic heading axis
``2^(p+1)`` points. The forward-reachable set of a cell is a box ``[c - R, c + R]``; its grid
points are the index box ``lo..hi`` with ``lo = ceil((c - R - origin) / h - tol)`` and
``hi = floor((c + R - origin) / h + tol)`` (outward rounding, conservative; spec §2.3).

Set operations never materialise edge lists: "does the box of (x, u) contain an unsafe cell" is
an 8-corner inclusion-exclusion lookup in a summed-area table of the unsafe mask, padded by
wrapping on the heading axis and by a constant (``exit_value``: outside the domain counts as
unsafe, spec §6 A7) on the position axes.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from safejax import _checks

__all__ = [
    "Grid",
    "make_grid",
    "axes",
    "points",
    "box_bounds",
    "box_exits",
    "summed_area",
    "box_count",
    "width_range",
    "box_reduce",
    "BoxIndex",
    "components",
    "box_index",
    "box_tables",
    "box_lookup",
]


class Grid(NamedTuple):
    """Static description of one grid level (hashable).

    Attributes:
      p: level; h = 2^-p.
      shape: (N1, N2, N3) = (2^p + 1, 2^p + 1, 2^(p+1)).
      origin: scaled coordinates of index (0, 0, 0): (0, 0, -1).
      periodic: which axes wrap: (False, False, True).
    """

    p: int
    shape: tuple
    origin: tuple = (0.0, 0.0, -1.0)
    periodic: tuple = (False, False, True)

    @property
    def h(self) -> float:
        return 2.0**-self.p


def make_grid(p: int) -> Grid:
    """Ch. 4, Sec. 4.3.2: the level-p grid of the scaled state space (p >= 1)."""
    p = _checks.count("p", p)
    n = 2**p
    return Grid(p=p, shape=(n + 1, n + 1, 2 * n))


def axes(grid: Grid, dtype=None):
    """The scaled coordinates of the grid points along each axis: three 1-D arrays (N_d,)."""
    return tuple(o + grid.h * jnp.arange(n, dtype=dtype) for o, n in zip(grid.origin, grid.shape))


def points(grid: Grid):
    """Scaled states of every cell, shape ``grid.shape + (3,)``."""
    return jnp.stack(jnp.meshgrid(*axes(grid), indexing="ij"), axis=-1)


def box_bounds(grid: Grid, centre, radius, tol: float = 1e-9):
    """Index boxes ``lo, hi`` (..., 3) int32 of the grid points in ``[centre - R, centre + R]``.

    Position bounds may fall outside ``0..N-1`` (the box leaves the domain); the heading bounds
    are left unwrapped (``box_count`` wraps them). ``centre`` given as three per-axis arrays
    (``components``) gives ``lo, hi`` as three per-axis arrays of the same shapes.
    """
    if isinstance(centre, (tuple, list)):
        parts = components(centre)
        lo = tuple(
            jnp.ceil((c - radius[d] - grid.origin[d]) / grid.h - tol).astype(jnp.int32)
            for d, c in enumerate(parts)
        )
        hi = tuple(
            jnp.floor((c + radius[d] - grid.origin[d]) / grid.h + tol).astype(jnp.int32)
            for d, c in enumerate(parts)
        )
        return lo, hi
    o = jnp.asarray(grid.origin)
    lo = jnp.ceil((centre - radius - o) / grid.h - tol).astype(jnp.int32)
    hi = jnp.floor((centre + radius - o) / grid.h + tol).astype(jnp.int32)
    return lo, hi


def box_exits(grid: Grid, centre, radius, tol: float = 1e-9):
    """(...) bool: the continuous box ``[centre - R, centre + R]`` leaves the domain on a
    position axis (spec §6 A7, by position, not by grid point).

    The index box of ``box_bounds`` rounds to grid points, so a box ending between the border
    point and the first point outside keeps its last index inside the grid and would never meet
    the exit padding; ``box_index(..., exits=)`` carries this flag to the lookups.
    """
    parts = components(centre)
    r = jnp.asarray(radius)
    out = jnp.zeros((), bool)
    for d, c in enumerate(parts):
        if grid.periodic[d]:
            continue
        rd = r[d] if r.ndim <= 1 else r[..., d]
        low = (c - rd - grid.origin[d]) / grid.h < -tol
        high = (c + rd - grid.origin[d]) / grid.h > grid.shape[d] - 1 + tol
        out = out | low | high
    return out


def summed_area(mask, pad, exit_value: bool = True):
    """Summed-area table of a boolean grid, padded for box queries.

    Args:
      mask: (N1, N2, N3) bool.
      pad: (P1, P2, P3) cells of padding per axis: constant ``exit_value`` on the two position
        axes, wrap-around on the heading axis.
      exit_value: whether cells outside the domain count (True: leaving X is unsafe).

    Returns:
      int32 table ``S`` of shape ``(N1 + 2 P1 + 1, N2 + 2 P2 + 1, N3 + 2 P3 + 1)`` with
      ``S[i, j, k] = sum(padded[:i, :j, :k])``.
    """
    m = mask.astype(jnp.int32)
    P1, P2, P3 = (int(x) for x in pad)
    m = jnp.pad(m, ((0, 0), (0, 0), (P3, P3)), mode="wrap")
    m = jnp.pad(m, ((P1, P1), (P2, P2), (0, 0)), constant_values=int(bool(exit_value)))
    S = m.cumsum(0).cumsum(1).cumsum(2)
    return jnp.pad(S, ((1, 0), (1, 0), (1, 0)))


def box_count(table, pad, shape, lo, hi):
    """Number of set cells in the index boxes ``lo..hi`` (..., 3) (inclusive) of the padded grid.

    Boxes wider than the padding are clipped to it (a position box reaching further than ``P``
    cells outside the domain is clipped to the padding, which only matters for ``exit_value``);
    a heading box spanning a full turn or more is treated as the full circle.
    """
    P = jnp.asarray([int(x) for x in pad])
    N = jnp.asarray(shape)
    lo, hi = jnp.asarray(lo, jnp.int32), jnp.asarray(hi, jnp.int32)
    full = (hi[..., 2] - lo[..., 2] + 1) >= N[2]
    lo = lo.at[..., 2].set(jnp.where(full, 0, lo[..., 2]))
    hi = hi.at[..., 2].set(jnp.where(full, N[2] - 1, hi[..., 2]))
    # shift the heading box so that lo lies in [0, N3): the padding then covers hi
    shift = jnp.floor_divide(lo[..., 2], N[2]) * N[2]
    lo = lo.at[..., 2].add(-shift)
    hi = hi.at[..., 2].add(-shift)
    a = jnp.clip(lo + P, 0, N + 2 * P - 1)
    b = jnp.clip(hi + P, -1, N + 2 * P - 1) + 1
    empty = jnp.any(b <= a, axis=-1)
    i0, j0, k0 = a[..., 0], a[..., 1], a[..., 2]
    i1, j1, k1 = b[..., 0], b[..., 1], b[..., 2]
    S = table
    total = (
        S[i1, j1, k1]
        - S[i0, j1, k1]
        - S[i1, j0, k1]
        - S[i1, j1, k0]
        + S[i0, j0, k1]
        + S[i0, j1, k0]
        + S[i1, j0, k0]
        - S[i0, j0, k0]
    )
    return jnp.where(empty, 0, total)


def width_range(lo, hi):
    """Static per-axis ``(min, max)`` of the box widths ``hi - lo + 1`` of concrete boxes."""
    w = np.asarray(hi) - np.asarray(lo) + 1
    w = w.reshape(-1, w.shape[-1])
    return tuple((max(1, int(a)), max(1, int(b))) for a, b in zip(w.min(0), w.max(0)))


class BoxIndex(NamedTuple):
    """Precomputed lookups of index boxes in the stacked sliding-reduction tables of
    ``box_tables`` (``box_index``): ``flat`` (...) int32 positions in the flattened tables,
    ``empty`` (...) bool for boxes with no cell and ``exits`` (...) bool (or None) for boxes whose
    continuous extent leaves the domain (``box_exits``; their lookups include the outside
    ``fill``). Computing it once lets a fixed point or a dynamic program reduce many value grids
    over the same boxes with one 1-D gather each."""

    flat: jax.Array
    empty: jax.Array
    exits: jax.Array | None = None


def _widths(g: Grid, widths):
    (a1, b1), (a2, b2), (a3, b3) = ((int(a), int(b)) for a, b in widths)
    if b3 >= g.shape[2]:
        raise ValueError(
            f"widths: heading boxes must be narrower than {g.shape[2]} cells, got {b3}"
        )
    return (a1, b1), (a2, b2), (a3, b3)


def components(x):
    """The three per-axis components of ``x``: a (..., 3) array or a sequence of three arrays
    (broadcastable against each other, e.g. a heading bound that depends on fewer axes)."""
    if isinstance(x, (tuple, list)):
        if len(x) != 3:
            raise ValueError(f"expected 3 per-axis components, got {len(x)}")
        return tuple(x)
    return tuple(x[..., d] for d in range(3))


def box_index(g: Grid, lo, hi, *, pad, widths, exits=None) -> BoxIndex:
    """Ch. 4, Sec. 4.3.2: ``BoxIndex`` of boxes ``lo..hi`` for ``box_tables(g, ..., pad, widths)``.

    ``lo``, ``hi``: (..., 3) int arrays or three broadcastable per-axis arrays
    (``components``)."""
    N1, N2, N3 = g.shape
    (a1, b1), (a2, b2), (a3, b3) = _widths(g, widths)
    P1, P2 = int(pad[0]), int(pad[1])
    lo, hi = components(lo), components(hi)
    w = [h_ - l_ + 1 for l_, h_ in zip(lo, hi)]
    i1 = jnp.clip(w[0] - a1, 0, b1 - a1)
    i2 = jnp.clip(w[1] - a2, 0, b2 - a2)
    i3 = jnp.clip(w[2] - a3, 0, b3 - a3)
    t = (i1 * (b2 - a2 + 1) + i2) * (b3 - a3 + 1) + i3
    M1, M2, M3 = N1 + 2 * P1, N2 + 2 * P2, N3 + b3
    x1 = jnp.clip(lo[0] + P1, 0, M1 - 1)
    x2 = jnp.clip(lo[1] + P2, 0, M2 - 1)
    x3 = jnp.mod(lo[2], N3)
    flat = ((t * M1 + x1) * M2 + x2) * M3 + x3
    empty = (w[0] <= 0) | (w[1] <= 0) | (w[2] <= 0)
    shape = jnp.broadcast_shapes(*(jnp.shape(a) for a in lo + hi))
    if exits is not None:
        exits = jnp.broadcast_to(jnp.asarray(exits, bool), shape)
    flat = jnp.broadcast_to(flat, shape).astype(jnp.int32)
    return BoxIndex(flat, jnp.broadcast_to(empty, shape), exits)


def _identity(values, op):
    if jnp.issubdtype(values.dtype, jnp.floating):
        return jnp.asarray(-jnp.inf if op is jax.lax.max else jnp.inf, values.dtype)
    info = jnp.iinfo(values.dtype)
    return jnp.asarray(info.min if op is jax.lax.max else info.max, values.dtype)


def box_tables(g: Grid, values, *, pad, widths, fill, op):
    """Sliding ``op``-reductions of ``values`` (N1, N2, N3) for every static width triple,
    stacked and flattened (the table ``box_index`` points into; see ``box_reduce``)."""
    (a1, b1), (a2, b2), (a3, b3) = _widths(g, widths)
    P1, P2 = int(pad[0]), int(pad[1])
    ident = _identity(values, op)
    v = jnp.concatenate([values, values[:, :, :b3]], axis=2)
    v = jnp.pad(v, ((P1, P1), (P2, P2), (0, 0)), constant_values=jnp.asarray(fill, v.dtype))

    def slide(x, axis, w):
        win = [1, 1, 1]
        win[axis] = w
        padding = [(0, 0)] * 3
        padding[axis] = (0, w - 1)
        return jax.lax.reduce_window(x, ident, op, tuple(win), (1, 1, 1), padding)

    tables = []
    for w1 in range(a1, b1 + 1):
        t1 = slide(v, 0, w1)
        for w2 in range(a2, b2 + 1):
            t2 = slide(t1, 1, w2)
            for w3 in range(a3, b3 + 1):
                tables.append(slide(t2, 2, w3))
    return jnp.stack(tables).reshape(-1)


def box_lookup(tables, index: BoxIndex, op, fill=None):
    """Reduced values of the boxes of ``index`` in ``tables`` (``box_tables`` with the same
    ``op``; empty boxes give the identity of ``op``). With ``fill`` (the tables' outside value),
    boxes flagged in ``index.exits`` also reduce it in."""
    out = tables.at[index.flat].get(mode="promise_in_bounds")
    out = jnp.where(index.empty, _identity(tables, op), out)
    if fill is not None and index.exits is not None:
        out = jnp.where(index.exits, op(out, jnp.asarray(fill, out.dtype)), out)
    return out


def box_reduce(g: Grid, values, lo, hi, *, pad, widths, fill, op):
    """Ch. 4, Sec. 4.3.2: reduce ``values`` over index boxes: ``op`` (``jax.lax.max`` /
    ``jax.lax.min``) of the cells in ``lo..hi`` (..., 3) (inclusive), cells outside the domain
    worth ``fill``, heading wrapped.

    The widths of every box per axis must lie in the static ranges ``widths`` (three
    ``(min, max)`` pairs, e.g. ``width_range``): for each width triple the sliding reduction of
    the padded grid is one separable ``lax.reduce_window`` pass per axis, and a box is then a
    single lookup in the table of its widths at its lower corner (empty boxes give the
    identity of ``op``). Reducing several value grids over the same boxes: compute
    ``box_index`` once and call ``box_lookup(box_tables(...), index, op)`` per grid.

    Args:
      g: grid level.
      values: (N1, N2, N3) grid values.
      lo, hi: (..., 3) int index boxes; position bounds may reach ``pad`` cells outside.
      pad: (P1, P2, P3) position padding (P3 unused: the heading wraps).
      widths: ((a1, b1), (a2, b2), (a3, b3)) static width ranges, ``b3 < N3``.
      fill: value of the cells outside the domain.
      op: ``jax.lax.max`` or ``jax.lax.min``.

    Returns:
      (...,) reduced values.
    """
    index = box_index(g, lo, hi, pad=pad, widths=widths)
    tables = box_tables(g, values, pad=pad, widths=widths, fill=fill, op=op)
    return box_lookup(tables, index, op)
