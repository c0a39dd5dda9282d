"""Path-safety estimators of seed 2: exact orthant probabilities (m = 1, 2, independent), the
marginal bounds, the tail utilities (Lemma 5, Lemma 6), paths under a GP, the baselines and
input validation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats
from scipy.linalg import cho_solve

from benchmarks import numpy_path_safety as ref
from safejax import gp
from safejax.planning import path_safety as ps
from safejax.planning import paths
from safejax.planning.options import EstimatorOptions


def _within_3se(p, se, exact):
    return abs(float(p) - exact) <= 3 * max(float(se), 1e-4)


def _numpy_orthant(model, pts, rng, n_samples):
    """Monte Carlo P(g > 0 at all of pts) of a ``NumpyGP`` posterior, sampled through its
    eigendecomposition (negative rounding eigenvalues clipped), so that it exists at every level,
    also where LAPACK's Cholesky gives up. Returns (p, binomial standard error)."""
    mean, cov = model.joint(pts)
    w, V = np.linalg.eigh(0.5 * (cov + cov.T))
    Z = mean + (rng.standard_normal((n_samples, len(mean))) * np.sqrt(np.clip(w, 0, None))) @ V.T
    p = float(np.mean(np.all(Z > 0, axis=1)))
    return p, np.sqrt(p * (1 - p) / n_samples)


def test_mc_orthant_one_two_and_independent_coordinates(x64):
    key = jax.random.PRNGKey(0)
    p, se = ps.mc_orthant(key, jnp.array([0.3]), jnp.array([[0.25]]), 20000)
    assert _within_3se(p, se, stats.norm.cdf(0.3 / 0.5))
    mean, cov = np.array([0.2, -0.1]), np.array([[1.0, 0.6], [0.6, 0.5]])
    exact = stats.multivariate_normal(-mean, cov).cdf(np.zeros(2))  # P(-z <= 0)
    p, se = ps.mc_orthant(key, mean, cov, 20000)
    assert _within_3se(p, se, exact)
    mean, sd = np.array([0.5, 1.0, 0.2, 0.8, 1.5]), np.array([0.4, 1.0, 0.3, 0.9, 1.2])
    p, se = ps.mc_orthant(key, mean, np.diag(sd**2), 20000)
    assert _within_3se(p, se, np.prod(stats.norm.cdf(mean / sd)))


def test_mc_orthant_jits_and_vmaps_over_keys_and_means(x64):
    keys = jax.random.split(jax.random.PRNGKey(1), 4)
    means = jnp.linspace(-0.5, 1.0, 4)[:, None] * jnp.ones((4, 3))
    cov = 0.3 * jnp.eye(3) + 0.1
    fn = jax.jit(jax.vmap(lambda k, m: ps.mc_orthant(k, m, cov, 5000)))
    p, se = fn(keys, means)
    for b in range(4):
        one = ps.mc_orthant(keys[b], means[b], cov, 5000)
        assert float(p[b]) == float(one[0]) and float(se[b]) == float(one[1])
    assert np.all(np.diff(np.asarray(p)) > 0)  # a higher mean is safer


def test_union_bound_and_tube(x64):
    mean, cov = np.array([0.2, 0.4]), np.array([[0.04, 0.03], [0.03, 0.09]])
    var = np.diag(cov)
    lb = float(ps.union_bound(mean, var))
    np.testing.assert_allclose(lb, 1 - stats.norm.cdf(-1.0) - stats.norm.cdf(-4 / 3), rtol=1e-12)
    exact = stats.multivariate_normal(-mean, cov).cdf(np.zeros(2))
    assert lb <= exact
    # deterministic coordinates: certain failure / certain safety
    assert float(ps.union_bound(jnp.array([-0.1, 1.0]), jnp.zeros(2))) == 0.0
    assert float(ps.union_bound(jnp.array([0.1, 1.0]), jnp.zeros(2))) == 1.0
    # tube: mu - gamma sigma = 0.2 - 2 * 0.2 < 0 fails; gamma = 0.9 passes
    assert not bool(ps.confidence_tube(mean, var, 2.0))
    assert bool(ps.confidence_tube(mean, var, 0.9))


