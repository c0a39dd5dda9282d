"""MLP policy: size, NumPy forward-pass parity, initialization, ravel/unravel and validation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax.rl import policies as P

SPEC = P.PolicySpec()


def _layers_numpy(spec, theta):
    """Slice theta by hand in the documented order [b_0, vec(W_0), b_1, vec(W_1), ...]."""
    theta = np.asarray(theta, np.float64)
    sizes = (spec.obs_size, *spec.hidden, spec.out)
    layers, i = [], 0
    for d_in, d_out in zip(sizes[:-1], sizes[1:]):
        b = theta[i : i + d_out]
        i += d_out
        W = theta[i : i + d_in * d_out].reshape(d_in, d_out)
        i += d_in * d_out
        layers.append((W, b))
    assert i == theta.size
    return layers


def _forward_numpy(spec, theta, obs):
    h = np.asarray(obs, np.float64)
    layers = _layers_numpy(spec, theta)
    for W, b in layers[:-1]:
        h = np.maximum(h @ W + b, 0.0)
    W, b = layers[-1]
    return h @ W + b


def test_n_params():
    # 24*20+20 + 20*20+20 + 20*20+20 + 20*1+1 (thesis §5.5.1).
    assert P.n_params(SPEC) == 500 + 420 + 420 + 21 == 1361
    assert P.n_params(P.PolicySpec(obs_size=3, hidden=(4,), out=2)) == 3 * 4 + 4 + 4 * 2 + 2
    assert P.n_params(P.PolicySpec(obs_size=5, hidden=(), out=1)) == 6


@pytest.mark.parametrize(
    "spec", [SPEC, P.PolicySpec(obs_size=3, hidden=(4, 6), out=2)], ids=["thesis", "small"]
)
def test_apply_matches_numpy_forward(spec, x64):
    rng = np.random.default_rng(0)
    theta = rng.standard_normal(P.n_params(spec))
    obs = rng.standard_normal((2, 5, spec.obs_size))
    out = P.apply(spec, jnp.asarray(theta), jnp.asarray(obs))
    assert out.shape == (2, 5, spec.out) and out.dtype == jnp.float64
    np.testing.assert_allclose(out, _forward_numpy(spec, theta, obs), rtol=1e-12, atol=1e-12)
    # Unbatched observation.
    np.testing.assert_allclose(
        P.apply(spec, theta, obs[0, 0]), _forward_numpy(spec, theta, obs[0, 0]), atol=1e-12
    )


def test_apply_vmap_over_theta_obs_pairs(x64):
    rng = np.random.default_rng(1)
    thetas = rng.standard_normal((4, P.n_params(SPEC)))
    obs = rng.standard_normal((4, 3, SPEC.obs_size))
    f = jax.jit(jax.vmap(lambda t, o: P.apply(SPEC, t, o)))
    out = f(jnp.asarray(thetas), jnp.asarray(obs))
    want = np.stack([_forward_numpy(SPEC, t, o) for t, o in zip(thetas, obs)])
    np.testing.assert_allclose(out, want, atol=1e-12)


def test_init_distribution():
    """Hidden kernels LeCun-normal (variance 1 / fan-in), output kernel U(-init_scale,
    init_scale) (0 by default), biases 0."""
    spec = SPEC._replace(init_scale=0.02)
    theta = P.init(spec, jax.random.PRNGKey(3))
    assert theta.shape == (1361,) and theta.dtype == jnp.float32
    layers = _layers_numpy(spec, theta)
    assert all(np.all(b == 0.0) for _, b in layers)
    for W, _ in layers[:-1]:  # truncated normal with variance 1 / fan_in
        np.testing.assert_allclose(W.var() * W.shape[0], 1.0, rtol=0.25)
        assert abs(W.mean()) < 4 / np.sqrt(W.shape[0] * W.size)
    head = layers[-1][0]
    assert np.all(np.abs(head) <= 0.02) and head.std() > 0.005
    # Independent keys give independent parameters; the same key the same ones.
    assert not np.allclose(theta, P.init(spec, jax.random.PRNGKey(4)))
    np.testing.assert_array_equal(theta, P.init(spec, jax.random.PRNGKey(3)))
    # the default head is zero
    assert np.all(_layers_numpy(SPEC, P.init(SPEC, jax.random.PRNGKey(3)))[-1][0] == 0.0)


def test_init_policy_drives_straight_but_is_sensitive_to_the_head():
    """The default initial output is exactly 0 (a straight-driving policy, Table 5.2's Init),
    and perturbing the parameters by sigma = 0.018 changes it at O(0.1) (an NES signal)."""
    theta = P.init(SPEC, jax.random.PRNGKey(0))
    obs = jnp.concatenate([jnp.array([0.0, 0.1, 1.0, 0.0]), jnp.full((20,), 1.0)])
    assert float(P.apply(SPEC, theta, obs)[0]) == 0.0
    eps = jax.random.normal(jax.random.PRNGKey(1), (200, theta.size))
    outs = jax.vmap(lambda e: P.apply(SPEC, theta + 0.018 * e, obs)[0])(eps)
    assert 0.02 < float(jnp.std(outs)) < 1.0


def test_ravel_unravel_round_trip(x64):
    theta = jnp.asarray(np.random.default_rng(2).standard_normal(1361))
    params = P.unravel(SPEC, theta)
    W0 = params["params"]["Dense_0"]["kernel"]
    assert W0.shape == (24, 20) and W0.dtype == jnp.float64
    np.testing.assert_array_equal(W0, _layers_numpy(SPEC, theta)[0][0])
    np.testing.assert_array_equal(P.ravel(SPEC, params), theta)
    again = P.unravel(SPEC, P.ravel(SPEC, params))
    for a, b in zip(jax.tree.leaves(again), jax.tree.leaves(params)):
        np.testing.assert_array_equal(a, b)


def test_errors():
    theta = P.init(SPEC, jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match="theta"):
        P.apply(SPEC, theta[:-1], jnp.zeros(24))
    with pytest.raises(ValueError, match="theta"):
        P.apply(SPEC, theta[None], jnp.zeros(24))
    with pytest.raises(ValueError, match="obs"):
        P.apply(SPEC, theta, jnp.zeros(23))
    with pytest.raises(ValueError, match="obs"):
        P.apply(SPEC, theta, jnp.zeros((5, 25)))
    with pytest.raises(ValueError, match="theta"):
        P.unravel(SPEC, jnp.zeros(1360))
    with pytest.raises(ValueError, match="params"):
        P.ravel(P.PolicySpec(hidden=(20, 20)), P.unravel(SPEC, theta))
    with pytest.raises(ValueError, match="spec.hidden"):
        P.n_params(P.PolicySpec(hidden=(20, 0)))
    with pytest.raises(ValueError, match="spec"):
        P.n_params((24, (20,), 1, 0.02))
    # Shape checks also run under jit (static shapes).
    with pytest.raises(ValueError, match="obs"):
        jax.jit(lambda t, o: P.apply(SPEC, t, o))(theta, jnp.zeros(20))
