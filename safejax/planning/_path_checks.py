"""Input checks of the path-safety estimators (``path_safety``, ``prm``, ``orthant``) and the
tolerances they use."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from safejax import _checks
from safejax import gp as _gp
from safejax.planning import sequential

# Relative diagonal jitter for sampling from a joint covariance (as in the authors' earlier MC
# code: 1e-6; choices B2); Algorithm 1 adds the same nugget.
SAMPLING_JITTER = sequential.JITTER

# Tolerance of the symmetry and (semi-)definiteness checks, relative to max_i cov_ii. A float32
# posterior covariance ``k(P, P) - V^T V`` loses about n eps of the *prior* variance to
# cancellation, which is 1e-5 .. 1e-3 of a small posterior variance; float64 loses ~1e-13.
PSD_TOL = {np.dtype(np.float32): 1e-3, np.dtype(np.float64): 1e-8}


def sampling_jitters(dtype) -> tuple[float, ...]:
    """Relative jitters tried in turn by ``mc_orthant``'s Cholesky: ``SAMPLING_JITTER``, then x10
    until 10 x the loosest eigenvalue the check accepts (float32: 1e-6 .. 1e-2; float64: 1e-6,
    1e-5), so every covariance that passes the check factors; the first success is used."""
    top = 10.0 * max(PSD_TOL[np.dtype(dtype)], SAMPLING_JITTER)
    out = [SAMPLING_JITTER]
    while out[-1] < top * (1 - 1e-9):
        out.append(out[-1] * 10.0)
    return tuple(out)


# ----------------------------------------------------------------------------------------------
# validation


def _check_eps(eps):
    eps = _checks.as_array("eps", eps)
    if eps.ndim != 0:
        raise ValueError(f"eps: expected a scalar in (0, 1), got shape {eps.shape}")
    xp, v = _checks.values(eps)
    _checks.check("eps", (v > 0) & (v < 1), "expected a value in (0, 1), got {}", v)
    return eps


def _check_gaussian(mean, cov, *, definite: bool):
    """Shapes, finiteness, symmetry and (semi-)definiteness of a joint Gaussian.

    Symmetry: ``max |cov - cov^T| <= tol s``; definiteness: ``lambda_min(cov) >= -tol s`` (semi)
    or ``>= -max(tol, SAMPLING_JITTER) s`` (definite up to the jitter), with
    ``s = max_i cov_ii`` and ``tol = PSD_TOL[dtype]``. Eager for concrete values, ``checkify``
    checks in checked mode under tracing (same messages).
    """
    mean = _checks.as_array("mean", mean, ndim=1)
    cov = _checks.as_array("cov", cov, ndim=2)
    m = mean.shape[0]
    if m < 1:
        raise ValueError("mean: expected at least one coordinate, got shape (0,)")
    if cov.shape != (m, m):
        raise ValueError(f"cov: expected shape ({m}, {m}) to match mean, got {cov.shape}")
    dtype = jnp.result_type(mean.dtype, cov.dtype, jnp.float32)
    mean, cov = mean.astype(dtype), cov.astype(dtype)
    if not (_checks.is_concrete(cov) or _checks.checking_enabled()):
        return mean, cov
    xp, c = _checks.values(cov)
    if xp is np:
        c = c.astype(np.float64)
    tol = PSD_TOL[np.dtype(dtype)]
    scale = xp.maximum(xp.max(xp.abs(xp.diagonal(c))), np.finfo(np.float64).tiny)
    _checks.check("cov", xp.max(xp.abs(c - c.T)) <= tol * scale, "expected a symmetric matrix")
    finite = xp.all(xp.isfinite(c))
    low = xp.min(xp.linalg.eigvalsh(xp.where(finite, 0.5 * (c + c.T), 0.0)))
    if definite:
        ok = low >= -max(tol, SAMPLING_JITTER) * scale
        _checks.check("cov", ok, "expected a positive-definite matrix")
    else:
        _checks.check("cov", low >= -tol * scale, "expected a positive semi-definite matrix")
    return mean, cov


def _check_path(path, mask):
    path = _checks.as_array("path", path, ndim=2)
    if path.shape[0] < 2:
        raise ValueError(f"path: expected at least two points, got shape {path.shape}")
    if mask is not None:
        mask = jnp.asarray(mask)
        if mask.shape != path.shape[:1] or mask.dtype != jnp.bool_:
            raise ValueError(f"mask: expected a ({path.shape[0]},) bool array, got {mask.shape}")
        xp, valid = _checks.values(mask)
        _checks.check("path", xp.sum(valid) >= 2, "expected at least two valid points under mask")
    return path.astype(jnp.result_type(path.dtype, jnp.float32)), mask


def _gp_dims(post) -> int:
    """Input dimension of a ``gp.Posterior`` (ValueError naming ``post`` for anything else)."""
    if not isinstance(post, _gp.Posterior):
        raise ValueError(f"post: expected a safejax.gp.Posterior, got {type(post).__name__}")
    return post.X.shape[1]


def _check_posterior(post, path=None):
    """``post`` is a Posterior and ``path`` (if given) has its number of input dimensions."""
    d = _gp_dims(post)
    if path is not None and path.shape[1] != d:
        raise ValueError(f"path: expected (P, {d}) vertices to match the GP, got {path.shape}")


def _check_sampling(n_samples, estimator="indicator", qmc=False, replicas=8):
    """The Monte Carlo options shared by ``mc_orthant``, ``adaptive`` and ``path_safety``."""
    n_samples = _checks.count("n_samples", n_samples)
    if estimator not in sequential.ESTIMATORS:
        raise ValueError(f"estimator: expected one of {sequential.ESTIMATORS}, got {estimator!r}")
    if qmc:
        replicas = _checks.count("replicas", replicas, 2)
        if n_samples % replicas:
            raise ValueError(
                f"n_samples: expected a multiple of replicas = {replicas} under qmc, "
                f"got {n_samples}"
            )
    return n_samples, bool(qmc), int(replicas)
