"""Orthant probabilities ``P(z_1 > 0, ..., z_m > 0)``, ``z ~ N(mean, cov)``, with less arithmetic
than plain Monte Carlo at equal accuracy (second source, Sec. 4's ``xi_m``; an option beside
``path_safety.mc_orthant``, which stays the reproductions' estimator).

* :func:`genz_weights`: Genz's separation-of-variables estimator (A. Genz, "Numerical computation
  of multivariate normal probabilities", J. Comput. Graph. Stat. 1, 1992). With ``z = mean + L e``
  (``L`` lower triangular) the event is ``e_i > a_i(e_<i) = -(mean_i + sum_{j<i} L_ij e_j) / L_ii``
  for every i, so

      P = E[ prod_i Phi(-a_i(e_<i)) ],   e_i ~ N(0, 1) truncated to (a_i, inf),

  one normal CDF and one quantile per dimension per sample (``lax.scan`` over dimensions). The
  weight is exact in the first dimension and whenever the coordinates are independent (zero
  variance there), and in general far less variable than the indicator of plain Monte Carlo.
* :func:`rqmc_uniforms` (``planning.qmc``): randomized quasi-Monte Carlo inputs, Sobol points
  under independent random digital shifts; each replica is an unbiased estimate, their spread
  gives an honest standard error.
* :func:`genz_orthant`: the estimate and its standard error from plain or randomized QMC inputs.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax.scipy.special import ndtr, ndtri

from safejax import _checks
from safejax.planning import path_safety
from safejax.planning._path_checks import _check_gaussian
from safejax.planning.qmc import replica_stderr, rqmc_uniforms

__all__ = ["genz_weights", "rqmc_uniforms", "genz_orthant"]


def genz_weights(mean, L, u, valid=None):
    """Genz's per-sample weights ``prod_i Phi(-a_i)`` (module doc); their mean is the estimate.

    Args:
      mean: (m,) mean of z.
      L: (m, m) lower Cholesky factor of z's covariance (positive diagonal where ``valid``).
      u: (N, m) uniforms in (0, 1) (pseudo-random or QMC).
      valid: optional (m,) bool; coordinates outside it impose nothing (padding).

    Returns:
      (N,) weights in [0, 1].
    """
    m = mean.shape[0]
    valid = jnp.ones((m,), bool) if valid is None else valid
    dt = mean.dtype
    tiny = jnp.finfo(dt).tiny
    n = u.shape[0]

    def body(carry, i):
        e, w = carry
        li = L[i]
        s = e @ li  # sum_{j<i} L_ij e_j (e_j = 0 for j >= i)
        diag = jnp.where(valid[i], li[i], 1.0)
        a = -(mean[i] + s) / diag
        t = jnp.where(valid[i], ndtr(-a), 1.0)  # P(e_i > a_i)
        v = jnp.clip(t * (1.0 - u[:, i]), tiny, 1.0)  # the truncated normal's upper-tail mass
        ei = jnp.where(valid[i] & (t > 0), -ndtri(v), 0.0)
        return (e.at[:, i].set(ei), w * t), None

    init = (jnp.zeros((n, m), dt), jnp.ones((n,), dt))
    (_, w), _ = jax.lax.scan(body, init, jnp.arange(m))
    return w


@functools.partial(jax.jit, static_argnames=("n_samples", "replicas", "qmc"))
def _genz_orthant(key, mean, cov, n_samples, replicas, qmc):
    m = mean.shape[0]
    dt = mean.dtype
    L, _ = path_safety.sampling_factor(cov, jnp.ones((m,), bool))
    if qmc:
        u = rqmc_uniforms(key, n_samples, m, replicas, dt)
        w = jax.vmap(lambda uu: genz_weights(mean, L, uu))(u).reshape(-1)
        p = jnp.mean(w)
        se = replica_stderr(w, replicas) if replicas > 1 else jnp.nan
    else:
        u = jax.random.uniform(key, (n_samples, m), dt, jnp.finfo(dt).eps, 1.0)
        w = genz_weights(mean, L, u)
        p = jnp.mean(w)
        se = jnp.std(w, ddof=1) / jnp.sqrt(n_samples) if n_samples > 1 else jnp.nan
    ok = jnp.all(jnp.isfinite(L)) & jnp.all(jnp.isfinite(mean))
    return jnp.where(ok, p, jnp.nan), jnp.where(ok, se, jnp.nan)


def genz_orthant(key, mean, cov, n_samples: int, *, qmc: bool = True, replicas: int = 8):
    """Second source, Sec. 4: Genz's estimate of ``P(z > 0)``, ``z ~ N(mean, cov)``, and its
    standard error.

    The covariance is factored as in ``mc_orthant`` (``path_safety.sampling_factor``: the first
    jitter of ``sampling_jitters`` that factors); NaN when none does or the mean is not finite.
    The inputs are checked as in ``mc_orthant`` (eagerly, and in checked mode under ``jit``): a
    non-finite mean or covariance, an asymmetric one or one that is not positive definite up to
    the tolerance raises a ``ValueError`` naming ``mean`` / ``cov``.

    Args:
      key: PRNG key.
      mean: (m,) mean.
      cov: (m, m) symmetric positive definite covariance (``PSD_TOL`` of its dtype).
      n_samples: points per replica (QMC; a power of 2 gives balanced nets) or samples.
      qmc: randomized Sobol inputs (``replicas`` independent digital shifts; the standard error
        is the replicas' spread) or pseudo-random ones (the standard error of the N weights).
      replicas: independent shifts (>= 2 for a standard error).

    Returns:
      ``(p, stderr)``.
    """
    n_samples = _checks.count("n_samples", n_samples)
    replicas = _checks.count("replicas", replicas)
    mean, cov = _check_gaussian(mean, cov, definite=True)  # mc_orthant's checks
    return _genz_orthant(key, mean, cov, n_samples, replicas, bool(qmc))
