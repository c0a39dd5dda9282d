"""Product-of-experts rules: combine M GP experts' predictions at m test points.

Every rule takes the experts' means and variances, shape (M, m), and returns the aggregated
``(mean (m,), var (m,))``. With expert precisions ``p_i = 1 / var_i`` and weights ``beta_i``:

* PoE (Hinton 2002): ``1/var = sum_i p_i``, ``mean = var sum_i p_i mu_i``
* gPoE (Cao & Fleet 2014): ``1/var = sum_i beta_i p_i``, ``mean = var sum_i beta_i p_i mu_i``,
  default ``beta_i = 1/M``; this is the 1/n-weighted PoE of the dissertation, Ch. 3,
  eqs. (3.2)-(3.3)
* BCM (Tresp 2000): ``1/var = sum_i p_i + (1 - M) / prior_var``, PoE mean formula
* rBCM (Deisenroth & Ng 2015): ``beta_i = 1/2 (log prior_var - log var_i)``,
  ``1/var = sum_i beta_i p_i + (1 - sum_i beta_i) / prior_var``
* GRBCM (Liu et al. 2018, ICML, eq. 19): a communication expert ``(mu_c, var_c)`` trained on
  the shared set X_c and experts trained on X_c U X_i with ``beta_1 = 1`` (first augmented
  expert), ``beta_i = 1/2 (log var_c - log var_i)`` for the others,
  ``1/var = sum_i beta_i p_i + (1 - sum_i beta_i) / var_c`` and
  ``mean = var (sum_i beta_i p_i mu_i + (1 - sum_i beta_i) mu_c / var_c)``.

Whether the variances include observation noise is the caller's choice; ``prior_var`` must
be on the same footing (prior variance of f, plus the noise if the experts' variances have it).

The BCM's precision ``sum_i p_i + (1 - M) / prior_var`` is positive when ``prior_var`` is at
least every expert's variance (experts conditioned from the same prior; then
``sum_i p_i >= M / prior_var``), but not in general: ``bcm`` rejects a ``prior_var`` for which
it is not positive. rBCM's and GRBCM's precisions are positive for all positive variances
(each term ``beta_i (p_i - 1/prior_var)`` is >= 0).

Under ``jit`` without checked mode (``safejax.checked``) a rule fed non-positive variances, or a
BCM with a non-positive precision, returns NaN means and variances at the affected test points
instead of plausible numbers.
"""

from __future__ import annotations

import jax.numpy as jnp

from safejax import _checks

__all__ = ["poe", "gpoe", "bcm", "rbcm", "grbcm"]


def _experts(means, variances):
    means = _checks.as_array("means", means, ndim=2)
    variances = _checks.positive("variances", _checks.as_array("variances", variances, ndim=2))
    if means.shape != variances.shape:
        raise ValueError(
            f"variances: expected shape {means.shape} to match means, got {variances.shape}"
        )
    _checks.nonempty("means", means)
    dtype = jnp.result_type(means, variances, 1.0)
    return means.astype(dtype), variances.astype(dtype)


def _per_point(name, value, m, *, positive=True):
    value = _checks.as_array(name, value, ndim=(0, 1))
    if positive:
        value = _checks.positive(name, value)
    if value.ndim == 1 and value.shape[0] != m:
        raise ValueError(f"{name}: expected shape ({m},) or a scalar, got {value.shape}")
    return jnp.broadcast_to(value, (m,))


def _weighted(means, variances, beta, prior_prec_weight=None, prior_mean_term=None):
    prec = beta / variances
    total = jnp.sum(prec, axis=0)
    num = jnp.sum(prec * means, axis=0)
    if prior_prec_weight is not None:
        total = total + prior_prec_weight
    if prior_mean_term is not None:
        num = num + prior_mean_term
    var = 1.0 / total
    # bad input under jit (unchecked): NaN rather than a plausible (negative) variance
    bad = jnp.any(~(variances > 0), axis=0) | (total < 0)
    return jnp.where(bad, jnp.nan, var * num), jnp.where(bad, jnp.nan, var)


