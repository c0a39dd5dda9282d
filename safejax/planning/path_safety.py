"""Safety of a path under a GP safety field (seed 2, Sections 4-5 and A.4).

The safety field g is a GP; a point is safe when ``g(x) > 0``. For discretization points
``t_1..t_m`` of a path tau with joint posterior values ``z_i = g(tau(t_i))`` (latent f, not
noisy observations), the safety cost is

    xi_m(tau) = P(z_1 > 0, ..., z_m > 0)                                 (seed 2, Sec. 4)

under the joint posterior, correlations along the path included. Estimators, one result type:

* ``mc_orthant``: the Monte Carlo orthant probability of a Gaussian vector (a fixed
  discretization); the building block everything else calls.
* ``union_bound`` / ``confidence_tube``: the conservative marginal checks of the dissertation
  (Ch. 4, Lemma 4.4.1): ``1 - sum_i Phi(-mu_i / sigma_i) <= xi`` and
  ``min_i mu_i - gamma sigma_i > 0``.
* ``path_safety(..., EstimatorOptions(method="equidistant"))``: the points at a given maximum
  spacing (Table 1's "equidistant coarse / fine" at 0.012 / 0.006).
* ``path_safety(..., EstimatorOptions(method="adaptive"))``: Algorithm 1
  (``safejax.planning.adaptive``) on a dense candidate grid in arc length.
* ``bisection_fractions`` + ``adaptive.sequential_orthant``: the bisection-grid benchmark of A.4.3.
* ``until_indefinite``: the equidistant baseline of Table A.1 that refines until the predictive
  covariance is numerically indefinite and reports the last valid estimate.

The options of every estimator are one record, ``options.EstimatorOptions``. Random draws come
from ``key``; vmap over keys and paths (``jax.vmap`` of ``path_safety`` with the options fixed).
Inputs are checked at this boundary when they are concrete. ``positions`` and ``estimate`` are
the two halves of ``path_safety`` that ``prm`` batches over many paths.
"""

from __future__ import annotations

import functools
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import ndtr

from safejax import _checks
from safejax import gp as _gp
from safejax.gp import exact as _exact
from safejax.planning import adaptive as _adaptive
from safejax.planning import paths as _paths
from safejax.planning import qmc as _qmc
from safejax.planning._path_checks import (
    PSD_TOL,
    SAMPLING_JITTER,
    _check_eps,
    _check_gaussian,
    _check_path,
    _check_posterior,
    _check_sampling,
    _gp_dims,
    sampling_jitters,
)
from safejax.planning.options import PATH_METHODS, EstimatorOptions, resolve
from safejax.planning.path_baselines import bisection_fractions, until_indefinite

__all__ = [
    "PathSafety",
    "mc_orthant",
    "sampling_factor",
    "union_bound",
    "confidence_tube",
    "gaussian_tail_factor",
    "adaptive",
    "path_safety",
    "path_posterior",
    "input_dim",
    "positions",
    "estimate",
    "bisection_fractions",
    "until_indefinite",
    "PSD_TOL",
    "SAMPLING_JITTER",
    "sampling_jitters",
]


class PathSafety(NamedTuple):
    """Safety estimate of one path (every method fills every field).

    Attributes:
      prob: estimated ``xi(tau)`` (for "tube": 1.0 if the tube test passes, else 0.0); NaN when
        the path's posterior is not finite or no sampling jitter factors its covariance.
      stderr: Monte Carlo standard error of ``prob`` (0 for the deterministic methods; NaN with
        a NaN ``prob``).
      n_points: number of discretization points used.
      s: (capacity,) arc-length positions of the points in the order they were used; NaN padding.
      residual: the largest residual risk at termination ("adaptive"; NaN otherwise).
      converged: "adaptive": stopped by Eq. (5); "equidistant": the spacing fit in ``max_points``;
        deterministic methods: True.
      jitter: the relative diagonal jitter (a fraction of ``max_i cov_ii``) the samples were
        drawn with: "equidistant" the first rung of ``sampling_jitters`` that factored,
        "adaptive" the nugget ``SAMPLING_JITTER`` of its sequential conditioning, 0 for the
        deterministic methods.
    """

    prob: jax.Array
    stderr: jax.Array
    n_points: jax.Array
    s: jax.Array
    residual: jax.Array
    converged: jax.Array
    jitter: jax.Array


# ----------------------------------------------------------------------------------------------
# fixed discretizations