def test_tail_factor_lemma6_and_lemma5(x64):
    eps = np.logspace(-12, np.log10(0.5), 40)
    alpha = np.asarray(jax.vmap(ps.gaussian_tail_factor)(jnp.asarray(eps)))
    assert np.all(2 * stats.norm.cdf(-alpha) <= eps)
    # Lemma 5: P(z > gamma) < eps4 with gamma = sqrt(2 var_bar log(1/eps4)) + mu_bar
    rng = np.random.default_rng(0)
    mu_bar, var_bar = 0.7, 0.3
    for eps4 in (0.1, 1e-3, 1e-8):
        gamma = np.sqrt(2 * var_bar * np.log(1 / eps4)) + mu_bar
        mu = rng.uniform(-2, mu_bar, 200)
        sd = np.sqrt(rng.uniform(1e-4, var_bar, 200))
        assert np.all(stats.norm.sf(gamma, mu, sd) <= eps4)


@pytest.fixture
def edge_gp():
    rng = np.random.default_rng(0)
    X = rng.uniform(0, 1, (60, 2))
    z = 0.5 - np.linalg.norm(X - 0.5, axis=1)  # safe near the centre
    return X, z, gp.condition(gp.kernels.RBF(0.5, 0.2), X, z, 0.01**2)


def test_path_posterior_equals_direct_solve(x64, edge_gp):
    X, z, post = edge_gp
    path = np.array([[0.1, 0.2], [0.5, 0.6], [0.9, 0.3]])
    s = np.linspace(0, float(paths.length(jnp.asarray(path))), 33)
    pts, mean, cov = ps.path_posterior(post, path, s)

    def k(A, B):
        return 0.5 * np.exp(-0.5 * np.sum((A[:, None] - B[None]) ** 2, -1) / 0.2**2)

    P = np.asarray(pts)
    Ky = k(X, X) + 1e-4 * np.eye(60)
    np.testing.assert_allclose(mean, k(P, X) @ np.linalg.solve(Ky, z), atol=1e-8)
    want = k(P, P) - k(P, X) @ cho_solve((np.linalg.cholesky(Ky), True), k(X, P))
    np.testing.assert_allclose(cov, want, atol=1e-8)
    # the polyline is followed: s = |v1 - v0| is the middle vertex
    mid = ps.path_posterior(post, path, np.array([np.hypot(0.4, 0.4)]))[0]
    np.testing.assert_allclose(mid[0], path[1], atol=1e-12)


def test_equidistant_is_mc_orthant_at_the_spaced_points(x64, edge_gp):
    *_, post = edge_gp
    a, b = np.array([0.2, 0.5]), np.array([0.8, 0.5])
    key = jax.random.PRNGKey(5)
    res = ps.path_safety(
        key, post, paths.segment(a, b), EstimatorOptions(method="equidistant", spacing=0.05)
    )
    m = int(res.n_points)
    assert m == 13 and bool(res.converged)  # ceil(0.6 / 0.05) + 1
    s = np.asarray(res.s[:m])
    np.testing.assert_allclose(np.diff(s), 0.05, atol=1e-12)
    _, mean, cov = ps.path_posterior(post, paths.segment(a, b), s)
    cap = res.s.shape[0]
    pad_mean = jnp.zeros(cap).at[:m].set(mean)
    pad_cov = jnp.eye(cap).at[:m, :m].set(cov)
    want = ps.mc_orthant(key, pad_mean, pad_cov, 3000, jnp.arange(cap) < m)
    assert float(res.prob) == float(want[0])
    # the same estimator without the padding, within Monte Carlo error
    p, se = ps.mc_orthant(jax.random.PRNGKey(6), mean, cov, 3000)
    assert abs(float(p) - float(res.prob)) < 4 * float(se + res.stderr) + 1e-3


