"""Forward-reachability boxes (Discrete, Sec. 4.3.2) and the OCA / UnsafeUpdate fixed point
(Algorithms 6 and 7 of the dissertation) on boolean grids.

For every cell x and control u the one-step forward-reachable set is the box
``FR(x, u) = [c - R, c + R]`` with ``c = x + eps (f(x, u) + mu(x, u))`` (Discrete, spec §2.3).
Algorithm 6 (OCA) seeds the unsafe set with the cells closer than ``m eps + h`` to an obstacle;
Algorithm 7 (UnsafeUpdate) then removes from ``U(x)`` every control whose box meets an unsafe
cell and declares x unsafe when no control is left, until nothing changes. The result is the
least fixed point (Lemma 4.4.15)

    W = S  union  { x : for all u, FR(x, u) meets W },     U(x) = { u : FR(x, u) misses W },

which is order independent, so it is computed here as one ``lax.while_loop`` of whole-grid
passes, each pass one box lookup per (cell, control) (``grid.box_reduce``); no edge
list is ever built. The number of passes is the number of BFS layers of Lemma 4.4.15.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from safejax.dslap import grid as _grid
from safejax.fixpoint import unsafe_fixed_point

__all__ = [
    "SafeSet",
    "fr_radius",
    "oca_margin",
    "ica_radius",
    "fr_boxes",
    "obstacle_seed",
    "ica_seed",
    "oca_unsafe_update",
]


class SafeSet(NamedTuple):
    """Outcome of OCA + UnsafeUpdate.

    Attributes:
      unsafe: (N1, N2, N3) bool, the least fixed point W.
      ok: (N1, N2, N3, U) bool, the remaining controls U(x) (all False on unsafe cells).
      layers: number of passes until nothing changed.
      converged: bool, the fixed point was reached (the pass cap, one more than the number of
        cells, never binds: every pass but the last adds a cell).
    """

    unsafe: jax.Array
    ok: jax.Array
    layers: jax.Array
    converged: jax.Array


def fr_boxes(g: _grid.Grid, centre_fn, controls, radius, tol: float = 1e-9):
    """Ch. 4, Sec. 4.3.2: index boxes of FR(x, u) for every cell and control.

    Args:
      g: the grid level.
      centre_fn: ``(s (3,), u) -> c (3,)``, the box centre ``s + eps (f(s, u) + mu(s, u))`` in
        scaled coordinates (heading not wrapped: the box queries wrap).
      controls: (U,) control values.
      radius: (3,) half widths R (or broadcastable to (N1, N2, N3, U, 3)).

    Returns:
      ``lo, hi`` int32 of shape (N1, N2, N3, U, 3).
    """
    s = _grid.points(g)
    c = jax.vmap(lambda u: jax.vmap(jax.vmap(jax.vmap(lambda p: centre_fn(p, u))))(s))(
        jnp.asarray(controls)
    )
    c = jnp.moveaxis(c, 0, 3)  # (N1, N2, N3, U, 3)
    return _grid.box_bounds(g, c, radius, tol)


def fr_radius(h, eps, gamma, sigma_bar, m, Lam):
    """Ch. 4, Sec. 4.3.2: per-dimension FR half widths ``R_d = eps gamma sigma_bar_d + alpha_d + h``
    (spec §6 A1).

    ``alpha_d = 2 h + 2 eps h sum_e Lam_de + eps^2 sum_e Lam_de m_e`` bounds the flow's deviation
    over ``eps`` (Lipschitz constants ``Lam`` (3, 3), rate bounds ``m`` (3,), scaled units);
    ``sigma_bar`` (3,) is the GP's sup predictive std per dimension (0 where nothing is learned).
    With equal rates this is the isotropic radius of Discrete (Sec. 4.3.2).
    """
    Lam, m = jnp.asarray(Lam), jnp.asarray(m)
    alpha = 2 * h + 2 * eps * h * jnp.sum(Lam, axis=1) + eps**2 * Lam @ m
    return eps * gamma * jnp.asarray(sigma_bar) + alpha + h


def oca_margin(h, eps, m_q):
    """Alg. 6 obstacle margin ``m eps + h`` (position rate bound ``m_q``)."""
    return m_q * eps + h


def ica_radius(h, eps, xi, m_q, zeta):
    """Ch. 4, Alg. 8: broadcast radius ``beta_1 = 2 xi m + 2 zeta + m eps + 2 h`` (reach over two
    iterations of length ``xi`` plus the robot radii and the grid margin)."""
    return 2 * xi * m_q + 2 * zeta + m_q * eps + 2 * h


def _positions(g: _grid.Grid):
    return _grid.points(g)[..., :2]


def obstacle_seed(g: _grid.Grid, rect_lo, rect_hi, margin):
    """Ch. 4, Alg. 6 line 3: cells with ``rho_inf(x_q, X_O) <= m eps + h`` (every heading).

    ``X_O`` is the axis-aligned rectangle ``[rect_lo, rect_hi]`` in scaled position coordinates
    (position only), ``rho_inf(q, X_O) = max_d (|q_d - centre_d| - w_d / 2)_+``.
    """
    lo, hi = jnp.asarray(rect_lo), jnp.asarray(rect_hi)
    q = _positions(g)
    gap = jnp.maximum(jnp.abs(q - (lo + hi) / 2) - (hi - lo) / 2, 0.0)
    return jnp.max(gap, axis=-1) <= margin


def ica_seed(g: _grid.Grid, centres, radii, mask):
    """Ch. 4, Alg. 8: seeds, the cells within ``rho_inf <= radius_j`` of the broadcast position of
    an active, higher-priority robot j (``mask`` (n,) selects them; radii
    ``beta_1^j + beta_2^i``)."""
    q = _grid.points(g)[:, :, 0, :2]  # positions only: the seeds hold for every heading
    d = jnp.max(jnp.abs(q[..., None, :] - jnp.asarray(centres)), axis=-1)  # (N1, N2, n)
    hit = jnp.any((d <= jnp.asarray(radii)) & jnp.asarray(mask), axis=-1)
    return jnp.broadcast_to(hit[:, :, None], g.shape)


def oca_unsafe_update(
    g: _grid.Grid,
    lo,
    hi,
    seed,
    *,
    pad,
    exit_value: bool = True,
    start=None,
    widths=None,
    index=None,
) -> SafeSet:
    """Ch. 4, Alg. 6-7: the least unsafe fixed point containing ``seed``.

    Args:
      g: grid level (static).
      lo, hi: (N1, N2, N3, U, 3) FR index boxes (``fr_boxes``).
      seed: (N1, N2, N3) bool initial unsafe cells (obstacle margin of Alg. 6, ICA seeds, ...).
      pad: (P1, P2, P3) position padding, at least the boxes' reach outside the grid (static).
      exit_value: cells outside the domain count as unsafe (spec §6 A7).
      start: optional (N1, N2, N3) bool set to iterate from: the fixed point of a subset of
        the seeds, united with the rest (OCA's W plus the ICA seeds, Alg. 8: the removals of
        ``U(x)`` are cumulative, so continuing from there reaches the same W in fewer passes).
      widths: static per-axis (min, max) box widths (``grid.width_range``); required under
        ``jit``, computed from concrete boxes otherwise.
      index: optional ``grid.BoxIndex`` of the boxes for these ``pad`` and ``widths``
        (``lo``, ``hi`` are then not read and may be None); its ``exits`` (``grid.box_exits``)
        count as meeting the outside.

    Returns:
      ``SafeSet``.
    """
    if widths is None:
        if lo is None or hi is None:
            raise ValueError("widths: required when the boxes come as an index (lo, hi None)")
        widths = _grid.width_range(lo, hi)
    widths = tuple((int(a), int(b)) for a, b in widths)
    start = seed if start is None else seed | start
    pad = tuple(pad)
    if index is None:
        index = _grid.box_index(g, lo, hi, pad=pad, widths=widths)  # once: the boxes are fixed
    return _fixed_point(g, index, seed, start, pad, bool(exit_value), widths)


@functools.partial(jax.jit, static_argnums=(0, 4, 5, 6))
def _fixed_point(g, index, seed, start, pad, exit_value, widths):

    def hits(unsafe):
        m = unsafe.astype(jnp.int8)
        fill = int(exit_value)
        tables = _grid.box_tables(g, m, pad=pad, widths=widths, fill=fill, op=jax.lax.max)
        return _grid.box_lookup(tables, index, jax.lax.max, fill=fill) > 0

    # W <- seed | {cells whose every control's box meets W}: the shared fixed point
    # (safejax.fixpoint, also Algorithm 12's); its last pass gives hits(W) for the control sets
    n_cells = g.shape[0] * g.shape[1] * g.shape[2]
    fp = unsafe_fixed_point(hits, seed, start=start, max_passes=n_cells + 1)
    return SafeSet(fp.unsafe, ~fp.hits & ~fp.unsafe[..., None], fp.passes, fp.converged)