def sampling_factor(cov, valid):
    """Lower Cholesky factor of ``cov + j s I`` (masked rows: identity) for the first relative
    jitter ``j`` of ``sampling_jitters`` that factors (``s = max_i cov_ii``); NaN if none does
    (``gp.exact.first_cholesky``). Returns ``(L (m, m), j ())``."""
    scale = jnp.maximum(jnp.max(jnp.abs(jnp.diagonal(cov))), jnp.finfo(cov.dtype).tiny)
    jitters = jnp.asarray(sampling_jitters(cov.dtype), cov.dtype) * scale
    sym = 0.5 * (cov + cov.T)  # as jnp.linalg.cholesky symmetrizes
    padded = sym + jnp.diag(jnp.where(valid, 0.0, 1.0).astype(cov.dtype))
    L, jitter = _exact.first_cholesky(padded, jitters, unit=valid.astype(cov.dtype))
    return L, jitter / scale


def warn_jitter(jitter, what: str = "mc_orthant") -> None:
    """Warn (``RuntimeWarning``, eager values only) when a sampling factorization needed more
    than the nugget ``SAMPLING_JITTER``: the samples then come from a covariance that differs
    from the given one by that fraction of its largest variance."""
    if _checks.is_concrete(jitter):
        j = float(np.max(np.asarray(jitter)))
        if j > SAMPLING_JITTER * (1 + 1e-6):
            warnings.warn(
                f"{what}: the covariance factored only with a relative jitter of {j:.0e} (the "
                f"nugget is {SAMPLING_JITTER:.0e}); the estimate is that of cov + {j:.0e} "
                "max_i cov_ii I. Use float64 for tighter covariances.",
                RuntimeWarning,
                stacklevel=3,
            )


def _nan_unless(ok, *xs):
    """``xs`` where ``ok``, NaN otherwise (a failed factorization or a non-finite input)."""
    return tuple(jnp.where(ok, x, jnp.nan) for x in xs)


@functools.partial(jax.jit, static_argnames=("n_samples", "qmc", "replicas"))
def _mc_orthant(key, mean, cov, n_samples: int, mask=None, qmc=False, replicas=8):
    m = mean.shape[0]
    valid = jnp.ones((m,), bool) if mask is None else mask
    pair = valid[:, None] & valid[None, :]
    cov = jnp.where(pair, cov, 0.0)
    L, jitter = sampling_factor(cov, valid)
    if qmc:
        e = _qmc.rqmc_normals(key, n_samples, m, replicas, mean.dtype)
    else:
        e = jax.random.normal(key, (n_samples, m), jnp.float32).astype(mean.dtype)
    z = mean + e @ L.T
    safe = jnp.all((z > 0) | ~valid, axis=1).astype(mean.dtype)
    p = jnp.mean(safe)
    se = _qmc.replica_stderr(safe, replicas) if qmc else jnp.sqrt(p * (1.0 - p) / n_samples)
    ok = jnp.all(jnp.isfinite(L)) & jnp.all(jnp.isfinite(jnp.where(valid, mean, 0.0)))
    return (*_nan_unless(ok, p, se), jitter)


def mc_orthant(key, mean, cov, n_samples: int, mask=None, *, qmc=False, replicas=8):
    """Second source, Sec. 4: Monte Carlo estimate of the orthant probability
    ``P(z_1 > 0, ..., z_m > 0)``.

    ``z ~ N(mean, cov)`` is sampled as ``mean + chol(cov + j I) e`` with ``e ~ N(0, I)`` and a
    relative jitter ``j = 1e-6 max_i cov_ii`` (choices B2), raised x10 at a time while the
    factorization fails (``sampling_jitters``: up to 1e-2 in float32, whose posterior
    covariances are indefinite by ~1e-5 .. 1e-3 of their scale); the estimate is the fraction of
    samples with every coordinate positive (seed 2, Sec. 4 / A.4.1). When no jitter factors or
    ``mean`` is not finite (possible only for traced inputs that skipped the checks), ``p`` and
    ``stderr`` are NaN, never a silent 0.

    Args:
      key: PRNG key.
      mean: (m,) mean.
      cov: (m, m) covariance, symmetric positive definite up to the tolerance ``PSD_TOL``
        of its dtype (checked eagerly, and in checked mode under ``jit``).
      n_samples: N >= 1, a Python int (static).
      mask: optional (m,) bool, the coordinates that count (padding rows where False are left
        out exactly: fixed shapes for a batch of paths with different numbers of points).
      qmc: randomized Sobol normals (``qmc.rqmc_normals``, beyond the paper) instead of
        pseudo-random ones; ``replicas`` independent shifts (>= 2, dividing N).

    Returns:
      ``(p, stderr)``: the estimate and its standard error: binomial ``sqrt(p (1 - p) / N)``,
      or the replicas' spread under ``qmc``. An eager call warns (``RuntimeWarning``) when the
      factorization needed a jitter above ``SAMPLING_JITTER``: the estimate is then that of
      the covariance plus that jitter (``path_safety`` records it in ``PathSafety.jitter``).
    """
    n_samples, qmc, replicas = _check_sampling(n_samples, qmc=qmc, replicas=replicas)
    mean, cov = _check_gaussian(mean, cov, definite=True)
    if mask is not None:
        mask = jnp.asarray(mask)
        if mask.shape != mean.shape or mask.dtype != bool:
            raise ValueError(
                f"mask: expected a bool array of shape {mean.shape}, got {mask.dtype} {mask.shape}"
            )
    p, se, jitter = _mc_orthant(key, mean, cov, n_samples, mask, qmc, replicas)
    warn_jitter(jitter)
    return p, se


