"""The NumPy closed-loop peer of bench_dslap equals dslap.loop.run on a small scenario."""

import math

import jax
import numpy as np
import pytest

from benchmarks import numpy_dslap_loop as ref
from safejax import dslap
from safejax.envs import wind, zermelo

PARAMS = zermelo.Params()


def test_numpy_wind_equals_the_field(x64):
    field = wind.sample(jax.random.PRNGKey(3), 0.4)
    x = np.random.default_rng(0).uniform(0, 100, (7, 3, 2))
    np.testing.assert_allclose(
        ref.wind_speed(ref.NumpyWind(field), x), np.asarray(wind.speed(field, x)), atol=1e-12
    )


def test_numpy_closed_loop_equals_the_jax_loop(x64):
    """Two robots crossing at p = 4 for three iterations with the same label noise: the same
    statuses, stop times and paths (every Execute segment start)."""
    P = math.pi / 2
    starts = np.array([[20.0, 80.0, 0.0], [80.0, 75.0, P * 2 - 0.1]])
    goals = np.array([[80.0, 80.0], [20.0, 75.0]])
    field = wind.sample(jax.random.PRNGKey(2), 0.3)
    cfg = dslap.config.Config(p_init=4, p_max=4, k_max=2)
    key = jax.random.PRNGKey(7)
    truth = dslap.knowledge.Truth(jax.tree_util.tree_map(lambda a: a[None], field))
    belief = dslap.knowledge.belief(cfg, PARAMS, truth)
    ours = dslap.loop.run(cfg, PARAMS, starts[None], goals[None], truth, belief, key)

    def noise(k, shape):
        keys = jax.random.split(jax.random.fold_in(key, k), 1)
        return jax.random.normal(keys[0], shape)

    peer = ref.run(cfg, PARAMS, starts, goals, field, cfg.k_max + 1, noise=noise)
    # the peer's own m and beta_1 (NumPy) are the library's (0.7 m/s at r_w = 0.3)
    m_q = float(dslap.knowledge.rate_bound(PARAMS, field, cfg))
    assert peer["m_q"] == pytest.approx(m_q, rel=1e-12) and m_q == pytest.approx(0.7)
    b1 = float(dslap.config.beta_1(cfg, PARAMS, 2.0**-4, m_q))
    np.testing.assert_allclose(peer["beta_1"], [b1, b1], rtol=1e-12)
    assert peer["iterations"] == ours.iterations == 3
    np.testing.assert_array_equal(peer["status"], ours.status[0])
    np.testing.assert_allclose(peer["time"], ours.time[0], atol=1e-9)
    np.testing.assert_allclose(peer["path"], ours.path[0], atol=1e-9)
    moved = np.linalg.norm(peer["path"][-1, -1] - starts[:, :2], axis=1)
    assert np.all(moved > 5.0)  # both robots travelled


def test_peer_runs_the_thesis_policy_delay_only():
    with pytest.raises(ValueError, match="policy_delay"):
        ref.run(
            dslap.config.Config(policy_delay=0), PARAMS, np.zeros((1, 3)), np.ones((1, 2)), None, 1
        )
