"""A straightforward NumPy implementation of Algorithm 1 of seed 2, one path at a time.

This is the reference the JAX estimator is tested against (same standard normals in, same
points and estimate out) and timed against in ``bench_planning`` (the paper's own implementation
was NumPy on a laptop). It is written for clarity, not speed: float64 throughout, the GP
posterior by Cholesky solves, Algorithm 1 as a Python loop over iterations.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import cho_solve, solve_triangular
from scipy.special import ndtr


def rbf(A, B, variance, lengthscale):
    """Squared-exponential kernel matrix (n, m)."""
    d2 = np.sum((A[:, None, :] - B[None, :, :]) ** 2, axis=-1)
    return variance * np.exp(-0.5 * d2 / lengthscale**2)


class NumpyGP:
    """Exact GP posterior with the Cholesky factor of ``K + noise_var I`` cached (seed 2, A.4.1)."""

    def __init__(self, X, y, variance, lengthscale, noise_var):
        self.X, self.variance, self.lengthscale = np.asarray(X, float), variance, lengthscale
        K = rbf(self.X, self.X, variance, lengthscale) + noise_var * np.eye(len(self.X))
        self.L = np.linalg.cholesky(K)
        self.alpha = cho_solve((self.L, True), np.asarray(y, float))

    def joint(self, P):
        """Posterior mean (m,) and covariance (m, m) of the latent field at points P (m, d)."""
        Ks = rbf(self.X, P, self.variance, self.lengthscale)
        V = solve_triangular(self.L, Ks, lower=True)
        return Ks.T @ self.alpha, rbf(P, P, self.variance, self.lengthscale) - V.T @ V


JITTER = 1e-6  # relative nugget, as in safejax.planning.sequential


def adaptive(mean, cov, E, eps, max_points=64, E_ends=None):
    """Algorithm 1 (greedy selection, indicator estimator, point stop rule).

    Args:
      mean: (K,) joint mean at the candidates; cov: (K, K) joint covariance.
      E: (N, K) standard normals: candidate k's value in sample s is drawn with ``E[s, k]``.
      eps: tolerance of Eq. (5).
      max_points: capacity.
      E_ends: optional (N, 2) normals of the two end points; when given, the marginal
        certificate of ``safejax.planning.adaptive`` is applied (stop before the loop when
        ``max_t P(z_t <= 0) < eps / 10``) and these replace the end points' columns of ``E``.

    Returns:
      ``(prob, order, residuals)``: the estimate, the selected candidates in order, and the
      largest residual risk seen after each added point (from 2 points on).
    """
    N, K = E.shape
    C = np.array(cov, float)
    C += JITTER * np.max(np.abs(np.diag(C))) * np.eye(K)
    M = np.tile(np.asarray(mean, float), (N, 1))
    allpos = np.ones(N, bool)
    selected = np.zeros(K, bool)
    order, residuals = [], []

    def add(j):
        nonlocal C, M, allpos
        c = C[:, j].copy()
        z = M[:, j] + np.sqrt(max(c[j], 0.0)) * E[:, j]
        if c[j] > 1e3 * np.finfo(float).eps * np.max(np.abs(np.diag(C))):
            M = M + np.outer(z - M[:, j], c / c[j])
            C = C - np.outer(c, c) / c[j]
            np.fill_diagonal(C, np.maximum(np.diag(C), 0.0))
        allpos &= z > 0
        selected[j] = True
        order.append(j)

    if E_ends is not None:
        E = E.copy()
        E[:, [0, K - 1]] = E_ends
        sd = np.sqrt(np.maximum(np.diag(C), 0.0))
        if np.max(ndtr(-np.asarray(mean, float) / sd)) < eps / 10:
            add(0)
            add(K - 1)
            return float(np.mean(allpos)), order, residuals
    add(0)
    add(K - 1)
    while True:
        sd = np.sqrt(np.maximum(np.diag(C), 0.0))
        below = (M + sd * E) <= 0
        r = np.mean(allpos[:, None] & below, axis=0)
        r[selected] = -np.inf
        j = int(np.argmax(r))
        residuals.append(max(r[j], 0.0))
        if residuals[-1] < eps or len(order) >= max_points or selected.all():
            break
        add(j)
    return float(np.mean(allpos)), order, residuals


def direct(mean, cov, rng, n_samples, eps, max_points=64):
    """Algorithm 1 read literally: every iteration draws fresh joint samples of all candidates
    (Cholesky of the jittered K x K covariance, computed once) and scores Eq. (4) from them."""
    K = len(mean)
    L = np.linalg.cholesky(cov + JITTER * np.max(np.abs(np.diag(cov))) * np.eye(K))
    selected = [0, K - 1]
    while True:
        Z = mean + rng.standard_normal((n_samples, K)) @ L.T
        allpos = np.all(Z[:, selected] > 0, axis=1)
        r = np.mean(allpos[:, None] & (Z <= 0), axis=0)
        r[selected] = -np.inf
        j = int(np.argmax(r))
        if r[j] < eps or len(selected) >= max_points:
            return float(np.mean(allpos)), selected
        selected.append(j)


def until_indefinite(gp, a, b, rng, n_samples, max_level=10):
    """The Table A.1 equidistant baseline on the straight edge a -> b (``path_baselines.
    until_indefinite`` edge by edge): level l has ``2^l + 1`` points (2 at l = 0); stop at the
    first level whose covariance has no Cholesky factor (no jitter) and return the last valid
    level's Monte Carlo estimate and its number of points."""
    return _until_indefinite(gp, lambda num: edge_points(a, b, num), rng, n_samples, max_level)


