"""Exact Gaussian-process regression (Rasmussen & Williams 2006, Algorithm 2.1).

Model: ``f ~ GP(m, k)``, ``y_i = f(x_i) + e_i`` with ``e_i ~ N(0, noise_var_i)``. With
``K_y = K(X, X) + diag(noise_var)`` and its lower Cholesky factor ``L``:

* ``alpha = K_y^{-1} (y - m(X)) = L^T \\ (L \\ (y - m(X)))``
* posterior mean  ``mu(x*) = m(x*) + k(X, x*)^T alpha``                       (R&W eq. 2.25)
* posterior cov   ``k(a, b) - v_a^T v_b`` with ``v = L \\ k(X, .)``            (R&W eq. 2.26)
* log marginal likelihood
  ``-1/2 (y - m)^T alpha - sum_i log L_ii - n/2 log(2 pi)``                    (R&W eq. 2.30)

Fixed-capacity buffers pass ``mask`` (n,) bool: masked-out rows are removed by
``K_pad = where(m_i m_j, K, 0) + diag(where(m, noise_var, 1))``, a zero residual and zero cross
covariances on those rows, so a padded problem gives exactly the unpadded answer. The
variance returned by ``predict`` is that of the latent ``f`` (no observation noise), as in
scikit-learn's ``GaussianProcessRegressor.predict`` whose ``alpha`` is our ``noise_var``.

Jitter: ``L`` is the plain Cholesky factor of ``K_y`` whenever that succeeds (every float64
case with a legal noise). When rounding makes it fail (float32 with a tiny noise, e.g. 200
points, lengthscale 0.3, noise 1e-6), the factorization is retried with ``K_y + c eps s I``
for ``c = 10, 100, 1000, 10^4`` (``eps`` of the dtype, ``s = max_i K_ii``), the first that
succeeds being kept: float32 then answers to its own accuracy instead of NaN. If every retry
fails, ``condition`` raises (concrete inputs; in checked mode also under ``jit``) and the
posterior is NaN otherwise, never silently.
"""

from __future__ import annotations

import functools
import math
import warnings
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import numpy as np

from safejax import _checks
from safejax.gp import means as _means
from safejax.gp.kernels import Kernel

__all__ = [
    "Posterior",
    "condition",
    "predict",
    "predict_mean",
    "predict_blocks",
    "cross_covariance",
    "sample",
    "log_marginal_likelihood",
]


class Posterior(NamedTuple):
    """A GP conditioned on data (a pytree; everything needed to predict)."""

    kernel: Kernel  # prior covariance function
    mean: Any  # prior mean function pytree, x (d,) -> ()
    X: jax.Array  # (n, d) training inputs (zero on masked-out rows)
    chol: jax.Array  # (n, n) lower Cholesky factor of the (padded) K + diag(noise_var)
    alpha: jax.Array  # (n,) K_y^{-1} (y - m(X)), zero on masked-out rows
    noise_var: jax.Array  # (n,) observation-noise variance per point
    mask: jax.Array | None  # (n,) bool valid rows, or None when every row is valid
    jitter: jax.Array  # () diagonal added to K_y beyond the noise by the Cholesky retry (0: none)


# ----------------------------------------------------------------------------------------------
# validation


def _float(arr):
    if not jnp.issubdtype(arr.dtype, jnp.inexact):
        arr = arr.astype(jnp.asarray(1.0).dtype)
    return arr


def _check_kernel(kernel):
    if not isinstance(kernel, Kernel):
        raise ValueError(f"kernel: expected a safejax.gp.kernels.Kernel, got {type(kernel)}")


def _check_kernel_dims(kernel, d: int):
    """Every ARD lengthscale in ``kernel`` (sums and products included) has ``d`` entries."""
    ls = getattr(kernel, "lengthscale", None)
    if ls is not None and jnp.ndim(ls) == 1 and jnp.shape(ls)[0] != d:
        raise ValueError(
            f"kernel: expected a scalar or ({d},) lengthscale to match X's {d} columns, "
            f"got shape {jnp.shape(ls)}"
        )
    for field in kernel._fields:
        child = getattr(kernel, field)
        if isinstance(child, Kernel):
            _check_kernel_dims(child, d)


