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

``"genz"`` (beyond the paper) is Genz's separation of variables in the selection order: selecting
j draws ``z_j`` from its conditional *truncated to z_j > 0* (by inversion of the same normal,
``u = Phi(E[:, j])``) and multiplies the sample's weight by ``P(z_j > 0 | z_selected) =
Phi(M[:, j] / sqrt(C_jj))``. No sample is ever lost, ``xi_hat_m = mean_s w_s`` is unbiased with
a far smaller spread than the indicator's, and ``r_hat = mean_s w_s Phi(-M[s, t] / sqrt(C_tt))``
keeps Theorem 1's identity exact for every draw.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
from jax.scipy.special import ndtr, ndtri

from safejax.planning import qmc

Estimator = Literal["indicator", "rao_blackwell", "genz"]
ESTIMATORS = ("indicator", "rao_blackwell", "genz")

__all__ = ["State", "init", "select", "residual_risk", "xi", "stderr", "Estimator", "ESTIMATORS"]


class State(NamedTuple):
    """Sequential-conditioning state for one candidate set (a pytree).

    Attributes:
      C: (K, K) covariance of the candidates given the selected values (zero rows once selected).
      M: (N, K) per-sample conditional means.
      E: (N, K) the standard normals that each candidate's value is drawn from.
      allpos: (N,) bool, every selected value of the sample is > 0.
      selected: (K,) bool.
      weight: (N,) the samples' weights (1 but under ``"genz"``: the product of the selected
        points' conditional probabilities of being > 0).
    """

    C: jax.Array
    M: jax.Array
    E: jax.Array
    allpos: jax.Array
    selected: jax.Array
    weight: jax.Array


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
        weight=jnp.ones((n_samples,), mean.dtype),
    )


def _std(state: State):
    return jnp.sqrt(jnp.maximum(jnp.diagonal(state.C), 0.0))


def select(state: State, j, estimator: Estimator = "indicator") -> State:
    """Draw candidate ``j`` from its exact conditional and condition every candidate on it.

    A candidate whose conditional variance is (numerically) zero is already determined by the
    selected ones: its value is ``M[:, j]`` and nothing else changes. Under ``"genz"`` the draw
    is truncated to ``z_j > 0`` and the weight takes its probability (module doc).
    """
    C, M = state.C, state.M
    c = C[:, j]
    cjj = c[j]
    tiny = 1e3 * jnp.finfo(C.dtype).eps * jnp.max(jnp.abs(jnp.diagonal(C)))
    informative = cjj > tiny
    sd = jnp.sqrt(jnp.maximum(cjj, 0.0))
    weight = state.weight
    if estimator == "genz":
        safe_sd = jnp.where(informative, sd, 1.0)
        t = jnp.where(informative, ndtr(M[:, j] / safe_sd), M[:, j] > 0)  # P(z_j > 0 | ...)
        v = jnp.clip(t * ndtr(-state.E[:, j]), jnp.finfo(C.dtype).tiny, 1.0)
        e = jnp.where(informative & (t > 0), -ndtri(v), 0.0)  # e > -M_j / sd, by inversion
        z = M[:, j] + sd * e
        weight = weight * t
        keep = jnp.ones_like(state.allpos)  # every sample survives, with its weight
    else:
        z = M[:, j] + sd * state.E[:, j]
        keep = z > 0
    inv = jnp.where(informative, 1.0 / jnp.where(informative, cjj, 1.0), 0.0)
    M = M + (z - M[:, j])[:, None] * (inv * c)[None, :]
    C = C - inv * jnp.outer(c, c)
    C = C.at[jnp.diag_indices(C.shape[0])].set(jnp.maximum(jnp.diagonal(C), 0.0))
    return State(
        C=C,
        M=M,
        E=state.E,
        allpos=state.allpos & keep,
        selected=state.selected.at[j].set(True),
        weight=weight,
    )


def _weights(state: State):
    return jnp.where(state.allpos, state.weight, 0.0)


def xi(state: State):
    """``xi_hat_m``: the (weighted) fraction of samples with every selected value > 0."""
    return jnp.mean(_weights(state))


def stderr(state: State, replicas: int = 1):
    """Standard error of ``xi(state)``: ``sqrt(var(w) / N)`` for independent samples (the
    binomial ``sqrt(p (1 - p) / N)`` under the indicator), the replicas' spread for randomized
    QMC normals laid out replica by replica (``qmc.rqmc_normals``)."""
    w = _weights(state)
    if replicas > 1:
        return qmc.replica_stderr(w, replicas)
    var = jnp.maximum(jnp.mean(w * w) - jnp.mean(w) ** 2, 0.0)
    return jnp.sqrt(var / w.shape[0])


def residual_risk(state: State, estimator: Estimator = "indicator"):
    """Estimated residual risk ``r_hat_m(t)`` of Eq. (4) of every candidate: (K,), 0 if selected."""
    s = _std(state)
    w = _weights(state)
    if estimator == "indicator":
        below = (state.M + s[None, :] * state.E) <= 0
        r = w @ below.astype(w.dtype) / w.shape[0]
    elif estimator in ("rao_blackwell", "genz"):
        safe_s = jnp.where(s > 0, s, 1.0)
        phi = jnp.where(s[None, :] > 0, ndtr(-state.M / safe_s[None, :]), state.M <= 0)
        r = w @ phi.astype(w.dtype) / w.shape[0]
    else:
        raise ValueError(f"estimator: expected one of {ESTIMATORS}, got {estimator!r}")
    return jnp.where(state.selected, 0.0, r)
