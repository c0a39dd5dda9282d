"""Hyperparameter fitting: the LML increases and lands at scikit-learn's optimum."""

import jax.numpy as jnp
import numpy as np
import optax
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process import kernels as skk

from safejax import gp


def _data(n=40, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-3, 3, (n, 1))
    y = np.sin(1.5 * X[:, 0]) + 0.1 * rng.standard_normal(n)
    return X, y


def test_fit_reaches_sklearn_optimum(x64):
    X, y = _data()
    res = gp.fit(gp.kernels.RBF(1.0, 1.0), X, y, 0.1, num_steps=300)
    assert np.all(np.isfinite(res.lml))
    assert res.lml[-1] > res.lml[0] + 10.0
    ref = GaussianProcessRegressor(
        skk.ConstantKernel(1.0) * skk.RBF(1.0) + skk.WhiteKernel(0.1), alpha=1e-10
    ).fit(X, y)
    const, rbf, white = ref.kernel_.k1.k1, ref.kernel_.k1.k2, ref.kernel_.k2
    # Our LML at our optimum equals sklearn's at its optimum (both maximise the same function).
    np.testing.assert_allclose(res.lml[-1], ref.log_marginal_likelihood_value_, atol=1e-4)
    np.testing.assert_allclose(res.kernel.variance, const.constant_value, rtol=2e-2)
    np.testing.assert_allclose(res.kernel.lengthscale, rbf.length_scale, rtol=2e-2)
    np.testing.assert_allclose(res.noise_var, white.noise_level + 1e-10, rtol=2e-2)
    # The trace is the LML of the returned hyperparameters.
    lml = gp.log_marginal_likelihood(res.kernel, X, y, res.noise_var)
    np.testing.assert_allclose(res.lml[-1], lml, rtol=1e-10)


def test_fit_custom_optimizer_fixed_noise_f32():
    X, y = _data(n=30, seed=1)
    X, y = jnp.asarray(X, jnp.float32), jnp.asarray(y, jnp.float32)
    k0 = gp.kernels.Matern52(0.5, 0.3) * gp.kernels.Constant(1.0)
    res = gp.fit(k0, X, y, 0.05, optimizer=optax.sgd(1e-3), num_steps=50, fit_noise=False)
    assert res.noise_var == pytest.approx(0.05, rel=1e-6)
    assert np.all(np.isfinite(res.lml)) and res.lml[-1] > res.lml[0]
    assert res.kernel.k2.value != pytest.approx(1.0)  # every kernel leaf is fitted


def test_fit_bad_inputs():
    X, y = _data(n=5)
    k = gp.kernels.RBF()
    for make, name in [
        (lambda: gp.fit(k, X, y, 0.1, num_steps=0), "num_steps"),
        (lambda: gp.fit(k, X, y, 0.1, optimizer="adam"), "optimizer"),
        (lambda: gp.fit(k, X, y, np.full(5, 0.1)), "noise_var"),
        (lambda: gp.fit(k, X, y, -0.1), "noise_var"),
    ]:
        with pytest.raises(ValueError, match=f"^{name}"):
            make()
