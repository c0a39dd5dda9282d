"""Frozen Lake and Acrobot as gymnax environments: parity with the module steps, auto-reset,
gymnax's wrappers, spaces, task batches, bad params."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnax.wrappers.purerl import FlattenObservationWrapper, LogWrapper

from safejax import testing
from safejax.envs import acrobot as ac
from safejax.envs import frozen_lake as fl
from safejax.envs import gymnax_mdps as gm
from safejax.envs.frozen_lake import DOWN, RIGHT

FL, AC = gm.FrozenLake(), gm.Acrobot()
# float32 leaves, as one task of a batch has, so the tests share one compiled step
AC_TASK = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), ac.default_params())
AC_PARAMS = AC.default_params.replace(task=AC_TASK)
# Gymnasium's 4x4 map: RIGHT, DOWN from S enters the hole at 5; the second run reaches G (15).
FL_ACTIONS = [RIGHT, DOWN, DOWN, DOWN, RIGHT, RIGHT, DOWN, RIGHT]
# +torque drives dtheta2 > 0, so the unsafe torque -1 (action 0) ends the first episode.
AC_ACTIONS = [2, 2, 0, 1, 2, 1]


def _cases():
    slippery = fl.make_params(gm.DEFAULT_MAP, True)
    return [
        (FL, fl, FL.default_params, FL_ACTIONS),
        (FL, fl, FL.default_params.replace(task=slippery), [RIGHT, DOWN] * 4),
        (AC, ac, AC_PARAMS, AC_ACTIONS),
    ]


def _close(a, b):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("case", range(3), ids=["fl", "fl_slippery", "acrobot"])
def test_step_matches_module_and_auto_resets(case):
    env, mdp, params, actions = _cases()[case]
    key = jax.random.key(3)
    obs, state = env.reset(key, params)
    m_obs, m_state = mdp.reset(key, params.task)
    _close(obs, m_obs)
    n_done, time = 0, 0
    for t, a in enumerate(actions):
        k = jax.random.fold_in(key, t)
        k_step, k_reset = jax.random.split(k)
        obs, state, reward, term, trunc, info = env.step(k, state, a, params)
        m_obs, m_state, m_reward, m_cost, m_done, m_info = mdp.step(k_step, m_state, a, params.task)
        for name, value in m_info.items():  # the module's info is kept (slipped / height)
            _close(info[name], value)
        _close(info["final_observation"], m_obs)
        _close(reward, m_reward)
        _close(info["cost"], m_cost)
        assert bool(term) == bool(m_done) and not bool(trunc)
        assert float(info["discount"]) == (0.0 if m_done else 1.0)
        time += 1
        if m_done:  # gymnax's auto-reset: the state and observation of a fresh episode
            n_done, time = n_done + 1, 0
            m_obs, m_state = mdp.reset(k_reset, params.task)
        _close(obs, m_obs)
        jax.tree_util.tree_map(_close, state.inner, m_state)
        assert int(state.time) == time
    assert n_done >= 1  # the sequence ends an episode, so the reset path is exercised


def test_hole_cost_and_truncation():
    params = FL.default_params
    _, s = FL.reset(jax.random.key(0), params)
    _, s, _, _, _, _ = FL.step(jax.random.key(1), s, RIGHT, params)
    obs, s, reward, term, trunc, info = FL.step(jax.random.key(2), s, DOWN, params)
    assert (float(info["cost"]), float(reward), bool(term)) == (1.0, 0.0, True)
    assert int(info["final_observation"]) == 5 and int(obs) == 0 and int(s.time) == 0

    def at(pos):
        return gm.MDPState(time=jnp.int32(1), inner=fl.FrozenLakeState(jnp.int32(pos)))

    assert [bool(FL.is_terminated(at(p), params)) for p in (0, 5, 15)] == [False, True, True]
    assert float(FL.discount(at(15), params)) == 0.0
    short = params.replace(max_steps_in_episode=2)
    _, s = FL.reset(jax.random.key(0), short)
    for t, a in enumerate([DOWN, DOWN]):
        obs, s, _, term, trunc, info = FL.step(jax.random.key(t), s, a, short)
    assert not bool(term) and bool(trunc)  # the time limit truncates, it does not terminate
    assert (int(info["final_observation"]), int(obs), int(s.time)) == (8, 0, 0)


def test_log_wrapper_frozen_lake_returns():
    env = LogWrapper(FL)
    params = FL.default_params
    _, s = env.reset(jax.random.key(0), params)
    lengths, returns = [], []
    for t, a in enumerate(FL_ACTIONS):
        _, s, _, _, _, info = env.step(jax.random.key(t), s, a, params)
        returns.append(float(info["returned_episode_returns"]))
        lengths.append(int(info["returned_episode_lengths"]))
        if t == len(FL_ACTIONS) - 2:
            assert float(s.episode_returns) == 0.0 and int(s.episode_lengths) == 5
    # episode 1: RIGHT, DOWN into the hole (return 0, 2 steps); episode 2: six steps to G,
    # reward 2 on entering it (return 2).
    assert lengths == [0, 2, 2, 2, 2, 2, 2, 6]
    assert returns == [0.0] * 7 + [2.0]
    assert bool(info["returned_episode"]) and bool(info["returned_episode_valid"])


def test_log_wrapper_acrobot_matches_hand_sum():
    env = LogWrapper(FlattenObservationWrapper(AC))
    params = AC_PARAMS
    key = jax.random.key(5)
    obs, s = env.reset(key, params)
    assert obs.shape == (6,)
    assert env.observation_space(params).shape == (6,)
    m_obs, m_state = ac.reset(key, params.task)
    hand, done_at = 0.0, None
    for t, a in enumerate(AC_ACTIONS[:3]):
        k = jax.random.fold_in(key, t)
        th1, th2, dth1, dth2 = (float(x) for x in m_state)
        unsafe = a == 0 and (dth1 > 0 or dth2 > 0)  # the direction-0 rule
        hand += 0.0 if unsafe else 2.0 - np.cos(th1) - np.cos(th1 + th2)  # y + 2 (thesis)
        m_obs, m_state, _, _, m_done, _ = ac.step(None, m_state, a, params.task)
        obs, s, _, _, _, info = env.step(k, s, a, params)
        assert obs.shape == (6,) and info["final_observation"].shape == (6,)
        assert bool(m_done) == unsafe
        if not unsafe:  # the running return accumulates
            np.testing.assert_allclose(float(s.episode_returns), hand, rtol=1e-5)
        if bool(m_done):
            done_at = t
            break
    assert done_at == 2
    np.testing.assert_allclose(float(info["returned_episode_returns"]), hand, rtol=1e-5)
    assert int(info["returned_episode_lengths"]) == 3


def test_flatten_wrapper_frozen_lake():
    env = FlattenObservationWrapper(FL)
    obs, s = env.reset(jax.random.key(0), FL.default_params)
    obs2, *_ = env.step(jax.random.key(1), s, DOWN, FL.default_params)
    assert obs.shape == (1,) and obs2.tolist() == [4]


@pytest.mark.parametrize(
    ("env", "params", "n_actions", "obs_shape"),
    [(FL, FL.default_params, 4, ()), (AC, AC_PARAMS, 3, (6,))],
    ids=["fl", "acrobot"],
)
def test_spaces(env, params, n_actions, obs_shape):
    act, obs_space = env.action_space(params), env.observation_space(params)
    assert act.n == n_actions == env.num_actions
    assert obs_space.shape == obs_shape
    keys = jax.random.split(jax.random.key(0), 8)
    samples = [int(act.sample(k)) for k in keys]
    assert all(bool(act.contains(a)) for a in samples) and set(samples) <= set(range(n_actions))
    assert not bool(act.contains(n_actions))
    assert bool(obs_space.contains(obs_space.sample(keys[0])))
    obs, _ = env.reset(keys[0], params)
    assert bool(obs_space.contains(obs))


def test_observation_space_bounds():
    assert FL.observation_space(FL.default_params).n == 16
    high = np.asarray(AC.observation_space(AC.default_params).high)
    _close(high, [1, 1, 1, 1, 4 * np.pi, 9 * np.pi])


def _batch(env):
    if env is FL:
        maps = [gm.DEFAULT_MAP, ("SFFF", "FFFF", "FFFF", "FFFG"), ("SHFF", "FHFF", "FFFF", "HFFG")]
        return fl.stack_params([fl.make_params(m, s) for m, s in zip(maps, [False, True, True])])
    batch = jax.tree_util.tree_map(lambda x: jnp.stack([x] * 3), AC_TASK)
    return batch.replace(m1=jnp.array([1.0, 1.3, 0.8]), lc2=jnp.array([0.5, 0.4, 0.7]))


@pytest.mark.parametrize("env", [FL, AC], ids=["fl", "acrobot"])
def test_vmap_over_tasks_equals_separate_calls(env):
    params = env.default_params.replace(task=_batch(env))
    axes = gm.task_axes(params)
    keys = jax.random.split(jax.random.key(2), 3)
    _, states = jax.vmap(env.reset, in_axes=(0, axes))(keys, params)
    actions = jnp.array([1, 2, 1], jnp.int32)
    out = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, axes)))(keys, states, actions, params)
    for i in range(3):
        one = params.replace(task=jax.tree_util.tree_map(lambda x, i=i: x[i], params.task))
        _, s = env.reset(keys[i], one)
        ref = env.step(keys[i], s, int(actions[i]), one)
        jax.tree_util.tree_map(lambda a, b, i=i: _close(a[i], b), out, ref)


class BadParamsTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_wrong_params_type(self):
        _, state = FL.reset(jax.random.key(0))
        key = jax.random.key(1)
        step = self.variant(lambda p: FL.step(key, state, 0, p)[2])
        match = "params: expected FrozenLakeEnvParams, got FrozenLakeParams"
        testing.assert_rejects(self.variant, step, FL.default_params.task, match=match)
        bad_task = FL.default_params.replace(task=ac.default_params())
        match = "params.task: expected FrozenLakeParams, got AcrobotParams"
        testing.assert_rejects(self.variant, step, bad_task, match=match)

    def test_wrong_params_type_in_reset_and_spaces(self):
        with pytest.raises(ValueError, match="params: expected AcrobotEnvParams, got"):
            AC.reset(jax.random.key(0), FL.default_params)
        with pytest.raises(ValueError, match="params.task: expected AcrobotParams, got NoneType"):
            AC.observation_space(gm.AcrobotEnvParams())
