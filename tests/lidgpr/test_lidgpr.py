"""Algorithm 1 end to end: U18 (jit/scan/vmap run = NumPy oracle), U3, U4, U8, U10, U9 on runs,
f32 positivity, shard_map path, and input validation."""

import functools
import importlib.util
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax import distributed, gp, lidgpr
from safejax.lidgpr import bounds

_SPEC = importlib.util.spec_from_file_location(
    "lidgpr_oracle", pathlib.Path(__file__).with_name("oracle.py")
)
oracle = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(oracle)

T, N = 12, 4
ZS = oracle.grid(8)  # S = 64
AGG = np.arange(64).reshape(8, 8)[::2, ::2].ravel()  # M = 16
Z_TRAJ = oracle.spiral(T)
W_SEQ = oracle.alternating(T)
VARIANCE, ELL = 3.0, 0.5
FIELDS = ("mu_local", "var_local", "mu_hat", "var_hat", "var_ave", "mu", "var")


def _draws(num, seed=0):
    rng = np.random.default_rng(seed)
    noise = rng.uniform(0.01, 0.25, (num, N))
    noise[0] = [0.02, 0.2, 0.1, 0.05]
    eta = oracle.signal(Z_TRAJ)
    Y = eta[None] + rng.normal(size=(num, T, N)) * np.sqrt(noise)[:, None, :]
    return noise, Y


def _params(noise, dtype=jnp.float64):
    return lidgpr.make_params(jnp.asarray(ZS, dtype), AGG, gp.kernels.RBF(VARIANCE, ELL), noise)


@functools.cache
def _vmapped_runs(cfg):
    noise, Y = _draws(3 if cfg == lidgpr.LiDGPRConfig() else 1)

    def one(nv, y):
        return lidgpr.run(p._replace(noise_var=nv), Z_TRAJ, y, W_SEQ, cfg)[1]

    with jax.enable_x64(True):
        p = _params(noise[0])
        out = jax.jit(jax.vmap(one))(jnp.asarray(noise), jnp.asarray(Y))
        out = jax.tree_util.tree_map(np.asarray, out)
    return noise, Y, out


CFGS = [
    (lidgpr.LiDGPRConfig(), {}),
    (lidgpr.LiDGPRConfig(fusion_weight="unit", fodac_delay=1), {"weight": "unit", "delay": 1}),
    (
        lidgpr.LiDGPRConfig(fusion_weight="gated_unit", local="full", capacity=T),
        {"weight": "gated_unit", "local": "full"},
    ),
]


@pytest.mark.parametrize("cfg,kw", CFGS, ids=["theory-d0", "unit-d1", "gated-full"])
def test_u18_run_equals_oracle(cfg, kw):
    """All outputs at all t equal the oracle to 1e-10.

    The qualification test of Alg. 4 line 2 is discontinuous: where a variance gap
    ``var - var_hat`` or ``var - var_ave`` is within 4e-15 of the rounding margin (far from all data
    every agent has ``var ~ sigma_f^2``), the two implementations may legitimately round to
    different sides. The fused outputs of such (t, agent) pairs are skipped -- fusion never feeds
    back into the state -- and they must be rare.
    """
    noise, Y, out = _vmapped_runs(cfg)
    tol = 16 * np.finfo(float).eps * VARIANCE
    n_border = 0
    for r in range(noise.shape[0]):
        ref = oracle.lidgpr(ZS, AGG, Z_TRAJ, Y[r], W_SEQ, noise[r], VARIANCE, ELL, **kw)
        want = {key: np.stack([step[key] for step in ref]) for key in ref[0]}
        va = want["var_local"][:, :, AGG] - tol
        gap = np.minimum(np.abs(va - want["var_hat"]), np.abs(va - want["var_ave"]))
        ok = ~np.any(gap < 4e-15, axis=-1)  # (T, n)
        n_border += int(np.sum(~ok))
        for key in FIELDS[:5]:
            np.testing.assert_allclose(getattr(out, key)[r], want[key], atol=1e-10, rtol=1e-10)
        for key in ("mu", "var"):
            np.testing.assert_allclose(
                getattr(out, key)[r][ok], want[key][ok], atol=1e-10, rtol=1e-10
            )
        for key in ("qualified", "nearest"):
            np.testing.assert_array_equal(getattr(out, key)[r][ok], want[key][ok])
    assert n_border <= 0.1 * noise.shape[0] * T * N
    # the fusion really acted somewhere
    assert np.any(out.var < out.var_local - 1e-6)