def _marginal_sd(var):
    return jnp.sqrt(jnp.maximum(var, 0.0))


def _union_bound(mean, var):
    sd = _marginal_sd(var)
    fail = jnp.where(sd > 0, ndtr(-mean / jnp.where(sd > 0, sd, 1.0)), (mean <= 0) * 1.0)
    return jnp.clip(1.0 - jnp.sum(fail), 0.0, 1.0)


def union_bound(mean, var):
    """Second source, union-bound baseline: ``max(0, 1 - sum_i P(z_i <= 0))`` <= ``P(all z_i > 0)``
    (Boole).

    Args:
      mean: (m,) marginal means; var: (m,) marginal variances >= 0 (0 = deterministic). A
        negative variance is rejected (it would read as certainty), except rounding of
        ``PSD_TOL[dtype] max_i var_i`` (a float32 posterior covariance's diagonal).

    Returns:
      The bound, a scalar in [0, 1].
    """
    mean = _checks.as_array("mean", mean, ndim=1)
    var = _checks.as_array("var", var, ndim=1)
    _checks.same_leading("mean", mean, "var", var)
    if var.size:
        xp, v = _checks.values(var)
        tol = PSD_TOL[np.dtype(jnp.result_type(var.dtype, jnp.float32))]
        ok = xp.min(v) >= -tol * xp.max(xp.abs(v))
        _checks.check("var", ok, "expected variances >= 0, got min {}", xp.min(v))
    return _union_bound(mean, var)


def gaussian_tail_factor(eps):
    """Second source, Lemma 6: ``alpha(eps) = sqrt(2 log(1/eps))``: ``2 Phi(-alpha) <= eps``.

    The same Gaussian tail as the dissertation's confidence factor: with ``gamma = alpha(eps)``
    the per-point failure probability ``e^{-gamma^2 / 2}`` of Lemma 4.4.1 is ``eps``.
    """
    eps = _check_eps(eps)
    return jnp.sqrt(2.0 * jnp.log(1.0 / eps))


def confidence_tube(mean, var, gamma):
    """Second source, tube baseline: deterministic test ``min_i (mu_i - gamma sigma_i) > 0``
    (dissertation Ch. 4).

    Args:
      mean: (m,) marginal means; var: (m,) marginal variances; gamma: confidence factor >= 0.

    Returns:
      bool scalar: every point's lower confidence bound is positive.
    """
    mean = _checks.as_array("mean", mean, ndim=1)
    var = _checks.as_array("var", var, ndim=1)
    _checks.same_leading("mean", mean, "var", var)
    gamma = _checks.positive("gamma", gamma, allow_zero=True)
    return jnp.all(mean - gamma * _marginal_sd(var) > 0)


# ----------------------------------------------------------------------------------------------
# Algorithm 1 on a given joint Gaussian


