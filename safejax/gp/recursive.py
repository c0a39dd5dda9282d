"""Recursive GP on fixed basis vectors (Huber 2014, "Recursive Gaussian process: on-line
regression and learning", Pattern Recognition Letters 45, Sec. 3, eqs. 7-11).

The latent function is summarised by its values ``g = f(B)`` at ``s`` fixed basis vectors
``B`` with a Gaussian belief ``N(mu, C)``, initially the prior ``N(m(B), K(B, B))``. A batch
``(X, y)`` is processed by a Kalman-like step of constant cost in the number of data seen:

* inference (eqs. 7-8): ``J = K(X, B) K(B, B)^{-1}``, ``B_X = K(X, X) - J K(B, X)``,
  ``mu_p = m(X) + J (mu - m(B))``, ``C_p = B_X + J C J^T``
* update (eqs. 9-11): ``G = C J^T (C_p + noise_var I)^{-1}``, ``mu <- mu + G (y - mu_p)``,
  ``C <- C - G J C``

Prediction at test inputs is the inference step (``mu_p``, ``C_p``). ``f(X)`` given ``g`` is
exactly ``N(m(X) + J (g - m(B)), B_X)`` under the prior, so after ONE update the belief on the
basis is the exact GP posterior at ``B``; over several updates the batches are treated as
conditionally independent given ``g`` (exact when the data lie on the basis, ``B_X = 0``).
Only the on-line regression part of the paper is implemented (no hyperparameter learning).
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl

from safejax import _checks
from safejax.gp import exact
from safejax.gp import means as _means

__all__ = ["RecursiveState", "init", "update", "predict"]


class RecursiveState(NamedTuple):
    """Belief on the basis values ``g = f(B)``."""

    kernel: Any  # prior covariance (Kernel pytree)
    mean: Any  # prior mean pytree, x (d,) -> ()
    basis: jax.Array  # (s, d) basis vectors B
    chol_bb: jax.Array  # (s, s) lower Cholesky factor of K(B, B) + jitter I
    mu: jax.Array  # (s,) posterior mean of g
    C: jax.Array  # (s, s) posterior covariance of g
    noise_var: jax.Array  # () observation-noise variance


def init(kernel, basis, noise_var, mean=None) -> RecursiveState:
    """Prior belief on the basis values.

    Args:
      kernel: prior covariance (``safejax.gp.kernels.Kernel``).
      basis: (s, d) basis vectors.
      noise_var: observation-noise variance (> 0), scalar.
      mean: prior mean, as in ``exact.condition``.

    Returns:
      A ``RecursiveState`` with ``mu = m(B)``, ``C = K(B, B)``.
    """
    exact._check_kernel(kernel)
    basis = exact._float(_checks.as_array("basis", basis, ndim=2))
    _checks.nonempty("basis", basis)
    noise_var = _checks.positive("noise_var", _checks.as_array("noise_var", noise_var, ndim=0))
    mean = _means.as_mean(mean)
    Kbb = kernel.matrix(basis, basis)
    scale = jnp.mean(jnp.diagonal(Kbb))
    eye = jnp.eye(basis.shape[0], dtype=Kbb.dtype)
    chol = exact._cholesky(Kbb + _checks.jitter(Kbb.dtype) * scale * eye)
    mu = _means.evaluate(mean, basis)
    return RecursiveState(kernel, mean, basis, chol, mu, Kbb, noise_var.astype(Kbb.dtype))


def _inference(state: RecursiveState, X):
    """Inference step (eqs. 7-8): J (b, s), mu_p (b,), B_X (b, b) and J C (b, s)."""
    Kbx = state.kernel.matrix(state.basis, X)
    J = jsl.cho_solve((state.chol_bb, True), Kbx).T
    prior_b = _means.evaluate(state.mean, state.basis)
    mu_p = _means.evaluate(state.mean, X) + J @ (state.mu - prior_b)
    JC = J @ state.C
    return J, Kbx, mu_p, JC


def update(state: RecursiveState, X, y, mask=None) -> RecursiveState:
    """Process one batch of observations (eqs. 7-11); cost O(b s^2 + b^3), independent of t.

    Args:
      state: a ``RecursiveState``.
      X: (b, d) batch inputs.
      y: (b,) batch observations.
      mask: optional (b,) bool; False rows are padding and are ignored.

    Returns:
      The updated state.
    """
    if not isinstance(state, RecursiveState):
        raise ValueError(f"state: expected a RecursiveState, got {type(state).__name__}")
    X = exact._check_test_inputs("X", X, state.basis.shape[1]).astype(state.mu.dtype)
    _checks.nonempty("X", X)
    y = _checks.as_array("y", y, ndim=1).astype(state.mu.dtype)
    _checks.same_leading("X", X, "y", y)
    if mask is not None:
        mask = exact._check_mask(mask, X)
    return _update(state, X, y, mask)


@jax.jit
def _update(state, X, y, mask):
    J, Kbx, mu_p, JC = _inference(state, X)
    cond_cov = state.kernel.matrix(X, X) - J @ Kbx  # B_X
    S = cond_cov + JC @ J.T  # C_p
    r = y - mu_p
    noise_var = jnp.full(X.shape[:1], state.noise_var, S.dtype)
    if mask is not None:
        both = mask[:, None] & mask[None, :]
        S = jnp.where(both, S, 0.0)
        JC = jnp.where(mask[:, None], JC, 0.0)
        r = jnp.where(mask, r, 0.0)
        noise_var = jnp.where(mask, noise_var, 1.0)
    Ls = exact._cholesky(S + jnp.diag(noise_var))
    W = jsl.solve_triangular(Ls, JC, lower=True)  # L_S^{-1} J C, so G J C = W^T W
    mu = state.mu + W.T @ jsl.solve_triangular(Ls, r, lower=True)
    C = state.C - W.T @ W
    return state._replace(mu=mu, C=0.5 * (C + C.T))


def predict(state: RecursiveState, Xs, full_cov: bool = False):
    """Predictive mean and (co)variance of f at ``Xs`` (the inference step, eqs. 7-8).

    Args:
      state: a ``RecursiveState``.
      Xs: (m, d) test inputs.
      full_cov: if True return the (m, m) covariance.

    Returns:
      ``(mean (m,), var (m,))`` or ``(mean (m,), cov (m, m))`` of the latent f.
    """
    if not isinstance(state, RecursiveState):
        raise ValueError(f"state: expected a RecursiveState, got {type(state).__name__}")
    Xs = exact._check_test_inputs("Xs", Xs, state.basis.shape[1]).astype(state.mu.dtype)
    return _predict(state, Xs, bool(full_cov))


@functools.partial(jax.jit, static_argnums=2)
def _predict(state, Xs, full_cov):
    J, Kbx, mu_p, JC = _inference(state, Xs)
    if full_cov:
        return mu_p, state.kernel.matrix(Xs, Xs) - J @ Kbx + JC @ J.T
    var = state.kernel.diag(Xs) - jnp.sum(J * Kbx.T, axis=1) + jnp.sum(JC * J, axis=1)
    return mu_p, jnp.maximum(var, 0.0)
