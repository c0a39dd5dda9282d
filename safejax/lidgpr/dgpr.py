"""Distributed GPR (dGPR), Algorithm 3 of the dissertation (Sec. 3.3.2).

Target: the 1/n-weighted product of experts on Z_agg, eqs. (3.2)-(3.3),

    (s_agg)^{-2} = (1/n) sum_i s_i^{-2},    mu_agg = s_agg^2 (1/n) sum_i s_i^{-2} mu_i,

tracked by first-order dynamic average consensus (FODAC, :mod:`safejax.consensus.fodac`) of three
reference signals per aggregation point (Alg. 3 lines 4, 6, 8):

    r_theta = mu / var,   r_xi = 1 / var,   r_lambda = var,

stacked as ``R (n, 3, M)``; the network update is ``X(t) = A(t-1) X(t-1) + R(t) - R(t-1)``, and the
readout (lines 9-11) is ``var_hat = 1/xi``, ``mu_hat = theta/xi``, ``var_ave = lambda``.

Time index (choices A1): ``delay = 0`` (default, the proofs' form) starts from ``X(0) = R(0)``, the
prior references ``(mu/sigma_f^2, 1/sigma_f^2, sigma_f^2) = (0, 1/sigma_f^2, sigma_f^2)``;
``delay = 1`` is the literal Alg. 3, ``X(t) = A(t-1) X(t-1) + R(t-1) - R(t-2)`` with
``X(0) = R(-1) = 0``, i.e. FODAC fed the delayed signal. Only the mixing ``A X`` communicates
(3 |Z_agg| floats per neighbour).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from safejax.consensus import fodac

__all__ = ["DGPRState", "references", "prior_references", "init", "update", "readout"]


class DGPRState(NamedTuple):
    """State of dGPR for a block of agents.

    Attributes:
      fodac: FODAC state with ``estimate (n, 3, M)`` = (theta, xi, lambda) and its last input.
      r_last: ``(n, 3, M)`` the latest references ``R(t)`` (the next input when ``delay = 1``).
    """

    fodac: fodac.FodacState
    r_last: jax.Array


def references(mu_agg, var_agg):
    """Ch. 3, Alg. 3: reference signals ``mu_agg, var_agg (n, M)`` -> ``R (n, 3, M)``."""
    return jnp.stack([mu_agg / var_agg, 1.0 / var_agg, var_agg], axis=-2)


def prior_references(n_agents: int, num_agg: int, variance, dtype):
    """``R(0)`` for the zero prior mean: ``(0, 1/sigma_f^2, sigma_f^2)`` at every point,
    ``(n, 3, M)``, with ``sigma_f^2 = variance`` the prior (signal) variance."""
    variance = jnp.asarray(variance, dtype)
    one = jnp.ones((n_agents, num_agg), dtype)
    return references(0.0 * one, variance * one)


def init(n_agents: int, num_agg: int, variance, dtype, delay: int = 0) -> DGPRState:
    """Ch. 3, Alg. 3: initial state (Alg. 1 line 3), for ``delay`` in {0, 1}; ``variance`` is
    the prior (signal) variance sigma_f^2."""
    r0 = prior_references(n_agents, num_agg, variance, dtype)
    state0 = fodac.init(r0 if delay == 0 else jnp.zeros_like(r0))
    return DGPRState(fodac=state0, r_last=r0)


def readout(x):
    """Lines 9-11: ``x (n, 3, M)`` -> ``(mu_hat, var_hat, var_ave)``, each ``(n, M)``."""
    theta, xi, lam = x[..., 0, :], x[..., 1, :], x[..., 2, :]
    var_hat = 1.0 / xi
    return theta * var_hat, var_hat, lam


def update(state: DGPRState, mu_agg, var_agg, W, *, delay: int = 0, axis_name=None):
    """One dGPR step for every agent.

    Args:
      state: the state after step ``t - 1``.
      mu_agg: ``(n, M)`` aGPR means on Z_agg at step ``t``.
      var_agg: ``(n, M)`` aGPR variances on Z_agg at step ``t``.
      W: ``(n, n)`` the weight matrix ``A(t-1)`` (rows = receivers); with ``axis_name`` the local
        block of rows ``(n_local, n)``.
      delay: 0 or 1 (see the module docstring).
      axis_name: mapped agent axis inside ``shard_map`` (the mixing becomes a collective).

    Returns:
      ``(state, (mu_hat, var_hat, var_ave))`` with the estimates ``(n, M)`` at step ``t``.
    """
    r = references(mu_agg, var_agg)
    signal = r if delay == 0 else state.r_last
    f = fodac.update(state.fodac, signal, W, axis_name=axis_name)
    return DGPRState(fodac=f, r_last=r), readout(f.estimate)