def _validate(kernel, X, y, noise_var, mean, mask):
    """Check and convert the arguments of condition / log_marginal_likelihood."""
    _check_kernel(kernel)
    X = _float(_checks.as_array("X", X, ndim=2))
    _checks.nonempty("X", X)
    if X.shape[1] == 0:
        raise ValueError(f"X: expected at least one column, got shape {X.shape}")
    _check_kernel_dims(kernel, X.shape[1])
    y = _float(_checks.as_array("y", y, ndim=1))
    _checks.same_leading("X", X, "y", y)
    n = X.shape[0]
    noise_var = _float(_checks.as_array("noise_var", noise_var, ndim=(0, 1)))
    if noise_var.ndim == 1:
        _checks.same_leading("X", X, "noise_var", noise_var)
    if mask is not None:
        mask = _check_mask(mask, X)
    # noise_var > 0 where it is used (valid rows); traced values too, in checked mode.
    scalar = mask is None or noise_var.ndim == 0
    used = noise_var if scalar else jnp.where(mask, noise_var, 1.0)
    _checks.positive("noise_var", used)
    dtype = jnp.result_type(X, y)
    X, y = X.astype(dtype), y.astype(dtype)
    noise_var = jnp.broadcast_to(noise_var, (n,)).astype(dtype)
    return X, y, noise_var, _means.as_mean(mean), mask


def _check_mask(mask, X):
    """Validate a ``(n,)`` bool validity mask matching the rows of ``X``."""
    mask = _checks.as_array("mask", mask, ndim=1)
    if mask.dtype != jnp.bool_:
        raise ValueError(f"mask: expected a bool array, got dtype {mask.dtype}")
    _checks.same_leading("X", X, "mask", mask)
    return mask


def _check_test_inputs(name, Xs, d):
    Xs = _float(_checks.as_array(name, Xs, ndim=2))
    if Xs.shape[1] != d:
        raise ValueError(f"{name}: expected {d} columns to match X, got shape {Xs.shape}")
    return Xs


def _check_posterior(post):
    if not isinstance(post, Posterior):
        raise ValueError(f"post: expected a Posterior, got {type(post).__name__}")


# ----------------------------------------------------------------------------------------------
# core (no validation; also used by fit and streaming under tracing)


def _cholesky(A):
    """Lower Cholesky factor of a matrix that is symmetric by construction."""
    return jax.lax.linalg.cholesky(A, symmetrize_input=False)


# Retry jitters of ``_gram_cholesky``, in units of ``eps(dtype) max_i A_ii``.
RETRY_JITTERS = (10.0, 100.0, 1e3, 1e4)


def first_cholesky(A, jitters, unit=None, init=None):
    """Lower Cholesky factor of ``A + jitters[i] diag(unit)`` for the first ``i`` that factors
    (finite), NaN if none does: a loop of at most ``len(jitters)`` passes on
    ``stop_gradient(A)`` (the retry is not differentiated).

    Args:
      A: (n, n) symmetric matrix.
      jitters: (J,) absolute jitters, tried in order.
      unit: (n,) diagonal the jitter is added along (default ones).
      init: a factor already computed (e.g. the plain one): when finite, no pass runs.

    Returns:
      ``(L (n, n), jitter ())``: the factor and the jitter it carries (0 when ``init`` was kept;
      the last one tried when none factors).
    """
    As = jax.lax.stop_gradient(A)
    unit = jnp.ones(A.shape[:1], A.dtype) if unit is None else unit

    def finite(L):
        return jnp.all(jnp.isfinite(L))

    def body(carry):
        i, _ = carry
        return i + 1, _cholesky(As + jnp.diag(jitters[i] * unit))

    def cond(carry):
        i, L = carry
        return ~finite(L) & (i < jitters.shape[0])

    L = jnp.full_like(A, jnp.nan) if init is None else jax.lax.stop_gradient(init)
    i, L = _checks.while_loop(cond, body, (jnp.asarray(0), L), max_iter=jitters.shape[0])
    return L, jnp.where(i > 0, jitters[jnp.maximum(i - 1, 0)], 0.0).astype(A.dtype)


def _gram_cholesky(A):
    """Cholesky factor of ``A``, or of ``A + c eps s I`` for the first retry jitter ``c`` of
    ``RETRY_JITTERS`` that factors when the plain one fails (module docstring); NaN if none does.
    Returns ``(L, jitter)``, the jitter added (0 for the plain factor).

    The common case costs one factorization (also under ``vmap``); gradients are exact through
    the plain factor and not defined through a retried one.
    """
    L0 = _cholesky(A)
    base = jnp.finfo(A.dtype).eps * jnp.max(jnp.abs(jnp.diagonal(jax.lax.stop_gradient(A))))
    c = jnp.stack([r * base for r in RETRY_JITTERS])
    L, jitter = first_cholesky(A, c, init=L0)
    plain = jnp.all(jnp.isfinite(L0))
    return jnp.where(plain, L0, L), jnp.where(plain, 0.0, jitter).astype(A.dtype)


