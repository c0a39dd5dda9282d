"""Bounds of Sec. 3.3.5: U3 equality at training points, Thm 3.3.8 Part I (a NumPy transcription
of the printed bound, U17 violation frequency, and its tightness in a worst case), and the Part II
expressions against hand-written NumPy versions."""

import importlib.util
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax import gp, lidgpr
from safejax.lidgpr import bounds

_SPEC = importlib.util.spec_from_file_location(
    "lidgpr_oracle", pathlib.Path(__file__).with_name("oracle.py")
)
oracle = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(oracle)

T, N, VARIANCE, ELL = 12, 4, 3.0, 0.5
KERNEL = gp.kernels.RBF(VARIANCE, ELL)
NOISE = np.array([0.02, 0.2, 0.1, 0.05])
Z_TRAJ = oracle.spiral(T)
W_SEQ = oracle.alternating(T)

# one compiled program per bound (eager dispatch of their few dozen ops costs seconds)
_thm333_part1 = jax.jit(bounds.thm333_part1)
_thm338_part1 = jax.jit(bounds.thm338_part1)
_thm333_part2_lb = jax.jit(bounds.thm333_part2_lb)
_thm338_part2_proxy = jax.jit(bounds.thm338_part2_proxy)


def test_u3_lower_bound_attained_at_training_points(x64):
    ZS = np.concatenate([oracle.grid(6), Z_TRAJ[:, 0]])  # agent 0's inputs are test points
    p = lidgpr.make_params(ZS, np.arange(9), gp.kernels.RBF(VARIANCE, ELL), NOISE)
    Y = np.random.default_rng(0).normal(size=(T, N))
    _, out = lidgpr.run(p, Z_TRAJ, Y, W_SEQ)
    lo, _ = _thm333_part1(jnp.asarray(NOISE), KERNEL, jnp.zeros(N))
    v = np.asarray(out.var_local[-1, 0, 36:])
    np.testing.assert_allclose(v, float(lo[0]), rtol=1e-12)
    assert np.all(np.asarray(out.var_local) >= np.asarray(lo)[None, :, None] - 1e-12)


def _mu_local(out):
    return out.mu_local


@jax.jit
def _runs(p, Y):
    return jax.vmap(lambda y: lidgpr.run(p, Z_TRAJ, y, W_SEQ, readout=_mu_local)[1])(Y)


def test_u17_thm338_part1_violation_frequency(x64):
    ZS = oracle.grid(8)
    p = lidgpr.make_params(ZS, np.arange(0, 64, 4), gp.kernels.RBF(VARIANCE, ELL), NOISE)
    rng = np.random.default_rng(3)
    alpha = rng.normal(0, 0.1, 10)
    w = rng.normal(0, 1, (10, 2))
    beta = 5.0

    def eta(Z):
        return beta * np.sum(alpha * np.sin(np.asarray(Z) @ w.T), axis=-1)

    draws = 300
    Y = eta(Z_TRAJ)[None] + rng.normal(size=(draws, T, N)) * np.sqrt(NOISE)
    mu = np.asarray(_runs(p, jnp.asarray(Y)))  # (R, T, n, S)
    G = np.stack(np.meshgrid(*[np.linspace(-0.5, 4.0, 46)] * 2), -1).reshape(-1, 2)
    G = np.concatenate([G, ZS])
    disp = np.stack(
        [
            np.sqrt(((G[:, None, None] - Z_TRAJ[None, : t + 1]) ** 2).sum(-1).min(1).max(0))
            for t in range(T)
        ]
    )  # (T, n)
    norm_eta = beta * np.sum(np.abs(alpha))  # rigorous sup bound
    ell_eta = beta * np.sum(np.abs(alpha) * np.linalg.norm(w, axis=1))  # rigorous Lipschitz
    s_max = np.sqrt(NOISE.max())
    eps = 2 * s_max
    bound = np.asarray(
        _thm338_part1(jnp.asarray(NOISE), KERNEL, jnp.asarray(disp), eps, ell_eta, norm_eta)
    )  # (T, n)
    viol = np.abs(mu - eta(ZS)[None, None, None]) > bound[None, :, :, None]
    freq = viol.mean(axis=0)  # per (t, agent, point)
    assert freq.max() <= s_max**2 / eps**2  # Chebyshev level 1/4
    # the bound is not vacuous: it shrinks as data accumulate
    assert np.all(bound[-1] < bound[0])


def _thm338_part1_by_hand(noise_var, variance, kappa, disp, eps, ell_eta, norm_eta):
    """Thm 3.3.8 Part I as printed: ``(1 - kappa(d^i(t)) / (sigma_f^2 + (s_e^i)^2)) |eta|_Z
    + ell_eta d^i(t) + eps`` for every ``(t, i)``, by loops."""
    out = np.zeros(disp.shape)
    for t in range(disp.shape[0]):
        for i in range(disp.shape[1]):
            shrink = 1.0 - kappa(disp[t, i]) / (variance + noise_var[i])
            out[t, i] = shrink * norm_eta + ell_eta * disp[t, i] + eps
    return out