def path_until_indefinite(gp, P, rng, n_samples, max_level=10):
    """``until_indefinite`` on the polyline P (V, 2), levels equally spaced in arc length."""
    return _until_indefinite(gp, lambda num: polyline_points(P, num), rng, n_samples, max_level)


def _until_indefinite(gp, points_of, rng, n_samples, max_level):
    p, points = float("nan"), 0
    for level in range(max_level + 1):
        num = 2**level + 1 if level > 0 else 2
        mean, cov = gp.joint(points_of(num))
        try:
            L = np.linalg.cholesky(cov)
        except np.linalg.LinAlgError:
            break
        Z = mean + rng.standard_normal((n_samples, num)) @ L.T
        p, points = float(np.mean(np.all(Z > 0, axis=1))), num
    return p, points


def edge_points(a, b, K):
    """K candidates equally spaced on the straight edge a -> b."""
    t = np.linspace(0.0, 1.0, K)
    return a[None, :] + t[:, None] * (b - a)[None, :]


def polyline_points(P, num):
    """``num`` points equally spaced in arc length along the polyline P (V, 2), ends included
    (``paths.uniform``)."""
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.linspace(0.0, 1.0, num) * cum[-1]
    i = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(P) - 2)
    frac = np.where(seg[i] > 0, (s - cum[i]) / np.where(seg[i] > 0, seg[i], 1.0), 0.0)
    return P[i] + frac[:, None] * (P[i + 1] - P[i])


def edge_safety_rng(gp, a, b, rng, num_candidates, n_samples, eps, max_points=64):
    """``edge_safety`` with NumPy's generator; the N x K normals are drawn only when the marginal
    certificate does not already stop the algorithm (as a careful NumPy port would)."""
    return _safety_rng(gp, edge_points(a, b, num_candidates), rng, n_samples, eps, max_points)


def path_safety_rng(gp, P, rng, num_candidates, n_samples, eps, max_points=64):
    """``edge_safety_rng`` on the polyline P (V, 2): candidates equally spaced in arc length."""
    return _safety_rng(gp, polyline_points(P, num_candidates), rng, n_samples, eps, max_points)


def _safety_rng(gp, candidates, rng, n_samples, eps, max_points):
    num_candidates = len(candidates)
    mean, cov = gp.joint(candidates)
    ends = rng.standard_normal((n_samples, 2))
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    if np.max(ndtr(-mean / sd)) < eps / 10:
        E = np.empty((n_samples, num_candidates))  # only the end points' columns are used
    else:
        E = rng.standard_normal((n_samples, num_candidates))
    return adaptive(mean, cov, E, eps, max_points, ends)


def edge_safety(gp, a, b, E, eps, max_points=64, E_ends=None):
    """Algorithm 1 on the straight edge a -> b with K = E.shape[1] candidates."""
    mean, cov = gp.joint(edge_points(a, b, E.shape[1]))
    return adaptive(mean, cov, E, eps, max_points, E_ends)
