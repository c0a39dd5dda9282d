"""Ch. 3, Lemma 3.4.1: LiDGPR's parameters and derived constants (Sec. 3.3.3-3.3.4, Table 3.1).

With ``s_i^2`` the noise variance of agent ``i`` and ``sigma_f^2 = kappa(0)`` the signal variance
(``variance`` in the code, ``kernel.variance``):

* ``phi_i = sigma_f^2 + s_i^2``, ``psi_i = sigma_f^2 / phi_i`` (steady-state shrinkage of the
  NN-GPR mean),
* ``chi_i = 1/s_i^2 + 1/sigma_f^2``, ``mu_chi = mean_i chi_i``,
* ``c = mu_chi^{-1} mean_j chi_j psi_j = sigma_f^2 / (sigma_f^2 + s_h^2)`` with ``s_h^2`` the
  harmonic mean of the noise variances, so ``c - psi_i > 0  <=>  s_i^2 > s_h^2``,
* ``f2(x) = sigma_f^2 x / (sigma_f^2 + x)`` (steady-state NN variance), ``beta_psi_i = mean_j
  1/phi_j - 1/phi_i``, ``beta_r_i = (sigma_f^2 + s_i^2) / (sigma_f^4 s_i^4)``,
* eq. (3.4): choose ``sigma_f^2 >= 1`` with ``sigma_chi^2 / (mu_chi^2 eps_+) <= s_min^2 / s_max^2``,
  ``sigma_chi^2 = sum_i (chi_i + mu_chi)^2`` (printed sign; ``"eq3.4_minus"`` uses ``-``),
  ``V_+ = {i : c sigma_f^2 - psi_i > 0}`` and ``eps_+ = min_{i in V_+} (c sigma_f^2 - psi_i)``.

The kernel is a kernel object, any ``gp.kernels.Stationary`` with a scalar lengthscale:
``k(z, z') = kappa(|z - z'|)`` as Assumption 3.3.1 asks (it also asks ``kappa`` positive and
decreasing, true of ``RBF``, ``Matern32`` and ``Matern52``; a new subclass must keep it). Nothing
in Ch. 3 uses the squared exponential in closed form: the guarantees (Thms. 3.3.3, 3.3.8) are
stated for every such ``kappa`` and (3.4) involves ``kappa(0)`` only. Sec. 3.5 uses the squared
exponential of Remark 3.3.2, ``sigma_f^2 exp(-2 |z - z'|^2)``, i.e.
``gp.kernels.RBF(variance, 0.5)``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from safejax import _checks
from safejax.gp import exact, kernels

__all__ = [
    "Params",
    "make_params",
    "Constants",
    "constants",
    "choose_variance",
    "f2",
]


class Params(NamedTuple):
    """LiDGPR problem (all leaves traced, so sweeps over the kernel's variance or the noise
    variances can ``vmap``: ``params._replace(kernel=params.kernel.replace(variance=v))``).

    Attributes:
      ZS: ``(S, 2)`` test inputs Z*.
      agg_idx: ``(M,)`` int32 indices of the aggregation set Z_agg inside Z* (M <= S).
      kernel: the covariance ``k(z, z') = kappa(|z - z'|)``, a ``gp.kernels.Stationary`` with
        ``()`` leaves of the problem's dtype; ``kernel.variance = kappa(0)`` is the chapter's
        signal variance sigma_f^2.
      noise_var: ``(n,)`` per-agent noise variances ``s_i^2``.
      D2_SA: ``(S, M)`` static squared distances ``|z* - z_a|^2``.
      order_SA: ``(S, M)`` int32 stable ``argsort`` of ``D2_SA`` along axis 1 (the nearest
        aggregation points of every test point, first index first among ties).
      rank_AS: ``(M, S)`` int16 (int32 if ``M >= 2^15``) inverse permutation, transposed:
        ``rank_AS[m, s]`` is the position of ``z_a = m`` in the order of test point ``s``.
    """

    ZS: jax.Array
    agg_idx: jax.Array
    kernel: kernels.Stationary
    noise_var: jax.Array
    D2_SA: jax.Array
    order_SA: jax.Array
    rank_AS: jax.Array


def kappa_d2(params: Params, d2):
    """``kappa`` of a squared distance, elementwise: ``params.kernel`` as a function of ``d2``
    (``sigma_f^2 exp(-d2 / (2 l^2))`` for the RBF)."""
    return params.kernel.of_sqdist(d2)


def _check_kernel(kernel) -> kernels.Stationary:
    """``kernel`` checked to be of the form ``kappa(|z - z'|)`` (Assumption 3.3.1): a
    ``gp.kernels.Stationary`` with a scalar (isotropic) lengthscale.

    Raises:
      ValueError: naming ``kernel`` for anything else (a sum, a product, an ARD lengthscale).
    """
    if not isinstance(kernel, kernels.Stationary):
        raise ValueError(
            "kernel: expected a gp.kernels.Stationary (k = kappa(|z - z'|), Assumption 3.3.1), "
            f"got {type(kernel).__name__}"
        )
    if jnp.ndim(kernel.lengthscale) != 0:
        raise ValueError(
            "kernel: expected a scalar lengthscale (k = kappa(|z - z'|), Assumption 3.3.1), "
            f"got shape {jnp.shape(kernel.lengthscale)}"
        )
    return kernel


def make_params(ZS, agg_idx, kernel, noise_var, *, dtype=None) -> Params:
    """Validate the problem and precompute the static Z* x Z_agg tables.

    Args:
      ZS: ``(S, 2)`` test inputs (finite).
      agg_idx: ``(M,)`` int indices into ``ZS``, ``0 <= agg_idx < S``, ``1 <= M <= S``.
      kernel: the covariance, a ``gp.kernels.Stationary`` with a scalar lengthscale
        (Assumption 3.3.1), e.g. ``gp.kernels.RBF(variance, lengthscale)``; its leaves are
        cast to ``dtype``.
      noise_var: ``(n,)`` noise variances (> 0).
      dtype: float dtype (default: that of ``ZS``).

    Returns:
      :class:`Params`.
    """
    ZS = _checks.nonempty("ZS", _checks.as_array("ZS", ZS, ndim=2))
    if ZS.shape[1] != 2:
        raise ValueError(f"ZS: expected shape (S, 2), got {ZS.shape}")
    dtype = ZS.dtype if dtype is None else jnp.zeros((), dtype).dtype
    if not jnp.issubdtype(dtype, jnp.floating):
        ZS = ZS.astype(jnp.zeros(()).dtype)
        dtype = ZS.dtype
    ZS = ZS.astype(dtype)
    agg_idx = _checks.as_array("agg_idx", agg_idx, ndim=1)
    if not jnp.issubdtype(agg_idx.dtype, jnp.integer):
        raise ValueError(f"agg_idx: expected integer indices, got dtype {agg_idx.dtype}")
    S, M = ZS.shape[0], agg_idx.shape[0]
    if M == 0 or M > S:
        raise ValueError(f"agg_idx: expected 1 <= |Z_agg| <= |Z*| = {S}, got {M}")
    xp, a = _checks.values(agg_idx)
    ok = (a.min() >= 0) & (a.max() < S)
    msg = f"expected indices in [0, {S}), got [{{}}, {{}}]"
    _checks.check("agg_idx", ok, msg, a.min(), a.max())
    distinct = xp.all(xp.diff(xp.sort(a)) != 0)
    _checks.check("agg_idx", distinct, "expected distinct indices")
    _check_kernel(kernel)
    for name in ("variance", "lengthscale"):
        _checks.positive(name, _checks.as_array(name, getattr(kernel, name), ndim=0))
    noise_var = _checks.positive("noise_var", _checks.as_array("noise_var", noise_var, ndim=1))
    _checks.nonempty("noise_var", noise_var)
    ZA = ZS[agg_idx]
    diff = ZS[:, None, :] - ZA[None, :, :]
    D2 = jnp.sum(diff * diff, axis=-1)
    order = jnp.argsort(D2, axis=1, stable=True).astype(jnp.int32)
    rank_dtype = jnp.int16 if M < 2**15 else jnp.int32
    rank = jnp.argsort(order, axis=1).astype(rank_dtype).T
    return Params(
        ZS=ZS,
        agg_idx=agg_idx.astype(jnp.int32),
        kernel=jax.tree_util.tree_map(lambda v: jnp.asarray(v).astype(dtype), kernel),
        noise_var=noise_var.astype(dtype),
        D2_SA=D2,
        order_SA=order,
        rank_AS=rank,
    )


def f2(x, variance):
    """Steady-state NN variance ``f2(x) = sigma_f^2 x / (sigma_f^2 + x)`` (Lemma 3.4.1), with
    ``sigma_f^2 = variance``."""
    return variance * x / (variance + x)


class Constants(NamedTuple):
    """Derived constants; ``(n,)`` per agent, ``()`` global.

    Attributes:
      phi, psi, chi, f2, beta_psi, beta_r: ``(n,)``.
      mu_chi, c, sigma_h2, sigma_chi2, sigma_chi2_minus, eps_plus: ``()``
        (``eps_plus = inf`` when ``V_+`` is empty).
      v_plus: ``(n,)`` bool, membership of ``V_+``.
    """

    phi: jax.Array
    psi: jax.Array
    chi: jax.Array
    f2: jax.Array
    beta_psi: jax.Array
    beta_r: jax.Array
    mu_chi: jax.Array
    c: jax.Array
    sigma_h2: jax.Array
    sigma_chi2: jax.Array
    sigma_chi2_minus: jax.Array
    eps_plus: jax.Array
    v_plus: jax.Array


def _constants(noise_var, variance) -> Constants:
    phi = variance + noise_var
    psi = variance / phi
    chi = 1.0 / noise_var + 1.0 / variance
    mu_chi = jnp.mean(chi)
    sigma_h2 = 1.0 / jnp.mean(1.0 / noise_var)
    c = variance / (variance + sigma_h2)
    v_plus = c * variance - psi > 0
    eps_plus = jnp.min(jnp.where(v_plus, c * variance - psi, jnp.inf))
    return Constants(
        phi=phi,
        psi=psi,
        chi=chi,
        f2=f2(noise_var, variance),
        beta_psi=jnp.mean(1.0 / phi) - 1.0 / phi,
        beta_r=(variance + noise_var) / (variance**2 * noise_var**2),
        mu_chi=mu_chi,
        c=c,
        sigma_h2=sigma_h2,
        sigma_chi2=jnp.sum((chi + mu_chi) ** 2),
        sigma_chi2_minus=jnp.sum((chi - mu_chi) ** 2),
        eps_plus=eps_plus,
        v_plus=v_plus,
    )


def constants(noise_var, variance) -> Constants:
    """Derived constants for noise variances ``(n,)`` and signal variance ``()`` (the chapter's
    sigma_f^2, ``kernel.variance``).

    Returns:
      :class:`Constants`.
    """
    noise_var = _checks.positive("noise_var", _checks.as_array("noise_var", noise_var, ndim=1))
    _checks.nonempty("noise_var", noise_var)
    variance = _checks.positive("variance", _checks.as_array("variance", variance, ndim=0))
    return _constants(noise_var, variance)


def eq34_lhs(noise_var, variance, *, minus: bool = False):
    """Left side of (3.4), ``sigma_chi^2 / (mu_chi^2 eps_+)`` (``inf`` if ``V_+`` is empty)."""
    k = _constants(noise_var, variance)
    s2 = k.sigma_chi2_minus if minus else k.sigma_chi2
    return s2 / (k.mu_chi**2 * k.eps_plus)


def default_grid(dtype=None):
    """Upward scan grid for (3.4): step 0.01 on [1, 10], then geometric up to 1e7."""
    g = np.concatenate([np.linspace(1.0, 10.0, 901), np.geomspace(10.0, 1e7, 3001)[1:]])
    return jnp.asarray(g, dtype)


def choose_variance(
    noise_var, rule: str = "fixed", *, value=3.0, grid=None, Z=None, y=None, kernel=None
):
    """Signal variance (the chapter's sigma_f^2) by one of the rules of choices A4.

    * ``"eq3.4"``: smallest grid value ``>= 1`` satisfying (3.4) as printed (``+`` in
      ``sigma_chi^2``); ``nan`` if no grid value does.
    * ``"eq3.4_minus"``: the same with ``sigma_chi^2 = sum (chi - mu_chi)^2``.
    * ``"fixed"``: ``value``.
    * ``"ml_max"``: every agent maximises its log marginal likelihood over ``grid`` on its own
      data ``(Z[i], y[i])`` (``kernel`` with its variance replaced by each grid value, the agent's
      noise variance), then the max over agents (max-consensus, Sec. 3.3.4), then the max with 1
      -- a simple grid version.

    Args:
      noise_var: ``(n,)`` noise variances (> 0).
      rule: one of the names above.
      value: the ``"fixed"`` value.
      grid: ``(G,)`` increasing candidate values (default :func:`default_grid`, or a geometric
        grid on [0.05, 50] for ``"ml_max"``).
      Z: ``(n, t0, 2)`` local inputs (``"ml_max"`` only).
      y: ``(n, t0)`` local observations (``"ml_max"`` only).
      kernel: the ``gp.kernels.Stationary`` of ``"ml_max"`` (its variance is the one scanned);
        default ``gp.kernels.RBF(1.0, 0.5)``, the Sec. 3.5 length scale.

    Returns:
      ``()`` the chosen signal variance (traceable; vmap over noise draws).
    """
    rules = ("eq3.4", "eq3.4_minus", "fixed", "ml_max")
    if rule not in rules:
        raise ValueError(f"rule: expected one of {rules}, got {rule!r}")
    noise_var = _checks.positive("noise_var", _checks.as_array("noise_var", noise_var, ndim=1))
    _checks.nonempty("noise_var", noise_var)
    dtype = noise_var.dtype
    if rule == "fixed":
        return _checks.positive("value", jnp.asarray(value, dtype))
    if rule == "ml_max":
        if Z is None or y is None:
            raise ValueError("Z: rule 'ml_max' needs local data Z (n, t0, 2) and y (n, t0)")
        Z = _checks.as_array("Z", Z, ndim=3)
        y = _checks.as_array("y", y, ndim=2)
        if Z.shape[:2] != y.shape or Z.shape[0] != noise_var.shape[0]:
            raise ValueError(f"y: expected shape {Z.shape[:2]} matching Z, got {y.shape}")
        g = jnp.geomspace(0.05, 50.0, 200).astype(dtype) if grid is None else jnp.asarray(grid)
        kernel = _check_kernel(kernels.RBF(1.0, 0.5) if kernel is None else kernel)
        base = jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype), kernel)

        def per_agent(Zi, yi, si):
            lml = exact.log_marginal_likelihood
            ll = jax.vmap(lambda s: lml(base.replace(variance=s), Zi, yi, si))
            return g[jnp.argmax(ll(g))]

        best = jax.vmap(per_agent)(Z, y, noise_var)
        return jnp.maximum(jnp.max(best), 1.0)
    g = default_grid(dtype) if grid is None else _checks.as_array("grid", grid, ndim=1)
    rhs = jnp.min(noise_var) / jnp.max(noise_var)
    lhs = jax.vmap(lambda s: eq34_lhs(noise_var, s, minus=rule == "eq3.4_minus"))(g)
    ok = (lhs <= rhs) & (g >= 1.0)
    return jnp.where(jnp.any(ok), g[jnp.argmax(ok)], jnp.nan)
