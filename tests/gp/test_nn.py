"""Streaming 1-NN GPR (safejax.gp.nn): U1 (= full GPR on the nearest pair), U2 (= brute force)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax import gp
from safejax.gp import nn


def _stream(dtype, n=40, S=30, seed=0):
    rng = np.random.default_rng(seed)
    Xs = 0.5 * rng.integers(0, 7, (S, 2))  # binary fractions: distances are exact
    X = rng.integers(0, 4, (n, 2)).astype(float)  # integer inputs: exact ties and repeats
    X[5] = X[2]  # an exact repeat
    y = rng.normal(size=n)
    return jnp.asarray(Xs, dtype), jnp.asarray(X, dtype), jnp.asarray(y, dtype)


def test_u2_streaming_equals_brute_force_with_ties(x64):
    Xs, X, y = _stream(jnp.float64)
    Xs_np, X_np = np.asarray(Xs), np.asarray(X)
    state = nn.init(Xs.shape[0], jnp.float64)
    upd = jax.jit(nn.update)
    n_ties = 0
    for t in range(X.shape[0]):
        state = upd(state, Xs, X[t], y[t])
        d2 = ((Xs_np[:, None, :] - X_np[None, : t + 1, :]) ** 2).sum(-1)
        j = np.argmin(d2, axis=1)  # numpy: first index among ties
        n_ties += int(np.sum((d2 == d2.min(1, keepdims=True)).sum(1) > 1))
        np.testing.assert_array_equal(np.asarray(state.best_idx), j)
        np.testing.assert_array_equal(np.asarray(state.best_d2), d2.min(1))
        np.testing.assert_array_equal(np.asarray(state.best_y), np.asarray(y)[j])
        ref = nn.batch(Xs, X, y, num_valid=t + 1)
        for a, b in zip(state, ref, strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert n_ties > 0  # the stream really exercised the tie rule


def test_update_many_equals_sequential(x64):
    Xs, X, y = _stream(jnp.float64, seed=1)
    seq = nn.init(Xs.shape[0], jnp.float64)
    for t in range(12):
        seq = nn.update(seq, Xs, X[t], y[t])
    many = nn.init(Xs.shape[0], jnp.float64)
    for t0 in range(0, 12, 4):
        many = nn.update_many(many, Xs, X[t0 : t0 + 4], y[t0 : t0 + 4])
    for a, b in zip(seq, many, strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("with_mean", [False, True])
def test_u1_predict_equals_one_point_gpr(dtype, with_mean):
    tol = 1e-12 if dtype == jnp.float64 else 2e-5
    Xs, X, y = _stream(dtype, seed=2)
    rng = np.random.default_rng(3)
    X = X + jnp.asarray(rng.uniform(0, 0.3, X.shape), dtype)  # no ties needed here
    kern = gp.kernels.RBF(2.5, 0.7)
    noise = 0.3
    mean = (lambda x: 0.3 * x[0] - 0.1) if with_mean else None
    state = nn.update_many(nn.init(Xs.shape[0], dtype), Xs, X[:15], y[:15])
    mu, var = nn.predict(state, Xs, kern, noise, mean=mean)

    def one(xs, xp, yp):
        post = gp.condition(kern, xp[None], yp[None], noise, mean=mean)
        m, v = gp.predict(post, xs[None])
        return m[0], v[0]

    m_ref, v_ref = jax.vmap(one)(Xs, state.best_x, state.best_y)
    np.testing.assert_allclose(mu, m_ref, atol=tol, rtol=tol)
    np.testing.assert_allclose(var, v_ref, atol=tol, rtol=tol)
    if not with_mean:  # eq. (3.5): var = sigma_f^2 - kappa(rho)^2 / phi, mean = kappa(rho) y' / phi
        kap = 2.5 * jnp.exp(-state.best_d2 / (2 * 0.7**2))
        np.testing.assert_allclose(var, 2.5 - kap**2 / 2.8, atol=tol, rtol=tol)
        np.testing.assert_allclose(mu, kap * state.best_y / 2.8, atol=tol, rtol=tol)


def test_predict_prior_without_data_and_per_point_noise(x64):
    Xs, X, y = _stream(jnp.float64, seed=4)
    kern = gp.kernels.RBF(1.7, 0.5)
    state = nn.init(Xs.shape[0], jnp.float64)
    mu, var = nn.predict(state, Xs, kern, 0.1)
    np.testing.assert_array_equal(np.asarray(mu), 0.0)
    np.testing.assert_array_equal(np.asarray(var), 1.7)
    state = nn.update_many(state, Xs, X[:5], y[:5])
    noise_s = jnp.linspace(0.05, 0.5, Xs.shape[0])
    _, var = nn.predict(state, Xs, kern, noise_s)
    kap = 1.7 * jnp.exp(-state.best_d2 / 0.5)
    np.testing.assert_allclose(var, 1.7 - kap**2 / (1.7 + noise_s), rtol=1e-12)


def test_bad_input():
    state = nn.init(4, jnp.float32)
    Xs = jnp.zeros((4, 2))
    with pytest.raises(ValueError, match="num_test"):
        nn.init(0)
    with pytest.raises(ValueError, match="Xs"):
        nn.update(state, jnp.zeros((5, 2)), jnp.zeros(2), 0.0)
    with pytest.raises(ValueError, match="x_new"):
        nn.update(state, Xs, jnp.array([0.0, jnp.nan]), 0.0)
    with pytest.raises(ValueError, match="x_new"):
        nn.update(state, Xs, jnp.zeros(3), 0.0)
    with pytest.raises(ValueError, match="y_new"):
        nn.update(state, Xs, jnp.zeros(2), jnp.inf)
    with pytest.raises(ValueError, match="y_new"):
        nn.update_many(state, Xs, jnp.zeros((3, 2)), jnp.zeros(2))
    with pytest.raises(ValueError, match="noise_var"):
        nn.predict(state, Xs, gp.kernels.RBF(1.0, 1.0), 0.0)
    with pytest.raises(ValueError, match="noise_var"):
        nn.predict(state, Xs, gp.kernels.RBF(1.0, 1.0), jnp.ones(3))
