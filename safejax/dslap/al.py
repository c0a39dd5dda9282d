"""Active learning (Algorithm 9, the MPC (4.3) of the dissertation) as an exact dynamic program.

Within an iteration ``w = e^{-psi k}``, ``U_k``, the FR boxes and the reward ``r = -sigma`` are
frozen, so (4.3) — minimise ``(1 - w) rho(x(t + phi eps), X_G) + w sum_tau r(x(tau), u(tau))``
over controls ``u(tau) in U_k(x(tau))`` and optimistic successors ``x(tau + eps) in FR_k`` — is
the backward recursion (spec ch4 §2.7)

    V_phi(x) = (1 - w) rho(x, X_G) + w min_{u in U_k(x)} r(x, u),
    V_j(x)   = min_{u in U_k(x)} [ w r(x, u) + min_{y in FR_k(x, u)} V_{j+1}(y) ],

and the policy table is the argmin of the j = 0 bracket (first control on ties). Cells without
controls (unsafe) carry +inf. The inner ``min over the box`` is one lookup per box in the
sliding-minimum tables of V (``grid.box_reduce``: +inf outside the domain, heading wrapped).
"""

from __future__ import annotations

import functools
import itertools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from safejax.dslap import grid as _grid

__all__ = [
    "goal_distance_inf",
    "box_min",
    "al_dynamic_program",
    "interpolate",
    "Corners",
    "interpolation_weights",
    "interpolate_with",
    "al_nominal_program",
    "nearest_safe",
]


def goal_distance_inf(q, goal, radius):
    """``rho_inf(q, X_G)`` to the disk ``{||p - goal||_2 <= radius}`` (spec §2.7), q (..., 2)."""
    d = jnp.abs(jnp.asarray(q) - jnp.asarray(goal))
    a, b = jnp.max(d, axis=-1), jnp.min(d, axis=-1)
    inside = a**2 + b**2 <= radius**2
    edge = a - radius >= b
    corner = ((a + b) - jnp.sqrt(jnp.maximum(2 * radius**2 - (a - b) ** 2, 0.0))) / 2
    return jnp.where(inside, 0.0, jnp.where(edge, a - radius, corner))


def box_min(g: _grid.Grid, V, lo, hi, *, widths, pad):
    """``min_{y in box(lo, hi)} V(y)`` for index boxes (..., 3) with widths in the static
    ranges ``widths`` (``grid.box_reduce``); cells outside the domain count as +inf."""
    return _grid.box_reduce(g, V, lo, hi, pad=pad, widths=widths, fill=jnp.inf, op=jax.lax.min)


def _recursion(rho_goal, reward, ok, w, phi, successor_value):
    """The backward recursion of (4.3); ``successor_value(V)`` gives (N1, N2, N3, U)."""
    inf = jnp.asarray(jnp.inf, rho_goal.dtype)
    r = jnp.where(ok, w * reward, inf)
    V = (1 - w) * rho_goal + jnp.min(r, axis=-1)
    q = r
    for _ in range(phi):
        q = jnp.where(ok, r + successor_value(V), inf)
        V = jnp.min(q, axis=-1)
    any_ok = jnp.any(ok, axis=-1)
    policy = jnp.where(any_ok, jnp.argmin(q, axis=-1), -1).astype(jnp.int32)
    return jnp.where(any_ok, V, inf), policy


@functools.partial(jax.jit, static_argnames=("g", "phi", "widths", "pad"))
def al_dynamic_program(g: _grid.Grid, rho_goal, reward, ok, lo, hi, w, *, phi: int, widths, pad):
    """Ch. 4, eq. (4.3): value and policy with optimistic successors (the thesis's reading).

    Args:
      g: grid level (static).
      rho_goal: (N1, N2, N3) distance of every cell to the goal set.
      reward: (N1, N2, N3, U) ``r_k(x, u)`` (``-sigma_k`` in the simulations).
      ok: (N1, N2, N3, U) bool, ``U_k(x)``.
      lo, hi: (N1, N2, N3, U, 3) FR index boxes.
      w: the exploration weight ``e^{-psi k}``.
      phi: MPC horizon (static, >= 1).
      widths: static per-axis (min, max) of the box widths (``grid.width_range``).
      pad: static position padding, at least the boxes' reach outside the grid.

    Returns:
      ``(V0 (N1, N2, N3), policy (N1, N2, N3) int32)``; +inf / -1 where ``U_k(x)`` is empty.
    """
    index = _grid.box_index(g, lo, hi, pad=pad, widths=widths)

    def successor_value(V):
        tables = _grid.box_tables(g, V, pad=pad, widths=widths, fill=jnp.inf, op=jax.lax.min)
        return _grid.box_lookup(tables, index, jax.lax.min)

    return _recursion(rho_goal, reward, ok, w, phi, successor_value)