def _matern52(r, variance, lengthscale):
    """Matern 5/2 as printed in R&W eq. 4.17, ``kappa(r)``, NumPy."""
    s = np.sqrt(5.0) * r / lengthscale
    return variance * (1.0 + s + s**2 / 3.0) * np.exp(-s)


@pytest.mark.parametrize(
    "kernel, kappa",
    [
        # Sec. 3.5: k(z, z') = sigma_f^2 exp(-2 |z - z'|^2), i.e. length scale 1/2
        (gp.kernels.RBF(VARIANCE, 0.5), lambda r: VARIANCE * np.exp(-2.0 * r**2)),
        # another length scale, in the RBF form sigma_f^2 exp(-r^2 / (2 l^2)) of gp.kernels
        (gp.kernels.RBF(VARIANCE, 1.3), lambda r: VARIANCE * np.exp(-(r**2) / (2 * 1.3**2))),
        # another kernel of Assumption 3.3.1 (the theorem is not specific to the SE kernel)
        (gp.kernels.Matern52(VARIANCE, 0.8), lambda r: _matern52(r, VARIANCE, 0.8)),
    ],
    ids=["sec35_kernel", "lengthscale_1.3", "matern52"],
)
def test_thm338_part1_matches_the_printed_formula(dtype, kernel, kappa):
    rng = np.random.default_rng(7)
    disp = rng.uniform(0.0, 3.0, (5, N))
    disp[0] = 0.0  # a fully covered Z
    eps, ell_eta, norm_eta = 0.9, 1.7, 2.3
    want = _thm338_part1_by_hand(NOISE, VARIANCE, kappa, disp, eps, ell_eta, norm_eta)
    got = np.asarray(
        _thm338_part1(
            jnp.asarray(NOISE, dtype),
            jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype), kernel),
            jnp.asarray(disp, dtype),
            jnp.asarray(eps, dtype),
            jnp.asarray(ell_eta, dtype),
            jnp.asarray(norm_eta, dtype),
        )
    )
    assert got.dtype == dtype and got.shape == disp.shape
    rtol = 1e-5 if dtype == jnp.float32 else 1e-12
    np.testing.assert_allclose(got, want, rtol=rtol)
    # d = 0: the steady-state form s_i^2 / (sigma_f^2 + s_i^2) |eta|_Z + eps (Sec. 3.3.5)
    np.testing.assert_allclose(got[0], NOISE / (VARIANCE + NOISE) * norm_eta + eps, rtol=rtol)


# A worst case of Thm 3.3.8 Part I: a ramp of slope L and depth H, every agent sampling the ray
# from its minimum z* at the distances DISTS (one sample per step, the same for all agents).
H, L = 10.0, 10.0
Z_MIN = np.array([2.0, 3.0])
DISTS = np.array([1.0, 0.8, 0.6, 0.5, 0.4, 0.3, 0.2, 0.1])
RAY = Z_MIN + DISTS[:, None] * np.array([1.0, 0.0])  # (T_ray, 2)


def _ramp(Z):
    return L * (np.asarray(Z)[..., 0] - Z_MIN[0]) - H


@jax.jit
def _ray_runs(p, Y):
    Z = jnp.broadcast_to(jnp.asarray(RAY)[:, None], (len(DISTS), N, 2))
    W = oracle.alternating(len(DISTS))
    return jax.vmap(lambda y: lidgpr.run(p, Z, y, W, readout=_mu_local)[1])(Y)


