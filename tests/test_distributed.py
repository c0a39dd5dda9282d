"""Sharding of agents and Monte Carlo seeds over (forced) CPU devices.

The device count is fixed when jax starts, so the multi-device checks run in a subprocess
(this file run as a script with ``XLA_FLAGS=--xla_force_host_platform_device_count=N``); it
prints the measured differences as JSON and the tests assert on them.
"""

import functools
import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax import distributed, gp, lidgpr
from safejax.consensus import fodac, graphs, max_consensus
from safejax.lidgpr import scenarios

N_AGENTS, T, M, N_SEEDS = 8, 12, 3, 16
LI_FIELDS = lidgpr.StepOutput._fields
LI_CASES = {  # name -> config
    "theory": lidgpr.LiDGPRConfig(fusion_weight="theory"),
    "unit": lidgpr.LiDGPRConfig(fusion_weight="unit"),
    "gated_unit": lidgpr.LiDGPRConfig(fusion_weight="gated_unit"),
    "gated_unit_full_delay1": lidgpr.LiDGPRConfig(
        fusion_weight="gated_unit", fodac_delay=1, local="full", capacity=T
    ),
}
# Cases per device count (the three fusion weights over both runs; kept short for the run time).
LI_CASES_BY_NDEV = {8: ("theory", "unit"), 4: ("gated_unit_full_delay1",)}
N_MC = 8


def _graph_sequence():
    """A 3-periodic time-varying doubly stochastic sequence on 8 agents, ``(3, 8, 8)`` NumPy.

    Rings with different self weights over three different agent orders.
    """
    mats = []
    for order, self_weight in [
        (range(N_AGENTS), 0.5),
        ([3, 0, 6, 1, 7, 2, 5, 4], 0.3),
        ([0, 2, 4, 6, 1, 3, 5, 7], 0.6),
    ]:
        perm = np.eye(N_AGENTS)[list(order)]
        mats.append(perm.T @ np.asarray(graphs.ring(N_AGENTS, self_weight), np.float64) @ perm)
    return np.stack(mats)


def _signals(seed):
    """``(T + 1, n, M)`` random-walk reference signals (NumPy)."""
    return np.cumsum(np.random.default_rng(seed).normal(size=(T + 1, N_AGENTS, M)), axis=0)


def _fodac_run(R, W_seq, *, axis_name=None):
    """FODAC over ``t = 1..T``; the step at ``t`` mixes with ``A(t-1)``. Returns ``(T+1, n, M)``."""
    state = fodac.init(R[0])

    def body(state, t):
        state = fodac.update(state, R[t], graphs.weights_at(W_seq, t - 1), axis_name=axis_name)
        return state, state.estimate

    _, xs = jax.lax.scan(body, state, jnp.arange(1, T + 1))
    return jnp.concatenate([R[:1], xs], axis=0)


def _agent_checks(R, W_seq, x0, *, axis_name=None):
    """FODAC trajectory, one mixing round ``A(2) R(T)`` and 4 rounds of max-consensus."""
    W_rows = graphs.weights_at(W_seq, 2)
    return (
        _fodac_run(R, W_seq, axis_name=axis_name),
        fodac.mix(W_rows, R[-1], axis_name),
        max_consensus(x0, W_seq, 4, axis_name=axis_name),
    )


def _mc_run(seed, W_seq):
    """One Monte Carlo run: error of the final FODAC estimates w.r.t. the network average."""
    R = jnp.cumsum(jax.random.normal(jax.random.key(seed), (T + 1, N_AGENTS, M)), axis=0)
    return _fodac_run(R, W_seq)[-1] - R[-1].mean(axis=0)


def _maxdiff(a, b) -> float:
    return float(np.abs(np.asarray(a) - np.asarray(b)).max())


