"""Genz's separation-of-variables orthant estimator with randomized Sobol inputs
(``planning.orthant``): exact where its weight is deterministic, unbiased against scipy on
correlated cases, and a standard error that shrinks faster than N^-1/2."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from safejax.planning import orthant
from tests.planning.gaussian_cases import case, scipy_orthant

NUGGET = 1e-6  # the sampling nugget of the factorization, relative to max_i cov_ii


@pytest.mark.parametrize("qmc", [True, False], ids=["rqmc", "pseudo-random"])
def test_one_dimension_and_independent_coordinates_are_exact(x64, qmc):
    # the weight is Phi(mean_i / sd_i) in every sample: the estimate is exact, its spread 0
    p, se = orthant.genz_orthant(
        jax.random.PRNGKey(0), jnp.asarray([0.7]), jnp.asarray([[2.0]]), 64, qmc=qmc
    )
    assert float(p) == pytest.approx(stats.norm.cdf(0.7 / np.sqrt(2.0)), rel=NUGGET)
    mean, sd = np.asarray([0.3, -0.4, 1.2]), np.asarray([1.0, 0.5, 2.0])
    p, se = orthant.genz_orthant(jax.random.PRNGKey(1), mean, np.diag(sd**2), 64, qmc=qmc)
    assert float(p) == pytest.approx(np.prod(stats.norm.cdf(mean / sd)), rel=10 * NUGGET)
    assert float(se) < 1e-12


@pytest.mark.parametrize("m,seed", [(3, 0), (5, 1), (8, 2)])
def test_unbiased_against_scipy_on_correlated_cases(x64, m, seed):
    mean, cov = case(seed, m)
    want = scipy_orthant(mean, cov)
    p, se = orthant.genz_orthant(jax.random.PRNGKey(seed), mean, cov, 1024, replicas=16)
    assert abs(float(p) - want) <= 4 * float(se) + 1e-6, (float(p), want, float(se))
    p2, se2 = orthant.genz_orthant(jax.random.PRNGKey(seed), mean, cov, 8192, qmc=False)
    assert abs(float(p2) - want) <= 4 * float(se2) + 1e-6


def test_rqmc_error_shrinks_faster_than_the_monte_carlo_rate(x64):
    # 16x the points: plain Monte Carlo's spread falls 4x; randomized Sobol's falls further
    mean, cov = case(1, 5)
    spread = {}
    for n in (256, 4096):
        ps = [
            float(orthant.genz_orthant(jax.random.PRNGKey(k), mean, cov, n, replicas=2)[0])
            for k in range(24)
        ]
        spread[n] = np.std(ps)
    assert spread[256] / spread[4096] > 6.0, spread


def test_digital_shifts_are_uniform_and_independent():
    u = np.asarray(orthant.rqmc_uniforms(jax.random.PRNGKey(0), 1024, 3, 4))
    assert u.shape == (4, 1024, 3) and 0 < u.min() and u.max() < 1
    for r in range(4):  # a digital shift of a (0, m, 2)-net keeps every column stratified
        counts = np.histogram(u[r, :, 0], bins=16, range=(0, 1))[0]
        assert np.all(counts == 64)
    assert not np.allclose(u[0], u[1])


def test_bad_input():
    with pytest.raises(ValueError, match="n_samples"):
        orthant.genz_orthant(jax.random.PRNGKey(0), jnp.zeros(2), jnp.eye(2), 0)
    with pytest.raises(ValueError, match="cov"):
        orthant.genz_orthant(jax.random.PRNGKey(0), jnp.zeros(2), jnp.eye(3), 8)
    with pytest.raises(ValueError, match="replicas"):
        orthant.genz_orthant(jax.random.PRNGKey(0), jnp.zeros(2), jnp.eye(2), 8, replicas=0)
