"""Steady state on a fully visited grid: U15 (closed forms of spec 3.6) and U16 (Thm 3.3.8
Part II by Monte Carlo over GP draws)."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax import gp, lidgpr
from safejax.lidgpr import bounds

SIDE, VARIANCE, ELL = 8, 2.0, 0.5
NOISE = np.array([0.02, 0.2, 0.1, 0.05])
N, T = 4, SIDE * SIDE + 3
_g = 0.5 * np.arange(SIDE)
ZS = np.stack(np.meshgrid(_g, _g, indexing="ij"), -1).reshape(-1, 2)
AGG = np.arange(SIDE * SIDE).reshape(SIDE, SIDE)[::2, ::2].ravel()
A1 = np.array([[0.5, 0, 0.5, 0], [0, 0.5, 0, 0.5], [0.5, 0, 0.5, 0], [0, 0.5, 0, 0.5]])
A2 = np.array(
    [[0.5, 0.25, 0, 0.25], [0.25, 0.5, 0.25, 0], [0, 0.25, 0.5, 0.25], [0.25, 0, 0.25, 0.5]]
)
W_SEQ = np.stack([A1 if k % 2 else A2 for k in range(T)])


def _visits(seed=0):
    """Each agent visits every grid point once (random order), then revisits 3 (ignored)."""
    rng = np.random.default_rng(seed)
    perms = np.stack([rng.permutation(SIDE * SIDE) for _ in range(N)], axis=1)  # (64, n)
    return np.concatenate([perms, perms[:3]])  # (T, n)


IDX = _visits()
Z_TRAJ = ZS[IDX]  # (T, n, 2)


def _u_and_same(nearest):
    a = AGG[np.maximum(nearest, 0)]  # (n, S) grid index of z_a
    u = np.exp(-np.sum((ZS[None] - ZS[a]) ** 2, -1) / (2 * ELL**2))
    return u, a == np.arange(SIDE * SIDE)[None]


@pytest.mark.parametrize("weight", ["theory", "unit"])
def test_u15_closed_form(x64, weight):
    rng = np.random.default_rng(1)
    eta = rng.normal(size=SIDE * SIDE)
    Y = eta[IDX] + rng.normal(size=(T, N)) * np.sqrt(NOISE)
    p = lidgpr.make_params(ZS, AGG, gp.kernels.RBF(VARIANCE, ELL), NOISE)
    _, out = lidgpr.run(p, Z_TRAJ, Y, W_SEQ, lidgpr.LiDGPRConfig(fusion_weight=weight))
    last = jax.tree_util.tree_map(lambda x: np.asarray(x[-1]), out)
    u, same = _u_and_same(last.nearest)
    ss = bounds.steady_state(jnp.asarray(NOISE), VARIANCE, jnp.asarray(u), same, weight)
    np.testing.assert_allclose(
        last.var_local, np.broadcast_to(ss.var_local[:, None], (N, 64)), rtol=1e-12
    )
    np.testing.assert_allclose(last.var_hat, float(ss.var_hat), rtol=1e-10)
    np.testing.assert_allclose(last.var_ave, float(ss.var_ave), rtol=1e-10)
    qual = np.asarray(ss.qualified)
    assert 0 < qual.sum() < N  # both cases occur
    for i in range(N):
        assert np.all(last.qualified[i]) if qual[i] else not np.any(last.qualified[i])
    # with all of Z_agg qualified, z_a is the nearest aggregation point (first index among ties)
    d2 = ((ZS[:, None] - ZS[AGG][None]) ** 2).sum(-1)
    for i in np.flatnonzero(qual):
        np.testing.assert_array_equal(last.nearest[i], np.argmin(d2, axis=1))
    np.testing.assert_allclose(last.var, ss.var, rtol=1e-10, atol=1e-12)
    # mean at the visited points: mu = psi_i y_i(z)
    psi = VARIANCE / (VARIANCE + NOISE)
    y_at = np.zeros((N, 64))
    for i in range(N):
        y_at[i, IDX[:64, i]] = Y[:64, i]
    np.testing.assert_allclose(last.mu_local, psi[:, None] * y_at, rtol=1e-12, atol=1e-12)


def _none(out):
    return None


@functools.partial(jax.jit, static_argnames="cfg")
def _final(p, eta, e, cfg):
    """Run T steps for one GP draw; return the last step's (mu~, mu)."""
    Y = eta[IDX] + e[IDX, np.arange(N)[None]]
    state, _ = lidgpr.run(p, Z_TRAJ[:-1], Y[:-1], W_SEQ[:-1], cfg, readout=_none)
    _, out = lidgpr.step(state, Z_TRAJ[-1], Y[-1], W_SEQ[-1], p, cfg)
    return out.mu, out.mu_local


@pytest.mark.parametrize("weight", ["theory", "unit"])
def test_u16_thm338_part2_monte_carlo(x64, weight):
    """Empirical E[(mu~ - eta)^2 - (mu - eta)^2] = Delta E of spec 3.6 within 4 standard errors.

    Theory weight: Delta E < 0 for the qualified agents (Thm 3.3.8 II), exactly 0 for the others.
    Unit weight (author code): the same closed form holds but Delta E > 0 occurs away from Z_agg.
    """
    draws = 2000
    key_eta, key_e = jax.random.split(jax.random.PRNGKey(0))
    d2 = ((ZS[:, None] - ZS[None]) ** 2).sum(-1)
    K = VARIANCE * np.exp(-d2 / (2 * ELL**2)) + 1e-10 * np.eye(64)
    L = jnp.asarray(np.linalg.cholesky(K))
    eta = jax.random.normal(key_eta, (draws, 64)) @ L.T
    e = jax.random.normal(key_e, (draws, 64, N)) * jnp.sqrt(jnp.asarray(NOISE))
    p = lidgpr.make_params(ZS, AGG, gp.kernels.RBF(VARIANCE, ELL), NOISE)
    cfg = lidgpr.LiDGPRConfig(fusion_weight=weight)
    mu_f, mu_c = jax.vmap(_final, in_axes=(None, 0, 0, None))(p, eta, e, cfg)
    diff = np.asarray((mu_f - eta[:, None]) ** 2 - (mu_c - eta[:, None]) ** 2)  # (R, n, S)
    mean, se = diff.mean(0), diff.std(0, ddof=1) / np.sqrt(draws)
    d2a = ((ZS[:, None] - ZS[AGG][None]) ** 2).sum(-1)
    nearest = np.broadcast_to(np.argmin(d2a, axis=1), (N, 64))
    u, same = _u_and_same(nearest)
    ss = bounds.steady_state(jnp.asarray(NOISE), VARIANCE, jnp.asarray(u), same, weight)
    de = np.asarray(ss.delta_e)
    qual = np.asarray(ss.qualified)
    for i in range(N):
        if qual[i]:
            assert np.all(np.abs(mean[i] - de[i]) <= 4 * se[i] + 1e-12)
            if weight == "theory":
                assert np.all(de[i] < 0)  # Thm 3.3.8 II: strictly better in expectation
                assert np.mean(mean[i]) < 0
        else:
            np.testing.assert_array_equal(diff[:, i], 0.0)
    if weight == "unit":
        assert np.any(de > 0) and np.any(mean > 4 * se)  # not covered by the theorem
