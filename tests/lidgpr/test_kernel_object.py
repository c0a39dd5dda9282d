"""LiDGPR takes the kernel object: a Matern 5/2 kernel (it satisfies Assumption 3.3.1) reaches
Algorithms 1-4, the pooled baselines and the bounds. Checked against the NumPy oracle with the
Matern formula of R&W eq. 4.17 and against scikit-learn's GaussianProcessRegressor."""

import importlib.util
import pathlib

import jax.numpy as jnp
import numpy as np
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import ConstantKernel, Matern

from safejax import gp, lidgpr
from safejax.lidgpr import bounds, gpr_baselines

_SPEC = importlib.util.spec_from_file_location(
    "lidgpr_oracle", pathlib.Path(__file__).with_name("oracle.py")
)
oracle = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(oracle)

T, N, VARIANCE, ELL = 8, 4, 2.0, 0.7
ZS = oracle.grid(6)  # S = 36
AGG = np.arange(36).reshape(6, 6)[::2, ::2].ravel()  # M = 9
NOISE = np.array([0.02, 0.2, 0.1, 0.05])
Z_TRAJ = oracle.spiral(T)
W_SEQ = oracle.alternating(T)
Y = oracle.signal(Z_TRAJ) + np.random.default_rng(3).normal(size=(T, N)) * np.sqrt(NOISE)
FIELDS = ("mu_local", "var_local", "mu_hat", "var_hat", "var_ave")


def _matern52_pair(z1, z2, variance, ell):
    """Matern 5/2 ``variance (1 + s + s^2 / 3) exp(-s)``, ``s = sqrt(5) |z1 - z2| / ell``."""
    s = np.sqrt(5.0) * np.linalg.norm(np.asarray(z1, float) - np.asarray(z2, float)) / ell
    return variance * (1.0 + s + s * s / 3.0) * np.exp(-s)


def _params():
    return lidgpr.make_params(ZS, AGG, gp.kernels.Matern52(VARIANCE, ELL), NOISE)


def test_matern52_run_equals_oracle(x64, monkeypatch):
    """Algorithm 1 with a Matern 5/2 kernel equals the oracle with the Matern formula (pairs at
    the qualification border skipped, as in ``test_lidgpr.test_u18_run_equals_oracle``)."""
    monkeypatch.setattr(oracle, "k", _matern52_pair)
    p = _params()
    assert isinstance(p.kernel, gp.kernels.Matern52) and p.kernel.variance.dtype == jnp.float64
    _, out = lidgpr.run(p, Z_TRAJ, Y, W_SEQ, lidgpr.LiDGPRConfig(fusion_weight="unit"))
    ref = oracle.lidgpr(ZS, AGG, Z_TRAJ, Y, W_SEQ, NOISE, VARIANCE, ELL, weight="unit")
    want = {key: np.stack([step[key] for step in ref]) for key in ref[0]}
    tol = 16 * np.finfo(float).eps * VARIANCE
    va = want["var_local"][:, :, AGG] - tol
    gap = np.minimum(np.abs(va - want["var_hat"]), np.abs(va - want["var_ave"]))
    ok = ~np.any(gap < 4e-15, axis=-1)  # (T, n)
    assert np.sum(~ok) <= 0.1 * T * N
    for key in FIELDS:
        np.testing.assert_allclose(getattr(out, key), want[key], atol=1e-10, rtol=1e-10)
    for key in ("mu", "var"):
        np.testing.assert_allclose(
            np.asarray(getattr(out, key))[ok], want[key][ok], atol=1e-10, rtol=1e-10
        )
    assert np.any(np.asarray(out.var) < np.asarray(out.var_local) - 1e-6)  # the fusion acted
    # the kernel object matters: the RBF of the same hyperparameters gives other variances
    rbf = lidgpr.make_params(ZS, AGG, gp.kernels.RBF(VARIANCE, ELL), NOISE)
    _, out_rbf = lidgpr.run(rbf, Z_TRAJ, Y, W_SEQ, lidgpr.LiDGPRConfig(fusion_weight="unit"))
    assert np.max(np.abs(np.asarray(out_rbf.var_local) - np.asarray(out.var_local))) > 1e-2


def test_matern52_central_full_equals_sklearn(x64):
    """Centralized full GPR (heteroscedastic, per-point noise) with a Matern 5/2 kernel equals
    scikit-learn's GaussianProcessRegressor with ``ConstantKernel * Matern(nu=2.5)``."""
    _, (mu, var) = gpr_baselines.run(_params(), Z_TRAJ, Y, "central_full")
    Zp, yp = Z_TRAJ.reshape(-1, 2), Y.reshape(-1)  # stream order: step-major, agent-minor
    kernel = ConstantKernel(VARIANCE, "fixed") * Matern(ELL, "fixed", nu=2.5)
    peer = GaussianProcessRegressor(kernel, alpha=np.tile(NOISE, T), optimizer=None).fit(Zp, yp)
    m, s = peer.predict(ZS, return_std=True)
    np.testing.assert_allclose(mu[-1], m, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(var[-1], s**2, rtol=1e-9, atol=1e-10)


def test_matern52_thm333_part1_holds_on_run(x64):
    """Thm. 3.3.3 Part I (stated for every kernel of Assumption 3.3.1) on a Matern 5/2 run:
    ``f2(s_i^2) <= var(z*) <= sigma_f^2 - kappa(d_i)^2 / (sigma_f^2 + s_i^2)`` with the
    dispersion over Z* and kappa the Matern formula."""
    p = _params()
    _, out = lidgpr.run(p, Z_TRAJ, Y, W_SEQ)
    var_local = np.asarray(out.var_local)  # (T, n, S)
    for t in range(T):
        data = Z_TRAJ[: t + 1].transpose(1, 0, 2)  # (n, t + 1, 2)
        d2 = np.sum((ZS[None, :, None, :] - data[:, None]) ** 2, -1)  # (n, S, t + 1)
        d_hat = np.sqrt(np.max(np.min(d2, axis=-1), axis=-1))  # (n,) dispersion over Z*
        lo, up = bounds.thm333_part1(jnp.asarray(NOISE), p.kernel, jnp.asarray(d_hat))
        kappa = np.array([_matern52_pair(np.zeros(2), [d, 0.0], VARIANCE, ELL) for d in d_hat])
        np.testing.assert_allclose(up, VARIANCE - kappa**2 / (VARIANCE + NOISE), rtol=1e-12)
        assert np.all(var_local[t] >= np.asarray(lo)[:, None] - 1e-12)
        assert np.all(var_local[t] <= np.asarray(up)[:, None] + 1e-12)
