"""Bounds of Sec. 3.3.5: U3 equality at training points, U17 (Thm 3.3.8 Part I violation
frequency), and the Part II expressions against hand-written NumPy versions."""

import importlib.util
import pathlib

import jax
import jax.numpy as jnp
import numpy as np

from safejax import lidgpr
from safejax.lidgpr import bounds

_SPEC = importlib.util.spec_from_file_location(
    "lidgpr_oracle", pathlib.Path(__file__).with_name("oracle.py")
)
oracle = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(oracle)

T, N, SF2, ELL = 12, 4, 3.0, 0.5
NOISE = np.array([0.02, 0.2, 0.1, 0.05])
Z_TRAJ = oracle.spiral(T)
W_SEQ = oracle.alternating(T)


def test_u3_lower_bound_attained_at_training_points(x64):
    ZS = np.concatenate([oracle.grid(6), Z_TRAJ[:, 0]])  # agent 0's inputs are test points
    p = lidgpr.make_params(ZS, np.arange(9), SF2, ELL, NOISE)
    Y = np.random.default_rng(0).normal(size=(T, N))
    _, out = lidgpr.run(p, Z_TRAJ, Y, W_SEQ)
    lo, _ = bounds.thm333_part1(jnp.asarray(NOISE), SF2, ELL, jnp.zeros(N))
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
    p = lidgpr.make_params(ZS, np.arange(0, 64, 4), SF2, ELL, NOISE)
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
        bounds.thm338_part1(jnp.asarray(NOISE), SF2, ELL, jnp.asarray(disp), eps, ell_eta, norm_eta)
    )  # (T, n)
    viol = np.abs(mu - eta(ZS)[None, None, None]) > bound[None, :, :, None]
    freq = viol.mean(axis=0)  # per (t, agent, point)
    assert freq.max() <= s_max**2 / eps**2  # Chebyshev level 1/4
    # the bound is not vacuous: it shrinks as data accumulate
    assert np.all(bound[-1] < bound[0])


def test_part2_expressions_by_hand(x64):
    rng = np.random.default_rng(4)
    ZS = oracle.grid(4)
    agg = np.array([0, 5, 10, 15])
    p = lidgpr.make_params(ZS, agg, SF2, ELL, NOISE)
    nn_d2 = rng.uniform(0, 2, (N, 16))
    nearest = rng.integers(-1, 4, (N, 16))
    nearest[0] = -1
    v = rng.uniform(0, 0.2, (N, 16))
    lb = np.asarray(bounds.thm333_part2_lb(jnp.asarray(nn_d2), jnp.asarray(nearest), p))
    px = np.asarray(bounds.thm338_part2_proxy(jnp.asarray(v), jnp.asarray(nearest), p))
    kap = lambda d2: SF2 * np.exp(-d2 / (2 * ELL**2))  # noqa: E731
    phi = SF2 + NOISE
    phi_max = SF2 + NOISE.max()
    beta_psi = np.mean(1 / phi) - 1 / phi
    s2h = 1 / np.mean(1 / NOISE)
    c = SF2 / (SF2 + s2h)
    psi = SF2 / phi
    f2 = SF2 * NOISE / phi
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
            q2 = (c - psi[i]) ** 2 * SF2 + f2[i] * (c * SF2 - psi[i])
            np.testing.assert_allclose(px[i, s], v[i, s] * (2 * q1 + v[i, s] * q2), rtol=1e-12)