def _noisy_gram(kernel, X, noise_var, mask):
    """K(X, X) + diag(noise_var), with masked-out rows/cols replaced by the identity."""
    K = kernel.matrix(X, X)
    if mask is None:
        return K + jnp.diag(noise_var)
    both = mask[:, None] & mask[None, :]
    return jnp.where(both, K, 0.0) + jnp.diag(jnp.where(mask, noise_var, 1.0))


def _residual(mean, X, y, mask):
    r = y - _means.evaluate(mean, X)
    return r if mask is None else jnp.where(mask, r, 0.0)


def _clean_inputs(X, mask):
    return X if mask is None else jnp.where(mask[:, None], X, 0.0)


@jax.jit
def _condition(kernel, X, y, noise_var, mean, mask) -> Posterior:
    X = _clean_inputs(X, mask)
    L, jitter = _gram_cholesky(_noisy_gram(kernel, X, noise_var, mask))
    alpha = jsl.cho_solve((L, True), _residual(mean, X, y, mask))
    return Posterior(kernel, mean, X, L, alpha, noise_var, mask, jitter)


@jax.jit
def _lml(kernel, X, y, noise_var, mean, mask):
    X = _clean_inputs(X, mask)
    L, _ = _gram_cholesky(_noisy_gram(kernel, X, noise_var, mask))
    r = _residual(mean, X, y, mask)
    v = jsl.solve_triangular(L, r, lower=True)
    n = X.shape[0] if mask is None else jnp.sum(mask)
    return (
        -0.5 * jnp.dot(v, v)
        - jnp.sum(jnp.log(jnp.diagonal(L)))
        - 0.5 * n * jnp.asarray(math.log(2.0 * math.pi), L.dtype)
    )


def _cross_to_train(post: Posterior, Xs):
    """k(X, Xs) with masked-out training rows zeroed: (n, m)."""
    Ks = post.kernel.matrix(post.X, Xs)
    return Ks if post.mask is None else jnp.where(post.mask[:, None], Ks, 0.0)


@jax.jit
def _predict_mean(post: Posterior, Xs):
    return _means.evaluate(post.mean, Xs) + _cross_to_train(post, Xs).T @ post.alpha


@functools.partial(jax.jit, static_argnums=2)
def _predict(post: Posterior, Xs, full_cov: bool):
    Ks = _cross_to_train(post, Xs)
    mu = _means.evaluate(post.mean, Xs) + Ks.T @ post.alpha
    V = jsl.solve_triangular(post.chol, Ks, lower=True)
    if full_cov:
        return mu, post.kernel.matrix(Xs, Xs) - V.T @ V
    var = post.kernel.diag(Xs) - jnp.sum(V * V, axis=0)
    return mu, jnp.maximum(var, 0.0)


@jax.jit
def _predict_blocks(post: Posterior, Xs):
    B, m, d = Xs.shape
    flat = Xs.reshape(B * m, d)
    Ks = _cross_to_train(post, flat)
    mu = (_means.evaluate(post.mean, flat) + Ks.T @ post.alpha).reshape(B, m)
    V = jsl.solve_triangular(post.chol, Ks, lower=True).reshape(-1, B, m)
    prior = jax.vmap(lambda x: post.kernel.matrix(x, x))(Xs)
    return mu, prior - jnp.einsum("nbi,nbj->bij", V, V)


@jax.jit
def _cross_covariance(post: Posterior, Xa, Xb):
    Va = jsl.solve_triangular(post.chol, _cross_to_train(post, Xa), lower=True)
    Vb = jsl.solve_triangular(post.chol, _cross_to_train(post, Xb), lower=True)
    return post.kernel.matrix(Xa, Xb) - Va.T @ Vb


@functools.partial(jax.jit, static_argnums=3)
def _sample(key, post: Posterior, Xs, num_samples: int):
    mu, cov = _predict(post, Xs, True)
    scale = jnp.mean(post.kernel.diag(Xs))
    eye = jnp.eye(Xs.shape[0], dtype=cov.dtype)
    Lc = _cholesky(cov + _checks.jitter(cov.dtype) * scale * eye)
    z = jax.random.normal(key, (num_samples, Xs.shape[0]), cov.dtype)
    return mu + z @ Lc.T


