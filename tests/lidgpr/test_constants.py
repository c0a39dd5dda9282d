"""Derived constants (spec 1.5) -- U11 -- and the sigma_f^2 rules (spec A4) -- U14."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax import lidgpr
from safejax.lidgpr.constants import default_grid, eq34_lhs


def test_u11_constants(x64):
    rng = np.random.default_rng(0)
    for _ in range(50):
        s2 = rng.uniform(1e-3, 0.25, 4)
        sf2 = rng.uniform(1.0, 6.0)
        k = lidgpr.constants(s2, sf2)
        s2h = 1.0 / np.mean(1.0 / s2)
        np.testing.assert_allclose(k.sigma_h2, s2h, rtol=1e-13)
        np.testing.assert_allclose(k.c, sf2 / (sf2 + s2h), rtol=1e-13)
        chi, psi = 1 / s2 + 1 / sf2, sf2 / (sf2 + s2)
        np.testing.assert_allclose(k.c, np.mean(chi * psi) / np.mean(chi), rtol=1e-13)
        np.testing.assert_allclose(k.chi * k.psi, 1 / s2, rtol=1e-13)
        np.testing.assert_allclose(k.f2, sf2 * (1 - psi), rtol=1e-11)
        assert np.mean(psi) <= float(k.c) <= psi.max()  # Chebyshev (3.13)
        np.testing.assert_array_equal(np.asarray(k.c - k.psi > 0), s2 > s2h)
        np.testing.assert_allclose(k.beta_psi, np.mean(1 / (sf2 + s2)) - 1 / (sf2 + s2))
        np.testing.assert_allclose(k.sigma_chi2, np.sum((chi + chi.mean()) ** 2), rtol=1e-13)


def test_u14_eq34_smallest_grid_value(x64):
    rng = np.random.default_rng(1)
    grid = default_grid(jnp.float64)
    for _ in range(5):
        s2 = jnp.asarray(rng.uniform(0.01, 0.25, 4))
        rhs = float(s2.min() / s2.max())
        for rule, minus in (("eq3.4", False), ("eq3.4_minus", True)):
            sf2 = float(lidgpr.choose_sigma_f2(s2, rule))
            assert np.isfinite(sf2) and sf2 >= 1.0
            assert float(eq34_lhs(s2, sf2, minus=minus)) <= rhs  # (3.4) holds
            k = int(np.searchsorted(np.asarray(grid), sf2))
            if k > 0:  # and fails at the previous grid value
                assert float(eq34_lhs(s2, grid[k - 1], minus=minus)) > rhs
            if not minus:
                assert sf2 >= 17.0  # the '+' reading forces sf2 >~ 17 for n = 4 (spec 3.1)


def test_choose_fixed_ml_max_and_vmap(x64):
    s2 = jnp.array([0.02, 0.2, 0.1, 0.05])
    assert float(lidgpr.choose_sigma_f2(s2, "fixed", value=3.0)) == 3.0
    # ml_max: agents' data from a GP with sf2 = 4; compare to a NumPy grid search
    rng = np.random.default_rng(2)
    Z = rng.uniform(0, 4, (4, 30, 2))
    true_sf2, ell = 4.0, 0.5
    y = []
    for i in range(4):
        d2 = ((Z[i][:, None] - Z[i][None]) ** 2).sum(-1)
        K = true_sf2 * np.exp(-d2 / (2 * ell**2)) + 1e-9 * np.eye(30)
        y.append(np.linalg.cholesky(K) @ rng.normal(size=30) + rng.normal(size=30) * 0.1)
    y = np.stack(y)
    grid = np.geomspace(0.05, 50.0, 200)
    best = []
    for i in range(4):
        d2 = ((Z[i][:, None] - Z[i][None]) ** 2).sum(-1)
        R = np.exp(-d2 / (2 * ell**2))
        ll = []
        for s in grid:
            C = s * R + float(s2[i]) * np.eye(30)
            sign, logdet = np.linalg.slogdet(C)
            ll.append(-0.5 * y[i] @ np.linalg.solve(C, y[i]) - 0.5 * logdet)
        best.append(grid[int(np.argmax(ll))])
    got = float(lidgpr.choose_sigma_f2(s2, "ml_max", Z=Z, y=y, lengthscale=ell))
    np.testing.assert_allclose(got, max(max(best), 1.0), rtol=1e-12)
    # traceable: one sigma_f^2 per noise draw
    draws = jnp.asarray(rng.uniform(0.01, 0.25, (6, 4)))
    vm = jax.vmap(lambda s: lidgpr.choose_sigma_f2(s, "eq3.4"))(draws)
    for r in range(6):
        assert float(vm[r]) == float(lidgpr.choose_sigma_f2(draws[r], "eq3.4"))


def test_bad_input():
    with pytest.raises(ValueError, match="rule"):
        lidgpr.choose_sigma_f2(jnp.ones(4) * 0.1, "bisect")
    with pytest.raises(ValueError, match="noise_var"):
        lidgpr.choose_sigma_f2(jnp.array([0.1, -0.1]), "eq3.4")
    with pytest.raises(ValueError, match="Z"):
        lidgpr.choose_sigma_f2(jnp.ones(4) * 0.1, "ml_max")
    with pytest.raises(ValueError, match="noise_var"):
        lidgpr.constants(jnp.array([0.1, 0.0]), 1.0)
    with pytest.raises(ValueError, match="sigma_f2"):
        lidgpr.constants(jnp.array([0.1, 0.2]), -1.0)
