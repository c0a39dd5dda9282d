"""Benchmarks of Sec. 3.5: U19 (padded full GPR = unpadded), agent/centralized full GPR and
cNN-GPR against NumPy transcriptions."""

import importlib.util
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax import gp, lidgpr
from safejax.lidgpr import agpr, gpr_baselines

_SPEC = importlib.util.spec_from_file_location(
    "lidgpr_oracle", pathlib.Path(__file__).with_name("oracle.py")
)
oracle = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(oracle)

T, N, VARIANCE, ELL = 10, 4, 3.0, 0.5
ZS = oracle.grid(8)
AGG = np.arange(64).reshape(8, 8)[::2, ::2].ravel()
NOISE = np.array([0.02, 0.2, 0.1, 0.05])
Z_TRAJ = oracle.spiral(T)
Y = oracle.signal(Z_TRAJ) + np.random.default_rng(0).normal(size=(T, N)) * np.sqrt(NOISE)


def _params():
    return lidgpr.make_params(ZS, AGG, gp.kernels.RBF(VARIANCE, ELL), NOISE)


def test_u19_padded_equals_unpadded(x64):
    p = _params()
    buf = agpr.buffer_init((), 16, 2, jnp.float64)
    push, predict = jax.jit(agpr.buffer_push), jax.jit(agpr.buffer_predict)
    X = Z_TRAJ[:, 0]
    for t in range(T):
        buf = push(buf, X[t : t + 1], Y[t : t + 1, 0], NOISE[:1])
        mu, var = predict(buf, p)
        mu_ref, var_ref = oracle.full_gpr(
            X[: t + 1], Y[: t + 1, 0], np.full(t + 1, NOISE[0]), ZS, VARIANCE, ELL
        )
        np.testing.assert_allclose(mu, mu_ref, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(var, var_ref, rtol=1e-10, atol=1e-10)
    post = gp.condition(p.kernel, X, Y[:, 0], NOISE[0])  # and the unpadded library GP
    mu_ref, var_ref = gp.predict(post, ZS)
    np.testing.assert_allclose(mu, mu_ref, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(var, var_ref, rtol=1e-10, atol=1e-10)


def test_agent_full_equals_numpy(x64):
    _, (mu, var) = gpr_baselines.run(_params(), Z_TRAJ, Y, "agent_full", capacity=T + 3)
    for t in (0, 4, T - 1):
        for i in range(N):
            m, v = oracle.full_gpr(
                Z_TRAJ[: t + 1, i], Y[: t + 1, i], np.full(t + 1, NOISE[i]), ZS, VARIANCE, ELL
            )
            np.testing.assert_allclose(mu[t, i], m, rtol=1e-10, atol=1e-10)
            np.testing.assert_allclose(var[t, i], v, rtol=1e-10, atol=1e-10)


def test_central_full_heteroscedastic_equals_numpy(x64):
    _, (mu, var) = gpr_baselines.run(_params(), Z_TRAJ, Y, "central_full")
    for t in (0, 5, T - 1):
        Zp = Z_TRAJ[: t + 1].reshape(-1, 2)
        yp = Y[: t + 1].reshape(-1)
        m, v = oracle.full_gpr(Zp, yp, np.tile(NOISE, t + 1), ZS, VARIANCE, ELL)
        np.testing.assert_allclose(mu[t], m, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(var[t], v, rtol=1e-10, atol=1e-10)
    # pooled data never hurts: central variance <= every agent's full-GPR variance
    _, (_, var_a) = gpr_baselines.run(_params(), Z_TRAJ, Y, "agent_full")
    assert np.all(np.asarray(var)[:, None] <= np.asarray(var_a) + 1e-12)


def test_cnn_owner_noise_equals_brute_force(x64):
    _, (mu, var) = gpr_baselines.run(_params(), Z_TRAJ, Y, "cnn")
    for t in (0, 3, T - 1):
        Zp = Z_TRAJ[: t + 1].reshape(-1, 2)  # stream order: step-major, agent-minor
        yp = Y[: t + 1].reshape(-1)
        owner = np.tile(np.arange(N), t + 1)
        for s, zs in enumerate(ZS):
            j, d2 = oracle.nearest(zs, Zp)
            kap = VARIANCE * np.exp(-d2 / (2 * ELL**2))
            phi = VARIANCE + NOISE[owner[j]]
            np.testing.assert_allclose(mu[t, s], kap / phi * yp[j], rtol=1e-12, atol=1e-14)
            np.testing.assert_allclose(var[t, s], VARIANCE - kap**2 / phi, rtol=1e-12)


def test_bad_input(x64):
    p = _params()
    with pytest.raises(ValueError, match="method"):
        gpr_baselines.run(p, Z_TRAJ, Y, "bcm")
    with pytest.raises(ValueError, match="capacity"):
        gpr_baselines.run(p, Z_TRAJ, Y, "agent_full", capacity=T - 1)
    with pytest.raises(ValueError, match="Z_traj"):
        gpr_baselines.run(p, Z_TRAJ[:-1], Y, "cnn")
    with pytest.raises(ValueError, match="Y"):
        gpr_baselines.run(p, Z_TRAJ, np.full_like(Y, np.nan), "cnn")
