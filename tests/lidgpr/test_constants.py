"""Derived constants (spec 1.5) -- U11 -- and the signal-variance (sigma_f^2) rules (spec A4) --
U14."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax import gp, lidgpr
from safejax.lidgpr.constants import default_grid, eq34_lhs


def test_u11_constants(x64):
    rng = np.random.default_rng(0)
    for _ in range(50):
        s2 = rng.uniform(1e-3, 0.25, 4)
        variance = rng.uniform(1.0, 6.0)
        k = lidgpr.constants(s2, variance)
        s2h = 1.0 / np.mean(1.0 / s2)
        np.testing.assert_allclose(k.sigma_h2, s2h, rtol=1e-13)
        np.testing.assert_allclose(k.c, variance / (variance + s2h), rtol=1e-13)
        chi, psi = 1 / s2 + 1 / variance, variance / (variance + s2)
        np.testing.assert_allclose(k.c, np.mean(chi * psi) / np.mean(chi), rtol=1e-13)
        np.testing.assert_allclose(k.chi * k.psi, 1 / s2, rtol=1e-13)
        np.testing.assert_allclose(k.f2, variance * (1 - psi), rtol=1e-11)
        assert np.mean(psi) <= float(k.c) <= psi.max()  # Chebyshev (3.13)
        np.testing.assert_array_equal(np.asarray(k.c - k.psi > 0), s2 > s2h)
        np.testing.assert_allclose(k.beta_psi, np.mean(1 / (variance + s2)) - 1 / (variance + s2))
        np.testing.assert_allclose(k.sigma_chi2, np.sum((chi + chi.mean()) ** 2), rtol=1e-13)


def test_u14_eq34_smallest_grid_value(x64):
    rng = np.random.default_rng(1)
    grid = default_grid(jnp.float64)
    for _ in range(5):
        s2 = jnp.asarray(rng.uniform(0.01, 0.25, 4))
        rhs = float(s2.min() / s2.max())
        for rule, minus in (("eq3.4", False), ("eq3.4_minus", True)):
            variance = float(lidgpr.choose_variance(s2, rule))
            assert np.isfinite(variance) and variance >= 1.0
            assert float(eq34_lhs(s2, variance, minus=minus)) <= rhs  # (3.4) holds
            k = int(np.searchsorted(np.asarray(grid), variance))
            if k > 0:  # and fails at the previous grid value
                assert float(eq34_lhs(s2, grid[k - 1], minus=minus)) > rhs
            if not minus:  # the '+' reading forces sigma_f^2 >~ 17 for n = 4 (spec 3.1)
                assert variance >= 17.0


def test_choose_fixed_ml_max_and_vmap(x64):
    s2 = jnp.array([0.02, 0.2, 0.1, 0.05])
    assert float(lidgpr.choose_variance(s2, "fixed", value=3.0)) == 3.0
    # ml_max: agents' data from a GP with signal variance 4; compare to a NumPy grid search
    rng = np.random.default_rng(2)
    Z = rng.uniform(0, 4, (4, 30, 2))
    true_variance, ell = 4.0, 0.5
    y = []
    for i in range(4):
        d2 = ((Z[i][:, None] - Z[i][None]) ** 2).sum(-1)
        K = true_variance * np.exp(-d2 / (2 * ell**2)) + 1e-9 * np.eye(30)
        y.append(np.linalg.cholesky(K) @ rng.normal(size=30) + rng.normal(size=30) * 0.1)
    y = np.stack(y)
    grid = np.geomspace(0.05, 50.0, 200)

    def numpy_ml_max(correlation):
        best = []
        for i in range(4):
            R = correlation(np.sqrt(((Z[i][:, None] - Z[i][None]) ** 2).sum(-1)))
            ll = []
            for s in grid:
                C = s * R + float(s2[i]) * np.eye(30)
                sign, logdet = np.linalg.slogdet(C)
                ll.append(-0.5 * y[i] @ np.linalg.solve(C, y[i]) - 0.5 * logdet)
            best.append(grid[int(np.argmax(ll))])
        return max(max(best), 1.0)

    got = float(lidgpr.choose_variance(s2, "ml_max", Z=Z, y=y, kernel=gp.kernels.RBF(1.0, ell)))
    want = numpy_ml_max(lambda r: np.exp(-(r**2) / (2 * ell**2)))
    np.testing.assert_allclose(got, want, rtol=1e-12)
    # the rule takes the kernel object: Matern 5/2 (R&W eq. 4.17) against the same grid search
    m52 = gp.kernels.Matern52(1.0, ell)
    got = float(lidgpr.choose_variance(s2, "ml_max", Z=Z, y=y, kernel=m52))
    r5 = lambda r: np.sqrt(5.0) * r / ell  # noqa: E731
    want = numpy_ml_max(lambda r: (1 + r5(r) + r5(r) ** 2 / 3) * np.exp(-r5(r)))
    np.testing.assert_allclose(got, want, rtol=1e-12)
    # traceable: one signal variance per noise draw
    draws = jnp.asarray(rng.uniform(0.01, 0.25, (6, 4)))
    vm = jax.vmap(lambda s: lidgpr.choose_variance(s, "eq3.4"))(draws)
    for r in range(6):
        assert float(vm[r]) == float(lidgpr.choose_variance(draws[r], "eq3.4"))


def test_bad_input():
    with pytest.raises(ValueError, match="rule"):
        lidgpr.choose_variance(jnp.ones(4) * 0.1, "bisect")
    with pytest.raises(ValueError, match="noise_var"):
        lidgpr.choose_variance(jnp.array([0.1, -0.1]), "eq3.4")
    with pytest.raises(ValueError, match="Z"):
        lidgpr.choose_variance(jnp.ones(4) * 0.1, "ml_max")
    with pytest.raises(ValueError, match="noise_var"):
        lidgpr.constants(jnp.array([0.1, 0.0]), 1.0)
    with pytest.raises(ValueError, match="variance"):
        lidgpr.constants(jnp.array([0.1, 0.2]), -1.0)
    with pytest.raises(ValueError, match="kernel"):
        Z, y = np.zeros((4, 3, 2)), np.zeros((4, 3))
        lidgpr.choose_variance(
            jnp.ones(4) * 0.1, "ml_max", Z=Z, y=y, kernel=gp.kernels.Constant(1.0)
        )
