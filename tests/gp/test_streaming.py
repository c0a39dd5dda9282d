"""Streaming exact GP: n appends equal the batch posterior; fixed shapes; overflow."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax import gp

K = gp.kernels


def _data(n=12, m=6, d=2, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-2, 2, (n, d))
    y = np.sin(X[:, 0]) + X[:, 1] ** 2 / 4 + 0.1 * rng.standard_normal(n)
    return X, y, rng.uniform(-2, 2, (m, d))


def test_appends_equal_batch_posterior(dtype):
    kernel = K.Matern52(1.2, 0.8)
    X, y, Xs = _data()
    n, cap, c = X.shape[0], 16, 0.3
    cast = lambda a: jnp.asarray(a, dtype)

    @jax.jit  # one compilation for the whole comparison
    def run(X, y, Xs):
        state = gp.streaming.init(kernel, cap, 2, 0.05, mean=c, dtype=dtype, test_points=Xs)
        state = gp.streaming.append(state, X[0], y[0])
        state = gp.streaming.extend(state, X[1:], y[1:])
        post = gp.condition(kernel, X, y, 0.05, mean=c)
        return (
            state,
            gp.streaming.predict(state),
            gp.streaming.predict(state, Xs, full_cov=True),
            post.chol,
            gp.predict(post, Xs, full_cov=True),
        )

    state, tracked, (mean_s, cov_s), chol, (mean, cov) = run(cast(X), cast(y), cast(Xs))
    assert int(state.count) == n and not bool(state.overflow)
    assert tracked[0].dtype == dtype
    tol = {jnp.float32: 2e-4, jnp.float64: 1e-11}[dtype]
    # The factor's valid block is the batch Cholesky factor, the rest the identity.
    np.testing.assert_allclose(state.L[:n, :n], chol, atol=tol)
    np.testing.assert_allclose(state.L[n:, n:], np.eye(cap - n), atol=0)
    np.testing.assert_allclose(tracked[0], mean, atol=tol)
    np.testing.assert_allclose(tracked[1], jnp.diagonal(cov), atol=tol)
    np.testing.assert_allclose(mean_s, mean, atol=tol)
    np.testing.assert_allclose(cov_s, cov, atol=tol)


def test_jit_append_compiles_once_and_overflow_flag(x64):
    kernel = K.RBF(1.0, 0.7)
    X, y, _ = _data(n=5)
    traces = []

    @jax.jit
    def step(s, x, yy):
        traces.append(1)
        return gp.streaming.append(s, x, yy)

    state = gp.streaming.init(kernel, 4, 2, 0.1)
    for i in range(5):
        state = step(state, X[i], y[i])
    assert len(traces) == 1
    # The fifth append hit a full buffer: dropped and flagged.
    assert int(state.count) == 4 and bool(state.overflow)
    np.testing.assert_allclose(state.X, X[:4])
    post = gp.condition(kernel, X[:4], y[:4], 0.1)
    np.testing.assert_allclose(gp.streaming.posterior(state).alpha, post.alpha, atol=1e-12)
    # Eager append to the full buffer raises.
    with pytest.raises(ValueError, match="^state"):
        gp.streaming.append(state, X[0], y[0])
    with pytest.raises(ValueError, match="^X"):
        gp.streaming.extend(gp.streaming.init(kernel, 4, 2, 0.1), X, y)


def test_vmap_over_agents(x64):
    kernel = K.RBF(1.0, 0.7)
    sets = [_data(n=6, seed=s) for s in range(3)]
    Xb = jnp.stack([s[0] for s in sets])
    yb = jnp.stack([s[1] for s in sets])
    Xs = jnp.asarray(sets[0][2])
    s0 = gp.streaming.init(kernel, 8, 2, 0.1)
    states = jax.vmap(lambda X, y: gp.streaming.extend(s0, X, y))(Xb, yb)
    means = jax.vmap(lambda s: gp.streaming.predict(s, Xs)[0])(states)
    for i, (X, y, _) in enumerate(sets):
        ref = gp.predict(gp.condition(kernel, X, y, 0.1), Xs)[0]
        np.testing.assert_allclose(means[i], ref, atol=1e-12)


def test_bad_inputs():
    k = K.RBF(1.0, 0.5)
    s = gp.streaming.init(k, 4, 2, 0.1)
    cases = [
        (lambda: gp.streaming.init(k, 0, 2, 0.1), "capacity"),
        (lambda: gp.streaming.init(k, 4, 0, 0.1), "dim"),
        (lambda: gp.streaming.init(k, 4, 2, 0.0), "noise_var"),
        (lambda: gp.streaming.init(k, 4, 2, 0.1, dtype=jnp.int32), "dtype"),
        (lambda: gp.streaming.init(k, 4, 2, 0.1, test_points=np.ones((3, 1))), "test_points"),
        (lambda: gp.streaming.append(s, np.ones(3), 1.0), "x"),
        (lambda: gp.streaming.append(s, np.ones(2), np.ones(2)), "y"),
        (lambda: gp.streaming.append(s, np.array([np.nan, 1.0]), 1.0), "x"),
        (lambda: gp.streaming.predict(s), "Xs"),
        (lambda: gp.streaming.predict(s, np.ones((2, 3))), "Xs"),
    ]
    for make, name in cases:
        with pytest.raises(ValueError, match=f"^{name}"):
            make()
