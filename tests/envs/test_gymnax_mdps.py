"""Frozen Lake, Acrobot, the boat and the obstacle course as gymnax environments: parity with
the module steps, auto-reset, gymnax's wrappers, spaces, task batches, bad params."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnax.wrappers.purerl import FlattenObservationWrapper, LogWrapper

from safejax import testing
from safejax.envs import acrobot as ac
from safejax.envs import boat, wind, zermelo
from safejax.envs import courses as cs
from safejax.envs import frozen_lake as fl
from safejax.envs import gymnax_mdps as gm
from safejax.envs import obstacle_course as oc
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


# --- the boat and the obstacle course ----------------------------------------------------------

BOAT, COURSE = gm.Boat(), gm.Course()
WSPEC = wind.WindSpec(n_omega=8, n_theta=4, lattice=21)
# 400 RK4 steps of 0.05 s per step (10 m at 0.5 m/s): straight east from (20, 50), the boat
# enters the obstacle box [47.5, 52.5] x [45, 55] within three steps
BOAT_SPEC = boat.BoatSpec(zermelo.Params(wind_spec=WSPEC), substeps=400)
COURSE_CFG = cs.course_config("thesis", disturbance="iid_uniform")
# one obstacle 1 m ahead of the start (0, 1): straight driving collides on its 5th step
COURSE_ONE = cs.make_course([[0.0, 2.0]], [0.2], COURSE_CFG)


def _boat_params(r_w=0.4, key=0, start=(20.0, 50.0, 0.0)):
    field = wind.sample(jax.random.PRNGKey(key), r_w, spec=WSPEC)
    return gm.BoatEnvParams(task=boat.BoatParams(field, jnp.asarray(start, jnp.float32), BOAT_SPEC))


def _course_params(course=COURSE_ONE, key=0):
    return gm.CourseEnvParams(task=oc.course_params(course, jax.random.PRNGKey(key), COURSE_CFG))


def _same(a, b):
    """Integer and bool leaves equal exactly, float leaves to float32 round-off."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.dtype == b.dtype
    if np.issubdtype(a.dtype, np.inexact):
        np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-6)
    else:
        np.testing.assert_array_equal(a, b)


CONTINUOUS = [
    (BOAT, boat, _boat_params, [0.0, 0.0, 0.0, 0.2, -0.3]),
    (COURSE, oc, _course_params, [jnp.zeros(1)] * 5 + [jnp.array([0.5]), jnp.array([-1.0])]),
]


@pytest.mark.parametrize("case", range(2), ids=["boat", "course"])
def test_boat_and_course_step_is_the_pure_step(case):
    """Step by step, the gymnax env's outputs are the pure module's (reward, cost, done, its
    info, obs, state), and after the episode ends (the boat in the obstacle, the robot on it)
    the state and observation are the module's reset."""
    env, mdp, make, actions = CONTINUOUS[case]
    params = make()
    m_reset, m_step = jax.jit(mdp.reset), jax.jit(mdp.step)  # compiled once, as gymnax's
    key = jax.random.key(3)
    obs, state = env.reset(key, params)
    m_obs, m_state = m_reset(key, params.task)
    _same(obs, m_obs)
    n_done, time = 0, 0
    for t, a in enumerate(actions):
        k = jax.random.fold_in(key, t)
        k_step, k_reset = jax.random.split(k)
        obs, state, reward, term, trunc, info = env.step(k, state, a, params)
        m_obs, m_state, m_reward, m_cost, m_done, m_info = m_step(k_step, m_state, a, params.task)
        assert set(m_info) <= set(info)
        for name, value in m_info.items():
            _same(info[name], value)
        _same(info["final_observation"], m_obs)
        _same(reward, m_reward)
        _same(info["cost"], m_cost)
        _same(term, m_done)
        assert not bool(trunc)
        assert float(info["discount"]) == (0.0 if m_done else 1.0)
        time += 1
        if m_done:
            n_done, time = n_done + 1, 0
            assert float(m_cost) == 1.0  # both episodes end in the unsafe set
            m_obs, m_state = m_reset(k_reset, params.task)
        _same(obs, m_obs)
        jax.tree_util.tree_map(_same, state.inner, m_state)
        assert int(state.time) == time
    assert n_done >= 1  # the reset path is exercised