def adaptive(
    key, mean, cov, options: EstimatorOptions = EstimatorOptions()
) -> _adaptive.AdaptiveResult:
    """Second source, Alg. 1: adaptive cost evaluation on K ordered candidates of a path.

    Args:
      key: PRNG key.
      mean: (K,) joint posterior mean of the safety field at the candidates, in path order
        (K >= 2; the end points are candidates 0 and K - 1).
      cov: (K, K) joint covariance, positive semi-definite (singular allowed).
      options: ``options.EstimatorOptions``, read for Eq. (5)'s tolerance ``eps`` in (0, 1)
        (may be traced), N = ``n_samples`` and the capacity m_max = ``max_points`` (static),
        ``stop_rule`` ("point": ``r_hat < eps``; "ucb": ``r_hat + 2 se < eps``, Fig. A.15),
        ``selection`` ("greedy": argmax over all candidates; "intervals": Fig. A.2 cache),
        ``estimator`` ("indicator", the paper; "rao_blackwell", lower-variance residual
        risks; "genz", Genz's separation of variables in the selection order, every estimate
        lower variance: ``sequential``) and ``qmc`` / ``replicas`` (randomized Sobol normals in
        ``replicas`` shifts, ``adaptive_orthant``); the other fields are not read. Bad options
        raise a ``ValueError`` naming the field.

    Returns:
      ``adaptive.AdaptiveResult`` (probability, points, residual-risk trace, MC standard error,
      converged flag).
    """
    options = resolve(options, num_candidates=None)  # the candidates are the K given
    eps = _check_eps(options.eps)
    mean, cov = _check_gaussian(mean, cov, definite=False)
    if mean.shape[0] < 2:
        raise ValueError(f"mean: expected at least two candidates, got {mean.shape[0]}")
    return _algorithm1(key, mean, cov, eps, options)


# the fields of EstimatorOptions that are (static) keyword arguments of adaptive_orthant
_ALGORITHM1 = ("n_samples", "max_points", "stop_rule", "selection", "estimator", "qmc", "replicas")


def _algorithm1(key, mean, cov, eps, options: EstimatorOptions) -> _adaptive.AdaptiveResult:
    """``adaptive.adaptive_orthant`` (no checks) with the settings ``_ALGORITHM1`` of
    ``options``."""
    settings = {name: getattr(options, name) for name in _ALGORITHM1}
    return _adaptive.adaptive_orthant(key, mean, cov, eps, **settings)


# ----------------------------------------------------------------------------------------------
# paths under a GP posterior


def input_dim(post) -> int:
    """The input dimension d of a ``gp.Posterior`` of the safety field, which every path and
    configuration must have (``ValueError`` naming ``post`` for anything else)."""
    return _gp_dims(post)


def path_posterior(post, path, s, mask=None):
    """Joint posterior of the latent safety field at arc-length positions ``s`` of a path.

    Returns:
      ``(points (k, d), mean (k,), cov (k, k))``.
    """
    _check_posterior(post, _checks.as_array("path", path, ndim=2))
    pts = _paths.points_at(path, s, mask)
    mean, cov = _gp.predict(post, pts, full_cov=True)
    return pts, mean, cov


def positions(path, mask, spacing, options: EstimatorOptions):
    """Arc-length positions (C,) a method evaluates on a path, their validity mask and "fits".

    "equidistant": ``options.max_points`` slots, the first m at most ``spacing`` apart (NaN
    after; "fits": m points sufficed); every other method: ``options.num_candidates`` (an int)
    equally spaced candidates. ``path`` (P, d) with ``mask`` (P,) or None; ``spacing`` may be
    traced; ``options`` is read for ``method``, ``num_candidates`` and ``max_points``.
    """
    L = _paths.length(path, mask)
    if options.method != "equidistant":
        num = options.num_candidates
        s = jnp.linspace(0.0, 1.0, num, dtype=path.dtype) * L
        return s, jnp.ones((num,), bool), jnp.asarray(True)
    max_points = options.max_points
    need = jnp.ceil(L / spacing - 1e-9).astype(jnp.int32) + 1  # (rounding of L / spacing)
    m = jnp.clip(need, 2, max_points)
    i = jnp.arange(max_points)
    valid = i < m
    s = jnp.where(valid, L * i / jnp.maximum(m - 1, 1), jnp.nan)
    return s, valid, need <= max_points


