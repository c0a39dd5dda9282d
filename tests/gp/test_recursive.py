"""Recursive GP (Huber 2014): exact on the basis after one update; batch splitting."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax import gp

K = gp.kernels


def _basis_and_data(seed=0):
    rng = np.random.default_rng(seed)
    basis = np.stack(np.meshgrid(np.linspace(-1.5, 1.5, 3), np.linspace(-1, 1, 3)), -1)
    basis = basis.reshape(-1, 2)
    X = rng.uniform(-2, 2, (10, 2))
    y = np.cos(X[:, 0]) * X[:, 1] + 0.1 * rng.standard_normal(10)
    return basis, X, y


TOL = {jnp.float32: 5e-4, jnp.float64: 1e-9}


def test_one_update_is_exact_posterior_on_basis(dtype):
    # f(X) | f(B) ~ N(m(X) + J (f(B) - m(B)), B_X) exactly, so one update with ANY inputs
    # gives the exact GP posterior of f(B).
    kernel = K.RBF(1.0, 0.9)
    basis, X, y = (jnp.asarray(a, dtype) for a in _basis_and_data())

    @jax.jit
    def run(basis, X, y):
        state = gp.recursive.init(kernel, basis, 0.05, mean=0.2)
        state = gp.recursive.update(state, X, y)
        post = gp.condition(kernel, X, y, 0.05, mean=0.2)
        return state, gp.predict(post, basis, full_cov=True), gp.recursive.predict(state, basis)

    state, (mean, cov), (pm, pv) = run(basis, X, y)
    np.testing.assert_allclose(state.mu, mean, atol=TOL[dtype])
    np.testing.assert_allclose(state.C, cov, atol=TOL[dtype])
    np.testing.assert_allclose(pm, mean, atol=TOL[dtype])
    np.testing.assert_allclose(pv, jnp.diagonal(cov), atol=TOL[dtype])


def test_data_on_basis_split_equals_one_batch_equals_exact(dtype):
    kernel = K.Matern52(1.5, 0.8)
    basis, _, _ = _basis_and_data()
    rng = np.random.default_rng(1)
    idx = rng.integers(0, basis.shape[0], 14)  # repeated visits to basis points
    X = basis[idx]
    y = np.sin(X.sum(1)) + 0.1 * rng.standard_normal(14)
    cast = lambda a: jnp.asarray(a, dtype)
    Xs = rng.uniform(-2, 2, (5, 2))

    @jax.jit
    def run(basis, X, y, Xs):
        s0 = gp.recursive.init(kernel, basis, 0.1)
        one = gp.recursive.update(s0, X, y)
        several = s0
        for lo, hi in ((0, 5), (5, 6), (6, 14)):
            several = gp.recursive.update(several, X[lo:hi], y[lo:hi])
        post = gp.condition(kernel, X, y, 0.1)
        return one, several, gp.recursive.predict(several, Xs, True), gp.predict(post, Xs, True)

    one, several, got, want = run(cast(basis), cast(X), cast(y), cast(Xs))
    np.testing.assert_allclose(several.mu, one.mu, atol=TOL[dtype])
    np.testing.assert_allclose(several.C, one.C, atol=TOL[dtype])
    # Exact GP at any test point (the data lie on the basis, so prediction is exact too).
    np.testing.assert_allclose(got[0], want[0], atol=TOL[dtype])
    np.testing.assert_allclose(got[1], want[1], atol=TOL[dtype])


def test_mask_ignores_padded_rows(x64):
    kernel = K.RBF(1.0, 0.9)
    basis, X, y = _basis_and_data()
    s0 = gp.recursive.init(kernel, basis, 0.05)
    mask = np.arange(10) < 7
    Xp = np.where(mask[:, None], X, 5.0)
    yp = np.where(mask, y, -9.0)
    a = gp.recursive.update(s0, X[:7], y[:7])
    b = gp.recursive.update(s0, Xp, yp, mask=jnp.asarray(mask))
    np.testing.assert_allclose(b.mu, a.mu, atol=1e-12)
    np.testing.assert_allclose(b.C, a.C, atol=1e-12)


def test_bad_inputs():
    k = K.RBF(1.0, 0.5)
    basis, X, y = _basis_and_data()
    s = gp.recursive.init(k, basis, 0.1)
    cases = [
        (lambda: gp.recursive.init(k, basis[:, 0], 0.1), "basis"),
        (lambda: gp.recursive.init(k, basis, -1.0), "noise_var"),
        (lambda: gp.recursive.update(s, X[:, :1], y), "X"),
        (lambda: gp.recursive.update(s, X, y[:3]), "y"),
        (lambda: gp.recursive.update(s, X, y, mask=np.ones(10)), "mask"),
        (lambda: gp.recursive.predict(s, np.ones(2)), "Xs"),
    ]
    for make, name in cases:
        with pytest.raises(ValueError, match=f"^{name}"):
            make()