def _li_graphs():
    """``(T, 8, 8)`` alternating Metropolis-Hastings weights of a ring and of a chorded path."""
    ring = np.roll(np.eye(N_AGENTS), 1, axis=1)
    ring = ring + ring.T
    path = np.zeros((N_AGENTS, N_AGENTS))
    for i, j in [(0, 4), (4, 1), (1, 5), (5, 2), (2, 6), (6, 3), (3, 7), (0, 7), (2, 5)]:
        path[i, j] = path[j, i] = 1.0
    a = np.asarray(graphs.metropolis_hastings(ring, jnp.float64))
    b = np.asarray(graphs.metropolis_hastings(path, jnp.float64))
    return np.stack([a if k % 2 == 0 else b for k in range(T)])


def _li_problem():
    """10 x 10 grid Z*, Z_agg every other point, 8 random-walk agents, random noise variances.

    Returns ``(params, Z_traj (T, n, 2), Y (T, n), signal, W_seq (T, n, n))``.
    """
    rng = np.random.default_rng(5)
    noise_var = rng.uniform(0.05, 0.6, N_AGENTS)
    ZS = scenarios.grid(10, dtype=jnp.float64)
    params = lidgpr.make_params(
        ZS, scenarios.subgrid_indices(10), gp.kernels.RBF(1.0, 1.0), noise_var
    )
    Z0 = rng.uniform(1.0, 10.0, (1, N_AGENTS, 2))
    Z_traj = np.clip(Z0 + np.cumsum(rng.normal(0.0, 0.8, (T, N_AGENTS, 2)), axis=0), 1.0, 10.0)
    # A Sec. 3.5 sine signal with mean square 0.25 over Z* (drawn in NumPy: no extra compiles).
    alpha, w = 0.1 * rng.normal(size=10), rng.normal(size=(10, 2))
    raw = np.sin(np.asarray(ZS) @ w.T) @ alpha
    signal = scenarios.SineSignal(
        jnp.asarray(alpha), jnp.asarray(w), jnp.asarray(np.sqrt(0.25 / np.mean(raw**2)))
    )
    Y = np.sin(Z_traj @ w.T) @ alpha * float(signal.beta)
    Y = Y + rng.normal(size=Y.shape) * np.sqrt(noise_var)
    return params, jnp.asarray(Z_traj), jnp.asarray(Y), signal, jnp.asarray(_li_graphs())


def _li_errors(out, eta):
    """Readout: per-agent mean squared error of the fused mean over Z*, ``(n,)``."""
    return jnp.mean((out.mu - eta) ** 2, axis=-1)


def _li_mc_run(key, params, Z_traj, signal, W_seq):
    """One Monte Carlo run: fresh noise, LiDGPR, per-step per-agent errors ``(T, n)``."""
    Y = scenarios.observations(key, signal, Z_traj, params.noise_var)
    cfg = LI_CASES["theory"]
    _, err = lidgpr.run(params, Z_traj, Y, W_seq, cfg, _li_errors, readout_args=signal(params.ZS))
    return err