def test_vmapped_edges_equal_one_by_one_and_methods_are_ordered(x64, edge_gp):
    *_, post = edge_gp
    starts = jnp.array([[0.3, 0.3], [0.05, 0.05], [0.4, 0.5]])
    ends = jnp.array([[0.7, 0.6], [0.95, 0.1], [0.6, 0.5]])
    edges = jnp.stack([starts, ends], axis=1)
    keys = jax.random.split(jax.random.PRNGKey(0), 3)
    opts = EstimatorOptions(eps=0.01, n_samples=2000, num_candidates=64)
    batch = jax.vmap(lambda k, e: ps.path_safety(k, post, e, opts))(keys, edges)
    for i in range(3):
        one = ps.path_safety(keys[i], post, edges[i], opts)
        assert float(one.prob) == float(batch.prob[i])
        assert int(one.n_points) == int(batch.n_points[i])
    assert float(batch.prob[2]) > 0.99 and float(batch.prob[1]) < 0.01  # centre vs corner
    ub = jax.vmap(lambda e: ps.path_safety(None, post, e, opts._replace(method="union_bound")))(
        edges
    )
    assert np.all(np.asarray(ub.prob) <= np.asarray(batch.prob) + 3 * np.asarray(batch.stderr))


def test_masked_polyline_equals_unpadded(x64, edge_gp):
    *_, post = edge_gp
    path = jnp.array([[0.3, 0.3], [0.5, 0.5], [0.7, 0.4]])
    padded = jnp.concatenate([path, jnp.full((2, 2), 0.9)])
    mask = jnp.array([True, True, True, False, False])
    key = jax.random.PRNGKey(2)
    opts = EstimatorOptions(num_candidates=48, n_samples=1000)
    a = ps.path_safety(key, post, path, opts)
    b = ps.path_safety(key, post, padded, opts, mask=mask)
    assert float(a.prob) == float(b.prob)
    np.testing.assert_allclose(np.asarray(a.s), np.asarray(b.s), atol=1e-12)


