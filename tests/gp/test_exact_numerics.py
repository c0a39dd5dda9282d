"""gp.condition in float32 with a tiny legal noise, and eager checks of condition / sample."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax import gp


def _data():
    rng = np.random.default_rng(0)
    X = rng.uniform(0, 1, (200, 1))
    return X, np.sin(6 * X[:, 0]), np.linspace(0, 1, 25)[:, None]


def test_tiny_noise_float32_is_finite_and_close_to_float64():
    # K + 1e-6 I of 200 points with lengthscale 0.3 is not positive definite in float32
    # rounding: the plain Cholesky is NaN (all-NaN predictions before the retry jitter)
    X, y, Xs = _data()
    k = gp.kernels.RBF(1.0, 0.3)
    with jax.enable_x64(True):
        m64, v64 = map(np.asarray, gp.predict(gp.condition(k, X, y, 1e-6), Xs))
    X32 = jnp.asarray(X, jnp.float32)
    A = k.matrix(X32, X32) + 1e-6 * jnp.eye(200, dtype=jnp.float32)
    assert not bool(jnp.all(jnp.isfinite(jax.lax.linalg.cholesky(A, symmetrize_input=False))))
    post = gp.condition(k, X.astype(np.float32), y.astype(np.float32), 1e-6)
    m, v = map(np.asarray, gp.predict(post, Xs.astype(np.float32)))
    assert m.dtype == np.float32
    np.testing.assert_allclose(m, m64, atol=1e-3)
    np.testing.assert_allclose(v, v64, atol=1e-4)


def test_plain_cholesky_kept_when_it_succeeds(x64):
    X, y, _ = _data()
    k = gp.kernels.RBF(1.0, 0.3)
    post = gp.condition(k, X[:20], y[:20], 1e-2)
    want = np.linalg.cholesky(np.asarray(k.matrix(X[:20], X[:20])) + 1e-2 * np.eye(20))
    np.testing.assert_allclose(np.asarray(post.chol), want, atol=1e-12)


def test_condition_and_sample_eager_checks():
    X, y = np.zeros((3, 2)), np.zeros(3)
    with pytest.raises(ValueError, match=r"kernel: expected a scalar or \(2,\) lengthscale"):
        gp.condition(gp.kernels.RBF(1.0, [0.3, 0.3, 0.3]), X, y, 0.1)
    with pytest.raises(ValueError, match=r"kernel: expected a scalar or \(2,\) lengthscale"):
        gp.condition(gp.kernels.RBF(1.0, 0.3) + gp.kernels.RBF(1.0, [1.0, 1.0, 1.0]), X, y, 0.1)
    post = gp.condition(gp.kernels.RBF(1.0, [0.3, 0.5]), X + np.arange(3)[:, None], y, 0.1)
    f = gp.sample(jax.random.key(0), post, np.zeros((4, 2)), num_samples=np.int64(3))
    assert f.shape == (3, 4) and bool(jnp.all(jnp.isfinite(f)))
    with pytest.raises(ValueError, match="num_samples: expected an int >= 1"):
        gp.sample(jax.random.key(0), post, np.zeros((4, 2)), num_samples=0)