def _lidgpr_checks() -> dict:
    """Sharded LiDGPR (agents over devices) and LiDGPR Monte Carlo (seeds over devices)."""
    ndev = jax.device_count()
    out = {}
    params, Z_traj, Y, signal, W_seq = _li_problem()
    m = distributed.mesh(("agents",))
    cases = LI_CASES_BY_NDEV.get(ndev, tuple(LI_CASES))
    for name in cases:
        cfg = LI_CASES[name]
        with jax.default_device(jax.devices()[0]):
            ref_final, ref = lidgpr.run(params, Z_traj, Y, W_seq, cfg)
        got_final, got = lidgpr.run_sharded(params, Z_traj, Y, W_seq, cfg, m)
        res = {}
        for field in LI_FIELDS:
            a, b = np.asarray(getattr(got, field)), np.asarray(getattr(ref, field))
            if a.dtype.kind == "f":
                res[field] = _maxdiff(a, b)
            else:
                res[field] = (
                    int(np.sum(a != b)) + (a.shape != b.shape) + 10**6 * (a.dtype != b.dtype)
                )
        res["state_rel_diff"] = max(  # relative: the states hold precisions 1/var
            _maxdiff(x, y) / max(float(np.abs(np.asarray(y)).max()), 1.0)
            for x, y in zip(jax.tree.leaves(got_final), jax.tree.leaves(ref_final), strict=True)
        )
        res["t_final"] = int(got_final.t)
        # Spread: every field lives on every device, each holding n / ndev agents (axis 1).
        res["devices"] = min(len(getattr(got, f).sharding.device_set) for f in LI_FIELDS)
        res["local_agents"] = sorted(
            {getattr(got, f).sharding.shard_shape(getattr(got, f).shape)[1] for f in LI_FIELDS}
        )
        # The compared outputs are not degenerate.
        q = np.asarray(ref.qualified)
        res["qualified_frac"] = float(q.mean())
        res["fused_frac"] = float((np.asarray(ref.nearest) >= 0).mean())
        res["w_range"] = [float(np.min(ref.w)), float(np.max(ref.w))]
        res["mu_fused_change"] = _maxdiff(ref.mu, ref.mu_local)
        if name == cases[0]:  # a readout with traced arguments, sharded the same way
            eta = signal(params.ZS)
            _, err = lidgpr.run_sharded(params, Z_traj, Y, W_seq, cfg, m, _li_errors, eta)
            res["readout_diff"] = _maxdiff(err, ((np.asarray(ref.mu) - eta) ** 2).mean(-1))
            res["readout_devices"] = len(err.sharding.device_set)
        out[name] = res

    # 6 agents do not split over 4 or 8 devices: a clear error naming the noise variances' axis.
    W6 = jnp.broadcast_to(graphs.ring(6, 0.5, jnp.float64), (T, 6, 6))
    p6 = params._replace(noise_var=params.noise_var[:6])
    try:
        lidgpr.run_sharded(p6, Z_traj[:, :6], Y[:, :6], W6, LI_CASES["theory"], m)
        out["indivisible_error"] = ""
    except ValueError as err:
        out["indivisible_error"] = str(err)

    # Monte Carlo: jit(vmap) over N_MC seeds of a LiDGPR run, the seed axis over the devices.
    keys = jax.random.split(jax.random.key(11), N_MC)
    mc = jax.jit(jax.vmap(_li_mc_run, in_axes=(0, None, None, None, None)))
    with jax.default_device(jax.devices()[0]):
        ref_mc = mc(keys, params, Z_traj, signal, W_seq)
    seeds_mesh = distributed.mesh(("seeds",))
    rep = distributed.replicate((params, Z_traj, signal, W_seq), seeds_mesh)
    got_mc = mc(distributed.shard_seeds(keys, seeds_mesh), *rep)
    out["mc"] = {
        "max_diff": _maxdiff(got_mc, ref_mc),
        "devices": len(got_mc.sharding.device_set),
        "local_seeds": got_mc.sharding.shard_shape(got_mc.shape)[0],
        "ref_devices": len(ref_mc.sharding.device_set),
        "seed_spread": float(np.ptp(np.asarray(ref_mc)[:, -1].mean(-1))),
        "shape": list(got_mc.shape),
        "ndev": ndev,
    }
    return out