class Corners(NamedTuple):
    """Trilinear interpolation data of query points (``interpolation_weights``), per axis:
    ``i0`` the lower grid index (int32) and ``t`` the fraction towards the next one, three
    arrays each, broadcastable to the points' shape (an axis that depends on fewer of the
    points' axes stays small)."""

    i0: tuple
    t: tuple


def interpolation_weights(g: _grid.Grid, c) -> Corners:
    """``Corners`` of scaled points c, (..., 3) or three broadcastable per-axis arrays
    (``grid.components``)."""
    c = _grid.components(c)
    u = [(c[d] - g.origin[d]) / g.h for d in range(3)]
    i0 = [jnp.floor(a) for a in u]
    t = tuple(a - b for a, b in zip(u, i0))
    return Corners(tuple(a.astype(jnp.int32) for a in i0), t)


def interpolate_with(g: _grid.Grid, V, corners: Corners):
    """Trilinear interpolation of V (N1, N2, N3) at the points of ``corners`` (positions
    clipped to the domain, heading periodic; the 8 corners summed in a fixed order)."""
    N = g.shape
    flat_v = V.reshape(-1)
    out = 0.0
    for corner in itertools.product((0, 1), repeat=3):
        idx = [corners.i0[d] + corner[d] for d in range(3)]
        wgt = 1.0
        for d in range(3):
            wgt = wgt * (corners.t[d] if corner[d] else 1 - corners.t[d])
        i, j, k = (
            jnp.clip(idx[0], 0, N[0] - 1),
            jnp.clip(idx[1], 0, N[1] - 1),
            jnp.mod(idx[2], N[2]),
        )
        v = flat_v.at[(i * N[1] + j) * N[2] + k].get(mode="promise_in_bounds")
        out = out + jnp.where(wgt > 0, wgt * v, 0.0)
    return out


def interpolate(g: _grid.Grid, V, c):
    """Trilinear interpolation of grid values V (N1, N2, N3) at scaled points c (..., 3)
    (positions clipped to the domain, heading periodic)."""
    return interpolate_with(g, V, interpolation_weights(g, c))


@functools.partial(jax.jit, static_argnames=("g", "phi"))
def al_nominal_program(g: _grid.Grid, rho_goal, reward, ok, centres, w, *, phi: int):
    """Ch. 4, eq. (4.3) with the nominal successor: the value at the FR box centre (interpolated).

    The box of a control in ``U_k(x)`` lies in X_safe (Lemma 4.4.7) and is at least one cell
    wide around its centre, so the interpolation only reads safe cells. ``centres``: the
    (N1, N2, N3, U, 3) box centres (scaled) or their ``interpolation_weights`` (``Corners``,
    computed once by a caller that reuses them); the other arguments as in
    ``al_dynamic_program``.
    """
    corners = centres if isinstance(centres, Corners) else interpolation_weights(g, centres)
    return _recursion(rho_goal, reward, ok, w, phi, lambda V: interpolate_with(g, V, corners))


def nearest_safe(g: _grid.Grid, safe, s):
    """Execute's ``Nearest(x, X_safe)``: the safe cell of least infinity-norm distance to the
    scaled state ``s`` (3,) (heading distance wrapped; first cell in index order on ties).

    Returns:
      ``(index (3,) int32, distance)``; distance +inf when no cell is safe.
    """
    s = jnp.asarray(s)
    # the infinity norm is a max of per-axis distances: three 1-D arrays, no (..., 3) grid
    d = [jnp.abs(x - s[a]) for a, x in enumerate(_grid.axes(g))]
    period = g.shape[2] * g.h
    d[2] = jnp.minimum(d[2], period - d[2])
    box = jnp.maximum(jnp.maximum(d[0][:, None, None], d[1][None, :, None]), d[2][None, None, :])
    dist = jnp.where(safe, box, jnp.inf)
    flat = jnp.argmin(dist)
    return jnp.stack(jnp.unravel_index(flat, g.shape)).astype(jnp.int32), dist.reshape(-1)[flat]