@pytest.mark.parametrize("cfg", [c for c, _ in CFGS], ids=["theory-d0", "unit-d1", "gated-full"])
def test_fused_variance_pareto_on_runs(cfg):
    """U9 on runs: 0 < var~ <= var for every agent, point and time, for all three weights
    (up to rounding: where the fusion leaves an agent alone both are one expression apart)."""
    _, _, out = _vmapped_runs(cfg)
    assert np.all(out.var > 0)
    assert np.all(out.var <= out.var_local * (1 + 1e-13))


def test_u10_least_noisy_agent_unchanged_and_u4_u8():
    noise, _, out = _vmapped_runs(lidgpr.LiDGPRConfig())
    for r in range(noise.shape[0]):
        k = lidgpr.constants(jnp.asarray(noise[r]), VARIANCE)
        for i in range(N):
            if float(k.c) <= float(k.psi[i]):  # includes the least-noisy agent
                np.testing.assert_allclose(out.mu[r, :, i], out.mu_local[r, :, i], rtol=1e-13)
                np.testing.assert_allclose(out.var[r, :, i], out.var_local[r, :, i], rtol=1e-13)
        i_min = int(np.argmin(noise[r]))
        np.testing.assert_allclose(out.var[r, :, i_min], out.var_local[r, :, i_min], rtol=1e-13)
        # U4: NN variance non-increasing in t, hence r_xi non-decreasing
        assert np.all(np.diff(out.var_local[r], axis=0) <= 0)
        # U8 (Claim 3.4.3.3): 1/sigma_f^2 <= xi <= n / f2(s_min^2) for t >= 1
        xi = 1.0 / out.var_hat[r]
        f2min = VARIANCE * noise[r].min() / (VARIANCE + noise[r].min())
        assert np.all(xi >= 1.0 / VARIANCE - 1e-12)
        assert np.all(xi <= N / f2min + 1e-9)


def test_u3_thm333_part1_on_run():
    noise, _, out = _vmapped_runs(lidgpr.LiDGPRConfig())
    fine = np.stack(np.meshgrid(*[np.linspace(-0.5, 4.5, 41)] * 2), -1).reshape(-1, 2)
    G = np.concatenate([fine, ZS])
    for r in range(noise.shape[0]):
        for t in range(T):
            Zt = Z_TRAJ[: t + 1]  # (t+1, n, 2)
            d_hat = np.sqrt(((G[:, None, None, :] - Zt[None]) ** 2).sum(-1).min(1).max(0))
            kernel = gp.kernels.RBF(VARIANCE, ELL)
            lo, hi = bounds.thm333_part1(jnp.asarray(noise[r]), kernel, jnp.asarray(d_hat))
            v = out.var_local[r, t]  # (n, S)
            assert np.all(v >= np.asarray(lo)[:, None] - 1e-12)
            assert np.all(v <= np.asarray(hi)[:, None] + 1e-12)


