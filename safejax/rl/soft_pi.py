"""Exact soft policy iteration on a finite meta-MDP (Section 6.4, update (6.4), Theorem 6.4.1).

The meta-MDP ``M_Theta`` of FTLPP: the state at round ``k`` is the task ``tau_k`` (one of
``n_tasks`` contexts), the action is the next meta parameter ``theta_hat_{k+1}`` from a finite
set ``Theta`` of size ``n``, the reward is ``R[tau, theta] = R(tau_k, theta_hat_{k+1})`` and the
task kernel ``P[tau, tau'] = T^T(tau' | tau)`` ignores the action. For a parameter policy
``zeta[tau, theta] = zeta(theta | tau)`` and entropy weight ``alpha > 0`` the soft Bellman
equations of Section 6.4.1 (as in SAC [184]) are

    Q(tau, theta) = R(tau, theta) + gamma sum_tau' P(tau' | tau) V(tau')
    V(tau)        = sum_theta zeta(theta | tau) (Q(tau, theta) - alpha log zeta(theta | tau)),

i.e. ``V = (I - gamma P)^{-1} (E_zeta R + alpha H(zeta))``, solved exactly (``soft_q``).
Update (6.4), ``argmin_zeta D^alpha_KL(zeta || exp(Q^{zeta_l} / alpha) / Z)``, has the closed
form ``zeta_{l+1}(. | tau) = softmax(Q^{zeta_l}(tau, .) / alpha)`` (``soft_policy_iteration``).
Because the kernel ignores the action, ``Q`` is ``R`` plus a per-task baseline, so the limit is
``softmax(R(tau, .) / alpha)`` for every ``gamma`` (the contextual-bandit structure) and
``E_{zeta_alpha}[max R(tau, .) - R(tau, theta)] <= alpha H(zeta_alpha) <= alpha log n``, which
is tighter than Theorem 6.4.1's ``alpha log n / (1 - gamma)`` (``optimality_gap``).

Regret (6.5) in terms of ``R``: with the predictable comparator ``theta_tilde_k =
argmax_theta R(tau_{k-1}, theta)`` the round-``k`` term is ``R(tau_{k-1}, theta_tilde_k) -
R(tau_{k-1}, theta_hat_k)`` (``R`` already averages ``eta_k`` over ``tau_k ~ T^T(. | tau_{k-1})``).
``theta_hat_1 ~ zeta_init(. | tau_0)`` and ``theta_hat_{k+1} ~ zeta_{alpha_k}(. | tau_k)`` as in
Theorem 6.4.1, so ``E[Regret_K] <= sum_{k=1}^{K-1} alpha_k log n / (1 - gamma) + init gap``; for
``alpha_k = 1/k`` the sum is at most ``1 + ln(K - 1)`` (the printed ``log K - 1`` is a slip).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
from jax.scipy.special import xlogy

from safejax import _checks

__all__ = [
    "SoftPI",
    "RegretSim",
    "soft_q",
    "soft_policy_iteration",
    "optimality_gap",
    "regret_bound",
    "regret_bound_harmonic",
    "simulate_regret",
]


class SoftPI(NamedTuple):
    """Result of ``soft_policy_iteration``.

    Attributes:
      zeta: (n_tasks, n) the last iterate ``zeta^{(l)}`` (rows sum to 1).
      iterations: int32 scalar, number of updates (6.4) applied.
      converged: bool scalar, ``max |zeta^{(l)} - zeta^{(l-1)}| < tol`` at exit.
      delta: scalar, that last sup-norm change.
    """

    zeta: jax.Array
    iterations: jax.Array
    converged: jax.Array
    delta: jax.Array


class RegretSim(NamedTuple):
    """Result of ``simulate_regret`` (K = len(alphas) + 1 rounds).

    Attributes:
      mean: scalar, expected regret averaged over the sampled chains (expectation over
        ``theta_hat`` taken exactly at every round).
      exact: scalar, the same expectation over the chain as well, from the task distribution
        ``e_{tau_0} P^{k-1}`` at round ``k`` (no sampling).
      per_chain: (n_chains,) per-chain sum of the round gaps (expectation over ``theta_hat``).
      realized: (n_chains,) per-chain regret (6.5) with ``theta_hat_k`` drawn from the policy.
      init_gap: scalar, round 1's gap ``E_{zeta_init(.|tau_0)}[max R(tau_0, .) - R(tau_0, .)]``.
      zetas: (K - 1, n_tasks, n) the soft-optimal policies ``zeta_{alpha_k}``.
    """

    mean: jax.Array
    exact: jax.Array
    per_chain: jax.Array
    realized: jax.Array
    init_gap: jax.Array
    zetas: jax.Array


# ----------------------------------------------------------------------------------------------
# validation


def _float(arr):
    if not jnp.issubdtype(arr.dtype, jnp.inexact):
        arr = arr.astype(jnp.asarray(1.0).dtype)
    return arr


def _check_R(R):
    R = _float(_checks.as_array("R", R, ndim=2))
    if 0 in R.shape:
        raise ValueError(f"R: expected shape (n_tasks, n) with n_tasks, n >= 1, got {R.shape}")
    return R


def _check_stochastic(name, x, shape, what):
    """A (..., m) array of the given shape whose rows are probability vectors (when concrete)."""
    x = _float(_checks.as_array(name, x, ndim=len(shape)))
    if x.shape != shape:
        raise ValueError(f"{name}: expected shape {shape} {what}, got {x.shape}")
    return _checks.stochastic_rows(name, x)


def _check_P(P, n_tasks):
    return _check_stochastic("P", P, (n_tasks, n_tasks), "(n_tasks, n_tasks) to match R")


def _check_zeta(name, zeta, shape):
    return _check_stochastic(name, zeta, shape, "(n_tasks, n) to match R")


def _scalar(name, x):
    if x.ndim:
        raise ValueError(f"{name}: expected a scalar, got shape {x.shape}")
    return x


def _check_alpha(alpha):
    return _scalar("alpha", _float(_checks.positive("alpha", alpha)))


def _check_gamma(gamma):
    return _scalar("gamma", _float(_checks.in_range("gamma", gamma, 0.0, 1.0, hi_open=True)))


def _check_alphas(alphas):
    alphas = _float(_checks.positive("alphas", _checks.as_array("alphas", alphas, ndim=1)))
    if alphas.shape[0] == 0:
        raise ValueError("alphas: expected at least one entry (K >= 2 rounds), got shape (0,)")
    return alphas


def _check_common(R, P, alpha, gamma):
    R = _check_R(R)
    P = _check_P(P, R.shape[0])
    alpha, gamma = _check_alpha(alpha), _check_gamma(gamma)
    dtype = jnp.result_type(R, P, alpha, gamma)
    return R.astype(dtype), P.astype(dtype), alpha.astype(dtype), gamma.astype(dtype)


def _tol(tol, R, alpha, gamma):
    """The stopping threshold: ``tol``, or by default 1e-10 in float64 and otherwise the
    rounding floor ``max(1e-6, 4 eps (1 + (max|R| + alpha log n) / (1 - gamma)) / alpha)`` of
    the logits ``Q / alpha`` (``|Q| <= (max|R| + alpha log n) / (1 - gamma)``)."""
    if tol is not None:
        return jnp.asarray(_checks.host_positive("tol", tol), R.dtype)
    if R.dtype == jnp.float64:
        return jnp.asarray(1e-10, R.dtype)
    eps = jnp.finfo(R.dtype).eps
    scale = 1.0 + (jnp.max(jnp.abs(R)) + alpha * math.log(R.shape[1])) / (1.0 - gamma)
    return jnp.maximum(1e-6, 4.0 * eps * scale / alpha).astype(R.dtype)


# ----------------------------------------------------------------------------------------------
# core (no validation)


def _soft_q(R, P, zeta, alpha, gamma):
    """Policy evaluation: V = (I - gamma P)^{-1} r_zeta, Q = R + gamma P V."""
    r_zeta = jnp.sum(zeta * R, axis=-1) - alpha * jnp.sum(xlogy(zeta, zeta), axis=-1)
    eye = jnp.eye(P.shape[0], dtype=P.dtype)
    V = jnp.linalg.solve(eye - gamma * P, r_zeta)
    return R + gamma * (P @ V)[:, None]


def _improve(R, P, zeta, alpha, gamma):
    """Update (6.4): zeta_{l+1}(. | tau) = softmax(Q^{zeta_l}(tau, .) / alpha)."""
    return jax.nn.softmax(_soft_q(R, P, zeta, alpha, gamma) / alpha, axis=-1)


@functools.partial(jax.jit, static_argnames="max_iter")
def _soft_pi(R, P, zeta0, alpha, gamma, tol, max_iter):
    def cond(state):
        _, delta, it = state
        return (delta >= tol) & (it < max_iter)

    def body(state):
        zeta, _, it = state
        new = _improve(R, P, zeta, alpha, gamma)
        return new, jnp.max(jnp.abs(new - zeta)), it + 1

    init = (zeta0, jnp.asarray(jnp.inf, R.dtype), jnp.asarray(0, jnp.int32))
    zeta, delta, it = _checks.while_loop(cond, body, init, max_iter=max_iter)
    return SoftPI(zeta, it, delta < tol, delta)


def _gap(R, zeta):
    return jnp.sum(zeta * (jnp.max(R, axis=-1, keepdims=True) - R), axis=-1)


# ----------------------------------------------------------------------------------------------
# public API


def soft_q(R, P, zeta, alpha, gamma) -> jax.Array:
    """Soft Q-function ``Q^zeta_alpha`` of a fixed parameter policy (Section 6.4.1), exactly.

    Solves the soft Bellman equations above (6.4) by one linear solve,
    ``V = (I - gamma P)^{-1} (sum_theta zeta (R - alpha log zeta))`` and ``Q = R + gamma P V``
    (``0 log 0 = 0``).

    Args:
      R: (n_tasks, n) reward ``R(tau, theta)``.
      P: (n_tasks, n_tasks) row-stochastic task kernel ``T^T(tau' | tau)``.
      zeta: (n_tasks, n) policy, rows are distributions over ``Theta``.
      alpha: scalar entropy weight > 0.
      gamma: scalar discount in [0, 1).

    Returns:
      (n_tasks, n) ``Q^zeta_alpha(tau, theta)``.
    """
    R, P, alpha, gamma = _check_common(R, P, alpha, gamma)
    zeta = _check_zeta("zeta", zeta, R.shape).astype(R.dtype)
    return jax.jit(_soft_q)(R, P, zeta, alpha, gamma)


def soft_policy_iteration(
    R, P, alpha, gamma, *, tol=None, max_iter: int = 100, zeta0=None
) -> SoftPI:
    """Ch. 6, Thm. 6.4.1: exact soft policy iteration, update (6.4), to the limit ``zeta_alpha``.

    ``zeta^{(l+1)}(. | tau) = softmax(Q^{zeta^{(l)}}_alpha(tau, .) / alpha)`` from ``zeta0``
    (uniform by default) in a ``lax.while_loop`` until ``max |zeta^{(l+1)} - zeta^{(l)}| < tol``
    or ``max_iter`` updates. On ``M_Theta`` the first update already gives
    ``softmax(R / alpha)``, so the loop stops after two updates. jit- and vmap-able in
    ``R, P, alpha, gamma``.

    Args:
      R: (n_tasks, n) reward ``R(tau, theta)``.
      P: (n_tasks, n_tasks) row-stochastic task kernel.
      alpha: scalar entropy weight > 0.
      gamma: scalar discount in [0, 1).
      tol: stopping threshold on the sup-norm change; None means 1e-10 in float64 and in
        float32 the rounding floor of ``Q / alpha``,
        ``max(1e-6, 4 eps (1 + (max|R| + alpha log n) / (1 - gamma)) / alpha)`` (rounding
        keeps float32 iterates moving by about ``eps |Q| / alpha``).
      max_iter: maximum number of updates (static int >= 1).
      zeta0: optional (n_tasks, n) initial policy.

    Returns:
      ``SoftPI(zeta, iterations, converged, delta)``.
    """
    R, P, alpha, gamma = _check_common(R, P, alpha, gamma)
    max_iter = _checks.count("max_iter", max_iter)
    tol = _tol(tol, R, alpha, gamma)
    if zeta0 is None:
        zeta0 = jnp.full(R.shape, 1.0 / R.shape[1], R.dtype)
    zeta0 = _check_zeta("zeta0", zeta0, R.shape).astype(R.dtype)
    return _soft_pi(R, P, zeta0, alpha, gamma, tol, max_iter)


def optimality_gap(R, zeta) -> jax.Array:
    """Per-task expected gap ``E_{theta ~ zeta(.|tau)}[max_theta' R(tau, theta') - R(tau, theta)]``.

    For ``zeta = zeta_alpha`` this is Theorem 6.4.1's left side in terms of ``R`` (the
    comparator is the predictable ``argmax_theta R(tau, theta)``); it is at most
    ``alpha log n``.

    Args:
      R: (n_tasks, n) reward.
      zeta: (n_tasks, n) policy.

    Returns:
      (n_tasks,) gaps, each >= 0.
    """
    R = _check_R(R)
    zeta = _check_zeta("zeta", zeta, R.shape)
    dtype = jnp.result_type(R, zeta)
    return _gap(R.astype(dtype), zeta.astype(dtype))


def regret_bound(alphas, n: int, gamma, init_gap) -> jax.Array:
    """Ch. 6, Thm. 6.4.1: regret bound ``sum_{k=1}^{K-1} alpha_k log n / (1 - gamma) + init_gap``.

    Args:
      alphas: (K - 1,) entropy weights ``alpha_1 .. alpha_{K-1}`` (> 0); ``alpha_k`` is the
        temperature of the policy that picks ``theta_hat_{k+1}``.
      n: ``|Theta|`` (int >= 1).
      gamma: scalar discount in [0, 1).
      init_gap: scalar round-1 gap (>= 0).

    Returns:
      scalar bound on ``E[Regret_K]``.
    """
    alphas = _check_alphas(alphas)
    n = _checks.count("n", n)
    gamma = _check_gamma(gamma)
    init_gap = _scalar("init_gap", _float(_checks.positive("init_gap", init_gap, allow_zero=True)))
    return jnp.sum(alphas) * math.log(n) / (1.0 - gamma) + init_gap


def regret_bound_harmonic(K: int, n: int, gamma, init_gap) -> jax.Array:
    """Closed form of ``regret_bound`` for ``alpha_k = 1/k``: ``(1 + ln(K-1)) log n / (1-gamma)``
    plus ``init_gap``, from ``sum_{k=1}^{K-1} 1/k <= 1 + ln(K - 1)`` (spec F5; the thesis prints
    ``log K - 1``).

    Args:
      K: number of rounds (int >= 2).
      n: ``|Theta|`` (int >= 1).
      gamma: scalar discount in [0, 1).
      init_gap: scalar round-1 gap (>= 0).

    Returns:
      scalar bound on ``E[Regret_K]``.
    """
    K = _checks.count("K", K, minimum=2)
    n = _checks.count("n", n)
    gamma = _check_gamma(gamma)
    init_gap = _scalar("init_gap", _float(_checks.positive("init_gap", init_gap, allow_zero=True)))
    return (1.0 + math.log(K - 1)) * math.log(n) / (1.0 - gamma) + init_gap


@functools.partial(jax.jit, static_argnames=("n_chains", "max_iter"))
def _simulate(key, R, P, alphas, gamma, tau0, zeta_init, n_chains, tols, max_iter):
    def solve(alpha, tol):
        return _soft_pi(R, P, zeta_init, alpha, gamma, tol, max_iter).zeta

    zetas = jax.vmap(solve)(alphas, tols)  # (K - 1, n_tasks, n)
    # round k = 1 uses zeta_init, round k >= 2 uses zeta_{alpha_{k-1}}; all conditioned on tau_{k-1}
    policies = jnp.concatenate([zeta_init[None], zetas])  # (K, n_tasks, n)
    gaps = jax.vmap(_gap, in_axes=(None, 0))(R, policies)  # (K, n_tasks)
    regret = jnp.max(R, axis=-1, keepdims=True) - R  # (n_tasks, n)
    logP = jnp.log(P)
    n_rounds = policies.shape[0]

    def chain(key):
        def step(tau, xs):
            k_theta, k_tau, zeta, gap = xs
            theta = jax.random.categorical(k_theta, jnp.log(zeta[tau]))
            nxt = jax.random.categorical(k_tau, logP[tau])
            return nxt, (gap[tau], regret[tau, theta])

        keys = jax.random.split(key, (n_rounds, 2))
        _, (g, r) = jax.lax.scan(step, tau0, (keys[:, 0], keys[:, 1], policies, gaps))
        return jnp.sum(g), jnp.sum(r)

    per_chain, realized = jax.vmap(chain)(jax.random.split(key, n_chains))

    def propagate(dist, gap):
        return dist @ P, dist @ gap

    dist0 = jax.nn.one_hot(tau0, P.shape[0], dtype=R.dtype)
    _, exact_terms = jax.lax.scan(propagate, dist0, gaps)
    return RegretSim(
        jnp.mean(per_chain), jnp.sum(exact_terms), per_chain, realized, gaps[0, tau0], zetas
    )


def simulate_regret(
    key,
    R,
    P,
    alphas,
    gamma,
    tau0,
    *,
    zeta_init=None,
    n_chains: int = 256,
    tol=None,
    max_iter: int = 100,
) -> RegretSim:
    """Expected dynamic regret (6.5) of exact soft-optimal meta updates over ``K`` rounds.

    Chain: ``tau_0`` is given (the task observed before round 1); ``tau_k ~ P(. | tau_{k-1})``.
    Round 1 draws ``theta_hat_1 ~ zeta_init(. | tau_0)`` (uniform by default); round
    ``k = 2 .. K`` draws ``theta_hat_k ~ zeta_{alpha_{k-1}}(. | tau_{k-1})``, the limit of
    ``soft_policy_iteration`` (Theorem 6.4.1's ``theta_hat_{k+1} ~ zeta_{alpha_k}``). The
    round-``k`` term is ``R(tau_{k-1}, theta_tilde_k) - R(tau_{k-1}, theta_hat_k)`` with the
    predictable comparator ``theta_tilde_k = argmax_theta R(tau_{k-1}, theta)`` (spec F4).

    ``mean`` takes the expectation over ``theta_hat`` exactly (the gap under the policy at the
    realized ``tau_{k-1}``), sums it over each sampled chain and averages over ``n_chains``
    chains (vmap); ``exact`` also averages over the chain exactly; ``realized`` is the literal
    regret with ``theta_hat`` sampled. Compare with ``regret_bound(alphas, n, gamma,
    init_gap)``.

    Args:
      key: PRNG key.
      R: (n_tasks, n) reward.
      P: (n_tasks, n_tasks) row-stochastic task kernel.
      alphas: (K - 1,) entropy weights ``alpha_1 .. alpha_{K-1}`` (> 0).
      gamma: scalar discount in [0, 1) of ``M_Theta``.
      tau0: int, the task preceding round 1, in [0, n_tasks).
      zeta_init: optional (n_tasks, n) round-1 policy; uniform by default.
      n_chains: number of sampled chains (static int >= 1).
      tol, max_iter: as in ``soft_policy_iteration``.

    Returns:
      ``RegretSim(mean, exact, per_chain, realized, init_gap, zetas)``.
    """
    R = _check_R(R)
    P = _check_P(P, R.shape[0])
    alphas = _check_alphas(alphas)
    gamma = _check_gamma(gamma)
    dtype = jnp.result_type(R, P, alphas, gamma)
    R, P, alphas, gamma = (x.astype(dtype) for x in (R, P, alphas, gamma))
    tau0 = _scalar("tau0", _checks.as_array("tau0", tau0))
    if not jnp.issubdtype(tau0.dtype, jnp.integer):
        raise ValueError(f"tau0: expected an integer task index, got dtype {tau0.dtype}")
    _, t = _checks.values(tau0)
    _checks.check(
        "tau0", (t >= 0) & (t < R.shape[0]), f"expected an index in [0, {R.shape[0]}), got {{}}", t
    )
    if zeta_init is None:
        zeta_init = jnp.full(R.shape, 1.0 / R.shape[1], dtype)
    zeta_init = _check_zeta("zeta_init", zeta_init, R.shape).astype(dtype)
    n_chains = _checks.count("n_chains", n_chains)
    max_iter = _checks.count("max_iter", max_iter)
    tols = jnp.broadcast_to(_tol(tol, R, alphas, gamma), alphas.shape)  # one per alpha_k
    return _simulate(key, R, P, alphas, gamma, tau0, zeta_init, n_chains, tols, max_iter)
