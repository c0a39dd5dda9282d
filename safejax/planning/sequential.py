"""Second source, Alg. 1, Thm. 1: exact sequential conditioning of a Gaussian vector, sample by
sample (spec §7).

The path-safety estimators work on a fixed candidate set: K parameter values along a path with
joint posterior ``z ~ N(mu, Sigma)``. Monte Carlo samples of the selected coordinates are drawn
one coordinate at a time from their exact conditionals:

* per sample s the conditional mean of every candidate given the values drawn so far,
  ``M[s, :]`` (N, K), and the shared conditional covariance ``C`` (K, K);
* selecting candidate j draws ``z_j = M[:, j] + sqrt(C_jj) E[:, j]`` with standard normals
  ``E`` (N, K) drawn once up front, then conditions everything on it (a rank-one update):
  ``M += (z_j - M[:, j]) C[j, :] / C_jj`` and ``C -= C[:, j] C[j, :] / C_jj``.

The selected coordinates are therefore an exact joint sample whatever the selection order (a
pivoted Cholesky factorisation of ``Sigma`` plus a small relative nugget, which keeps it stable
for near-duplicate points), and the residual risk of Eq. (4) of every unselected candidate,

    r_m(t) = P(z_t <= 0, z_1 > 0, ..., z_m > 0),

is estimated from the same draws: ``r_hat = mean_s allpos_s 1[M[s, t] + sqrt(C_tt) E[s, t] <= 0]``
("indicator", the paper's estimator) or ``mean_s allpos_s Phi(-M[s, t] / sqrt(C_tt))``
("rao_blackwell", lower variance, beyond the paper). With the indicator, the identity of
Theorem 1, ``xi_hat_m - xi_hat_{m+1} = r_hat_m(t_{m+1})``, holds exactly for every draw.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
from jax.scipy.special import ndtr

Estimator = Literal["indicator", "rao_blackwell"]

__all__ = ["State", "init", "select", "residual_risk", "xi", "Estimator"]


class State(NamedTuple):
    """Sequential-conditioning state for one candidate set (a pytree).

    Attributes:
      C: (K, K) covariance of the candidates given the selected values (zero rows once selected).
      M: (N, K) per-sample conditional means.
      E: (N, K) the standard normals that each candidate's value is drawn from.
      allpos: (N,) bool, every selected value of the sample is > 0.
      selected: (K,) bool.
    """

    C: jax.Array
    M: jax.Array
    E: jax.Array
    allpos: jax.Array
    selected: jax.Array


# Relative diagonal jitter (a nugget of JITTER * max_k cov_kk): without it, conditioning on many
# near-duplicate points divides rounding errors by vanishing variances (choices B2).
JITTER = 1e-6


def init(key, mean, cov, n_samples: int, jitter: float = JITTER, E=None) -> State:
    """Nothing selected yet: ``M`` is the prior mean in every sample, ``C`` the covariance.

    Args:
      key: PRNG key for the standard normals ``E``.
      mean: (K,) joint mean.
      cov: (K, K) joint covariance (positive semi-definite; singular is fine).
      n_samples: N, the number of Monte Carlo samples.
      jitter: relative nugget added to the diagonal, ``jitter * max_k cov_kk`` (the same as
        the Cholesky jitter of ``path_safety.mc_orthant``, so both estimate the same thing).
      E: optional (N, K) standard normals to use instead of drawing them from ``key``.

    The normals are drawn in float32 and cast (drawing float64 normals costs twice as much on CPU
    and adds nothing to an indicator's accuracy).
    """
    K = mean.shape[0]
    scale = jnp.max(jnp.abs(jnp.diagonal(cov)))
    cov = cov + jitter * scale * jnp.eye(K, dtype=cov.dtype)
    if E is None:
        E = jax.random.normal(key, (n_samples, K), jnp.float32).astype(mean.dtype)
    M = jnp.broadcast_to(mean, (n_samples, K))
    return State(
        C=cov,
        M=M,
        E=E,
        allpos=jnp.ones((n_samples,), bool),
        selected=jnp.zeros((K,), bool),
    )


def _std(state: State):
    return jnp.sqrt(jnp.maximum(jnp.diagonal(state.C), 0.0))


def select(state: State, j) -> State:
    """Draw candidate ``j`` from its exact conditional and condition every candidate on it.

    A candidate whose conditional variance is (numerically) zero is already determined by the
    selected ones: its value is ``M[:, j]`` and nothing else changes.
    """
    C, M = state.C, state.M
    c = C[:, j]
    cjj = c[j]
    z = M[:, j] + jnp.sqrt(jnp.maximum(cjj, 0.0)) * state.E[:, j]
    tiny = 1e3 * jnp.finfo(C.dtype).eps * jnp.max(jnp.abs(jnp.diagonal(C)))
    informative = cjj > tiny
    inv = jnp.where(informative, 1.0 / jnp.where(informative, cjj, 1.0), 0.0)
    M = M + (z - M[:, j])[:, None] * (inv * c)[None, :]
    C = C - inv * jnp.outer(c, c)
    C = C.at[jnp.diag_indices(C.shape[0])].set(jnp.maximum(jnp.diagonal(C), 0.0))
    return State(
        C=C,
        M=M,
        E=state.E,
        allpos=state.allpos & (z > 0),
        selected=state.selected.at[j].set(True),
    )


def xi(state: State):
    """``xi_hat_m``: the fraction of samples with every selected value > 0."""
    return jnp.mean(state.allpos.astype(state.M.dtype))


def residual_risk(state: State, estimator: Estimator = "indicator"):
    """Estimated residual risk ``r_hat_m(t)`` of Eq. (4) of every candidate: (K,), 0 if selected."""
    s = _std(state)
    w = state.allpos.astype(state.M.dtype)
    if estimator == "indicator":
        below = (state.M + s[None, :] * state.E) <= 0
        r = w @ below.astype(w.dtype) / w.shape[0]
    elif estimator == "rao_blackwell":
        safe_s = jnp.where(s > 0, s, 1.0)
        phi = jnp.where(s[None, :] > 0, ndtr(-state.M / safe_s[None, :]), state.M <= 0)
        r = w @ phi.astype(w.dtype) / w.shape[0]
    else:
        raise ValueError(f"estimator: expected 'indicator' or 'rao_blackwell', got {estimator!r}")
    return jnp.where(state.selected, 0.0, r)