# ----------------------------------------------------------------------------------------------
# public API


def condition(kernel, X, y, noise_var, *, mean=None, mask=None) -> Posterior:
    """Condition a GP prior on noisy observations (R&W Algorithm 2.1, lines 2-3).

    Args:
      kernel: prior covariance, a ``safejax.gp.kernels.Kernel``.
      X: (n, d) training inputs, n >= 1.
      y: (n,) observations.
      noise_var: observation-noise variance (> 0), scalar or (n,) per point (heteroscedastic).
      mean: prior mean: None (zero), a scalar, a ``means`` pytree or a callable x (d,) -> ().
      mask: optional (n,) bool; False rows are padding and do not influence anything.

    Returns:
      A ``Posterior`` pytree. ``chol`` is the plain Cholesky factor of ``K + diag(noise_var)``, or
      that of ``K + diag(noise_var) + c eps max_i K_ii I`` for the smallest ``c`` of
      ``RETRY_JITTERS`` that factors when rounding makes the plain one fail (float32, tiny
      noise); see the module docstring.

    Raises:
      ValueError: naming ``noise_var`` when even the largest retry jitter fails (eagerly, or in
        checked mode under ``jit``).
    """
    X, y, noise_var, mean, mask = _validate(kernel, X, y, noise_var, mean, mask)
    post = _condition(kernel, X, y, noise_var, mean, mask)
    if _checks.is_concrete(post.chol) or _checks.checking_enabled():
        _checks.check(
            "noise_var",
            jnp.all(jnp.isfinite(post.chol)),
            f"expected K(X, X) + diag(noise_var) to be positive definite in {X.dtype.name}, but "
            "its Cholesky failed even with the largest retry jitter; raise noise_var or use "
            "float64",
        )
    _warn_jitter(post)
    return post


def _warn_jitter(post: Posterior) -> None:
    """Warn (eager values only) when the retry jitter exceeds 10x the smallest noise variance in
    use: the posterior is then that of noise + jitter, which can differ visibly."""
    if not (_checks.is_concrete(post.jitter) and _checks.is_concrete(post.noise_var)):
        return
    noise = np.asarray(
        post.noise_var if post.mask is None else post.noise_var[np.asarray(post.mask)]
    )
    jitter = float(post.jitter)
    if noise.size and jitter > 10.0 * float(noise.min()):
        warnings.warn(
            f"gp.condition: K(X, X) + diag(noise_var) factored in {post.chol.dtype} only with a "
            f"jitter of {jitter:.1e}, {jitter / float(noise.min()):.0f}x the smallest noise "
            f"variance {float(noise.min()):.1e}; the posterior is that of noise + jitter. "
            "Use float64 or a larger noise_var (README, float32).",
            RuntimeWarning,
            stacklevel=3,
        )


def predict(post: Posterior, Xs, full_cov: bool = False):
    """Posterior mean and (co)variance of the latent f at test inputs (R&W eqs. 2.25-2.26).

    Args:
      post: a ``Posterior`` from ``condition`` (or ``streaming.posterior``).
      Xs: (m, d) test inputs.
      full_cov: if True return the full (m, m) covariance, else the (m,) diagonal. A Python
        bool: it sets the output's shape, so under ``jit`` it is static,
        ``jax.jit(gp.predict, static_argnames="full_cov")`` (or close over it with
        ``functools.partial(gp.predict, full_cov=True)``).

    Returns:
      ``(mean (m,), var (m,))`` or ``(mean (m,), cov (m, m))``; no observation noise added.

    Raises:
      ValueError: ``full_cov`` traced (``jit`` without ``static_argnames``) or not a bool.
    """
    _check_posterior(post)
    Xs = _check_test_inputs("Xs", Xs, post.X.shape[1])
    if isinstance(full_cov, jax.core.Tracer):
        raise ValueError(
            "full_cov: must be a Python bool, got a traced value; it sets the output's shape, "
            'so jit gp.predict with static_argnames="full_cov" or close over it with '
            "functools.partial(gp.predict, full_cov=True)"
        )
    if not isinstance(full_cov, (bool, np.bool_)):
        raise ValueError(f"full_cov: expected a bool, got {full_cov!r}")
    return _predict(post, Xs, bool(full_cov))


