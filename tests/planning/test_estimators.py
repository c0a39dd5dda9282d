"""Lower-variance estimators in Algorithm 1 and the orthant probability (beyond the paper):
Genz's truncated draws in the selection order (``sequential`` estimator "genz") and randomized
Sobol normals (``qmc``): exact where the weight is deterministic, unbiased against scipy's
multivariate normal CDF, Theorem 1's identity kept, and spreads below the paper's indicator."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from safejax.planning import path_safety as ps
from safejax.planning import sequential
from safejax.planning.options import EstimatorOptions
from tests.planning.gaussian_cases import case, scipy_orthant

NUGGET = 1e-6  # sequential.JITTER, relative to max_i cov_ii


def _sequential(key, mean, cov, order, n, estimator):
    state = sequential.init(key, jnp.asarray(mean), jnp.asarray(cov), n)
    xi, r = [], []
    for j in order:
        r.append(np.asarray(sequential.residual_risk(state, estimator)))
        state = sequential.select(state, j, estimator)
        xi.append(float(sequential.xi(state)))
    return state, np.asarray(xi), r


def test_genz_is_exact_on_independent_coordinates(x64):
    mean, sd = np.asarray([0.3, -0.4, 1.2, 0.0]), np.asarray([1.0, 0.5, 2.0, 0.7])
    state, xi, _ = _sequential(
        jax.random.PRNGKey(0), mean, np.diag(sd**2), [2, 0, 3, 1], 64, "genz"
    )
    want = np.cumprod(stats.norm.cdf(mean[[2, 0, 3, 1]] / sd[[2, 0, 3, 1]]))
    np.testing.assert_allclose(xi, want, rtol=10 * NUGGET)
    assert float(sequential.stderr(state)) < 1e-12  # every sample carries the same weight


@pytest.mark.parametrize("m,seed", [(2, 0), (5, 1), (12, 2)])
def test_genz_in_the_selection_order_is_unbiased_against_scipy(x64, m, seed):
    mean, cov = case(seed, m)
    order = np.random.default_rng(seed).permutation(m)
    state, xi, _ = _sequential(jax.random.PRNGKey(seed), mean, cov, order, 4000, "genz")
    want = scipy_orthant(mean, cov + NUGGET * np.max(np.diag(cov)) * np.eye(m))
    se = float(sequential.stderr(state))
    assert abs(xi[-1] - want) <= 4 * se + 1e-9, (xi[-1], want, se)
    # the indicator on the same problem: a spread at least 3x larger
    ind, _, _ = _sequential(jax.random.PRNGKey(seed), mean, cov, order, 4000, "indicator")
    assert float(sequential.stderr(ind)) > 3 * se


def test_genz_keeps_theorem_1_exact_for_every_draw(x64):
    mean, cov = case(3, 8)
    order = [0, 7, 3, 5, 1]
    _, xi, r = _sequential(jax.random.PRNGKey(4), mean, cov, order, 500, "genz")
    # xi_m - xi_{m+1} = r_m(t_{m+1}) with the residual risks scored before each addition
    drops = xi[:-1] - xi[1:]
    risks = np.asarray([r[i + 1][order[i + 1]] for i in range(len(order) - 1)])
    np.testing.assert_allclose(drops, risks, atol=1e-14)
    assert np.all(drops >= 0)


@pytest.mark.parametrize("estimator,qmc", [("genz", False), ("genz", True), ("indicator", True)])
def test_algorithm_1_options_agree_with_the_paper_estimator(x64, estimator, qmc):
    # a risky 64-candidate path (Algorithm 1 adds points): same probability within the standard
    # errors, and on the points the option selected its estimate is scipy's within 4 SE
    t = np.linspace(0, 1, 64)
    mean = 1.6 + 1.2 * np.cos(2 * np.pi * t)  # a dip in the middle
    cov = 0.6 * np.exp(-0.5 * (t[:, None] - t[None]) ** 2 / 0.08**2)
    key = jax.random.PRNGKey(5)
    paper = ps.adaptive(key, mean, cov, EstimatorOptions(eps=0.01, n_samples=4096))
    res = ps.adaptive(
        key, mean, cov, EstimatorOptions(eps=0.01, n_samples=4096, estimator=estimator, qmc=qmc)
    )
    assert int(res.n_points) >= 3 and bool(res.converged)
    assert abs(float(res.prob) - float(paper.prob)) <= 4 * np.hypot(res.stderr, paper.stderr)
    assert float(res.stderr) < float(paper.stderr)
    sel = np.asarray(res.order[: int(res.n_points)])
    c = cov + NUGGET * np.max(np.diag(cov)) * np.eye(64)
    want = scipy_orthant(mean[sel], c[np.ix_(sel, sel)])
    assert float(res.prob) >= want - 4 * float(res.stderr) - 1e-9  # in-loop bias is upward


def test_rqmc_mc_orthant_is_unbiased_and_shrinks_faster_than_monte_carlo(x64):
    mean, cov = case(1, 4)
    want = scipy_orthant(mean, cov + NUGGET * np.max(np.diag(cov)) * np.eye(4))
    p, se = ps.mc_orthant(jax.random.PRNGKey(0), mean, cov, 8192, qmc=True, replicas=16)
    assert abs(float(p) - want) <= 4 * float(se) + 1e-9
    spread = {}
    for n in (512, 8192):
        ps_ = [
            float(ps.mc_orthant(jax.random.PRNGKey(k), mean, cov, n, qmc=True, replicas=2)[0])
            for k in range(24)
        ]
        spread[n] = np.std(ps_)
    # 16x the points: Monte Carlo's spread falls 4x; the indicator's discontinuity limits QMC,
    # but it still falls further
    assert spread[512] / spread[8192] > 6.0, spread  # measured 8.4 (Monte Carlo: 3.5)


def test_bad_estimator_options():
    mean, cov = jnp.zeros(3) + 1.0, jnp.eye(3)
    with pytest.raises(ValueError, match="estimator"):
        ps.adaptive(
            jax.random.PRNGKey(0),
            mean,
            cov,
            EstimatorOptions(eps=0.01, n_samples=64, estimator="sobol"),
        )
    with pytest.raises(ValueError, match="n_samples"):
        ps.adaptive(
            jax.random.PRNGKey(0),
            mean,
            cov,
            EstimatorOptions(eps=0.01, n_samples=100, qmc=True, replicas=8),
        )
    with pytest.raises(ValueError, match="replicas"):
        ps.mc_orthant(jax.random.PRNGKey(0), mean, cov, 64, qmc=True, replicas=1)
