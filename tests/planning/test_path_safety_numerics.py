"""Path safety in float32 and float64: the answer within Monte Carlo error of a float64 SciPy
reference, NaN (never a silent 0) when the input is broken under jit, and the value checks in
eager and checked mode."""

import functools

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats
from scipy.linalg import cho_factor, cho_solve

from safejax import gp, testing
from safejax.planning import path_safety as ps
from safejax.planning import paths, prm
from safejax.planning.options import EstimatorOptions


def _data():
    rng = np.random.default_rng(0)
    X = rng.uniform(0, 1, (16, 2))
    z = 0.5 - np.linalg.norm(X - 0.5, axis=1)  # safe inside the disc of radius 0.5
    return X, z


def _post(dtype):
    X, z = _data()
    return gp.condition(gp.kernels.RBF(0.5, 0.3), X.astype(dtype), z.astype(dtype), 1e-4)


EDGE = np.array([[0.2, 0.5], [0.8, 0.5]])
S51 = np.linspace(0.0, 0.6, 51)  # the equidistant points of EDGE, 0.012 apart


@functools.cache
def _p_ref() -> float:
    """P(g > 0 at the 51 points of EDGE) in float64, independently of the library: the GP
    posterior (zero prior mean, RBF variance 0.5, lengthscale 0.3, noise 1e-4) by a NumPy
    Cholesky solve, and its orthant probability by SciPy's Genz integration (absolute error
    1e-4, against a Monte Carlo standard error of 0.0077; about 0.8601)."""
    X, z = _data()

    def k(a, b):
        return 0.5 * np.exp(-0.5 * np.sum((a[:, None] - b[None]) ** 2, -1) / 0.3**2)

    P = EDGE[0] + S51[:, None] * (EDGE[1] - EDGE[0]) / np.linalg.norm(EDGE[1] - EDGE[0])
    c = cho_factor(k(X, X) + 1e-4 * np.eye(len(X)), lower=True)
    Ks = k(P, X)
    mean = Ks @ cho_solve(c, z)
    cov = k(P, P) - Ks @ cho_solve(c, Ks.T)
    cov = 0.5 * (cov + cov.T)
    mvn = stats.multivariate_normal(
        -mean, cov, allow_singular=True, seed=0, abseps=1e-4, releps=0.0
    )
    return float(mvn.cdf(np.zeros(len(S51))))  # P(-g <= 0)


def test_equidistant_float32_matches_float64(dtype):
    # the float32 posterior covariance at 51 points 0.012 apart has eigenvalues down to
    # -1.6e-5 of its scale: the 1e-6 sampling jitter alone gave NaN samples and p = 0
    res = ps.path_safety(
        jax.random.PRNGKey(0),
        _post(dtype),
        EDGE,
        EstimatorOptions(method="equidistant", n_samples=2000),
    )
    assert int(res.n_points) == 51 and bool(res.converged)
    np.testing.assert_allclose(np.asarray(res.s)[:51], S51, atol=1e-6)
    p, se = float(res.prob), float(res.stderr)
    assert se == pytest.approx(np.sqrt(p * (1 - p) / 2000), rel=1e-4)  # binomial
    assert abs(p - _p_ref()) < 4 * se


def test_readme_snippet_runs_in_both_dtypes(dtype):
    post = _post(dtype)
    Xs = paths.points_at(jnp.asarray(EDGE, dtype), jnp.asarray(S51, dtype))
    mean, cov = gp.predict(post, Xs, full_cov=True)
    assert cov.dtype == dtype
    p, se = ps.mc_orthant(jax.random.key(0), mean, cov, 3000)  # was rejected in float32
    assert abs(float(p) - _p_ref()) < 4 * float(se)


def test_nan_input_under_jit_gives_nan_not_zero():
    post = _post(np.float32)
    f = jax.jit(
        lambda path, method: ps.path_safety(
            jax.random.PRNGKey(0),
            post,
            path,
            EstimatorOptions(method=method, n_samples=64, num_candidates=8, max_points=8),
        ),
        static_argnums=1,
    )
    bad = jnp.asarray(EDGE, jnp.float32).at[1, 0].set(jnp.nan)
    for method in ("equidistant", "union_bound"):
        res = f(bad, method)
        assert np.isnan(float(res.prob)) and np.isnan(float(res.stderr)), method
    mean, cov = jnp.ones(3), jnp.eye(3).at[0, 1].set(jnp.nan)
    p, se = jax.jit(ps.mc_orthant, static_argnums=3)(jax.random.PRNGKey(0), mean, cov, 64)
    assert np.isnan(float(p)) and np.isnan(float(se))


def test_failed_factorization_under_jit_gives_nan():
    cov = jnp.array([[1.0, 2.0], [2.0, 1.0]])  # eigenvalue -1: no jitter of the ladder factors
    p, se = jax.jit(ps.mc_orthant, static_argnums=3)(jax.random.PRNGKey(0), jnp.ones(2), cov, 64)
    assert np.isnan(float(p)) and np.isnan(float(se))


def test_sampling_jitters_reach_past_the_check_tolerance():
    assert ps.sampling_jitters(jnp.float32) == pytest.approx((1e-6, 1e-5, 1e-4, 1e-3, 1e-2))
    assert ps.sampling_jitters(jnp.float64) == pytest.approx((1e-6, 1e-5))


class CheckedModeTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_mc_orthant_rejects_an_indefinite_covariance(self):
        f = self.variant(lambda cov: ps.mc_orthant(jax.random.PRNGKey(0), jnp.ones(2), cov, 16))
        bad = jnp.array([[1.0, 2.0], [2.0, 1.0]])
        testing.assert_rejects(self.variant, f, bad, match="cov: expected a positive-definite")
        asym = jnp.array([[1.0, 0.5], [0.0, 1.0]])
        testing.assert_rejects(self.variant, f, asym, match="cov: expected a symmetric matrix")

    @chex.variants(with_jit=True, without_jit=True)
    def test_path_safety_rejects_eps_out_of_range(self):
        post = _post(np.float32)
        f = self.variant(
            lambda eps: ps.path_safety(
                jax.random.PRNGKey(0),
                post,
                EDGE,
                EstimatorOptions(method="union_bound", eps=eps, num_candidates=4),
            )
        )
        testing.assert_rejects(self.variant, f, 1.5, match=r"eps: expected a value in \(0, 1\)")


def test_bad_inputs_name_the_argument():
    with pytest.raises(ValueError, match="var: expected variances >= 0"):
        ps.union_bound(jnp.ones(3), jnp.array([1.0, -0.5, 1.0]))
    post = _post(np.float32)
    path3 = np.zeros((2, 3))
    with pytest.raises(ValueError, match=r"path: expected \(P, 2\) vertices"):
        ps.path_safety(jax.random.PRNGKey(0), post, path3)
    with pytest.raises(ValueError, match=r"pool: expected \(P, 2\) configurations"):
        prm.build(jax.random.PRNGKey(0), post, np.zeros((10, 3)), n_vertices=4)
    with pytest.raises(ValueError, match="n_vertices: expected an int >= 1, got 0"):
        prm.build(jax.random.PRNGKey(0), post, np.zeros((10, 2)), n_vertices=0)