def predict_mean(post: Posterior, Xs):
    """Posterior mean ``m(Xs) + k(X, Xs)^T alpha`` (eq. 2.25) only, without the variance's
    triangular solve.

    Args:
      post: a ``Posterior``.
      Xs: (m, d) test inputs.

    Returns:
      (m,) the mean of the latent f.
    """
    _check_posterior(post)
    Xs = _checks.as_array("Xs", Xs, ndim=2)
    if Xs.shape[1] != post.X.shape[1]:
        raise ValueError(f"Xs: expected {post.X.shape[1]} input dimensions, got shape {Xs.shape}")
    return _predict_mean(post, Xs.astype(post.X.dtype))


def predict_blocks(post: Posterior, Xs):
    """Joint posteriors of B separate point sets (e.g. the points of B paths): ``vmap`` of
    ``predict(..., full_cov=True)`` computed with a single triangular solve.

    Args:
      post: a ``Posterior``.
      Xs: (B, m, d) B sets of m test inputs.

    Returns:
      ``(mean (B, m), cov (B, m, m))``, latent f, no cross-set covariances.
    """
    _check_posterior(post)
    Xs = _checks.as_array("Xs", Xs, ndim=3)
    if Xs.shape[2] != post.X.shape[1]:
        raise ValueError(f"Xs: expected {post.X.shape[1]} input dimensions, got shape {Xs.shape}")
    return _predict_blocks(post, Xs.astype(post.X.dtype))


def cross_covariance(post: Posterior, Xa, Xb):
    """Posterior covariance ``k(Xa, Xb) - k(X, Xa)^T K_y^{-1} k(X, Xb)``.

    Args:
      post: a ``Posterior``.
      Xa: (ma, d) first test set.
      Xb: (mb, d) second test set.

    Returns:
      (ma, mb) posterior cross covariance of the latent f.
    """
    _check_posterior(post)
    d = post.X.shape[1]
    Xa = _check_test_inputs("Xa", Xa, d)
    Xb = _check_test_inputs("Xb", Xb, d)
    return _cross_covariance(post, Xa, Xb)


def _check_key(name: str, key):
    """``key`` checked to be one PRNG key: a typed key of shape () or a raw key of the default
    implementation's shape and dtype (``jax.random.PRNGKey``)."""
    raw = jax.eval_shape(jax.random.PRNGKey, 0)
    dtype, shape = getattr(key, "dtype", None), getattr(key, "shape", None)
    typed = dtype is not None and jax.dtypes.issubdtype(dtype, jax.dtypes.prng_key)
    if (typed and shape == ()) or (not typed and (dtype, shape) == (raw.dtype, raw.shape)):
        return key
    got = type(key).__name__ if dtype is None else f"{dtype} array of shape {shape}"
    raise ValueError(
        f"{name}: expected a PRNG key (jax.random.key(seed) or jax.random.PRNGKey(seed)), got {got}"
    )


def sample(key, post: Posterior, Xs, num_samples: int = 1):
    """Joint samples of the latent f at ``Xs`` from the posterior.

    ``f = mu + L_* z`` with ``L_* L_*^T = cov + jitter * s * I`` (``z ~ N(0, I)``; ``s`` the
    mean prior variance at ``Xs``, jitter from ``safejax._checks.jitter``).

    Args:
      key: one ``jax.random`` key (``jax.random.key`` or ``PRNGKey``; anything else raises).
      post: a ``Posterior``.
      Xs: (m, d) test inputs.
      num_samples: number of joint samples, a Python or NumPy int >= 1 (static).

    Returns:
      (num_samples, m) samples.
    """
    key = _check_key("key", key)
    _check_posterior(post)
    Xs = _check_test_inputs("Xs", Xs, post.X.shape[1])
    num_samples = _checks.count("num_samples", num_samples)  # Python or NumPy int
    return _sample(key, post, Xs, num_samples)


def log_marginal_likelihood(kernel, X, y, noise_var, *, mean=None, mask=None):
    """Log marginal likelihood ``log p(y | X)`` (R&W eq. 2.30), counting valid rows only.

    Args:
      kernel, X, y, noise_var, mean, mask: as in ``condition``.

    Returns:
      Scalar log marginal likelihood.
    """
    X, y, noise_var, mean, mask = _validate(kernel, X, y, noise_var, mean, mask)
    return _lml(kernel, X, y, noise_var, mean, mask)
