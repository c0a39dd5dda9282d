"""Algorithm 1 of seed 2: parity with the NumPy transcription, Theorem 1, Lemma 1, the rank-one
conditioning, and the toy / thin-obstacle checks of spec §5 B and C (quick sizes, float64)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import ndtr

from benchmarks import numpy_path_safety as ref
from safejax import gp
from safejax.planning import adaptive as ad
from safejax.planning import path_safety as ps
from safejax.planning import sequential, toy
from safejax.planning.options import EstimatorOptions


def _toy(noise_var=0.05, seed=2, K=513, kernel=None, model_noise_var=None):
    X, z = toy.data(jax.random.PRNGKey(seed), 1000, noise_var)
    post = toy.posterior(X, z, kernel, model_noise_var)
    t = jnp.linspace(*toy.PATH, K)
    mean, cov = ps.path_posterior(post, jnp.asarray([[toy.PATH[0]], [toy.PATH[1]]]), t - 8.0)[1:]
    return t, mean, cov


@pytest.fixture(scope="module")
def toy_problem():
    with jax.enable_x64(True):
        t, mean, cov = _toy()
        yield np.asarray(t), np.asarray(mean), np.asarray(cov)


def test_same_points_and_estimate_as_numpy_transcription(x64, toy_problem):
    t, mean, cov = toy_problem
    key, N = jax.random.PRNGKey(3), 800
    res = ps.adaptive(key, mean, cov, EstimatorOptions(eps=1e-2, n_samples=N))
    K = mean.shape[0]
    k_init, k_rest = jax.random.split(key)  # the end points' normals come from their own key
    E = np.asarray(jax.random.normal(k_rest, (N, K), jnp.float32), np.float64)
    E[:, [0, K - 1]] = np.asarray(jax.random.normal(k_init, (N, 2), jnp.float32), np.float64)
    p, order, residuals = ref.adaptive(mean, cov, E, 1e-2)
    m = int(res.n_points)
    assert m == len(order) >= 3
    np.testing.assert_array_equal(np.asarray(res.order[:m]), order)
    assert float(res.prob) == pytest.approx(p, rel=1e-12)  # same draws, same count
    np.testing.assert_allclose(np.asarray(res.residual_trace[1:m]), residuals, atol=1e-15)


def test_theorem1_identity_and_monotone_trace(x64, toy_problem):
    _, mean, cov = toy_problem
    for seed in range(3):
        res = ps.adaptive(
            jax.random.PRNGKey(seed), mean, cov, EstimatorOptions(eps=1e-3, n_samples=2000)
        )
        m = int(res.n_points)
        xi, r = np.asarray(res.xi_trace[:m]), np.asarray(res.residual_trace[:m])
        # xi_m - xi_{m+1} = r_m(t_{m+1}) for every added point, exactly (same draws)
        np.testing.assert_allclose(xi[1:-1] - xi[2:], r[1:-1], atol=1e-15)
        assert np.all(np.diff(xi) <= 0)
        assert bool(res.converged) and float(res.residual) < 1e-3
        assert np.all(np.isnan(np.asarray(res.xi_trace[m:])))


def test_rank_one_conditioning_equals_schur_complement(x64, toy_problem):
    _, mean, cov = toy_problem
    state = sequential.init(jax.random.PRNGKey(0), mean, cov, 50)
    S = [0, 512, 77, 300, 140]
    for j in S:
        state = sequential.select(state, j)
    # conditional covariance Sigma - Sigma[:, S] Sigma_SS^{-1} Sigma[S, :] (Sigma with the nugget)
    cov = cov + sequential.JITTER * np.max(np.diag(cov)) * np.eye(cov.shape[0])
    G = np.linalg.solve(cov[np.ix_(S, S)], cov[S, :])
    np.testing.assert_allclose(np.asarray(state.C), cov - cov[:, S] @ G, atol=1e-12)
    # per-sample conditional means given the drawn values (M[:, S] holds them)
    zS = np.asarray(state.M[:, S])
    np.testing.assert_allclose(np.asarray(state.M), mean + (zS - mean[S]) @ G, atol=1e-10)


def test_selected_values_are_joint_samples(x64, toy_problem):
    _, mean, cov = toy_problem
    S = [0, 512, 256, 100, 400]
    state = sequential.init(jax.random.PRNGKey(1), mean, cov, 20000)
    for j in S:
        state = sequential.select(state, j)
    Z = np.asarray(state.M[:, S])
    sub = cov[np.ix_(S, S)]
    se = np.sqrt((np.outer(np.diag(sub), np.diag(sub)) + sub**2) / 20000)
    assert np.all(np.abs(np.cov(Z.T) - sub) < 4 * se)
    assert np.all(np.abs(Z.mean(0) - mean[S]) < 4 * np.sqrt(np.diag(sub) / 20000))


def _rb_terms(state):
    """Per-sample Rao-Blackwellised residual-risk terms allpos_s Phi(-M_st / sd_t): (N, K)."""
    sd = np.sqrt(np.maximum(np.diag(np.asarray(state.C)), 0.0))
    M = np.asarray(state.M)
    with np.errstate(divide="ignore"):
        phi = np.where(sd > 0, ndtr(-M / np.where(sd > 0, sd, 1.0)), M <= 0)
    return np.asarray(state.allpos)[:, None] * np.where(np.asarray(state.selected), 0.0, phi)


def test_lemma1_residual_risk_only_shrinks(x64, toy_problem):
    _, mean, cov = toy_problem
    N = 4000
    state = sequential.init(jax.random.PRNGKey(2), mean, cov, N)
    state = sequential.select(sequential.select(state, 0), 512)
    for _ in range(6):
        before = _rb_terms(state)
        r = np.asarray(sequential.residual_risk(state, "rao_blackwell"))
        np.testing.assert_allclose(before.mean(0), r, atol=1e-14)
        state = sequential.select(state, int(np.argmax(r)))
        d = _rb_terms(state) - before  # same samples: r_{m+1}(t) - r_m(t) per sample
        assert np.all(d.mean(0) <= 3 * d.std(0) / np.sqrt(N) + 1e-12)
        assert d.mean(0).min() < -1e-4  # it does shrink somewhere


def test_interval_cache_agrees_with_greedy(x64, toy_problem):
    _, mean, cov = toy_problem
    for seed in range(3):
        key = jax.random.PRNGKey(seed)
        g = ps.adaptive(key, mean, cov, EstimatorOptions(eps=1e-3, n_samples=2000))
        c = ps.adaptive(
            key, mean, cov, EstimatorOptions(eps=1e-3, n_samples=2000, selection="intervals")
        )
        assert bool(c.converged)
        assert abs(int(c.n_points) - int(g.n_points)) <= 2
        assert abs(float(c.prob) - float(g.prob)) < 0.01
        # the first points (before Monte Carlo ties matter) coincide
        np.testing.assert_array_equal(np.asarray(c.order[:4]), np.asarray(g.order[:4]))


def test_toy_adaptive_points_cluster_at_minima_and_fresh_estimate(x64, toy_problem):
    t, mean, cov = toy_problem
    # reference: dense equidistant discretization, many samples
    ref_p, ref_se = ps.mc_orthant(jax.random.PRNGKey(9), mean[::2], cov[::2, ::2], 20000)
    assert 0.75 <= float(ref_p) <= 0.87
    fail = ndtr(-mean / np.sqrt(np.diag(cov)))  # marginal P(z_t <= 0)
    m_final = []
    for seed in range(3):
        key = jax.random.PRNGKey(10 + seed)
        res = ps.adaptive(key, mean, cov, EstimatorOptions(eps=1e-3, n_samples=3000))
        m = int(res.n_points)
        m_final.append(m)
        added = np.asarray(res.order[2:m])
        near = np.min(np.abs(t[added][:, None] - np.asarray(toy.MINIMA)[None]), axis=1) < 1.5
        assert m <= 30 and near.mean() >= 0.8
        assert np.all(fail[added] > 1e-3 / 3)  # r_m(t) <= P(z_t <= 0): only where it is unsure
        # fresh re-estimate at the final points (spec §5 B.11): only an over-estimate of xi
        idx = np.asarray(res.order[:m])
        fresh, fse = ps.mc_orthant(
            jax.random.fold_in(key, 1), mean[idx], cov[np.ix_(idx, idx)], 20000
        )
        assert float(ref_p) - 3 * float(ref_se + fse) <= float(fresh) <= float(ref_p) + 0.02
    assert min(m_final) >= 6


def test_smaller_eps_never_stops_earlier_and_ucb_is_stricter(x64, toy_problem):
    _, mean, cov = toy_problem
    key = jax.random.PRNGKey(4)
    m = [
        int(ps.adaptive(key, mean, cov, EstimatorOptions(eps=e, n_samples=2000)).n_points)
        for e in (0.02, 0.01, 1e-3)
    ]
    assert m[0] <= m[1] <= m[2] and m[0] < m[2]
    ucb = ps.adaptive(key, mean, cov, EstimatorOptions(eps=0.01, n_samples=2000, stop_rule="ucb"))
    assert int(ucb.n_points) >= m[1]


def test_certain_toy_variant_stops_at_the_end_points(x64):
    # noise std 0.05 (the other reading of A.4.3) with its ML hyper-parameters: nothing to do
    kernel = gp.kernels.RBF(variance=0.17, lengthscale=0.29)
    _, mean, cov = _toy(noise_var=0.05**2, seed=0, K=257, kernel=kernel, model_noise_var=0.052**2)
    res = ps.adaptive(jax.random.PRNGKey(0), mean, cov, EstimatorOptions(eps=1e-3, n_samples=3000))
    assert int(res.n_points) == 2 and float(res.prob) > 0.995 and bool(res.converged)


def test_toy_posterior_takes_a_kernel_object(x64):
    """``toy.posterior`` with a Matern 5/2 kernel equals the dense NumPy posterior (R&W eqs.
    2.25-2.26 with the Matern formula of eq. 4.17); the default is the RBF of HYPERPARAMETERS."""
    X, z = toy.data(jax.random.PRNGKey(5), 120, 0.05)
    Xn, zn, P = np.asarray(X), np.asarray(z), np.linspace(8.0, 17.0, 7)[:, None]

    def m52(A, B, variance=0.17, lengthscale=0.445):
        s = np.sqrt(5.0) * np.abs(A[:, None, 0] - B[None, :, 0]) / lengthscale
        return variance * (1.0 + s + s**2 / 3.0) * np.exp(-s)

    Ky = m52(Xn, Xn) + 0.0543 * np.eye(len(Xn))
    mu_ref = m52(P, Xn) @ np.linalg.solve(Ky, zn)
    cov_ref = m52(P, P) - m52(P, Xn) @ np.linalg.solve(Ky, m52(Xn, P))
    post = toy.posterior(X, z, gp.kernels.Matern52(0.17, 0.445), 0.0543)
    mu, cov = gp.predict(post, P, full_cov=True)
    np.testing.assert_allclose(mu, mu_ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(cov, cov_ref, rtol=1e-8, atol=1e-12)
    default = toy.posterior(X, z)
    assert type(default.kernel) is gp.kernels.RBF
    assert (default.kernel.variance, default.kernel.lengthscale) == (0.17, 0.445)
    np.testing.assert_allclose(default.noise_var, toy.HYPERPARAMETERS["noise_var"])


def _thin_dip():
    t = np.linspace(0.0, 0.6, 1201)
    mean = 0.3 - 0.4 * np.exp(-((t - 0.306) ** 2) / (2 * 0.003**2))
    cov = 4e-4 * np.exp(-0.5 * (t[:, None] - t[None, :]) ** 2 / 0.05**2)
    return t, mean, cov


def test_thin_obstacle_mechanism(x64):
    t, mean, cov = _thin_dip()  # spec §5 C.14: a 0.0045-wide dip between coarse grid points
    key = jax.random.PRNGKey(0)
    coarse = np.arange(0, 1201, 24)  # spacing 0.012 -> 51 points
    fine = np.arange(0, 1201, 12)  # spacing 0.006 -> 101 points
    p_coarse, _ = ps.mc_orthant(key, mean[coarse], cov[np.ix_(coarse, coarse)], 3000)
    p_fine, _ = ps.mc_orthant(key, mean[fine], cov[np.ix_(fine, fine)], 3000)
    res = ps.adaptive(key, mean, cov, EstimatorOptions(eps=0.01, n_samples=3000))
    m = int(res.n_points)
    assert float(p_coarse) > 0.9 and float(p_fine) < 0.05
    assert float(res.prob) < 0.05 and m <= 5
    assert np.min(np.abs(t[np.asarray(res.order[:m])] - 0.306)) < 0.003


def test_jit_and_vmap_over_keys_and_problems(x64):
    t, mean, cov = _thin_dip()
    sub = slice(0, 1201, 4)
    mean, cov = jnp.asarray(mean[sub]), jnp.asarray(cov[sub, sub])
    shifted = jnp.stack([mean, mean + 0.5])
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    fn = jax.vmap(lambda k, m: ad.adaptive_orthant(k, m, cov, 0.01, n_samples=1000))
    out = fn(keys, shifted)
    for b in range(2):
        one = ad.adaptive_orthant(keys[b], shifted[b], cov, 0.01, n_samples=1000)
        np.testing.assert_array_equal(np.asarray(out.order[b]), np.asarray(one.order))
        assert float(out.prob[b]) == float(one.prob)
    assert float(out.prob[0]) < 0.05 < 0.95 < float(out.prob[1])


def test_marginal_certificate_equals_the_full_loop_on_a_safe_path(x64, toy_problem):
    _, mean, cov = toy_problem
    safe = mean + 1.0  # every candidate far above the threshold
    key = jax.random.PRNGKey(7)
    a = ad.adaptive_orthant(key, safe, cov, 0.01, n_samples=1000)
    b = ad.adaptive_orthant(key, safe, cov, 0.01, n_samples=1000, certify=False)
    assert int(a.n_points) == int(b.n_points) == 2 and bool(a.converged) and bool(b.converged)
    assert float(a.prob) == float(b.prob)
    np.testing.assert_allclose(np.asarray(a.xi_trace[:2]), np.asarray(b.xi_trace[:2]), atol=0)
    assert float(b.residual) <= float(a.residual) < 1e-3  # the certificate bounds the residual


def test_bisection_grid_stays_above_adaptive_at_equal_m(x64):
    # spec §5 B.8: the bisection grid finds the dip late, so at equal m its estimate is higher
    X, z = toy.data(jax.random.PRNGKey(2), 1000, 0.05)
    post = toy.posterior(X, z)
    t = 8.0 + 9.0 * ps.bisection_fractions(17)
    ends = jnp.asarray([[toy.PATH[0]], [toy.PATH[1]]])
    _, mean, cov = ps.path_posterior(post, ends, jnp.asarray(t - 8.0))
    bis = np.asarray(ad.sequential_orthant(jax.random.PRNGKey(0), mean, cov, jnp.arange(17)))
    _, cm, cc = _toy()
    res = ps.adaptive(jax.random.PRNGKey(1), cm, cc, EstimatorOptions(eps=1e-3, n_samples=3000))
    m = min(17, int(res.n_points))
    ada = np.asarray(res.xi_trace[:m])
    assert np.all(bis[2:m] >= ada[2:m] - 0.02)
    assert bis[8] > 0.95 > 0.9 > ada[2]  # 9 grid points miss the dip; one adaptive point finds it
