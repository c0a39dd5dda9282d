"""Sharding of agents and Monte Carlo seeds over (forced) CPU devices.

The device count is fixed when jax starts, so the multi-device checks run in a subprocess
(this file run as a script with ``XLA_FLAGS=--xla_force_host_platform_device_count=N``); it
prints the measured differences as JSON and the tests assert on them.
"""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax import distributed
from safejax.consensus import fodac, graphs, max_consensus

N_AGENTS, T, M, N_SEEDS = 8, 12, 3, 16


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


def _worker() -> dict:
    """The multi-device checks (run in the subprocess)."""
    ndev = jax.device_count()
    out = {"devices": ndev}
    with jax.enable_x64(True):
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
    return out


def _run_worker(ndev: int) -> dict:
    env = dict(os.environ)
    env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={ndev}"
    env["JAX_PLATFORMS"] = "cpu"
    proc = subprocess.run(
        [sys.executable, __file__], env=env, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("ndev", [8, 4])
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


def test_single_device_mesh_matches_plain(x64):
    """On the local device(s) the wrapped FODAC run equals the plain one exactly."""
    W_seq = jnp.asarray(_graph_sequence())
    R = jnp.asarray(_signals(3))
    m = distributed.mesh(("agents",), devices=jax.devices()[:1])
    got = jax.jit(distributed.shard_agents(_fodac_run, m, in_axes=(1, 1), out_axes=1))(R, W_seq)
    np.testing.assert_allclose(got, _fodac_run(R, W_seq), rtol=0, atol=1e-12)


if __name__ == "__main__":
    print(json.dumps(_worker()))