def estimate(key, s, valid, fits, mean, cov, eps, gamma, options: EstimatorOptions) -> PathSafety:
    """Second source, Sec. 4: one method on the joint posterior at the ``positions`` of a path.

    Args:
      key: PRNG key; s, valid, fits: from ``positions``.
      mean: (C,) and cov: (C, C) the joint posterior of the safety field at ``s``.
      eps, gamma: Eq. (5)'s tolerance and the tube factor (arrays or Python floats).
      options: read for its static fields (``method``, ``n_samples``, ``max_points``,
        ``stop_rule``, ``selection``, ``estimator``, ``qmc``, ``replicas``); under ``jit`` pass
        ``options.static()`` as a static argument.

    Returns:
      ``PathSafety``.
    """
    method, n_samples = options.method, options.n_samples
    qmc, replicas = options.qmc, options.replicas
    dtype = mean.dtype
    nan = jnp.asarray(jnp.nan, dtype)
    if method == "equidistant":
        p, se, jitter = _mc_orthant(key, mean, cov, n_samples, valid, qmc, replicas)
        return PathSafety(p, se, jnp.sum(valid).astype(jnp.int32), s, nan, fits, jitter)
    if method == "adaptive":
        res = _algorithm1(key, mean, cov, eps, options)
        s_used = jnp.where(res.order >= 0, s[jnp.maximum(res.order, 0)], jnp.nan)
        finite = jnp.all(jnp.isfinite(mean)) & jnp.all(jnp.isfinite(cov))
        prob, se = _nan_unless(finite, res.prob, res.stderr)
        nugget = jnp.asarray(SAMPLING_JITTER, dtype)
        return PathSafety(prob, se, res.n_points, s_used, res.residual, res.converged, nugget)
    finite = jnp.all(jnp.isfinite(mean)) & jnp.all(jnp.isfinite(cov))
    var = jnp.diagonal(cov)
    if method == "union_bound":
        prob = _union_bound(mean, var)
    elif method == "tube":
        prob = confidence_tube(mean, var, gamma).astype(dtype)
    else:
        raise ValueError(
            f"method: expected 'adaptive', 'equidistant', 'union_bound' or 'tube', got {method!r}"
        )
    n = jnp.asarray(s.shape[0], jnp.int32)
    prob, se = _nan_unless(finite, prob, jnp.zeros((), dtype))
    return PathSafety(prob, se, n, s, nan, jnp.asarray(True), jnp.zeros((), dtype))


@functools.partial(jax.jit, static_argnames=("options",))
def _path_safety(key, post, path, mask, eps, spacing, gamma, *, options):
    s, valid, fits = positions(path, mask, spacing, options)
    _, mean, cov = path_posterior(post, path, jnp.where(valid, s, 0.0), mask)
    return estimate(key, s, valid, fits, mean, cov, eps, gamma, options)


def path_safety(
    key, post, path, options: EstimatorOptions = EstimatorOptions(), *, mask=None
) -> PathSafety:
    """Second source, Sec. 4: safety probability of a polyline path under a GP safety field
    (safe <=> g > 0).

    Args:
      key: PRNG key (unused by the deterministic methods).
      post: ``safejax.gp.Posterior`` of the safety field.
      path: (P, d) vertices, P >= 2 (a straight edge is ``paths.segment(a, b)``).
      options: ``options.EstimatorOptions``: the method ("adaptive": Algorithm 1 on
        ``num_candidates`` points equally spaced in arc length, default 256; "equidistant":
        points at most ``spacing`` apart, at most ``max_points``; "union_bound" or "tube":
        marginals at the candidates, tube factor ``gamma``, default
        ``gaussian_tail_factor(eps)``), Eq. (5)'s ``eps``, N = ``n_samples``, Algorithm 1's
        ``stop_rule``, ``selection`` and ``estimator``, and ``qmc`` / ``replicas``
        (randomized Sobol normals, ``adaptive``). ``eps``, ``spacing`` and ``gamma`` may be
        traced.
      mask: optional (P,) bool of valid vertices (padded paths; valid ones first).

    Returns:
      ``PathSafety``.
    """
    path, mask = _check_path(path, mask)
    _check_posterior(post, path)
    options = resolve(options, num_candidates=256)
    if options.method not in PATH_METHODS:
        raise ValueError(
            f"method: expected 'adaptive', 'equidistant', 'union_bound' or 'tube' for one path "
            f"(until_indefinite: prm.evaluate_paths), got {options.method!r}"
        )
    eps = _check_eps(options.eps)
    spacing = _checks.positive("spacing", options.spacing)
    gamma = gaussian_tail_factor(eps) if options.gamma is None else options.gamma
    gamma = _checks.positive("gamma", gamma, allow_zero=True)
    return _path_safety(key, post, path, mask, eps, spacing, gamma, options=options.static())