def _worker(lidgpr_only: bool = False) -> dict:
    """The multi-device checks (run in the subprocess); ``lidgpr_only``: only ``"lidgpr"``."""
    ndev = jax.device_count()
    out = {"devices": ndev}
    with jax.enable_x64(True):
        if lidgpr_only:
            out["lidgpr"] = _lidgpr_checks()
            return out
        W_seq = jnp.asarray(_graph_sequence())
        R = jnp.asarray(_signals(0))
        m = distributed.mesh(("agents",))

        x0 = jnp.asarray(np.random.default_rng(1).normal(size=(N_AGENTS, 2)))

        # FODAC over a time-varying graph (lax.scan over t), one mixing round and
        # max-consensus, inside shard_map versus plain.
        ref = jax.jit(_agent_checks)(R, W_seq, x0)
        sharded = distributed.shard_agents(_agent_checks, m, in_axes=(1, 1, 0), out_axes=(1, 0, 0))
        got = jax.jit(sharded)(R, W_seq, x0)
        out["fodac_max_diff"] = _maxdiff(got[0], ref[0])
        out["fodac_out_devices"] = len(got[0].sharding.device_set)
        out["fodac_sum_err"] = float(np.abs(np.asarray(got[0]).sum(1) - np.asarray(R).sum(1)).max())
        out["mix_max_diff"] = _maxdiff(got[1], np.asarray(W_seq[1]) @ np.asarray(R[-1]))
        out["max_consensus_diff"] = _maxdiff(got[2], ref[2])
        try:  # 6 agents do not split over 4 or 8 devices: clear error before tracing
            sharded(R[:, :6], W_seq[:, :6, :6], x0[:6])
            out["indivisible_error"] = ""
        except ValueError as err:
            out["indivisible_error"] = str(err)
        out["max_consensus_err"] = _maxdiff(got[2], np.broadcast_to(np.asarray(x0).max(0), (8, 2)))

        # Monte Carlo seeds over devices: jit(vmap(run)) on a sharded seed axis.
        seeds_mesh = distributed.mesh(("seeds",))
        seeds = np.arange(N_SEEDS, dtype=np.uint32)
        run = jax.jit(jax.vmap(_mc_run, in_axes=(0, None)))
        ref_mc = run(jax.device_put(seeds, jax.devices()[0]), W_seq)
        got_mc = run(
            distributed.shard_seeds(seeds, seeds_mesh), distributed.replicate(W_seq, seeds_mesh)
        )
        out["mc_max_diff"] = _maxdiff(got_mc, ref_mc)
        out["mc_out_devices"] = len(got_mc.sharding.device_set)
        out["mc_scale"] = float(np.abs(np.asarray(ref_mc)).max())
        out["lidgpr"] = _lidgpr_checks()
    return out


# Device counts whose tests read only the LiDGPR checks (test_sharded_equals_unsharded: 8 only).
LIDGPR_ONLY = (4,)


