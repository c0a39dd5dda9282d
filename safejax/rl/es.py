"""Antithetic natural-evolution-strategies gradient of FedGen's oracle (thesis §5.5.1).

Search distribution ``theta ~ N(mu, diag(sigma^2))`` over the policy parameters. The smoothed loss
``F(mu, sigma) = E_{eps ~ N(0, I)}[L(mu + sigma * eps)]`` has the gradients (thesis §5.5.1, the two
displayed NES identities; Wierstra et al. 2014)::

    grad_mu F    = E[L(mu + sigma * eps) eps] / sigma
    grad_sigma F = E[L(mu + sigma * eps) (eps * eps - 1)] / sigma

(elementwise products and divisions). With ``P`` antithetic pairs ``eps_p ~ N(0, I)`` and
``L_p^+- = L(mu +- sigma * eps_p)`` the estimates are::

    g_mu    = (1/P) sum_p eps_p (L_p^+ - L_p^-) / (2 sigma)          (z of Algorithm 10)
    g_sigma = (1/P) sum_p clip((eps_p^2 - 1) (L_p^+ + L_p^-) / (2 sigma), -c, c)

Antithetic pairs cancel any constant in ``L`` exactly in ``g_mu`` (not in ``g_sigma``).
``noise_var = (1/P) sum_j Var_p(eps_p (L_p^+ - L_p^-) / (2 sigma))_j`` (population variance over
the pairs) estimates ``E||g_mu - grad_mu F||^2``, the squared noise level of Assumption 5.3.4,
used by FedGen's ``q_mode="auto"``.

The update of the thesis is plain descent on ``L`` (:func:`es_step`), with the step size ``r/k^rho``
on the GLOBAL iteration clock ``k`` of Algorithm 10; :func:`optimizer` and
:func:`scheduled_update` give the same schedule as an optax transformation.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from safejax import _checks

__all__ = [
    "NESEstimate",
    "SHAPINGS",
    "nes_gradient",
    "surrogate_cost",
    "es_step",
    "optimizer",
    "scheduled_update",
]

SHAPINGS = ("none", "centered_ranks", "z_score")


class NESEstimate(NamedTuple):
    """Result of :func:`nes_gradient` (P = n_pairs, n = parameter dimension)."""

    g_mu: jax.Array  # (n,) estimate of grad_mu of the loss; zeros when not finite
    g_sigma: jax.Array  # (n,) estimate of grad_sigma of the loss; zeros when not finite
    noise_var: jax.Array  # () estimate of E||g_mu - grad_mu||^2; 0 when not finite
    loss_plus: jax.Array  # (P,) raw losses at mu + sigma * eps_p
    loss_minus: jax.Array  # (P,) raw losses at mu - sigma * eps_p
    finite: jax.Array  # () bool, all 2P losses finite


# ----------------------------------------------------------------------------------------------
# fitness shaping (applied jointly to all 2P losses)


def _centered_ranks(losses):
    """Ranks of the losses mapped linearly to [-0.5, 0.5] (Salimans et al. 2017; ties averaged)."""
    ranks = jax.scipy.stats.rankdata(losses) - 1.0  # 0..N-1, halves on ties
    span = max(losses.shape[0] - 1, 1)
    return (2.0 * ranks - span) / (2.0 * span)  # = ranks/span - 1/2, exactly 0 at the middle rank


def _z_score(losses):
    """(losses - mean) / std, and zeros when all losses are equal."""
    centred = losses - jnp.mean(losses)
    std = jnp.sqrt(jnp.mean(centred**2))
    return jnp.where(std > 0, centred / jnp.where(std > 0, std, 1.0), 0.0)


def _shape(losses, shaping):
    if shaping == "centered_ranks":
        return _centered_ranks(losses).astype(losses.dtype)
    if shaping == "z_score":
        return _z_score(losses)
    return losses


# ----------------------------------------------------------------------------------------------
# estimator


def _check_args(mu, sigma, n_pairs, shaping, sigma_grad_clip):
    mu = _checks.as_array("mu", mu, ndim=1)
    sigma = _checks.as_array("sigma", sigma, ndim=1)
    if sigma.shape != mu.shape:
        raise ValueError(f"sigma: expected shape {mu.shape} to match mu, got shape {sigma.shape}")
    _checks.nonempty("mu", mu)
    _checks.positive("sigma", sigma)
    n_pairs = _checks.count("n_pairs", n_pairs, 1)
    if shaping not in SHAPINGS:
        raise ValueError(f"shaping: expected one of {SHAPINGS}, got {shaping!r}")
    if sigma_grad_clip is not None:
        sigma_grad_clip = _checks.host_positive("sigma_grad_clip", sigma_grad_clip)
    dtype = jnp.result_type(mu, sigma, 1.0)
    return mu.astype(dtype), sigma.astype(dtype), n_pairs, sigma_grad_clip


def nes_gradient(
    fitness: Callable[[jax.Array], jax.Array],
    mu,
    sigma,
    key,
    *,
    n_pairs: int = 30,
    maximize: bool = False,
    shaping: str = "none",
    sigma_grad_clip: float | None = None,
) -> NESEstimate:
    """Ch. 5, Alg. 10: antithetic NES estimate of the gradients of
    ``E_{theta ~ N(mu, sigma^2)}[L(theta)]``.

    Args:
      fitness: ``theta (n,) -> ()``; vmapped internally over the ``2P`` perturbed parameters (it
        may itself vmap rollouts; pass common random numbers by closing over them).
      mu: ``(n,)`` mean of the search distribution (``theta_k`` of Algorithm 10).
      sigma: ``(n,)`` standard deviations, > 0.
      key: PRNG key; ``eps = jax.random.normal(key, (n_pairs, n))``.
      n_pairs: ``P``, the number of antithetic pairs (30 in the thesis: 60 evaluations).
      maximize: if True the loss is ``L = -fitness``, else ``L = fitness``. The estimate is always
        of the gradient of ``L``, so the update is ``mu <- mu - lr * g_mu``.
      shaping: ``"none"`` (raw losses, the thesis), ``"centered_ranks"`` (ranks of the 2P losses
        mapped to [-0.5, 0.5], OpenAI-ES) or ``"z_score"`` (standardized 2P losses). Shaping
        replaces the losses in ``g_mu``, ``g_sigma`` and ``noise_var``; ``loss_plus`` and
        ``loss_minus`` stay raw.
      sigma_grad_clip: ``c``, elementwise clip of each per-pair sigma gradient to ``[-c, c]``
        (reference code: 1); None for no clip.

    Returns:
      :class:`NESEstimate`. Under ``jit``/``vmap`` a non-finite loss gives zero ``g_mu``,
      ``g_sigma`` and ``noise_var`` with ``finite=False`` (the caller logs it).

    Raises:
      ValueError: bad shapes or options; ``sigma <= 0``; and a fitness that returns non-finite
        values (the values eagerly, and under ``jit`` in checked mode, ``safejax.checked``).
    """
    mu, sigma, n_pairs, clip = _check_args(mu, sigma, n_pairs, shaping, sigma_grad_clip)
    eps, thetas = _perturb(mu, sigma, key, n_pairs)
    values = jax.vmap(fitness)(thetas)
    if jnp.shape(values) != (2 * n_pairs,):
        raise ValueError(
            f"fitness: expected a scalar output per theta, got output shape {jnp.shape(values)[1:]}"
        )
    values = jnp.asarray(values)
    if not jnp.issubdtype(values.dtype, jnp.inexact):
        values = values.astype(mu.dtype)
    est = _combine(eps, sigma, values, bool(maximize), shaping, clip)
    xp, losses = _checks.values(jnp.concatenate([est.loss_plus, est.loss_minus]))
    _checks.check(
        "fitness",
        est.finite,
        f"returned non-finite values (nan or inf) at {{}} of the {2 * n_pairs} perturbed "
        "parameters",
        xp.sum(~xp.isfinite(losses)),
    )
    return est


@functools.partial(jax.jit, static_argnums=(3,))
def _perturb(mu, sigma, key, n_pairs):
    """``eps (P, n)`` and the antithetic parameters ``[mu + sigma eps; mu - sigma eps] (2P, n)``."""
    eps = jax.random.normal(key, (n_pairs, mu.shape[0]), mu.dtype)
    return eps, jnp.concatenate([mu + sigma * eps, mu - sigma * eps])


@functools.partial(jax.jit, static_argnums=(3, 4, 5))
def _combine(eps, sigma, values, maximize, shaping, clip) -> NESEstimate:
    """The estimates from the 2P fitness values (one compiled kernel, also for eager callers)."""
    n_pairs = eps.shape[0]
    losses = -values if maximize else values
    finite = jnp.all(jnp.isfinite(losses))
    # Shaped losses with non-finite entries replaced by 0, so no NaN reaches the gradients.
    shaped = _shape(jnp.where(jnp.isfinite(losses), losses, 0.0), shaping)
    s_plus, s_minus = shaped[:n_pairs, None], shaped[n_pairs:, None]
    per_pair_mu = eps * (s_plus - s_minus) / (2.0 * sigma)  # (P, n)
    per_pair_sigma = (eps**2 - 1.0) * (s_plus + s_minus) / (2.0 * sigma)  # (P, n)
    if clip is not None:
        per_pair_sigma = jnp.clip(per_pair_sigma, -clip, clip)
    g_mu = jnp.mean(per_pair_mu, axis=0)
    g_sigma = jnp.mean(per_pair_sigma, axis=0)
    noise_var = jnp.sum(jnp.var(per_pair_mu, axis=0)) / n_pairs
    zero = jnp.zeros_like
    return NESEstimate(
        g_mu=jnp.where(finite, g_mu, zero(g_mu)),
        g_sigma=jnp.where(finite, g_sigma, zero(g_sigma)),
        noise_var=jnp.where(finite, noise_var, zero(noise_var)),
        loss_plus=losses[:n_pairs],
        loss_minus=losses[n_pairs:],
        finite=finite,
    )


# ----------------------------------------------------------------------------------------------
# surrogate and updates


def surrogate_cost(rho, J, weight=0.1):
    """The training surrogate ``J_hat = weight * rho + J`` (thesis §5.5.1; weight 0.1).

    ``rho`` is the distance to the goal at the first collision or the end of the horizon and
    ``J`` the Kruzkov-normalized arrival cost; broadcasting shapes.
    """
    return weight * jnp.asarray(rho) + jnp.asarray(J)


def es_step(mu, sigma, est: NESEstimate, lr, lr_sigma, sigma_min=1e-4):
    """Ch. 5, Alg. 10: plain NES descent step
    ``(mu - lr g_mu, max(sigma - lr_sigma g_sigma, sigma_min))``.

    The thesis's update of ``(mu, sigma)`` (Algorithm 10 line 10 with ``lr = r/k^rho``); the floor
    ``sigma_min`` keeps the search distribution proper (the only projection, our addition).
    Returns ``(mu_new (n,), sigma_new (n,))``.
    """
    if not isinstance(est, NESEstimate):
        raise ValueError(f"est: expected an NESEstimate, got {type(est).__name__}")
    mu = jnp.asarray(mu)
    sigma = jnp.asarray(sigma)
    if mu.shape != est.g_mu.shape or sigma.shape != est.g_sigma.shape:
        raise ValueError(
            f"mu: expected shapes {est.g_mu.shape} (mu, sigma) to match est, got "
            f"{mu.shape} and {sigma.shape}"
        )
    mu_new = mu - lr * est.g_mu
    sigma_new = jnp.maximum(sigma - lr_sigma * est.g_sigma, sigma_min)
    return mu_new, sigma_new


def optimizer(r, rho) -> optax.GradientTransformation:
    """Stateless-schedule descent with step size ``r / k^rho`` as an optax transformation.

    ``optax.scale_by_schedule(lambda c: -r / (c + 1) ** rho)``: the update is ``-r/(c+1)^rho * g``
    where ``c`` is the transformation's count. FedGen's schedule is on the GLOBAL iteration ``k``
    of Algorithm 10 (the clock does not restart after an adoption, nor pause while a learner is
    stopped), so drive it with :func:`scheduled_update` at the global ``k`` rather than letting
    each learner's own count advance. ``rho = 0`` gives the code's constant step.
    """
    r = _checks.host_positive("r", r)
    rho = _checks.host_positive("rho", rho, allow_zero=True)
    return optax.scale_by_schedule(lambda count: -r / (count + 1.0) ** rho)


def scheduled_update(opt: optax.GradientTransformation, g, k):
    """Update of ``opt`` for gradient ``g`` at global iteration ``k >= 1`` (may be traced).

    Builds ``opt.init(g)`` with every ``count`` field set to ``k - 1`` and returns the update
    (add it to the parameters). With :func:`optimizer` this is exactly ``-r / k^rho * g``.
    Only schedule state is reconstructed, so use it with stateless-in-``g`` transformations.
    """
    state = opt.init(g)
    count = jnp.asarray(k, jnp.int32) - 1
    state = optax.tree_utils.tree_set(state, count=count)
    updates, _ = opt.update(g, state)
    return updates
