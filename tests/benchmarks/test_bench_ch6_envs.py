"""What ``benchmarks/bench_ch6_envs.py`` times is what Gymnasium computes.

Frozen Lake: the jitted batched auto-reset rollout on a non-slippery map, driven by fixed action
sequences, visits the positions of Gymnasium's ``SyncVectorEnv`` with same-step autoreset, step
by step (episodes ended by holes, the goal and the 100-step time limit). Acrobot: the batched
step equals Gymnasium's ``AcrobotEnv.step`` from set states (float64), and a rollout with the
safe actions follows Gymnasium's trajectory from our initial states.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from benchmarks import bench_ch6_envs as bench
from safejax.envs import acrobot

gymnasium = pytest.importorskip("gymnasium")

T_LAKE = 120


def _lake_actions():
    """(T, 3): env 0 walks to the wall at tile 3 and pushes UP until the time limit; env 1 walks
    S -> G (DOWN, DOWN, RIGHT, RIGHT, DOWN, RIGHT) over and over; env 2 acts at random."""
    a0 = [2, 2, 2] + [3] * (T_LAKE - 3)
    a1 = ([1, 1, 2, 2, 1, 2] * T_LAKE)[:T_LAKE]
    a2 = np.random.default_rng(0).integers(0, 4, T_LAKE)
    return np.stack([a0, a1, a2], axis=1).astype(np.int32)


def test_frozen_lake_rollout_matches_gymnasium_vector_env():
    env = bench.frozen_lake_env(is_slippery=False)
    actions = _lake_actions()
    n = actions.shape[1]
    ret, ends, _, states = bench.make_rollout(env, n, T_LAKE, record=True)(
        jax.random.PRNGKey(0), jnp.asarray(actions)
    )
    pos = np.asarray(states.pos)

    venv = gymnasium.vector.SyncVectorEnv(
        [lambda: bench._gym_make(env) for _ in range(n)],
        autoreset_mode=gymnasium.vector.AutoresetMode.SAME_STEP,
    )
    obs, _ = venv.reset(seed=0)
    gym_pos, gym_ret, gym_ends = [obs], np.zeros(n), np.zeros(n, int)
    for a in actions:
        obs, r, term, trunc, _ = venv.step(a)
        gym_pos.append(obs)
        gym_ret += r
        gym_ends += term | trunc
    venv.close()

    np.testing.assert_array_equal(pos, np.stack(gym_pos))
    np.testing.assert_array_equal(np.asarray(ends), gym_ends)
    np.testing.assert_allclose(np.asarray(ret), 2.0 * gym_ret)  # the thesis pays 2 at the goal
    # the cases are exercised: truncation at step 100 (tile 3 -> start), 20 goals, some holes
    assert pos[99, 0] == 3 and pos[100, 0] == 0
    assert gym_ret[1] == T_LAKE // 6
    assert gym_ends[2] > 0


def _gym_step(state, action):
    e = gymnasium.make("Acrobot-v1").unwrapped
    e.reset(seed=0)
    e.state = np.array(state, dtype=np.float64)
    e.step(int(action))
    return e.state


def test_acrobot_batched_step_matches_gymnasium(x64):
    rng = np.random.default_rng(1)
    states = np.concatenate(
        [
            rng.uniform([-np.pi, -np.pi, -4, -9], [np.pi, np.pi, 4, 9], (6, 4)),
            [[3.1, -3.1, 12.5, 28.0], [0.0, 0.0, 0.0, 0.0], [-3.0, 2.9, -12.0, -27.0]],
        ]
    )
    actions = np.arange(len(states)) % 3
    want = np.stack([_gym_step(s, a) for s, a in zip(states, actions, strict=True)])

    env = bench.acrobot_env()
    s = acrobot.AcrobotState(*(jnp.asarray(states[:, i]) for i in range(4)))
    step = jax.vmap(env.step, (None, 0, 0, None))
    _, new, *_ = step(jax.random.PRNGKey(0), s, jnp.asarray(actions), env.params)
    got = np.stack([np.asarray(x) for x in new], axis=1)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    assert np.any(np.abs(want[:, 2:]) == [4 * np.pi, 9 * np.pi])  # a velocity was clipped


def test_acrobot_rollout_follows_gymnasium(x64):
    T, n = 25, 4
    env = bench.acrobot_env()
    actions = np.random.default_rng(2).integers(1, 3, (T, n)).astype(np.int32)  # never unsafe
    _, ends, _, states = bench.make_rollout(env, n, T, record=True)(
        jax.random.PRNGKey(3), jnp.asarray(actions)
    )
    traj = np.stack([np.asarray(x) for x in states], axis=-1)  # (T + 1, n, 4)
    assert np.all(np.asarray(ends) == 0)
    for i in range(n):
        e = gymnasium.make("Acrobot-v1").unwrapped
        e.reset(seed=0)
        e.state = traj[0, i].copy()
        for t in range(T):
            _, _, term, _, _ = e.step(int(actions[t, i]))
            assert not term
            np.testing.assert_allclose(traj[t + 1, i], e.state, rtol=1e-9, atol=1e-9)