def test_f32_positivity_and_agreement():
    noise, Y = _draws(1, seed=5)
    p32 = _params(noise[0], jnp.float32)
    for w in ("theory", "unit"):  # (all three weights: test_fgpr's float32 test)
        cfg = lidgpr.LiDGPRConfig(fusion_weight=w)
        _, out = lidgpr.run(p32, Z_TRAJ.astype(np.float32), Y[0].astype(np.float32), W_SEQ, cfg)
        assert out.var.dtype == jnp.float32
        assert bool(jnp.all(out.var > 0)) and bool(jnp.all(out.var <= out.var_local * (1 + 1e-6)))
        assert bool(jnp.all(jnp.isfinite(out.mu)))
    # The continuous outputs agree with the float64 oracle. (The fused outputs are discontinuous
    # where a qualification gap is below float32 resolution, so they are not compared.)
    ref = oracle.lidgpr(ZS, AGG, Z_TRAJ, Y[0], W_SEQ, noise[0], VARIANCE, ELL, weight="unit")
    for key in FIELDS[:5]:
        want = np.stack([s[key] for s in ref])
        np.testing.assert_allclose(getattr(out, key), want, atol=5e-4, rtol=5e-4)


def test_step_equals_run_readout_and_variance_vmap(x64):
    noise, Y = _draws(1, seed=7)
    p = _params(noise[0])
    cfg = lidgpr.LiDGPRConfig(fusion_weight="unit")
    state = lidgpr.init(p, N, cfg)
    for t in range(3):
        state, out = lidgpr.step(state, Z_TRAJ[t], Y[0, t], W_SEQ[t], p, cfg)
    assert int(state.t) == 3
    eta = jnp.asarray(oracle.signal(ZS))
    variances = jnp.array([VARIANCE, 1.1])

    def one(variance):
        q = p._replace(kernel=p.kernel.replace(variance=variance))
        return lidgpr.run(q, Z_TRAJ[:3], Y[0, :3], W_SEQ[:3], cfg, _metrics, readout_args=eta)[1]

    var_m, err_m = jax.vmap(one)(variances)  # (2, 3, n) each
    np.testing.assert_allclose(var_m[0, -1], out.var.mean(axis=1), rtol=1e-12)
    np.testing.assert_allclose(err_m[0, -1], ((out.mu - eta) ** 2).mean(axis=1), rtol=1e-12)
    ref = oracle.lidgpr(ZS, AGG, Z_TRAJ[:3], Y[0, :3], W_SEQ[:3], noise[0], 1.1, ELL, weight="unit")
    np.testing.assert_allclose(var_m[1], [s["var"].mean(axis=1) for s in ref], rtol=1e-10)


def _metrics(out, eta):
    return out.var.mean(axis=1), ((out.mu - eta) ** 2).mean(axis=1)


def test_shard_map_path_equals_plain(x64):
    """The agent axis as a shard_map axis (all local devices): same outputs as the plain run."""
    noise, Y = _draws(1, seed=8)
    p = _params(noise[0])
    cfg = lidgpr.LiDGPRConfig(fusion_weight="unit")
    mesh = distributed.mesh(("agents",))

    def local(params, noise_var, Z, Yv, W, *, axis_name):
        params = params._replace(noise_var=noise_var)
        return lidgpr.run(params, Z, Yv, W, cfg, readout=_mu_var, axis_name=axis_name)[1]

    f = distributed.shard_agents(local, mesh, in_axes=(None, 0, 1, 1, 1), out_axes=1)
    got = jax.jit(f)(p, p.noise_var, jnp.asarray(Z_TRAJ), jnp.asarray(Y[0]), jnp.asarray(W_SEQ))
    want = lidgpr.run(p, Z_TRAJ, Y[0], W_SEQ, cfg, readout=_mu_var)[1]
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def _mu_var(out):
    return jnp.stack([out.mu, out.var], axis=-1)


