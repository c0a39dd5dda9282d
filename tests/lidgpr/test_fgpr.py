"""Fused GPR (Alg. 4): oracle parity, nearest qualified point, U9 (0 < var~ <= var and the
identity (3.14)), U10 (no-op cases bit for bit), float32 positivity for every weight."""

import importlib.util
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax import gp, lidgpr
from safejax.lidgpr import fgpr

_SPEC = importlib.util.spec_from_file_location(
    "lidgpr_oracle", pathlib.Path(__file__).with_name("oracle.py")
)
oracle = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(oracle)

ZS = oracle.grid(8)
AGG = np.arange(64).reshape(8, 8)[::2, ::2].ravel()
VARIANCE, ELL = 2.0, 0.5


def _inputs(rng, p_qual=0.4):
    """Random aGPR/dGPR values; about ``p_qual`` of Z_agg qualified."""
    S, M = len(ZS), len(AGG)
    var = rng.uniform(0.05, VARIANCE, S)
    mu = rng.normal(size=S)
    va = var[AGG]
    good = rng.uniform(size=M) < p_qual
    var_hat = np.where(good, va * rng.uniform(0.05, 0.99, M), va * rng.uniform(1.0, 1.5, M))
    var_ave = np.where(rng.uniform(size=M) < 0.8, va * rng.uniform(0.1, 0.99, M), va * 1.2)
    mu_hat = rng.normal(size=M)
    return mu, var, mu_hat, var_hat, var_ave


@pytest.fixture(scope="module")
def params64():
    with jax.enable_x64(True):
        yield lidgpr.make_params(ZS, AGG, gp.kernels.RBF(VARIANCE, ELL), np.ones(4) * 0.1)


def test_nearest_qualified_equals_masked_argmin(x64, params64):
    rng = np.random.default_rng(0)
    D2 = np.asarray(params64.D2_SA)
    near = jax.jit(fgpr.nearest_qualified)
    for _ in range(20):
        mask = rng.uniform(size=len(AGG)) < 0.3
        got = np.asarray(near(jnp.asarray(mask), params64))
        if not mask.any():
            assert np.all(got == -1)
            continue
        want = np.argmin(np.where(mask[None], D2, np.inf), axis=1)  # first index among ties
        np.testing.assert_array_equal(got, want)
    # the grid has exact distance ties, so the tie rule was exercised
    assert np.any(np.sum(D2 == D2.min(1, keepdims=True), axis=1) > 1)


_fuse = jax.jit(fgpr.fuse)


@pytest.mark.parametrize("w", [0.0, 0.07, 0.5, 1.0])
def test_fuse_equals_oracle_and_u9(x64, params64, w):
    rng = np.random.default_rng(1)
    for _ in range(5):
        mu, var, mu_hat, var_hat, var_ave = _inputs(rng)
        out = _fuse(*map(jnp.asarray, (mu, var, mu_hat, var_hat, var_ave)), w, params64)
        mu_o, var_o, mask_o, near_o = oracle.fgpr(
            mu, var, mu_hat, var_hat, var_ave, ZS, AGG, w, VARIANCE, ELL
        )
        np.testing.assert_array_equal(np.asarray(out.qualified), mask_o)
        np.testing.assert_array_equal(np.asarray(out.nearest), near_o)
        np.testing.assert_allclose(out.mu, mu_o, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(out.var, var_o, rtol=1e-12, atol=1e-12)
        # U9: 0 < var~ <= var, and gamma = gamma1 gamma2 gamma3 var_min (3.14)
        assert np.all(np.asarray(out.var) > 0) and np.all(np.asarray(out.var) <= var)
        a = AGG[near_o]
        u = np.exp(-np.sum((ZS - ZS[a]) ** 2, 1) / (2 * ELL**2))
        va, vh = var[a], var_hat[near_o]
        vmin = np.minimum(var, va)
        gamma = (u * w) ** 2 * ((va - vh) / va) * (vmin / va) * vmin
        np.testing.assert_allclose(var - np.asarray(out.var), gamma, rtol=1e-9, atol=1e-13)
        if w > 0:
            assert np.any(np.asarray(out.var) < var)


def test_u10_noop_bit_for_bit(x64, params64):
    rng = np.random.default_rng(2)
    mu, var, mu_hat, var_hat, var_ave = map(jnp.asarray, _inputs(rng))
    out = fgpr.fuse(mu, var, mu_hat, var_hat, var_ave, 0.0, params64)  # c <= psi_i
    np.testing.assert_array_equal(np.asarray(out.mu), np.asarray(mu))
    np.testing.assert_array_equal(np.asarray(out.var), np.asarray(var))
    empty = fgpr.fuse(mu, var, mu_hat, var[AGG] * 1.01, var_ave, 1.0, params64)  # Zagg^i empty
    assert not np.any(np.asarray(empty.qualified)) and np.all(np.asarray(empty.nearest) == -1)
    np.testing.assert_array_equal(np.asarray(empty.mu), np.asarray(mu))
    np.testing.assert_array_equal(np.asarray(empty.var), np.asarray(var))
    # var_ave alone can disqualify (both conditions of line 2 are needed)
    none = fgpr.fuse(mu, var, mu_hat, var[AGG] * 0.5, var[AGG], 1.0, params64)
    assert not np.any(np.asarray(none.qualified))


@pytest.mark.parametrize("kind", fgpr.FUSION_WEIGHTS)
def test_float32_positivity_extreme(kind):
    """Tiny dGPR variance under the unit weight at z* = z_a: the printed form var + v^2 (vh - va)
    cancels to 0 in float32; the factored form stays > 0."""
    p = lidgpr.make_params(
        jnp.asarray(ZS, jnp.float32), AGG, gp.kernels.RBF(3.0, ELL), np.ones(4) * 0.1
    )
    var = jnp.full(len(ZS), 2.9, jnp.float32)
    mu = jnp.zeros(len(ZS), jnp.float32)
    var_hat = jnp.full(len(AGG), 1e-7, jnp.float32)
    w = fgpr.weight(kind, jnp.float32(0.99), jnp.float32(0.5))
    out = fgpr.fuse(mu, var, jnp.ones(len(AGG), jnp.float32), var_hat, var_hat, w, p)
    assert out.var.dtype == jnp.float32
    assert bool(jnp.all(out.var > 0)) and bool(jnp.all(out.var <= var))
    printed = var + out.v**2 * (var_hat[jnp.maximum(out.nearest, 0)] - var)
    if kind != "theory":
        assert float(jnp.min(printed)) <= 0.0  # what the factored form avoids


def test_weight_values():
    c, psi = jnp.float32(0.9), jnp.array([0.8, 0.95], jnp.float32)
    np.testing.assert_allclose(fgpr.weight("theory", c, psi), [0.1, 0.0], atol=1e-7)
    np.testing.assert_array_equal(fgpr.weight("gated_unit", c, psi), [1.0, 0.0])
    np.testing.assert_array_equal(fgpr.weight("unit", c, psi), [1.0, 1.0])
    with pytest.raises(ValueError, match="fusion_weight"):
        fgpr.weight("c_sigma_f2", c, psi)
