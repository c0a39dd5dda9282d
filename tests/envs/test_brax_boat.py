"""The boat as a brax Env: brax's training wrappers, batched rollouts, rewards by hand."""

import importlib.util
import math
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.wrappers import training

from safejax.envs import brax_boat, wind, zermelo

_LOADER = importlib.util.spec_from_file_location(
    "brax_trainers", pathlib.Path(__file__).with_name("brax_trainers.py")
)
brax_trainers = importlib.util.module_from_spec(_LOADER)
_LOADER.loader.exec_module(brax_trainers)

SPEC = wind.WindSpec(n_omega=8, n_theta=4, lattice=21)
PARAMS = zermelo.Params(wind_spec=SPEC)


def _env(substeps=20):
    fields = jax.vmap(lambda k: wind.sample(k, 0.2, spec=SPEC))(
        jax.random.split(jax.random.PRNGKey(0), 4)
    )
    return brax_boat.BoatEnv(fields, PARAMS, substeps=substeps)


def test_step_is_the_zermelo_physics_and_rewards_progress():
    env = _env()
    state = env.reset(jax.random.PRNGKey(1))
    team, index = state.pipeline_state["team"], state.pipeline_state["field"]
    nxt = env.step(state, jnp.array([0.5]))
    field = jax.tree.map(lambda a: a[index], env._fields)
    want = team
    for _ in range(20):
        want = zermelo.step(PARAMS, want, jnp.array([0.15 * math.pi]), field)[0]
    np.testing.assert_allclose(
        np.asarray(nxt.pipeline_state["team"].x), np.asarray(want.x), atol=1e-5
    )
    goal = np.array([90.0, 50.0])
    progress = np.linalg.norm(np.asarray(team.x[0, :2]) - goal) - np.linalg.norm(
        np.asarray(want.x[0, :2]) - goal
    )
    assert abs(float(nxt.reward) - progress) < 1e-4
    obs = np.asarray(nxt.obs)
    np.testing.assert_allclose(obs[:2], np.asarray(want.x[0, :2]) / 100, atol=1e-6)
    np.testing.assert_allclose(obs[4:], (goal - np.asarray(want.x[0, :2])) / 100, atol=1e-6)


def test_brax_training_wrappers_and_batched_rollouts():
    """A vmapped batch of 8 boats through brax's training wrappers is the 8 single-env
    rollouts (the bare Env, reset with the same key) one by one."""
    base = _env()
    env = training.wrap(base, episode_length=50, action_repeat=1)
    keys = jax.random.split(jax.random.PRNGKey(2), 8)
    state = jax.jit(env.reset)(keys)
    assert state.obs.shape == (8, 6)
    step = jax.jit(env.step)
    obs, rew, done, xs = [state.obs], [], [], []
    for _ in range(10):
        state = step(state, jnp.zeros((8, 1)))  # steer straight
        obs.append(state.obs)
        rew.append(state.reward)
        done.append(state.done)
        xs.append(state.pipeline_state["team"].x)
    obs, rew, done, xs = (np.asarray(jnp.stack(a, 1)) for a in (obs, rew, done, xs))
    # no episode ended within the 10 steps, so the auto-reset never replaced a state and the
    # bare Env's rollouts are the reference
    assert not done.any()
    assert np.all(np.asarray(state.info["steps"]) == 10)
    single_reset, single_step = jax.jit(base.reset), jax.jit(base.step)
    for b in range(8):
        s = single_reset(keys[b])
        np.testing.assert_allclose(obs[b, 0], np.asarray(s.obs), rtol=1e-6, atol=1e-6)
        for t in range(10):
            s = single_step(s, jnp.zeros(1))
            np.testing.assert_allclose(obs[b, t + 1], np.asarray(s.obs), rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(rew[b, t], float(s.reward), rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(
                xs[b, t], np.asarray(s.pipeline_state["team"].x), rtol=1e-5, atol=1e-5
            )
    assert len({tuple(np.round(o, 6)) for o in obs[:, 0]}) > 1  # the 8 starts differ
    # heading straight for 10 x 1 s at 0.5 m/s plus wind: |progress| <= 10 (0.5 + 0.2 + 0.05) m
    assert np.all(np.abs(rew.sum(1)) <= 10 * 0.76 + 1e-6)


def test_eval_wrapper_accumulates_the_episode_reward():
    """brax's EvalWrapper adds ``reward`` to ``metrics``; the step merges its metrics into the
    state's instead of replacing them, so the wrapper's episode sums are the step rewards."""
    env = training.EvalWrapper(training.wrap(_env(), episode_length=50, action_repeat=1))
    state = jax.jit(env.reset)(jax.random.split(jax.random.PRNGKey(4), 4))
    step = jax.jit(env.step)
    total = np.zeros(4)
    for _ in range(3):
        state = step(state, jnp.zeros((4, 1)))
        total += np.asarray(state.reward)
    episode = state.info["eval_metrics"].episode_metrics
    assert set(episode) == {"arrived", "collided", "reward"}
    np.testing.assert_allclose(np.asarray(episode["reward"]), total, rtol=1e-6)


def test_collision_ends_the_episode_with_a_penalty():
    env = _env(substeps=200)  # 10 s per step
    state = env.reset(jax.random.PRNGKey(3))
    team = zermelo.reset(PARAMS, jnp.array([[44.0, 50.0, 0.0]]), jnp.array([[90.0, 50.0]]))
    state = state.replace(pipeline_state={**state.pipeline_state, "team": team})
    nxt = env.step(state, jnp.zeros(1))  # straight into the box at x = 47.5
    assert float(nxt.done) == 1.0 and float(nxt.metrics["collided"]) == 1.0
    progress = float(nxt.pipeline_state["team"].x[0, 0]) - 44.0  # stopped at the box face
    assert abs(progress - 3.5) < 0.05
    assert abs(float(nxt.reward) - (progress - 10.0)) < 1e-4


@pytest.mark.parametrize("kind", ["es", "ppo"])
def test_brax_trainer_reward_is_a_reproducible_episode_return(kind):
    """brax's ES and PPO train on the boat; with one start and one field their deterministic
    evaluation is one episode, and re-playing the returned policy through ``step`` gives it."""
    env = brax_trainers.FixedReset(_env())
    make_policy, params, metrics = brax_trainers.train(kind, env, 10)
    got = float(metrics["eval/episode_reward"])
    want = brax_trainers.episode_return(env, make_policy, params, 10)
    assert np.isfinite(got) and abs(got - want) < 1e-3
    assert abs(got) <= 10 * 0.76 + 10  # |progress| <= 0.76 m/s x 10 s, plus one event