def test_thm338_part1_tightness_worst_case(x64):
    """Thm 3.3.8 Part I is approached: 3/4-quantile of the error / bound > 0.5 (measured 0.79).

    The proof's three inequalities are near equalities when ``eta`` is a ramp
    ``eta(z) = L (z_1 - z*_1) - H`` on ``Z = {z*} u {the samples}``, z* its minimum, and the
    agents sample the ray from z* at decreasing distances ``d_t``: then ``d^i(t) = d_t`` is
    attained at z*, ``|eta(z*)| = |eta|_Z = H`` and ``eta(z') - eta(z*) = L d_t``, so with
    ``a = kappa(d_t) / phi_i`` the error at z* is ``(1 - a) H + a L d_t + a e`` against the bound
    ``(1 - a) H + L d_t + eps``. The remaining slack is the factor ``a`` on the Lipschitz term and
    ``eps = 2 s_max`` against the noise. The bound holds per point with probability >= 3/4, so
    its tightness is the 3/4-quantile of the error over noise draws divided by the bound:
    measured 0.79 at the worst (t, agent) (0.75 noise-free), and never above 1 (the theorem).
    A bound 3x too loose would give 0.26 < 0.5. (With the Sec. 3.5 sum-of-sines signal and the
    rigorous constants ``beta sum|alpha|``, ``beta sum|alpha| |w|`` of test_u17 the largest
    error is 0.11 of the bound: those constants, not the theorem, are loose there.)
    """
    ZS = np.concatenate([Z_MIN[None], RAY])  # Z = Z*: the sup in d, |eta|_Z and ell_eta is exact
    p = lidgpr.make_params(ZS, np.array([0]), gp.kernels.RBF(VARIANCE, ELL), NOISE)
    rng = np.random.default_rng(5)
    draws = 400
    Y = _ramp(RAY)[None, :, None] + rng.normal(size=(draws + 1, len(DISTS), N)) * np.sqrt(NOISE)
    Y[0] = _ramp(RAY)[:, None]  # draw 0 is noise-free
    mu = np.asarray(_ray_runs(p, jnp.asarray(Y)))  # (draws + 1, T, n, S)
    err = np.abs(mu - _ramp(ZS))
    # the constants of the theorem, by brute force over the finite Z
    disp = np.array(
        [
            np.linalg.norm(ZS[:, None] - RAY[None, : t + 1], axis=-1).min(1).max()
            for t in range(len(DISTS))
        ]
    )
    np.testing.assert_allclose(disp, DISTS, rtol=1e-12)  # attained at z*
    norm_eta = np.abs(_ramp(ZS)).max()
    D = np.linalg.norm(ZS[:, None] - ZS[None], axis=-1) + np.eye(len(ZS))
    slopes = np.abs(_ramp(ZS)[:, None] - _ramp(ZS)[None]) / D
    ell_eta = slopes.max()
    assert norm_eta == pytest.approx(H, rel=1e-12) and ell_eta == pytest.approx(L, rel=1e-12)
    eps = 2 * np.sqrt(NOISE.max())
    disp_tn = np.repeat(disp[:, None], N, axis=1)
    bound = np.asarray(_thm338_part1(jnp.asarray(NOISE), KERNEL, disp_tn, eps, ell_eta, H))
    # noise-free: the error at z* is (1 - a) H + a L d exactly
    a = VARIANCE * np.exp(-(disp_tn**2) / (2 * ELL**2)) / (VARIANCE + NOISE)
    np.testing.assert_allclose(err[0, :, :, 0], (1 - a) * H + a * L * disp_tn, rtol=1e-10)
    ratio_clean = err[0, :, :, 0] / bound
    # noisy draws: Chebyshev level and the 3/4-quantile
    noisy = err[1:, :, :, 0]
    assert (noisy > bound).mean(axis=0).max() <= NOISE.max() / eps**2
    ratio_q = np.quantile(noisy, 0.75, axis=0) / bound  # (T, n)
    assert ratio_q.max() <= 1.0
    assert ratio_q.max() > 0.5, ratio_q.max()  # measured 0.79
    assert ratio_clean.max() > 0.5, ratio_clean.max()  # measured 0.75


def test_part2_expressions_by_hand(x64):
    rng = np.random.default_rng(4)
    ZS = oracle.grid(4)
    agg = np.array([0, 5, 10, 15])
    p = lidgpr.make_params(ZS, agg, gp.kernels.RBF(VARIANCE, ELL), NOISE)
    nn_d2 = rng.uniform(0, 2, (N, 16))
    nearest = rng.integers(-1, 4, (N, 16))
    nearest[0] = -1
    v = rng.uniform(0, 0.2, (N, 16))
    lb = np.asarray(_thm333_part2_lb(jnp.asarray(nn_d2), jnp.asarray(nearest), p))
    px = np.asarray(_thm338_part2_proxy(jnp.asarray(v), jnp.asarray(nearest), p))
    kap = lambda d2: VARIANCE * np.exp(-d2 / (2 * ELL**2))  # noqa: E731
    phi = VARIANCE + NOISE
    phi_max = VARIANCE + NOISE.max()
    beta_psi = np.mean(1 / phi) - 1 / phi
    s2h = 1 / np.mean(1 / NOISE)
    c = VARIANCE / (VARIANCE + s2h)
    psi = VARIANCE / phi
    f2 = VARIANCE * NOISE / phi
    for i in range(N):
        for s in range(16):
            m = nearest[i, s]
            if m < 0:
                assert lb[i, s] == 0.0 and px[i, s] == 0.0
                continue
            za = agg[m]
            k_sa = kap(np.sum((ZS[s] - ZS[za]) ** 2))
            mean_j = np.mean([kap(nn_d2[j, za]) ** 2 for j in range(N)])
            br = phi[i] * mean_j - phi_max * kap(nn_d2[i, za]) ** 2
            want = k_sa**2 * NOISE[i] ** 4 / (phi[i] ** 3 * phi_max) * br * beta_psi[i]
            np.testing.assert_allclose(lb[i, s], want, rtol=1e-12, atol=1e-300)
            q1 = (psi[i] - 1) * (c - psi[i]) * k_sa
            q2 = (c - psi[i]) ** 2 * VARIANCE + f2[i] * (c * VARIANCE - psi[i])
            np.testing.assert_allclose(px[i, s], v[i, s] * (2 * q1 + v[i, s] * q2), rtol=1e-12)