@functools.cache
def _run_worker(ndev: int) -> dict:
    """Run the checks in a subprocess with ``ndev`` CPU devices (once per count per session)."""
    env = dict(os.environ)
    flags = env.get("XLA_FLAGS", "")  # keeps the suite's flags (conftest)
    env["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={ndev}"
    env["JAX_PLATFORMS"] = "cpu"
    proc = subprocess.run(
        [sys.executable, __file__, *(["lidgpr"] if ndev in LIDGPR_ONLY else [])],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("ndev", [8])
def test_sharded_equals_unsharded(ndev):
    res = _run_worker(ndev)
    assert res["devices"] == ndev
    # Agents over devices: same FODAC trajectory, output spread over every device.
    assert res["fodac_max_diff"] <= 1e-12
    assert res["fodac_out_devices"] == ndev
    assert res["fodac_sum_err"] <= 1e-10  # invariant sum_i x_i(t) = sum_i r_i(t)
    assert res["mix_max_diff"] <= 1e-12
    assert res["max_consensus_diff"] == 0.0
    assert res["max_consensus_err"] == 0.0  # the 8-ring rounds reach everyone in 4 steps
    assert res["indivisible_error"].startswith("args[0]: expected axis 1 divisible by the")
    # Monte Carlo seeds over devices.
    assert res["mc_out_devices"] == ndev
    assert res["mc_max_diff"] <= 1e-12
    assert res["mc_scale"] > 1e-3  # the compared numbers are not trivially zero


@pytest.mark.parametrize("ndev", [8, 4])
def test_lidgpr_sharded_equals_unsharded(ndev):
    """LiDGPR with the agents over ``ndev`` devices equals the one-device run, step by step."""
    res = _run_worker(ndev)["lidgpr"]
    cases = LI_CASES_BY_NDEV[ndev]
    assert set(res) == {*cases, "mc", "indivisible_error"}
    assert res["indivisible_error"].startswith("args[0]: expected axis 0 divisible by the")
    for name in cases:
        r = res[name]
        for field in LI_FIELDS:
            tol = 1e-12 if field not in ("qualified", "nearest") else 0
            assert r[field] <= tol, (name, field, r[field])
        assert r["state_rel_diff"] <= 1e-12, name
        assert r["t_final"] == T
        assert r["devices"] == ndev
        assert r["local_agents"] == [N_AGENTS // ndev]
        # Non-degenerate comparison: some points qualify and get fused, the fusion acts.
        assert 0.0 < r["qualified_frac"] < 1.0, name
        assert r["fused_frac"] > 0.1, name
        assert r["mu_fused_change"] > 1e-3, name
    assert res[cases[0]]["readout_diff"] <= 1e-12
    assert res[cases[0]]["readout_devices"] == ndev
    # The weights act as designed (noise variances spread on both sides of s_h^2).
    if ndev == 4:
        assert res["gated_unit_full_delay1"]["w_range"] == [0.0, 1.0]
    else:
        assert res["unit"]["w_range"] == [1.0, 1.0]
        lo, hi = res["theory"]["w_range"]
        assert lo == 0.0 and 0.0 < hi < 1.0


@pytest.mark.parametrize("ndev", [8, 4])
def test_lidgpr_monte_carlo_seeds_sharded(ndev):
    """jit(vmap) of a LiDGPR run over 8 seeds sharded over the devices equals the plain run."""
    mc = _run_worker(ndev)["lidgpr"]["mc"]
    assert mc["shape"] == [N_MC, T, N_AGENTS]
    assert mc["devices"] == ndev and mc["local_seeds"] == N_MC // ndev
    assert mc["ref_devices"] == 1
    assert mc["max_diff"] <= 1e-12
    assert mc["seed_spread"] > 1e-4  # the seeds give different runs


def test_bad_arguments():
    m = distributed.mesh(("agents",))
    with pytest.raises(ValueError, match="axis_name"):
        distributed.shard_agents(lambda x, *, axis_name: x, m, axis_name="seeds")
    with pytest.raises(ValueError, match="axis_shapes"):
        distributed.mesh(("seeds", "agents"))
    with pytest.raises(ValueError, match="axis_shapes"):
        distributed.mesh(("seeds",), axis_shapes=(jax.device_count() + 1,))
    with pytest.raises(ValueError, match="in_axes"):
        distributed.shard_agents(lambda x, y, *, axis_name: x, m, in_axes=(0,))(
            jnp.ones(2), jnp.ones(2)
        )
    with pytest.raises(ValueError, match="axis"):
        distributed.agent_spec(-1)
    params = lidgpr.make_params(
        jnp.zeros((2, 2)), jnp.arange(1), gp.kernels.RBF(1.0, 1.0), jnp.ones(2)
    )
    args = (params, jnp.zeros((1, 2, 2)), jnp.zeros((1, 2)))
    with pytest.raises(ValueError, match="mesh"):
        lidgpr.run_sharded(*args, jnp.eye(2)[None], lidgpr.LiDGPRConfig(), "agents")
    with pytest.raises(ValueError, match="W_seq"):  # not doubly stochastic, checked whole
        lidgpr.run_sharded(*args, jnp.ones((1, 2, 2)), lidgpr.LiDGPRConfig(), m)


def test_single_device_mesh_matches_plain(x64):
    """On the local device(s) the wrapped FODAC run equals the plain one exactly."""
    W_seq = jnp.asarray(_graph_sequence())
    R = jnp.asarray(_signals(3))
    m = distributed.mesh(("agents",), devices=jax.devices()[:1])
    got = jax.jit(distributed.shard_agents(_fodac_run, m, in_axes=(1, 1), out_axes=1))(R, W_seq)
    np.testing.assert_allclose(got, _fodac_run(R, W_seq), rtol=0, atol=1e-12)


if __name__ == "__main__":
    print(json.dumps(_worker(lidgpr_only=sys.argv[1:] == ["lidgpr"])))