def test_course_steps_read_the_disturbance_of_their_time_step():
    """The i.i.d. disturbances are the params' sequence, entry t at step t: driving straight
    up (heading pi / 2) the robot drifts by dt * d_t in x1 per step."""
    params = _course_params(cs.make_course(np.zeros((0, 2)), np.zeros(0), COURSE_CFG), key=4)
    ds = np.asarray(params.task.disturbances)
    assert ds.shape == (150,) and np.ptp(ds[:4]) > 0.01
    _, state = COURSE.reset(jax.random.key(0), params)
    for t in range(4):
        x1 = float(state.inner.x[0])
        _, state, _, _, _, info = COURSE.step(jax.random.key(t), state, jnp.zeros(1), params)
        assert float(info["disturbance"]) == ds[t]
        assert int(state.inner.t) == t + 1
        step = float(state.inner.x[0]) - x1  # v cos(pi / 2) is ~1e-7
        assert abs(step - COURSE_CFG.dt * ds[t]) < 1e-6


@pytest.mark.parametrize("case", range(2), ids=["boat", "course"])
def test_boat_and_course_vmap_over_tasks_equals_separate_calls(case):
    env, _, make, _ = CONTINUOUS[case]
    if env is BOAT:
        tasks = [_boat_params(r, k).task for r, k in [(0.2, 1), (0.4, 2), (0.6, 3)]]
        actions = jnp.array([0.0, 0.3, -0.3])
    else:
        bank = [COURSE_ONE, cs.make_course([[1.0, 3.0]], [0.25], COURSE_CFG), COURSE_ONE]
        tasks = [_course_params(c, k).task for k, c in enumerate(bank)]
        actions = jnp.array([[0.0], [1.0], [-0.5]])
    params = make().replace(task=jax.tree_util.tree_map(lambda *x: jnp.stack(x), *tasks))
    axes = gm.task_axes(params)
    keys = jax.random.split(jax.random.key(2), 3)
    _, states = jax.vmap(env.reset, in_axes=(0, axes))(keys, params)
    out = jax.jit(jax.vmap(env.step, in_axes=(0, 0, 0, axes)))(keys, states, actions, params)
    for i in range(3):
        one = params.replace(task=tasks[i])
        _, s = env.reset(keys[i], one)
        ref = env.step(keys[i], s, actions[i], one)
        jax.tree_util.tree_map(lambda a, b, i=i: _same(a[i], b), out, ref)
    assert len({tuple(np.round(np.asarray(o), 5)) for o in out[0]}) == 3  # three outcomes


@pytest.mark.parametrize("env", [BOAT, COURSE], ids=["boat", "course"])
def test_boat_and_course_spaces_hold_their_observations(env):
    # the course's default task (thesis config, von Karman field); the boat's on a coarse field
    params = _boat_params() if env is BOAT else env.default_params
    assert env is BOAT or params.task.disturbances is None
    act = env.action_space(params)
    assert act.shape == (() if env is BOAT else (1,))
    obs, s = env.reset(jax.random.key(0), params)
    space = env.observation_space(params)
    assert space.shape == obs.shape == ((6,) if env is BOAT else (24,))
    for t in range(3):
        a = act.sample(jax.random.key(t))
        assert bool(act.contains(a))
        obs, s, *_ = env.step(jax.random.key(t), s, a, params)
        assert bool(space.contains(obs))


def test_boat_and_course_reject_the_wrong_task():
    with pytest.raises(ValueError, match="params.task: expected BoatParams, got CourseParams"):
        BOAT.reset(jax.random.key(0), gm.BoatEnvParams(task=_course_params().task))
    _, s = COURSE.reset(jax.random.key(0), _course_params())
    with pytest.raises(ValueError, match=r"action: expected shape \(1,\)"):
        COURSE.step(jax.random.key(0), s, jnp.zeros(2), _course_params())
