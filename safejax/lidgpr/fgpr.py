"""Fused GPR (fGPR), Algorithm 4 of the dissertation (Sec. 3.3.3, derivation Sec. 3.4.1).

For one agent ``i``: the qualified aggregation points (line 2)

    Zagg^i(t) = {z_a in Z_agg : var_hat(z_a) < var(z_a)  and  var_ave(z_a) < var(z_a)},

and for every test point ``z*`` its nearest qualified point ``z_a`` (line 7; first index among
ties), the cross-covariance surrogate and the Kalman-like correction (lines 8-12)

    g = min{var(z*), var(z_a)} w / k(z*, z*),      v = g k(z*, z_a) / var(z_a),
    mu~  = mu(z*)  + v (mu_hat(z_a) - mu(z_a)),
    var~ = var(z*) + v^2 (var_hat(z_a) - var(z_a)),

with the fusion weight ``w`` (choices A2): ``"theory"`` ``max{0, c - psi_i}`` as printed,
``"gated_unit"`` ``1[c > psi_i]``, ``"unit"`` 1. If ``Zagg^i(t)`` is empty the aGPR output is
returned unchanged (lines 3-4). The strict comparisons of line 2 are taken beyond a rounding
margin (:func:`qualify_tol`).

The fused variance is evaluated in the factored form of identity (3.14),
``var~ = var(z*) (1 - r) + v^2 var_hat(z_a)`` with ``r = (w u)^2 (m / var(z_a)) (m / var(z*))``,
``u = k(z*, z_a) / k(z*, z*)`` and ``m = min{var(z*), var(z_a)}``: every factor of ``r`` is in
[0, 1] in floating point too, so ``0 < var~ <= var(z*)`` holds in float32 for every weight.
The nearest qualified point is found without a ``(S, M)`` masked argmin or gather: a running
minimum, over the qualified points, of their precomputed rank in every test point's distance
order (``Params.rank_AS``), then one lookup in the order (``Params.order_SA``).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from safejax.lidgpr.constants import Params, kappa_d2

__all__ = [
    "FUSION_WEIGHTS",
    "FusedOutput",
    "weight",
    "qualify_tol",
    "qualified",
    "nearest_qualified",
    "fuse",
]

FUSION_WEIGHTS = ("theory", "gated_unit", "unit")


class FusedOutput(NamedTuple):
    """Output of fGPR for one agent (add a leading agent axis when vmapped).

    Attributes:
      mu: ``(S,)`` fused mean.
      var: ``(S,)`` fused (latent) variance.
      qualified: ``(M,)`` bool membership of ``Zagg^i(t)``.
      nearest: ``(S,)`` int32 index into Z_agg of ``z_a`` (-1 when ``Zagg^i(t)`` is empty).
      v: ``(S,)`` the correction gain ``v^i_{z*}(t)`` (0 when nothing is fused).
    """

    mu: jax.Array
    var: jax.Array
    qualified: jax.Array
    nearest: jax.Array
    v: jax.Array


def weight(kind: str, c, psi):
    """Ch. 3, Alg. 4: fusion weight ``w`` in [0, 1] replacing ``max{0, c - psi_i}`` (choices A2)."""
    if kind == "theory":
        return jnp.maximum(0.0, c - psi)
    if kind == "gated_unit":
        return (c > psi).astype(jnp.result_type(c, psi))
    if kind == "unit":
        return jnp.ones_like(jnp.asarray(psi))
    raise ValueError(f"fusion_weight: expected one of {FUSION_WEIGHTS}, got {kind!r}")


def qualify_tol(variance, dtype):
    """Rounding margin of the strict comparisons of line 2: ``16 eps(dtype) variance`` (the
    signal variance sigma_f^2).

    At ``t = 1`` the dGPR estimates equal the agent's own values in exact arithmetic
    (``X(1) = R(1)``), so ``var_hat < var`` would otherwise be decided by rounding.
    """
    return 16.0 * float(jnp.finfo(dtype).eps) * variance


def qualified(var_agg, var_hat, var_ave, tol=0.0):
    """Line 2: ``(M,)`` bool, ``var_hat < var_agg`` and ``var_ave < var_agg`` (beyond ``tol``)."""
    return (var_hat < var_agg - tol) & (var_ave < var_agg - tol)


def nearest_qualified(mask, params: Params):
    """Index into Z_agg of the nearest qualified point of every test point (line 7).

    The first qualified entry of each test point's distance order is the minimum of the ranks
    ``rank_AS[m, s]`` over qualified ``m``: an O(S M) loop of elementwise minima over ``m`` (no
    ``(S, M)`` gather or masked argmin is materialised). Equal to a first-index masked argmin of
    the distances ``D2_SA``.

    Args:
      mask: ``(M,)`` bool qualified set.
      params: the problem (``order_SA``, ``rank_AS``).

    Returns:
      ``(S,)`` int32, -1 when ``mask`` is empty.
    """
    rank = params.rank_AS
    M = rank.shape[0]
    big = jnp.asarray(M, rank.dtype)

    def body(m, best):
        return jnp.minimum(best, jnp.where(mask[m], rank[m], big))

    # first iteration peeled: the carry then has the type of ``mask`` (also inside shard_map)
    best = jax.lax.fori_loop(1, M, body, jnp.where(mask[0], rank[0], big), unroll=8)
    pos = jnp.minimum(best.astype(jnp.int32), M - 1)
    a = jnp.take_along_axis(params.order_SA, pos[:, None], axis=1)[:, 0]
    return jnp.where(best < M, a, -1).astype(jnp.int32)


def _ratio(m, x):
    """``m / x`` for ``0 <= m <= x``, taken as 1 when ``x = 0`` (no nan from a zero variance)."""
    pos = x > 0
    return jnp.where(pos, m / jnp.where(pos, x, 1.0), 1.0)


def fuse(mu, var, mu_hat, var_hat, var_ave, w, params: Params) -> FusedOutput:
    """Ch. 3, Alg. 4: fused GPR for one agent.

    Args:
      mu: ``(S,)`` aGPR mean on Z*.
      var: ``(S,)`` aGPR variance on Z*.
      mu_hat: ``(M,)`` dGPR mean on Z_agg.
      var_hat: ``(M,)`` dGPR variance on Z_agg.
      var_ave: ``(M,)`` dGPR average variance on Z_agg.
      w: ``()`` fusion weight in [0, 1] (see :func:`weight`).
      params: the problem (distance tables, kernel).

    Returns:
      :class:`FusedOutput`.
    """
    var_a_all = var[params.agg_idx]
    mu_a_all = mu[params.agg_idx]
    mask = qualified(var_a_all, var_hat, var_ave, qualify_tol(params.kernel.variance, var.dtype))
    a = nearest_qualified(mask, params)
    any_q = a >= 0
    a0 = jnp.maximum(a, 0)
    d2 = jnp.take_along_axis(params.D2_SA, a0[:, None], axis=1)[:, 0]
    u = kappa_d2(params, d2) / params.kernel.variance  # k(z*, z_a) / k(z*, z*)
    var_a = var_a_all[a0]
    vmin = jnp.minimum(var, var_a)
    wu = jnp.where(any_q, w * u, 0.0)
    v = wu * _ratio(vmin, var_a)
    r = (wu * wu) * _ratio(vmin, var_a) * _ratio(vmin, var)
    mu_f = mu + v * (mu_hat[a0] - mu_a_all[a0])
    var_f = jnp.minimum(var * (1.0 - r) + (v * v) * var_hat[a0], var)
    return FusedOutput(mu=mu_f, var=var_f, qualified=mask, nearest=a.astype(jnp.int32), v=v)
