"""The obstacle course as a brax Env: wrappers, the functional step, rewards by hand, and short
runs of brax's own ES and PPO trainers whose reported rewards are re-evaluated with ``rollout``."""

import importlib.util
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.wrappers import training

from safejax.envs import brax_course
from safejax.envs import courses as cs
from safejax.envs import obstacle_course as oc

_LOADER = importlib.util.spec_from_file_location(
    "brax_trainers", pathlib.Path(__file__).with_name("brax_trainers.py")
)
brax_trainers = importlib.util.module_from_spec(_LOADER)
_LOADER.loader.exec_module(brax_trainers)

CFG = cs.course_config("thesis", disturbance="iid_uniform")


def _bank(cfg, n=4, seed=0):
    """Course 0: one obstacle at (0, 5.5), R 0.2; then n - 1 courses of 20 obstacles from the
    thesis generator's ranges, built on the host."""
    rng = np.random.default_rng(seed)
    courses = [cs.make_course([[0.0, 5.5]], [0.2], cfg)] + [
        cs.make_course(rng.uniform((-5, 2), (5, 10), (20, 2)), rng.uniform(0.1, 0.25, 20), cfg)
        for _ in range(n - 1)
    ]
    return jax.tree.map(lambda *a: jnp.stack(a), *courses)


def test_step_is_the_functional_step_with_rewards_by_hand():
    env = brax_course.CourseEnv(_bank(CFG), CFG)
    assert (env.observation_size, env.action_size, env.backend) == (24, 1, "kinematic")
    state = jax.jit(env.reset)(jax.random.PRNGKey(1))
    ps = state.pipeline_state
    assert 0 <= int(ps["course"]) < 4
    course = env.course(ps["course"])
    obs0 = jax.jit(oc.observe, static_argnums=2)(jnp.asarray(CFG.x0), course, CFG)
    np.testing.assert_allclose(np.asarray(state.obs), np.asarray(obs0), atol=1e-4)
    action = jnp.array([0.3])
    step = jax.jit(env.step)
    nxt = step(state, action)
    x = ps["robot"].x
    want = jax.jit(oc.euler_step, static_argnums=3)(x, action, ps["d"][0], CFG)
    np.testing.assert_allclose(np.asarray(nxt.pipeline_state["robot"].x), want, atol=1e-6)
    assert abs(float(nxt.reward) - float(want[1] - x[1])) < 1e-6  # progress in x2
    assert float(nxt.done) == 0.0
    # a step into an obstacle: -10 and done; a step over the goal line: +10 and done
    # course 0: the obstacle is 0.375 ahead of x2 = 5.125 (< 0.27 + 0.2)
    here = jnp.array([0.0, 5.0, jnp.pi / 2])
    for x, reward in [(here, 0.125 - 10.0), (jnp.array([0.0, 10.05, jnp.pi / 2]), 0.125 + 10.0)]:
        robot = ps["robot"]._replace(x=x)
        s = state.replace(pipeline_state={**ps, "robot": robot, "course": ps["course"] * 0})
        out = step(s, jnp.zeros(1))
        assert float(out.done) == 1.0
        assert abs(float(out.reward) - reward) < 1e-5
        ended = "arrived" if reward > 0 else "collided"
        assert float(out.metrics[ended]) == 1.0
        frozen = step(out, jnp.ones(1))  # after the end: no motion, no reward, no new event
        assert float(frozen.reward) == 0.0 and float(frozen.metrics[ended]) == 0.0
        np.testing.assert_array_equal(
            np.asarray(frozen.pipeline_state["robot"].x), np.asarray(out.pipeline_state["robot"].x)
        )


def _mlp(theta, obs):
    w1, w2 = theta
    return jnp.tanh(jax.nn.relu(obs @ w1) @ w2)


def test_wrapped_batched_episodes_match_rollout():
    env = brax_course.CourseEnv(_bank(CFG), CFG)
    wrapped = training.wrap(env, episode_length=CFG.horizon, action_repeat=1)
    rng = np.random.default_rng(2)
    theta = (
        jnp.asarray(0.05 * rng.normal(size=(24, 8))),
        jnp.asarray(0.05 * rng.normal(size=(8, 1))),
    )

    @jax.jit
    def episodes(keys):
        state = wrapped.reset(keys)

        def body(carry, _):
            s, active, ret = carry
            s = wrapped.step(s, _mlp(theta, s.obs))
            # auto reset restarts finished episodes: count each first episode only
            return (s, active * (1 - s.done), ret + active * s.reward), s.obs[:, 1]

        (_, _, ret), x2 = jax.lax.scan(
            body, (state, jnp.ones(8), jnp.zeros(8)), None, length=CFG.horizon
        )
        ps = state.pipeline_state
        r = jax.vmap(
            lambda i, d: oc.rollout(lambda o: _mlp(theta, o), env.course(i), None, CFG, False, d)
        )(ps["course"], ps["d"])
        return state, ret, x2, r

    state, ret, x2, r = episodes(jax.random.split(jax.random.PRNGKey(3), 8))
    assert state.obs.shape == (8, 24) and state.reward.shape == (8,)
    assert len(set(np.asarray(state.pipeline_state["course"]).tolist())) > 1
    # 3 straight-ahead steps of 0.125 from x2 = 1 come first (no obstacle is that close)
    np.testing.assert_allclose(np.asarray(x2[0]), 1.125, atol=0.01)
    want = np.asarray(r.x_end[:, 1]) - CFG.x0[1] + 10.0 * np.asarray(r.arrived)
    want -= 10.0 * np.asarray(r.collided)
    np.testing.assert_allclose(np.asarray(ret), want, atol=1e-4)
    assert np.asarray(r.collided).any()  # some episodes end early, then the auto reset


def _reported_reward_is_the_episode_return(env, cfg, make_policy, params, metrics):
    """A trainer's deterministic eval reward equals a ``rollout`` of its returned policy on the
    bank's one course; returns that reward."""
    policy = make_policy(params, deterministic=True)
    r = oc.rollout(lambda o: policy(o, jax.random.PRNGKey(0))[0], env.course(0), None, cfg)
    want = float(r.x_end[1]) - cfg.x0[1] + 10 * bool(r.arrived) - 10 * bool(r.collided)
    got = float(metrics["eval/episode_reward"])
    assert np.isfinite(got) and abs(got - want) < 1e-3
    return got


@pytest.mark.parametrize("kind", ["es", "ppo"])
def test_brax_trainer_reward_is_a_reproducible_episode_return(kind):
    """brax's ES and PPO train on the course, unpatched (PPO calls jax.device_put_replicated:
    the pin jax < 0.10 keeps it), and their deterministic evaluation equals a ``rollout`` of the
    returned policy."""
    cfg = cs.course_config("thesis", disturbance="none", horizon=20)
    env = brax_course.CourseEnv(_bank(cfg, 1), cfg)  # one course, no noise: deterministic
    make_policy, params, metrics = brax_trainers.train(kind, env, cfg.horizon)
    got = _reported_reward_is_the_episode_return(env, cfg, make_policy, params, metrics)
    assert got > -10.8  # above the worst case: turning back into the bottom wall
