"""Kernels: values against scikit-learn's kernels, algebra, pytree behaviour, validation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.gaussian_process import kernels as skk

from safejax import gp

K = gp.kernels


def _data(dtype, n1=6, n2=5, d=3, seed=0):
    rng = np.random.default_rng(seed)
    return (
        jnp.asarray(rng.uniform(-1, 1, (n1, d)), dtype),
        jnp.asarray(rng.uniform(-1, 1, (n2, d)), dtype),
    )


@pytest.mark.parametrize(
    "ours, peer",
    [
        (K.RBF(1.7, 0.6), skk.ConstantKernel(1.7) * skk.RBF(0.6)),
        (K.Matern32(0.8, 0.9), skk.ConstantKernel(0.8) * skk.Matern(0.9, nu=1.5)),
        (K.Matern52(2.0, 0.4), skk.ConstantKernel(2.0) * skk.Matern(0.4, nu=2.5)),
        (
            K.RBF(1.2, np.array([0.3, 0.8, 1.5])),
            skk.ConstantKernel(1.2) * skk.RBF(np.array([0.3, 0.8, 1.5])),
        ),
        (
            K.Matern52(1.0, np.array([0.5, 1.0, 2.0])),
            skk.Matern(np.array([0.5, 1.0, 2.0]), nu=2.5),
        ),
    ],
    ids=["rbf", "m32", "m52", "rbf-ard", "m52-ard"],
)
def test_matrix_and_diag_match_sklearn(ours, peer, dtype):
    X1, X2 = _data(dtype)
    tol = 1e-12 if dtype == jnp.float64 else 1e-5
    want = peer(np.asarray(X1, np.float64), np.asarray(X2, np.float64))
    np.testing.assert_allclose(ours.matrix(X1, X2), want, atol=tol, rtol=tol)
    np.testing.assert_allclose(ours(X1), peer(np.asarray(X1, np.float64)), atol=tol, rtol=tol)
    np.testing.assert_allclose(ours.diag(X1), peer.diag(np.asarray(X1, np.float64)), atol=tol)


def test_wide_inputs_use_vmapped_evaluate(x64):
    # d > 32 takes the generic vmap-of-evaluate path; both agree with sklearn.
    X1, X2 = _data(jnp.float64, d=40)
    peer = skk.ConstantKernel(0.7) * skk.Matern(2.5, nu=1.5)
    np.testing.assert_allclose(K.Matern32(0.7, 2.5).matrix(X1, X2), peer(X1, X2), rtol=1e-12)


@pytest.mark.parametrize("make", [K.RBF, K.Matern32, K.Matern52], ids=["rbf", "m32", "m52"])
def test_of_sqdist_is_the_kernel_of_a_distance(make, x64):
    X1, X2 = _data(jnp.float64)
    k = make(1.3, 0.7)
    d2 = np.sum((np.asarray(X1)[:, None] - np.asarray(X2)[None]) ** 2, -1)
    np.testing.assert_allclose(k.of_sqdist(d2), k.matrix(X1, X2), rtol=1e-13)
    with pytest.raises(ValueError, match="lengthscale"):
        make(1.0, np.array([0.5, 1.0, 2.0])).of_sqdist(d2)


def test_algebra_sum_product_scale(x64):
    X1, X2 = _data(jnp.float64)
    a, b = K.RBF(1.5, 0.5), K.Matern32(0.7, 1.1)
    A, B = a.matrix(X1, X2), b.matrix(X1, X2)
    np.testing.assert_allclose((a + b).matrix(X1, X2), A + B, rtol=1e-14)
    np.testing.assert_allclose((a * b).matrix(X1, X2), A * B, rtol=1e-14)
    np.testing.assert_allclose((3.0 * a).matrix(X1, X2), 3.0 * A, rtol=1e-14)
    np.testing.assert_allclose((a * 2.0 + 0.5).diag(X1), 2.0 * a.diag(X1) + 0.5, rtol=1e-14)
    # evaluate on one pair agrees with the vmapped matrix.
    np.testing.assert_allclose((a * b).evaluate(X1[1], X2[2]), A[1, 2] * B[1, 2], rtol=1e-14)


def test_pytree_jit_vmap_grad(x64):
    X1, _ = _data(jnp.float64)
    k = K.RBF(1.0, 0.5) + 2.0 * K.Matern52(1.0, 0.3)
    leaves, tree = jax.tree_util.tree_flatten(k)
    assert len(leaves) == 5
    # vmap over a batch of variances equals per-value kernels.
    ks = jax.vmap(lambda v: K.RBF(v, 0.5).matrix(X1, X1))(jnp.array([0.5, 2.0]))
    np.testing.assert_allclose(ks[1], K.RBF(2.0, 0.5).matrix(X1, X1), rtol=1e-14)
    # d k / d variance = k / variance for the RBF; gradients finite at r = 0 (Matern sqrt).
    g = jax.grad(lambda kk: jnp.sum(kk.matrix(X1, X1)))(K.RBF(1.3, 0.5))
    np.testing.assert_allclose(g.variance, jnp.sum(K.RBF(1.0, 0.5).matrix(X1, X1)), rtol=1e-12)
    for cls in (K.Matern32, K.Matern52):
        gm = jax.grad(lambda ls, c=cls: jnp.sum(c(1.0, ls).matrix(X1, X1)))(0.5)
        assert np.isfinite(gm)
        eps = 1e-6
        fd = (
            jnp.sum(cls(1.0, 0.5 + eps).matrix(X1, X1))
            - jnp.sum(cls(1.0, 0.5 - eps).matrix(X1, X1))
        ) / (2 * eps)
        np.testing.assert_allclose(gm, fd, rtol=1e-6)
    jitted = jax.jit(lambda kk: kk.matrix(X1, X1))(k)
    np.testing.assert_allclose(jitted, k.matrix(X1, X1), rtol=1e-14)


@pytest.mark.parametrize(
    "make, name",
    [
        (lambda: K.RBF(0.0, 1.0), "variance"),
        (lambda: K.RBF(-1.0, 1.0), "variance"),
        (lambda: K.Matern32(1.0, -0.5), "lengthscale"),
        (lambda: K.Matern52(1.0, jnp.array([1.0, 0.0])), "lengthscale"),
        (lambda: K.RBF(1.0, jnp.ones((2, 2))), "lengthscale"),
        (lambda: K.RBF(jnp.nan, 1.0), "variance"),
        (lambda: K.RBF(1.0) * -2.0, "value"),
        (lambda: K.Sum(K.RBF(), 3), "k2"),
    ],
)
def test_bad_hyperparameters_raise(make, name):
    with pytest.raises(ValueError, match=f"^{name}"):
        make()


class _RationalQuadratic1(K.Stationary):
    """A kernel defined outside the library: ``variance / (1 + r^2 / 2)`` (rational quadratic,
    alpha = 1), only ``profile`` written."""

    def profile(self, r2):
        return 1.0 / (1.0 + 0.5 * r2)


def test_stationary_subclass_needs_only_profile(x64):
    """``gp.kernels.Stationary`` is the public base: a subclass with only ``profile`` matches
    scikit-learn's RationalQuadratic(alpha=1) and conditions like any kernel (sklearn's GPR)."""
    from sklearn.gaussian_process import GaussianProcessRegressor

    X1, X2 = _data(jnp.float64)
    k = _RationalQuadratic1(1.4, 0.6)
    peer = skk.ConstantKernel(1.4) * skk.RationalQuadratic(0.6, alpha=1.0)
    np.testing.assert_allclose(k.matrix(X1, X2), peer(np.asarray(X1), np.asarray(X2)), rtol=1e-13)
    np.testing.assert_allclose(k.diag(X1), 1.4, rtol=1e-15)
    y = np.sin(np.asarray(X1).sum(1))
    mu, var = gp.predict(gp.condition(k, X1, y, noise_var=0.05), X2)
    fixed = skk.ConstantKernel(1.4, "fixed") * skk.RationalQuadratic(0.6, 1.0, "fixed", "fixed")
    ref = GaussianProcessRegressor(fixed, alpha=0.05, optimizer=None).fit(np.asarray(X1), y)
    m, s = ref.predict(np.asarray(X2), return_std=True)
    np.testing.assert_allclose(mu, m, rtol=1e-10)
    np.testing.assert_allclose(var, s**2, rtol=1e-10)


def test_replace_hyperparameters(x64):
    k = K.Matern52(1.0, 0.3)
    k2 = k.replace(variance=2.5)
    assert type(k2) is K.Matern52 and (k2.variance, k2.lengthscale) == (2.5, 0.3)
    assert k.variance == 1.0  # the original is unchanged
    X1, _ = _data(jnp.float64)
    np.testing.assert_allclose(k2.matrix(X1, X1), 2.5 * k.matrix(X1, X1), rtol=1e-14)
    # traced values pass through (a vmap over a hyperparameter)
    ks = jax.vmap(lambda v: k.replace(lengthscale=v).matrix(X1, X1))(jnp.array([0.3, 0.9]))
    np.testing.assert_allclose(ks[1], K.Matern52(1.0, 0.9).matrix(X1, X1), rtol=1e-14)
    with pytest.raises(ValueError, match="^variance"):
        k.replace(variance=-1.0)
    with pytest.raises(ValueError, match="^value: not a hyperparameter of Matern52"):
        k.replace(value=1.0)