def test_bad_input(x64):
    noise = np.array([0.02, 0.2, 0.1, 0.05])
    p = _params(noise)
    Y = np.zeros((T, N))
    with pytest.raises(ValueError, match="ZS"):
        lidgpr.make_params(np.zeros((5, 3)), [0], gp.kernels.RBF(VARIANCE, ELL), noise)
    with pytest.raises(ValueError, match="ZS"):
        lidgpr.make_params(np.full((5, 2), np.nan), [0], gp.kernels.RBF(VARIANCE, ELL), noise)
    with pytest.raises(ValueError, match="agg_idx"):
        lidgpr.make_params(ZS, [0, 64], gp.kernels.RBF(VARIANCE, ELL), noise)
    with pytest.raises(ValueError, match="agg_idx"):
        lidgpr.make_params(ZS[:3], [0, 1, 2, 0], gp.kernels.RBF(VARIANCE, ELL), noise)
    with pytest.raises(ValueError, match="agg_idx"):
        lidgpr.make_params(ZS, [1, 1], gp.kernels.RBF(VARIANCE, ELL), noise)
    with pytest.raises(ValueError, match="agg_idx"):
        lidgpr.make_params(ZS, [0.5], gp.kernels.RBF(VARIANCE, ELL), noise)
    with pytest.raises(ValueError, match="variance"):
        lidgpr.make_params(ZS, AGG, gp.kernels.RBF(0.0, ELL), noise)
    with pytest.raises(ValueError, match="lengthscale"):
        lidgpr.make_params(ZS, AGG, gp.kernels.RBF(VARIANCE, -1.0), noise)
    with pytest.raises(ValueError, match="kernel: expected a gp.kernels.Stationary"):
        lidgpr.make_params(ZS, AGG, gp.kernels.RBF(VARIANCE, ELL) + 0.1, noise)
    with pytest.raises(ValueError, match="kernel: expected a scalar lengthscale"):
        lidgpr.make_params(ZS, AGG, gp.kernels.RBF(VARIANCE, np.array([ELL, ELL])), noise)
    with pytest.raises(ValueError, match="kernel"):
        lidgpr.make_params(ZS, AGG, VARIANCE, noise)
    with pytest.raises(ValueError, match="noise_var"):
        lidgpr.make_params(ZS, AGG, gp.kernels.RBF(VARIANCE, ELL), [0.1, 0.0, 0.1, 0.1])
    with pytest.raises(ValueError, match="Z_traj"):
        lidgpr.run(p, Z_TRAJ[:, :, :1], Y, W_SEQ)
    with pytest.raises(ValueError, match="Z_traj"):
        lidgpr.run(p, Z_TRAJ[:-1], Y, W_SEQ)
    with pytest.raises(ValueError, match="Y"):
        lidgpr.run(p, Z_TRAJ, np.full((T, N), np.inf), W_SEQ)
    with pytest.raises(ValueError, match="Y"):
        lidgpr.run(p, Z_TRAJ[:, :3], Y[:, :3], W_SEQ[:, :3, :3])
    with pytest.raises(ValueError, match="W_seq"):
        lidgpr.run(p, Z_TRAJ, Y, W_SEQ[:-1])
    bad = W_SEQ.copy()
    bad[3, 0, 0] += 0.1
    with pytest.raises(ValueError, match="W_seq.*doubly stochastic"):
        lidgpr.run(p, Z_TRAJ, Y, bad)
    state = lidgpr.init(p, N)
    with pytest.raises(ValueError, match="W"):
        lidgpr.step(state, Z_TRAJ[0], Y[0], bad[3], p)
    with pytest.raises(ValueError, match="y_t"):
        lidgpr.step(state, Z_TRAJ[0], Y[0, :3], W_SEQ[0], p)
    with pytest.raises(ValueError, match="cfg"):
        lidgpr.run(p, Z_TRAJ, Y, W_SEQ, lidgpr.LiDGPRConfig(local="full", capacity=T - 1))
    with pytest.raises(ValueError, match="fusion_weight"):
        lidgpr.LiDGPRConfig(fusion_weight="c_sigma_f2")
    with pytest.raises(ValueError, match="fodac_delay"):
        lidgpr.LiDGPRConfig(fodac_delay=2)
    with pytest.raises(ValueError, match="local"):
        lidgpr.LiDGPRConfig(local="knn")
    with pytest.raises(ValueError, match="capacity"):
        lidgpr.LiDGPRConfig(local="full")
    with pytest.raises(ValueError, match="params"):
        lidgpr.init((ZS, AGG), N)
