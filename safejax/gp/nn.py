"""Nearest-neighbour GP regression (1-NN GPR) on a fixed test set.

For every test input ``z*`` the prediction is full GPR (eq. 2.1) fed with the *single* nearest
training pair ``(z', y')``, ``z' in proj(z*, Z)`` (Algorithm 2 of the dissertation, "agent-based
GPR"; eq. 3.5 for a stationary kernel and zero prior mean):

    mean(z*) = mu(z*) + k(z*, z') (k(z', z') + noise_var)^{-1} (y' - mu(z')),
    var(z*)  = k(z*, z*) - k(z*, z')^2 (k(z', z') + noise_var)^{-1}    (latent variance).

Because the training set only grows, each test point just keeps its current nearest distance and
the observation there (streaming equivalent): a new sample replaces the stored one where it is
*strictly* closer, so ties go to the earliest point, exactly as a first-index ``argmin`` over the
stored data. Memory and compute per sample are O(S) for S test points, independent of the number
of samples seen.

Usage (optax-style pair)::

    state = nn.init(S, jnp.float64)
    state = nn.update(state, Xs, x_new, y_new)       # once per sample
    mean, var = nn.predict(state, Xs, kernel, noise_var)

:func:`batch` computes the same state by brute force from stored data (the test oracle).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from safejax import _checks
from safejax.gp.exact import _check_kernel

__all__ = ["NNState", "init", "update", "update_many", "batch", "predict"]


class NNState(NamedTuple):
    """Nearest stored sample for every test point.

    Attributes:
      best_d2: ``(S,)`` squared distance to the nearest sample (``+inf`` before any data).
      best_y: ``(S,)`` observation at the nearest sample (0 before any data).
      best_x: ``(S, d)`` input of the nearest sample (0 before any data).
      best_idx: ``(S,)`` int32 stream index of the nearest sample (-1 before any data).
      count: ``()`` int32 number of samples seen.
    """

    best_d2: jax.Array
    best_y: jax.Array
    best_x: jax.Array
    best_idx: jax.Array
    count: jax.Array


def init(num_test: int, dtype=jnp.float32, dim: int = 2) -> NNState:
    """Empty state for ``num_test`` test points of dimension ``dim``.

    Args:
      num_test: S, the number of test points (> 0).
      dtype: float dtype of the state.
      dim: input dimension d.

    Returns:
      An :class:`NNState` with no data.
    """
    if not isinstance(num_test, int) or num_test <= 0:
        raise ValueError(f"num_test: expected a positive int, got {num_test!r}")
    if not isinstance(dim, int) or dim <= 0:
        raise ValueError(f"dim: expected a positive int, got {dim!r}")
    if not jnp.issubdtype(jnp.dtype(dtype), jnp.floating):
        raise ValueError(f"dtype: expected a float dtype, got {dtype!r}")
    dtype = jnp.zeros((), dtype).dtype  # respects the x64 setting
    return NNState(
        best_d2=jnp.full((num_test,), jnp.inf, dtype),
        best_y=jnp.zeros((num_test,), dtype),
        best_x=jnp.zeros((num_test, dim), dtype),
        best_idx=jnp.full((num_test,), -1, jnp.int32),
        count=jnp.zeros((), jnp.int32),
    )


def _check_xs(state: NNState, Xs):
    Xs = _checks.as_array("Xs", Xs, ndim=2)
    if Xs.shape != state.best_x.shape:
        raise ValueError(
            f"Xs: expected shape {state.best_x.shape} (num_test, dim) as in init, got {Xs.shape}"
        )
    return Xs


def sq_dists(Xs, x):
    """Squared Euclidean distances ``(S,)`` from the rows of ``Xs (S, d)`` to ``x (d,)``."""
    diff = Xs - x
    return jnp.sum(diff * diff, axis=-1)


def _update(state: NNState, Xs, x_new, y_new) -> NNState:
    d2 = sq_dists(Xs, x_new).astype(state.best_d2.dtype)
    take = d2 < state.best_d2
    return NNState(
        best_d2=jnp.where(take, d2, state.best_d2),
        best_y=jnp.where(take, y_new.astype(state.best_y.dtype), state.best_y),
        best_x=jnp.where(take[:, None], x_new.astype(state.best_x.dtype), state.best_x),
        best_idx=jnp.where(take, state.count, state.best_idx),
        count=state.count + 1,
    )


def update(state: NNState, Xs, x_new, y_new) -> NNState:
    """Add one sample ``(x_new, y_new)``; O(S).

    Args:
      state: current state.
      Xs: ``(S, d)`` the fixed test inputs (the same array at every call).
      x_new: ``(d,)`` new training input.
      y_new: ``()`` new observation.

    Returns:
      The new state; a test point switches to the new sample only if it is strictly closer.
    """
    Xs = _check_xs(state, Xs)
    x_new = _checks.as_array("x_new", x_new, ndim=1)
    y_new = _checks.as_array("y_new", y_new, ndim=0)
    if x_new.shape[0] != Xs.shape[1]:
        raise ValueError(f"x_new: expected shape ({Xs.shape[1]},), got {x_new.shape}")
    return _update(state, Xs, x_new, y_new)


def update_many(state: NNState, Xs, X_new, y_new) -> NNState:
    """Add ``m`` samples at once, in row order (stream indices ``count .. count + m - 1``).

    Equal to ``m`` calls of :func:`update` (first-index ties), with one ``(S, m)`` distance table.

    Args:
      state: current state.
      Xs: ``(S, d)`` the fixed test inputs.
      X_new: ``(m, d)`` new training inputs.
      y_new: ``(m,)`` new observations.

    Returns:
      The new state.
    """
    Xs = _check_xs(state, Xs)
    X_new = _checks.as_array("X_new", X_new, ndim=2)
    y_new = _checks.as_array("y_new", y_new, ndim=1)
    _checks.nonempty("X_new", X_new)
    _checks.same_leading("X_new", X_new, "y_new", y_new)
    if X_new.shape[1] != Xs.shape[1]:
        raise ValueError(f"X_new: expected {Xs.shape[1]} columns, got shape {X_new.shape}")
    d2 = jax.vmap(lambda x: sq_dists(Xs, x), out_axes=1)(X_new).astype(state.best_d2.dtype)
    j = jnp.argmin(d2, axis=1)  # first index among ties
    d2j = jnp.take_along_axis(d2, j[:, None], axis=1)[:, 0]
    take = d2j < state.best_d2
    return NNState(
        best_d2=jnp.where(take, d2j, state.best_d2),
        best_y=jnp.where(take, y_new[j].astype(state.best_y.dtype), state.best_y),
        best_x=jnp.where(take[:, None], X_new[j].astype(state.best_x.dtype), state.best_x),
        best_idx=jnp.where(take, state.count + j.astype(jnp.int32), state.best_idx),
        count=state.count + X_new.shape[0],
    )


def batch(Xs, X, y, num_valid=None) -> NNState:
    """Brute-force nearest neighbours from stored data (reference for :func:`update`).

    Args:
      Xs: ``(S, d)`` test inputs.
      X: ``(N, d)`` stored training inputs in stream order.
      y: ``(N,)`` observations.
      num_valid: optional number of leading valid rows (a padded buffer), an int in
        ``[0, N]`` (may be traced); default N.

    Returns:
      The :class:`NNState` that streaming the first ``num_valid`` rows would give.
    """
    Xs = _checks.as_array("Xs", Xs, ndim=2)
    X = _checks.as_array("X", X, ndim=2)
    y = _checks.as_array("y", y, ndim=1)
    _checks.same_leading("X", X, "y", y)
    if X.shape[1] != Xs.shape[1]:
        raise ValueError(f"X: expected {Xs.shape[1]} columns, got shape {X.shape}")
    n = X.shape[0]
    num_valid = n if num_valid is None else _num_valid(num_valid, n)
    valid = jnp.arange(n) < num_valid
    d2 = jax.vmap(lambda x: sq_dists(Xs, x), out_axes=1)(X)
    d2 = jnp.where(valid[None, :], d2, jnp.inf)
    j = jnp.argmin(d2, axis=1)
    d2j = jnp.take_along_axis(d2, j[:, None], axis=1)[:, 0]
    has = jnp.isfinite(d2j)
    return NNState(
        best_d2=d2j,
        best_y=jnp.where(has, y[j], 0.0).astype(Xs.dtype),
        best_x=jnp.where(has[:, None], X[j], 0.0).astype(Xs.dtype),
        best_idx=jnp.where(has, j, -1).astype(jnp.int32),
        count=jnp.asarray(num_valid, jnp.int32),
    )


def _num_valid(num_valid, n):
    num_valid = _checks.as_array("num_valid", num_valid, ndim=0)
    if not jnp.issubdtype(num_valid.dtype, jnp.integer):
        raise ValueError(f"num_valid: expected an int, got dtype {num_valid.dtype}")
    ok = (num_valid >= 0) & (num_valid <= n)
    _checks.check("num_valid", ok, f"expected an int in [0, {n}] (rows of X), got {{}}", num_valid)
    return num_valid


def predict(state: NNState, Xs, kernel, noise_var, mean=None):
    """Ch. 3, Alg. 2: 1-NN GPR prediction (lines 4-5): full GPR (2.1) on the nearest pair.

    Args:
      state: the nearest-neighbour state.
      Xs: ``(S, d)`` test inputs (the same array as in :func:`update`).
      kernel: a :class:`safejax.gp.kernels.Kernel` (``evaluate`` on one pair of points; anything
        else raises a ``ValueError``).
      noise_var: observation-noise variance (> 0): scalar, or ``(S,)`` the noise variance of each
        test point's selected sample (e.g. its owner's noise variance for pooled data).
      mean: optional prior-mean callable ``(d,) -> ()``; default zero.

    Returns:
      ``(mean (S,), var (S,))`` the predictive mean and latent variance; test points without data
      get the prior. Under ``jit`` (unchecked) a non-positive or non-finite ``noise_var`` gives NaN
      variances instead of a plausible number.
    """
    Xs = _check_xs(state, Xs)
    _check_kernel(kernel)
    noise_var = _checks.positive("noise_var", _checks.as_array("noise_var", noise_var, ndim=(0, 1)))
    if noise_var.ndim == 1 and noise_var.shape[0] != Xs.shape[0]:
        raise ValueError(
            f"noise_var: expected a scalar or shape ({Xs.shape[0]},), got {noise_var.shape}"
        )
    return _predict(state, Xs, kernel, noise_var, mean)


def _predict(state: NNState, Xs, kernel, noise_var, mean=None):
    has = state.best_idx >= 0
    k_sx = jax.vmap(kernel.evaluate)(Xs, state.best_x)
    k_xx = kernel.diag(state.best_x)
    k_ss = kernel.diag(Xs)
    if mean is None:
        resid = state.best_y
        m_s = jnp.zeros_like(k_ss)
    else:
        resid = state.best_y - jax.vmap(mean)(state.best_x)
        m_s = jax.vmap(mean)(Xs)
    gain = k_sx / (k_xx + noise_var)
    mu = jnp.where(has, m_s + gain * resid, m_s)
    var = jnp.where(has, k_ss - gain * k_sx, k_ss)
    return mu, jnp.where(noise_var > 0, var, jnp.nan)  # bad noise_var (traced, unchecked): visible
