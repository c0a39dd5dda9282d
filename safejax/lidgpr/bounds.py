"""Performance guarantees of LiDGPR (Sec. 3.3.5) and the steady-state closed form.

* Theorem 3.3.3 Part I (uncertainty of aGPR):
  ``f2(s_i^2) <= var(z*) <= sigma_f^2 - kappa(d_i(t))^2 / (sigma_f^2 + s_i^2)``.
* Theorem 3.3.3 Part II, the explicit lower bound of the variance reduction (proof, lines
  6330-6385; ``beta_psi`` to the first power as printed, choices A19):
  ``gamma_LB = kappa(rho(z*, z_a))^2 s_i^8 / (phi_i^3 phi_max) [phi_i mean_j kappa(rho(z_a, Z^j))^2
  - phi_max kappa(rho(z_a, Z^i))^2 - phi_max phi_i h(t)] beta_psi_i``.
* Theorem 3.3.8 Part I (accuracy of aGPR, probability ``>= 1 - s_max^2 / eps^2`` per point):
  ``|mu(z*) - eta(z*)| <= (1 - kappa(d_i)/(sigma_f^2 + s_i^2)) |eta|_Z + ell_eta d_i + eps``.
* Theorem 3.3.8 Part II proxy (choices A9): ``v (2 q1 + v q2)`` with
  ``q1 = (psi_i - 1)(c - psi_i) k(z*, z_a)`` and
  ``q2 = (c - psi_i)^2 sigma_f^2 + f2(s_i^2)(c sigma_f^2 - psi_i)`` (the (3.35) bound).
* Steady state: every agent has observed every grid point once and FODAC has converged;
  closed forms of the fused variance and of the expected squared-error change ``Delta E``.

Here ``sigma_f^2 = kernel.variance = kappa(0)`` is the chapter's signal variance and ``kappa``
the kernel as a function of distance, any kernel of Assumption 3.3.1 (``constants``): the
theorems are stated for every such kernel, so the bounds take the kernel object
(``Params.kernel``) and evaluate ``kappa`` through it, with no squared-exponential closed form.

All functions are pure and traceable; ``n`` agents, ``S`` test points, ``M`` aggregation points.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from safejax.lidgpr.constants import Params, _check_kernel, _constants, f2, kappa_d2
from safejax.lidgpr.fgpr import weight

__all__ = [
    "thm333_part1",
    "thm333_part2_lb",
    "thm338_part1",
    "thm338_part2_proxy",
    "SteadyState",
    "steady_state",
]


def _kappa(d, kernel):
    """The kernel ``kappa`` at distance ``d``."""
    return kernel.of_sqdist(jnp.square(d))


def thm333_part1(noise_var, kernel, dispersion):
    """Ch. 3, Thm. 3.3.3: Part I, bounds of the aGPR variance.

    Args:
      noise_var: ``(n,)`` noise variances.
      kernel: the covariance, a ``gp.kernels.Stationary`` with a scalar lengthscale
        (``Params.kernel``); ``kernel.variance`` is sigma_f^2.
      dispersion: ``(..., n)`` dispersion ``d_i(t) = sup_z rho(z, Z^i(t))`` (e.g. over a grid).

    Returns:
      ``(lower (n,), upper (..., n))`` bounds of the aGPR variance.
    """
    variance = _check_kernel(kernel).variance
    phi = variance + noise_var
    lower = f2(noise_var, variance)
    upper = variance - _kappa(dispersion, kernel) ** 2 / phi
    return lower, upper


def _gather_agg(x_agg, nearest):
    """``x_agg (n, M)``, ``nearest (n, S)`` -> ``x_agg[i, nearest[i, s]]`` ``(n, S)``."""
    rows = jnp.arange(x_agg.shape[0])[:, None]
    return x_agg[rows, jnp.maximum(nearest, 0)]


def _k_star_a(params: Params, nearest):
    """``k(z*, z_a)`` for every agent and test point, ``(n, S)``."""
    S = params.D2_SA.shape[0]
    d2 = params.D2_SA[jnp.arange(S)[None, :], jnp.maximum(nearest, 0)]
    return kappa_d2(params, d2)


def thm333_part2_lb(nn_d2, nearest, params: Params, h=0.0):
    """Ch. 3, Thm. 3.3.3: Part II, explicit lower bound ``gamma_LB`` of ``var - var~``.

    Args:
      nn_d2: ``(n, S)`` squared distance of each test point to each agent's data
        (``StepOutput.nn_d2``).
      nearest: ``(n, S)`` index into Z_agg of ``z_a`` (``StepOutput.nearest``; -1: none).
      params: the problem.
      h: FODAC error bound ``h(t)`` (3.15); 0 by default (choices A9).

    Returns:
      ``(n, S)`` the bound, 0 where ``Zagg^i(t)`` is empty. Positive only for ``beta_psi_i > 0``.
    """
    s2, variance = params.noise_var, params.kernel.variance
    k = _constants(s2, variance)
    phi_max = variance + jnp.max(s2)
    kap_agg2 = kappa_d2(params, nn_d2[:, params.agg_idx]) ** 2  # (n, M)
    mean_j = jnp.mean(kap_agg2, axis=0)  # (M,)
    own = _gather_agg(kap_agg2, nearest)  # (n, S)
    mean_at = mean_j[jnp.maximum(nearest, 0)]
    phi = k.phi[:, None]
    bracket = phi * mean_at - phi_max * own - phi_max * phi * h
    pref = _k_star_a(params, nearest) ** 2 * (s2**4)[:, None] / (phi**3 * phi_max)
    gamma = pref * bracket * k.beta_psi[:, None]
    return jnp.where(nearest >= 0, gamma, 0.0)


def thm338_part1(noise_var, kernel, dispersion, eps, ell_eta, norm_eta):
    """Ch. 3, Thm. 3.3.8: Part I bound of ``|mu(z*) - eta(z*)|``.

    Args:
      noise_var: ``(n,)`` noise variances.
      kernel: the covariance, as in :func:`thm333_part1`.
      dispersion: ``(..., n)`` dispersion ``d_i(t)``.
      eps: ``()`` the confidence radius ``eps > s_max`` (choices A8: ``2 s_max``).
      ell_eta: ``()`` Lipschitz constant of ``eta``.
      norm_eta: ``()`` ``sup_Z |eta|``.

    Returns:
      ``(..., n)`` the bound (holds per point with probability ``>= 1 - s_max^2 / eps^2``).
    """
    kap = _kappa(dispersion, _check_kernel(kernel))
    return (1.0 - kap / (kernel.variance + noise_var)) * norm_eta + ell_eta * dispersion + eps


def thm338_part2_proxy(v, nearest, params: Params):
    """Ch. 3, Thm. 3.3.8: Part II proxy ``v (2 q1 + v q2)`` of the squared-error change
    (choices A9).

    Args:
      v: ``(n, S)`` correction gains (``StepOutput.v``).
      nearest: ``(n, S)`` fused aggregation point (``StepOutput.nearest``).
      params: the problem.

    Returns:
      ``(n, S)``, 0 where nothing is fused; negative values are predicted improvements.
    """
    s2, variance = params.noise_var, params.kernel.variance
    k = _constants(s2, variance)
    psi = k.psi[:, None]
    q1 = (psi - 1.0) * (k.c - psi) * _k_star_a(params, nearest)
    q2 = (k.c - psi) ** 2 * variance + k.f2[:, None] * (k.c * variance - psi)
    return jnp.where(nearest >= 0, v * (2.0 * q1 + v * q2), 0.0)


class SteadyState(NamedTuple):
    """Closed-form steady state; agents on axis 0.

    Attributes:
      var_local: ``(n,)`` aGPR variance ``f2(s_i^2)``.
      var_hat: ``()`` dGPR variance ``1/mu_chi``.
      var_ave: ``()`` ``mean_j f2(s_j^2)``.
      qualified: ``(n,)`` bool, ``lim Zagg^i = Zagg`` (else empty).
      w: ``(n,)`` fusion weight.
      var: ``(n, ...)`` fused variance at relative covariance ``u``.
      delta_e: ``(n, ...)`` ``E[(mu~ - eta)^2 - (mu - eta)^2]`` under ``eta ~ GP(0, k)``.
    """

    var_local: jax.Array
    var_hat: jax.Array
    var_ave: jax.Array
    qualified: jax.Array
    w: jax.Array
    var: jax.Array
    delta_e: jax.Array


def steady_state(noise_var, variance, u, same_point, fusion_weight: str = "theory"):
    """Steady state of LiDGPR on a fully visited grid.

    Args:
      noise_var: ``(n,)`` noise variances.
      variance: ``()`` signal variance sigma_f^2 (only ``kappa(0)`` enters, through ``u``).
      u: ``(n, ...)`` or broadcastable: ``k(z*, z_a) / sigma_f^2`` for the fused point ``z_a``.
      same_point: bool, broadcastable like ``u``: ``z* == z_a``.
      fusion_weight: ``"theory" | "gated_unit" | "unit"``.

    Returns:
      :class:`SteadyState`.
    """
    s2 = noise_var
    k = _constants(s2, variance)
    n = s2.shape[0]
    f2i = k.f2
    var_ave = jnp.mean(f2i)
    qual = f2i > var_ave
    w = weight(fusion_weight, k.c, k.psi)
    u = jnp.asarray(u)
    extra = (1,) * max(u.ndim - 1, 0)

    def ex(x):  # per-agent (n,) -> (n, 1, ...) to broadcast against u
        return x.reshape(x.shape + extra)

    v = jnp.where(ex(qual), ex(w) * u, 0.0)
    nm = n * k.mu_chi
    psi, c = ex(k.psi), k.c
    var = ex(f2i) + v**2 * (1.0 / k.mu_chi - ex(f2i))
    q1 = (psi - 1.0) * (c - psi) * variance * u
    q2 = (c - psi) ** 2 * variance + jnp.sum(1.0 / s2) / nm**2 - 2.0 * psi / nm + psi**2 * ex(s2)
    same = 2.0 * v * psi * (1.0 / nm - psi * ex(s2))
    delta = 2.0 * v * q1 + v**2 * q2 + jnp.where(same_point, same, 0.0)
    return SteadyState(
        var_local=f2i,
        var_hat=1.0 / k.mu_chi,
        var_ave=var_ave,
        qualified=qual,
        w=w,
        var=var,
        delta_e=delta,
    )