def test_until_indefinite_stops_gracefully_at_the_last_valid_level(x64, edge_gp):
    *_, post = edge_gp
    edges = jnp.array([[[0.3, 0.3], [0.7, 0.6]], [[0.4, 0.5], [0.45, 0.5]]])
    out = ps.until_indefinite(jax.random.PRNGKey(0), post, edges, n_samples=1000, max_level=9)
    for i in range(2):
        lv = int(out["levels"][i])
        assert 1 < lv < 10 and np.isfinite(out["prob"][i])
        assert out["n_points"][i] == (2 ** (lv - 1) + 1 if lv > 1 else 2)
        # the next level's covariance really has no Cholesky factor in float64
        s = np.linspace(0, 1, 2**lv + 1) * float(paths.length(edges[i]))
        cov = np.asarray(ps.path_posterior(post, edges[i], s)[2])
        assert not np.all(np.isfinite(np.asarray(jnp.linalg.cholesky(cov))))
    assert out["levels"][1] < out["levels"][0]  # the shorter edge degenerates first
    # the NumPy port (benchmarks: Table A.1's creation ratio in NumPy) stops at the same level,
    # up to one level where LAPACK's Cholesky decides a borderline covariance differently
    X, z, _ = edge_gp
    model = ref.NumpyGP(X, z, 0.5, 0.2, 0.01**2)
    rng = np.random.default_rng(0)
    for i in range(2):
        n = int(out["n_points"][i])
        _, m = ref.until_indefinite(model, *np.asarray(edges[i]), rng, 4000, max_level=9)
        assert m in (n, 2 * n - 1, (n + 1) // 2)
        # the probability at our level, whichever level the port stopped at
        p, se = _numpy_orthant(model, ref.edge_points(*np.asarray(edges[i]), n), rng, 20000)
        assert abs(p - out["prob"][i]) <= 4 * max(np.hypot(out["stderr"][i], se), 1e-4)


def test_numpy_polyline_ports_match_ours(x64, edge_gp):
    """The NumPy ports of the planning benchmark (Table A.1's planning ratio in NumPy) place
    their points as ``paths.uniform`` does and stop the equidistant baseline at our level."""
    X, z, post = edge_gp
    path = np.array([[0.2, 0.3], [0.5, 0.55], [0.52, 0.56], [0.8, 0.35]])
    for num in (2, 17, 128):
        np.testing.assert_allclose(
            ref.polyline_points(path, num),
            np.asarray(paths.uniform(jnp.asarray(path), num)[1]),
            atol=1e-12,
        )
    out = ps.until_indefinite(jax.random.PRNGKey(0), post, jnp.asarray(path)[None], n_samples=1000)
    model = ref.NumpyGP(X, z, 0.5, 0.2, 0.01**2)
    rng = np.random.default_rng(0)
    _, m = ref.path_until_indefinite(model, path, rng, 4000)
    n = int(out["n_points"][0])
    assert m in (n, 2 * n - 1, (n + 1) // 2)
    # the probability at our level, whichever level the port stopped at
    p, se = _numpy_orthant(model, ref.polyline_points(path, n), rng, 20000)
    assert abs(p - out["prob"][0]) <= 4 * max(np.hypot(out["stderr"][0], se), 1e-4)


def test_bisection_fractions_are_nested_dyadic():
    f = ps.bisection_fractions(17)
    np.testing.assert_allclose(f[:7], [0, 1, 0.5, 0.25, 0.75, 0.125, 0.375])
    assert len(set(f)) == 17 and np.all((f * 16) == np.round(f * 16))


def test_bad_input_raises_value_error_naming_the_argument(edge_gp):
    *_, post = edge_gp
    key = jax.random.PRNGKey(0)
    cases = [
        (lambda: ps.path_safety(key, post, np.zeros((1, 2))), "path"),
        (lambda: ps.mc_orthant(key, np.zeros(2), np.full((2, 2), np.nan), 10), "cov"),
        (lambda: ps.mc_orthant(key, np.zeros(2), np.array([[1.0, 2.0], [2.0, 1.0]]), 10), "cov"),
        (lambda: ps.mc_orthant(key, np.zeros(2), np.eye(2), 0), "n_samples"),
        (lambda: ps.mc_orthant(key, np.zeros(3), np.eye(2), 10), "cov"),
        (lambda: ps.adaptive(key, np.zeros(3), np.eye(3), EstimatorOptions(eps=0.0)), "eps"),
        (lambda: ps.adaptive(key, np.zeros(3), np.eye(3), EstimatorOptions(eps=1.5)), "eps"),
        (lambda: ps.adaptive(key, np.zeros(3), -np.eye(3), EstimatorOptions(eps=0.1)), "cov"),
        (lambda: ps.adaptive(key, np.zeros(3), np.eye(3), 0.01), "options"),
        (
            lambda: ps.adaptive(key, np.zeros(3), np.eye(3), EstimatorOptions(selection="lazy")),
            "selection",
        ),
        (
            lambda: ps.path_safety(key, post, np.zeros((3, 2)), EstimatorOptions(n_samples=0)),
            "n_samples",
        ),
        (lambda: ps.path_safety(key, post, np.zeros((3, 2)), EstimatorOptions(eps=1.0)), "eps"),
        (lambda: ps.path_safety(key, "post", np.zeros((3, 2))), "post"),
        (
            lambda: ps.path_safety(key, post, np.zeros((3, 2)), EstimatorOptions(method="grid")),
            "method",
        ),
    ]
    for fn, name in cases:
        with pytest.raises(ValueError, match=f"^{name}"):
            fn()
