"""Exact GP: parity with scikit-learn, masks, batching, sampling and input validation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process import kernels as skk

from safejax import gp

K = gp.kernels
# (ours, sklearn) with the sklearn kernel frozen.
PAIRS = {
    "rbf": (K.RBF(1.3, 0.7), skk.ConstantKernel(1.3, "fixed") * skk.RBF(0.7, "fixed")),
    "m32": (
        K.Matern32(0.9, 0.5),
        skk.ConstantKernel(0.9, "fixed") * skk.Matern(0.5, "fixed", nu=1.5),
    ),
    "m52": (
        K.Matern52(2.0, np.array([0.6, 1.2])),
        skk.ConstantKernel(2.0, "fixed") * skk.Matern(np.array([0.6, 1.2]), "fixed", nu=2.5),
    ),
}
# f64: the acceptance bound; f32: single precision through a Cholesky of a n = 40 system.
PARITY_TOL = {jnp.float32: 2e-3, jnp.float64: 1e-6}


def _data(n=40, m=9, d=2, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(-2, 2, (n, d))
    y = np.sin(2 * X[:, 0]) * np.cos(X[:, 1]) + 0.1 * rng.standard_normal(n)
    Xs = rng.uniform(-2.5, 2.5, (m, d))
    return X, y, Xs


def _finite(*arrays):
    for a in arrays:
        assert np.all(np.isfinite(np.asarray(a))), "non-finite output"


def test_predict_and_lml_match_sklearn(dtype):
    X, y, Xs = _data()
    noise = 0.05
    names = sorted(PAIRS)
    cast = lambda a: jnp.asarray(a, dtype)

    @jax.jit  # one compilation for all kernels and outputs
    def run(kernels, X, y, Xs):
        out = []
        for kernel in kernels:
            post = gp.condition(kernel, X, y, noise)
            out.append(
                (
                    *gp.predict(post, Xs),
                    *gp.predict(post, Xs, full_cov=True),
                    gp.log_marginal_likelihood(kernel, X, y, noise),
                )
            )
        return out

    results = run(tuple(PAIRS[k][0] for k in names), cast(X), cast(y), cast(Xs))
    tol = PARITY_TOL[dtype]
    for name, (mean, var, mean_f, cov, lml) in zip(names, results, strict=True):
        ref = GaussianProcessRegressor(PAIRS[name][1], alpha=noise, optimizer=None).fit(X, y)
        ref_mean, ref_cov = ref.predict(Xs, return_cov=True)
        _, ref_std = ref.predict(Xs, return_std=True)
        _finite(mean, var, cov, lml)
        assert mean.dtype == dtype and cov.dtype == dtype
        np.testing.assert_allclose(mean, ref_mean, atol=tol, err_msg=name)
        np.testing.assert_allclose(var, ref_std**2, atol=tol, err_msg=name)
        np.testing.assert_allclose(mean_f, ref_mean, atol=tol, err_msg=name)
        np.testing.assert_allclose(cov, ref_cov, atol=tol, err_msg=name)
        np.testing.assert_allclose(lml, ref.log_marginal_likelihood(), rtol=tol, err_msg=name)
    # The eager (un-jitted) path gives the same numbers.
    post = gp.condition(PAIRS["rbf"][0], cast(X), cast(y), noise)
    np.testing.assert_allclose(
        gp.predict(post, cast(Xs))[0],
        results[names.index("rbf")][0],
        atol=1e-5 if dtype == jnp.float32 else 1e-12,
    )


def test_heteroscedastic_noise_and_constant_mean(x64):
    ours, peer = PAIRS["rbf"]
    X, y, Xs = _data()
    noise = np.linspace(0.01, 0.2, X.shape[0])
    c = 0.7
    # A constant prior mean c equals a zero-mean GP on y - c, shifted back.
    ref = GaussianProcessRegressor(peer, alpha=noise, optimizer=None).fit(X, y - c)
    ref_mean, ref_std = ref.predict(Xs, return_std=True)

    @jax.jit
    def run(X, y, noise, Xs):
        post = gp.condition(ours, X, y, noise, mean=c)
        lml = gp.log_marginal_likelihood(ours, X, y, noise, mean=gp.means.Constant(c))
        # A callable mean m(x) = 0.3 x_0 equals conditioning on the residual y - m(X).
        post_fn = gp.condition(ours, X, y, noise, mean=lambda x: 0.3 * x[0])
        post_res = gp.condition(ours, X, y - 0.3 * X[:, 0], noise)
        return (
            gp.predict(post, Xs),
            lml,
            gp.predict(post_fn, Xs)[0],
            gp.predict(post_res, Xs)[0] + 0.3 * Xs[:, 0],
        )

    (mean, var), lml, m_fn, m_res = run(X, y, noise, Xs)
    np.testing.assert_allclose(mean, ref_mean + c, atol=1e-10)
    np.testing.assert_allclose(var, ref_std**2, atol=1e-10)
    np.testing.assert_allclose(lml, ref.log_marginal_likelihood(), rtol=1e-10)
    np.testing.assert_allclose(m_fn, m_res, atol=1e-12)


def test_mask_padded_equals_unpadded(dtype):
    ours, _ = PAIRS["m52"]
    X, y, Xs = _data(n=25)
    rng = np.random.default_rng(3)
    cap = 40
    slots = np.sort(rng.choice(cap, 25, replace=False))  # valid rows scattered in the buffer
    Xp = rng.normal(size=(cap, 2)) * 10.0
    yp = rng.normal(size=cap) * 10.0
    Xp[slots], yp[slots] = X, y
    mask = np.zeros(cap, bool)
    mask[slots] = True
    noise_p = np.full(cap, 0.05)
    noise_p[~mask] = 123.0  # unused
    cast = lambda a: jnp.asarray(a, dtype)

    @jax.jit
    def run(X, y, noise, mask, Xs):
        post = gp.condition(ours, X, y, noise, mask=mask)
        lml = gp.log_marginal_likelihood(ours, X, y, noise, mask=mask)
        return gp.predict(post, Xs), gp.predict(post, Xs, True), lml

    plain = run(cast(X), cast(y), cast(np.full(25, 0.05)), jnp.ones(25, bool), cast(Xs))
    padded = run(cast(Xp), cast(yp), cast(noise_p), jnp.asarray(mask), cast(Xs))
    tol = {jnp.float32: 1e-5, jnp.float64: 1e-12}[dtype]
    for a, b in zip(jax.tree.leaves(plain), jax.tree.leaves(padded), strict=True):
        np.testing.assert_allclose(a, b, atol=tol, rtol=tol)
    # mask=None path (no masking code) agrees with an all-true mask.
    post = gp.condition(ours, cast(X), cast(y), 0.05)
    np.testing.assert_allclose(gp.predict(post, cast(Xs))[1], plain[0][1], atol=tol)


def test_jit_vmap_over_datasets_equals_per_set(x64):
    ours, _ = PAIRS["rbf"]
    sets = [_data(n=20, seed=s) for s in range(4)]
    Xb = jnp.stack([s[0] for s in sets])
    yb = jnp.stack([s[1] for s in sets])
    Xs = jnp.asarray(sets[0][2])

    @jax.jit
    def one(X, y):
        post = gp.condition(ours, X, y, 0.05)
        return (*gp.predict(post, Xs), gp.log_marginal_likelihood(ours, X, y, 0.05))

    mb, vb, lb = jax.vmap(one)(Xb, yb)
    for i, (X, y, _) in enumerate(sets):
        post = gp.condition(ours, X, y, 0.05)
        m, v = gp.predict(post, Xs)
        np.testing.assert_allclose(mb[i], m, atol=1e-12)
        np.testing.assert_allclose(vb[i], v, atol=1e-12)
        np.testing.assert_allclose(lb[i], gp.log_marginal_likelihood(ours, X, y, 0.05), rtol=1e-12)
    # Posterior is a pytree: it goes through jit as an argument and comes out of vmap.
    posts = jax.vmap(lambda X, y: gp.condition(ours, X, y, 0.05))(Xb, yb)
    m2 = jax.jit(jax.vmap(lambda p: gp.predict(p, Xs)[0]))(posts)
    np.testing.assert_allclose(m2, mb, atol=1e-12)


def test_cross_covariance_blocks_of_full_cov(x64):
    ours, _ = PAIRS["m32"]
    X, y, Xs = _data()
    post = gp.condition(ours, X, y, 0.05)
    _, cov = gp.predict(post, Xs, full_cov=True)
    cross = gp.cross_covariance(post, Xs[:4], Xs[4:])
    np.testing.assert_allclose(cross, cov[:4, 4:], atol=1e-12)
    np.testing.assert_allclose(cov, cov.T, atol=1e-12)


def test_samples_have_posterior_mean_and_covariance(dtype):
    ours, _ = PAIRS["rbf"]
    X, y, _ = _data(n=15)
    Xs = jnp.asarray(np.array([[0.1, 0.2], [0.3, 0.1], [-1.0, 1.5], [2.4, -2.4]]), dtype)
    post = gp.condition(ours, jnp.asarray(X, dtype), jnp.asarray(y, dtype), 0.05)
    mean, cov = gp.predict(post, Xs, full_cov=True)
    N = 20000
    f = gp.sample(jax.random.key(0), post, Xs, num_samples=N)
    assert f.shape == (N, 4)
    _finite(f)
    mean, cov = np.asarray(mean, np.float64), np.asarray(cov, np.float64)
    f = np.asarray(f, np.float64)
    sd = np.sqrt(np.diag(cov))
    # 5-sigma bounds from the sampling distribution of the sample mean and covariance.
    np.testing.assert_array_less(np.abs(f.mean(0) - mean), 5 * sd / np.sqrt(N) + 1e-6)
    emp = np.cov(f, rowvar=False)
    se = np.sqrt((np.outer(sd**2, sd**2) + cov**2) / N)
    np.testing.assert_array_less(np.abs(emp - cov), 5 * se + 1e-6)


def test_bad_inputs_raise_naming_argument():
    k = K.RBF(1.0, 0.5)
    X, y, Xs = _data(n=5)
    post = gp.condition(k, X, y, 0.1)
    cases = [
        (lambda: gp.condition(k, X[:, 0], y, 0.1), "X"),
        (lambda: gp.condition(k, X[:0], y[:0], 0.1), "X"),
        (lambda: gp.condition(k, X, y[:, None], 0.1), "y"),
        (lambda: gp.condition(k, X, y[:4], 0.1), "y"),
        (lambda: gp.condition(k, np.where(X > 1, np.nan, X), y, 0.1), "X"),
        (lambda: gp.condition(k, X, np.full(5, np.inf), 0.1), "y"),
        (lambda: gp.condition(k, X, y, 0.0), "noise_var"),
        (lambda: gp.condition(k, X, y, -0.1), "noise_var"),
        (lambda: gp.condition(k, X, y, np.ones(4)), "noise_var"),
        (lambda: gp.condition(k, X, y, np.ones((5, 5))), "noise_var"),
        (lambda: gp.condition(k, X, y, 0.1, mask=np.ones(5)), "mask"),
        (lambda: gp.condition(k, X, y, 0.1, mask=np.ones(4, bool)), "mask"),
        (lambda: gp.condition(k, X, y, 0.1, mean="zero"), "mean"),
        (lambda: gp.condition("rbf", X, y, 0.1), "kernel"),
        (lambda: gp.log_marginal_likelihood(k, X, y, 0.0), "noise_var"),
        (lambda: gp.predict(post, Xs[:, 0]), "Xs"),
        (lambda: gp.predict(post, np.ones((3, 3))), "Xs"),
        (lambda: gp.predict((1, 2), Xs), "post"),
        (lambda: gp.cross_covariance(post, Xs, np.ones((2, 1))), "Xb"),
        (lambda: gp.sample(jax.random.key(0), post, Xs, num_samples=0), "num_samples"),
    ]
    for make, name in cases:
        with pytest.raises(ValueError, match=f"^{name}"):
            make()


def test_predict_blocks_equals_predict_per_block(x64):
    rng = np.random.default_rng(0)
    X, y = rng.uniform(0, 1, (30, 2)), rng.normal(size=30)
    post = gp.condition(gp.kernels.Matern52(1.3, 0.4), X, y, 0.05)
    Xs = rng.uniform(0, 1, (3, 7, 2))
    mean, cov = gp.predict_blocks(post, Xs)
    for b in range(3):
        m, c = gp.predict(post, Xs[b], full_cov=True)
        np.testing.assert_allclose(mean[b], m, atol=1e-12)
        np.testing.assert_allclose(cov[b], c, atol=1e-12)
    with pytest.raises(ValueError, match="^Xs"):
        gp.predict_blocks(post, Xs[..., :1])


def test_predict_full_cov_is_static_under_jit(x64):
    """``jit(gp.predict)`` with a traced ``full_cov`` is a ValueError naming it and the fix; the
    two documented forms (``static_argnames``, ``functools.partial``) give sklearn's covariance."""
    import functools

    rng = np.random.default_rng(0)
    X, Xs = rng.uniform(0, 1, (12, 1)), rng.uniform(0, 1, (7, 1))
    y = np.sin(6 * X[:, 0])
    post = gp.condition(gp.kernels.RBF(1.3, 0.4), X, y, 0.01)
    with pytest.raises(ValueError, match="^full_cov: must be a Python bool.*static_argnames"):
        jax.jit(gp.predict)(post, Xs, full_cov=True)
    with pytest.raises(ValueError, match="^full_cov: expected a bool"):
        gp.predict(post, Xs, full_cov="yes")
    sk = GaussianProcessRegressor(
        skk.ConstantKernel(1.3, "fixed") * skk.RBF(0.4, "fixed"), alpha=0.01, optimizer=None
    ).fit(X, y)
    _, cov_sk = sk.predict(Xs, return_cov=True)
    _, cov_static = jax.jit(gp.predict, static_argnames="full_cov")(post, Xs, full_cov=True)
    _, cov_partial = jax.jit(functools.partial(gp.predict, full_cov=True))(post, Xs)
    np.testing.assert_allclose(np.asarray(cov_static), cov_sk, atol=1e-9)
    np.testing.assert_allclose(np.asarray(cov_partial), cov_sk, atol=1e-9)