def poe(means, variances):
    """Product of experts.

    Args:
      means: (M, m) expert means.
      variances: (M, m) expert variances (> 0).

    Returns:
      ``(mean (m,), var (m,))``.
    """
    means, variances = _experts(means, variances)
    return _weighted(means, variances, 1.0)


def gpoe(means, variances, beta=None):
    """Generalised product of experts.

    Args:
      means: (M, m) expert means.
      variances: (M, m) expert variances (> 0).
      beta: weights, scalar, (M,) or (M, m) (>= 0); default 1/M.

    Returns:
      ``(mean (m,), var (m,))``.
    """
    means, variances = _experts(means, variances)
    M = means.shape[0]
    if beta is None:
        beta = jnp.asarray(1.0 / M, means.dtype)
    beta = _checks.positive("beta", _checks.as_array("beta", beta, ndim=(0, 1, 2)), allow_zero=True)
    if beta.ndim == 1:
        if beta.shape[0] != M:
            raise ValueError(f"beta: expected shape ({M},), got {beta.shape}")
        beta = beta[:, None]
    elif beta.ndim == 2 and beta.shape != means.shape:
        raise ValueError(f"beta: expected shape {means.shape}, got {beta.shape}")
    return _weighted(means, variances, beta.astype(means.dtype))


def bcm(means, variances, prior_var):
    """Bayesian committee machine.

    Args:
      means: (M, m) expert means.
      variances: (M, m) expert variances (> 0).
      prior_var: (m,) or scalar prior variance at the test points (> 0), with a positive
        precision ``sum_i 1/var_i + (1 - M)/prior_var`` (e.g. ``prior_var >= max_i var_i``).

    Returns:
      ``(mean (m,), var (m,))``.
    """
    means, variances = _experts(means, variances)
    M, m = means.shape
    prior_var = _per_point("prior_var", prior_var, m).astype(means.dtype)
    prior_term = (1.0 - M) / prior_var
    total = jnp.sum(1.0 / variances, axis=0) + prior_term
    _checks.check(
        "prior_var",
        total > 0,
        "expected a prior variance with a positive BCM precision sum_i 1/var_i + (1 - M)/prior_var"
        " (true when prior_var >= every expert's variance), got a minimum precision of {}",
        jnp.min(total),
    )
    return _weighted(means, variances, 1.0, prior_term)


def rbcm(means, variances, prior_var):
    """Robust Bayesian committee machine, ``beta_i = 1/2 (log prior_var - log var_i)``.

    Args:
      means: (M, m) expert means.
      variances: (M, m) expert variances (> 0).
      prior_var: (m,) or scalar prior variance at the test points (> 0).

    Returns:
      ``(mean (m,), var (m,))``.
    """
    means, variances = _experts(means, variances)
    prior_var = _per_point("prior_var", prior_var, means.shape[1]).astype(means.dtype)
    beta = 0.5 * (jnp.log(prior_var) - jnp.log(variances))
    return _weighted(means, variances, beta, (1.0 - jnp.sum(beta, axis=0)) / prior_var)


def grbcm(means, variances, comm_mean, comm_var):
    """Generalised robust BCM with a communication expert.

    Args:
      means: (M, m) means of the experts trained on X_c U X_i (the first gets beta = 1).
      variances: (M, m) their variances (> 0).
      comm_mean: (m,) mean of the communication expert (trained on X_c).
      comm_var: (m,) variance of the communication expert (> 0).

    Returns:
      ``(mean (m,), var (m,))``.
    """
    means, variances = _experts(means, variances)
    m = means.shape[1]
    comm_mean = _per_point("comm_mean", comm_mean, m, positive=False).astype(means.dtype)
    comm_var = _per_point("comm_var", comm_var, m).astype(means.dtype)
    beta = 0.5 * (jnp.log(comm_var) - jnp.log(variances))
    beta = beta.at[0].set(1.0)
    rest = 1.0 - jnp.sum(beta, axis=0)
    return _weighted(means, variances, beta, rest / comm_var, rest * comm_mean / comm_var)
