"""Screening of paths by the local-variance certificate (safejax.planning.screen)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax import gp
from safejax.planning import prm, screen
from safejax.planning.options import EstimatorOptions


def _gp(n=80, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(0, 1, (n, 2))
    z = 0.6 - np.linalg.norm(X - 0.5, axis=1)  # safe near the centre
    return gp.condition(gp.kernels.RBF(0.5, 0.15), X, z, 0.05**2)


def test_local_variance_bounds_the_posterior_variance(x64):
    post = _gp()
    P = jnp.asarray(np.random.default_rng(1).uniform(0.2, 0.8, (40, 2)))
    exact = np.asarray(gp.predict(post, P)[1])
    for J in (5, 20, 60):
        bound = np.asarray(screen.local_variance_bound(post, P, J))
        assert np.all(bound >= exact - 1e-12)
    full = np.asarray(screen.local_variance_bound(post, P, 80))  # S = all data: equality
    np.testing.assert_allclose(full, exact, atol=1e-10)


@pytest.mark.parametrize(
    "extra", [{}, {"estimator": "genz", "qmc": True, "n_samples": 1024}], ids=["paper", "genz-rqmc"]
)
def test_screened_evaluation_equals_the_full_algorithm(x64, extra):
    post = _gp()
    rng = np.random.default_rng(2)
    a = rng.uniform(0.3, 0.7, (24, 2))
    b = np.clip(a + rng.normal(0, 0.25, (24, 2)), 0, 1)  # some edges leave the safe disc
    segs = np.stack([a, b], axis=1)
    opts = EstimatorOptions(eps=0.01, n_samples=1000, num_candidates=32)._replace(**extra)
    key = jax.random.PRNGKey(0)
    on = prm.evaluate_paths(key, post, segs, options=opts)
    off = prm.evaluate_paths(key, post, segs, options=opts._replace(screen=False))
    np.testing.assert_array_equal(np.asarray(on.n_points), np.asarray(off.n_points))
    np.testing.assert_allclose(np.asarray(on.prob), np.asarray(off.prob), atol=1e-12)
    pts = jax.vmap(lambda s: jnp.linspace(0, 1, 32)[:, None] * (s[1] - s[0]) + s[0])(segs)
    paper = EstimatorOptions(eps=0.01, n_samples=1000)
    certified, _ = screen.screen(key, post, pts, jnp.arange(24), paper)
    certified = np.asarray(certified)
    assert 0 < certified.sum() < 24  # both kinds present
    assert np.all(np.asarray(off.n_points)[certified] == 2)


def test_screen_refuses_bad_options():
    post = _gp(n=10)
    pts, ids = jnp.zeros((1, 4, 2)), jnp.arange(1)
    key = jax.random.PRNGKey(0)
    with pytest.raises(ValueError, match="options"):
        screen.screen(key, post, pts, ids, {"eps": 0.01})
    with pytest.raises(ValueError, match="eps"):
        screen.screen(key, post, pts, ids, EstimatorOptions(eps=1.5))
    with pytest.raises(ValueError, match="stop_rule"):
        screen.screen(key, post, pts, ids, EstimatorOptions(stop_rule="lcb"))
