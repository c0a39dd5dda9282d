"""Cheap exact screening of paths that Algorithm 1 would end at their two end points.

``adaptive.adaptive_orthant`` stops before its loop when ``max_t P(z_t <= 0) < eps / margin``
(the marginal certificate, choices B7). Deciding that needs the posterior mean and variance at
every candidate; the variance costs a triangular solve against all n training points per
candidate, which dominates a roadmap's construction. Two facts make a cheaper, still exact
certificate:

* the mean ``mu(t) = m(x_t) + k(X, x_t)^T alpha`` costs O(n) per candidate;
* conditioning on a subset S of the training data leaves a larger variance than conditioning
  on all of it, ``sigma_S^2(t) >= sigma^2(t)``, so ``Phi(-mu / sigma_S) >= Phi(-mu / sigma)``
  wherever ``mu > 0``.

With S the J training points nearest to a path's centre, ``max_t Phi(-mu_t / sigma_S,t) <
eps / margin`` certifies the path at O(nK + J^2 K) instead of O(n^2 K); it then only needs the
joint posterior of its end points and the Monte Carlo estimate ``xi_hat_2`` from the same draws
Algorithm 1 would use. Paths that fail the screen go to the full algorithm.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl

from safejax.gp import exact as _exact
from safejax.planning import adaptive as _adaptive
from safejax.planning import sequential
from safejax.planning.options import EstimatorOptions, resolve

__all__ = ["local_variance_bound", "screen"]


def local_variance_bound(post, P, num_neighbors: int):
    """Upper bounds on the posterior variance at points P (K, d) from J nearest training points.

    S is the ``num_neighbors`` valid training points nearest to the mean of P; the returned
    ``k(p, p) - k(S, p)^T (K_SS + diag(noise_S))^{-1} k(S, p)`` is >= the full posterior
    variance at every p (conditioning on less data never lowers the variance).
    """
    centre = jnp.mean(P, axis=0)
    d2 = jnp.sum((post.X - centre) ** 2, axis=1)
    if post.mask is not None:
        d2 = jnp.where(post.mask, d2, jnp.inf)
    J = min(num_neighbors, post.X.shape[0])
    _, idx = jax.lax.top_k(-d2, J)
    valid = jnp.isfinite(d2[idx])
    XS = post.X[idx]
    K = post.kernel.matrix(XS, XS)
    K = jnp.where(valid[:, None] & valid[None, :], K, 0.0)
    K = K + jnp.diag(jnp.where(valid, post.noise_var[idx], 1.0))
    L = jnp.linalg.cholesky(K)
    V = jsl.solve_triangular(
        L, jnp.where(valid[:, None], post.kernel.matrix(XS, P), 0.0), lower=True
    )
    return post.kernel.diag(P) - jnp.sum(V * V, axis=0)


def screen(key, post, pts, ids, options: EstimatorOptions, *, num_neighbors: int = 64):
    """Second source, Alg. 1 (certificate): certify paths (B, K, d candidates each) and estimate
    ``xi_hat_2`` for the certified ones.

    Args:
      key: PRNG key; path b draws from ``fold_in(key, ids[b])``.
      post: ``gp.Posterior`` of the safety field.
      pts: (B, K, d) candidates of each path, in path order (end points first and last).
      ids: (B,) int path ids.
      options: ``options.EstimatorOptions``, read for Eq. (5)'s ``eps``, N = ``n_samples``,
        ``stop_rule``, ``estimator`` and ``qmc`` / ``replicas``, as Algorithm 1 reads them; bad
        options raise a ``ValueError`` naming the field.
      num_neighbors: J, the training points of the local variance bound.

    Returns:
      ``(certified (B,) bool, result)`` where ``result`` is an ``AdaptiveResult`` batch (only
      meaningful where certified) equal to what ``adaptive_orthant`` returns on a certified
      path, up to the nugget scale (the end points' variances instead of all candidates').
    """
    options = resolve(options, num_candidates=None)  # the candidates are the K given
    return _screen(key, post, pts, ids, options.eps, options.static(), num_neighbors)


@functools.partial(jax.jit, static_argnames=("options", "num_neighbors"))
def _screen(key, post, pts, ids, eps, options, num_neighbors):
    n_samples, stop_rule, estimator = options.n_samples, options.stop_rule, options.estimator
    qmc, replicas = options.qmc, options.replicas
    B, K, _ = pts.shape
    flat = pts.reshape(B * K, -1)
    mu = _exact.predict_mean(post, flat)
    mu = mu.reshape(B, K)
    var = jax.vmap(lambda P: local_variance_bound(post, P, num_neighbors))(pts)
    sd = jnp.sqrt(jnp.maximum(var, 0.0))
    marginal = jnp.max(jax.scipy.special.ndtr(-mu / jnp.where(sd > 0, sd, 1.0)), axis=1)
    marginal = jnp.where(jnp.all((sd > 0) | (mu > 0), axis=1), marginal, 1.0)
    stop = _adaptive._stop_value(marginal, n_samples, stop_rule)
    certified = stop < eps / _adaptive.CERTIFICATE_MARGIN
    ends = pts[:, jnp.array([0, K - 1])]
    mean2, cov2 = _exact.predict_blocks(post, ends)
    max_points = 2

    def one(args):
        i, m, c, r = args
        c = c + sequential.JITTER * jnp.max(jnp.diagonal(c)) * jnp.eye(2, dtype=c.dtype)
        ends = jnp.asarray([0, K - 1], jnp.int32)
        draw = _adaptive.initial_normals
        _, E, _ = draw(jax.random.fold_in(key, i), n_samples, K, ends, m.dtype, qmc, replicas)
        first_last = jnp.arange(2, dtype=jnp.int32)
        return _adaptive._initial_only(
            m,
            c,
            first_last,
            E,
            r,
            n_samples,
            max_points,
            2,
            estimator=estimator,
            replicas=replicas if qmc else 1,
        )

    return certified, jax.lax.map(one, (ids, mean2, cov2, marginal))
