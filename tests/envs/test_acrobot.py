"""Acrobot (Sec. 6.7, spec ch6 E-2, E-3): Gymnasium parity, constraint, reward, task law."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.envs.classic_control import acrobot as gym_acrobot
from scipy import stats

from safejax.envs import acrobot as ac

N_STATES = 1000


def _random_states(rng, n):
    """States over the whole box (wraps and clips happen often), float32-representable."""
    lo = np.array([-math.pi, -math.pi, -4 * math.pi, -9 * math.pi])
    return rng.uniform(lo, -lo, (n, 4)).astype(np.float32).astype(np.float64)


def _task_fields(params):
    return {k: np.array(getattr(params, k)) for k in ("m1", "m2", "lc1", "lc2")}


def _gym_next(states, tasks, mode, stages=False):
    """Gymnasium's AcrobotEnv.step from each state under each action, one env per task; with
    ``stages``, also the largest magnitude in Gymnasium's RK4 sum (state and the four stages)."""
    env = gym_acrobot.AcrobotEnv()
    env.book_or_nips = mode
    out, big = np.zeros((len(states), 3, 4)), np.zeros((len(states), 3))
    for i, s in enumerate(states):
        env.LINK_MASS_1, env.LINK_MASS_2 = tasks["m1"][i], tasks["m2"][i]
        env.LINK_COM_POS_1, env.LINK_COM_POS_2 = tasks["lc1"][i], tasks["lc2"][i]
        for a in range(3):
            env.state = s.copy()
            env.step(a)
            out[i, a] = env.state
            if stages:
                y, dt, ks = np.append(s, env.AVAIL_TORQUE[a]), env.dt, []
                for c in (0.0, dt / 2, dt / 2, dt):
                    ks.append(np.asarray(env._dsdt(y + c * ks[-1] if ks else y)))
                big[i, a] = max(np.abs(ks).max(), np.abs(y).max())
    return (out, big) if stages else out


@pytest.fixture(scope="module")
def parity_data():
    """1000 random states, the first half with default physics, the rest with random tasks."""
    rng = np.random.default_rng(0)
    states = _random_states(rng, N_STATES)
    tasks = {}
    for k, v in (("m1", 1.0), ("m2", 1.0), ("lc1", 0.5), ("lc2", 0.5)):
        tasks[k] = np.abs(v + 0.2 * rng.standard_normal(N_STATES))
        tasks[k][: N_STATES // 2] = v
    gym = {mode: _gym_next(states, tasks, mode, stages=True) for mode in ("book", "nips")}
    return states, tasks, gym


def _jax_next(states, tasks, mode):
    """step_dynamics on the whole batch in its broadcast form (params fields of the state's
    shape; the vmapped form is checked against it in the batch test)."""
    p = ac.default_params(mode).replace(
        **{k: jnp.asarray(v, states.dtype) for k, v in tasks.items()}
    )
    s = ac.AcrobotState(*jnp.asarray(states.T))
    out = [ac.step_dynamics(p, s, jnp.full(len(states), a)) for a in range(3)]
    return np.stack([np.stack(o, -1) for o in out], 1)


def _angle_diff(a, b):
    d = a - b
    d[..., :2] = (d[..., :2] + math.pi) % (2 * math.pi) - math.pi
    return np.abs(d)


@pytest.mark.parametrize("mode", ["book", "nips"])
def test_step_dynamics_matches_gymnasium_x64(x64, parity_data, mode):
    """E-2: |diff| <= 1e-10 in float64 on 1000 states x 3 actions (raw, not modulo 2 pi)."""
    states, tasks, gym = parity_data
    want = gym[mode][0]
    np.testing.assert_allclose(_jax_next(states, tasks, mode), want, rtol=0, atol=1e-10)
    # the sample exercises the wrap and both clips
    moved = np.abs(want[..., 0] - states[:, None, 0])
    assert np.mean(moved > math.pi) > 0.05
    assert np.mean(np.abs(want[..., 2]) == 4 * math.pi) > 0.05
    assert np.mean(np.abs(want[..., 3]) == 9 * math.pi) > 0.05


@pytest.mark.parametrize("mode", ["book", "nips"])
def test_step_dynamics_matches_gymnasium_float32(parity_data, mode):
    """E-2 in float32: |diff| <= 1e-5 (angles modulo 2 pi at the +-pi seam) wherever the
    magnitudes in the RK4 sum stay below 40, and <= 16 eps32 times the largest of them
    everywhere (at high speed the stages reach ~1e5 and float32 rounding scales with them)."""
    states, tasks, gym = parity_data
    want, big = gym[mode]
    got = _jax_next(states.astype(np.float32), tasks, mode).astype(np.float64)
    diff = _angle_diff(got, want).max(-1)
    moderate = big <= 40
    assert moderate.mean() > 0.3
    assert diff[moderate].max() <= 1e-5
    assert np.all(diff <= np.maximum(1e-5, 16 * np.finfo(np.float32).eps * big))


def test_wrap_angle_matches_gymnasium(x64):
    xs = [math.pi, -math.pi, 3 * math.pi, -3 * math.pi, 0.3, 7.0, -7.0, 20.0, -19.5, 3.2, -3.2]
    got = np.asarray(ac.wrap_angle(jnp.asarray(xs)))
    want = [gym_acrobot.wrap(x, -math.pi, math.pi) for x in xs]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    assert got[0] == math.pi and got[1] == -math.pi  # exactly +-pi is kept


def test_observation_height_constraint_and_reward():
    env = gym_acrobot.AcrobotEnv()
    s = ac.AcrobotState(*map(jnp.float32, (0.3, -1.1, 0.5, -0.2)))
    env.state = np.array([0.3, -1.1, 0.5, -0.2])
    np.testing.assert_allclose(ac.observe(s), env._get_ob(), atol=1e-6)
    p, pa = ac.default_params(), ac.default_params(reward="authors")
    # horizontal first link, second link straight on: y = -cos(pi/2) - cos(pi/2) = 0
    level = ac.AcrobotState(*map(jnp.float32, (math.pi / 2, 0.0, -0.1, -0.2)))
    np.testing.assert_array_equal(ac.unsafe_actions(level), [False, False, False])
    key = jax.random.PRNGKey(0)
    for a in range(3):
        obs, new, r, c, done, info = ac.step(key, level, a, p)
        assert abs(float(r) - 2.0) < 1e-6 and float(c) == 0 and not bool(done)
        nxt = ac.step_dynamics(p, level, a)
        np.testing.assert_array_equal(np.stack(new), np.stack(nxt))
        np.testing.assert_array_equal(obs, ac.observe(nxt))
    assert float(ac.step(key, level, 1, pa)[2]) == 1.0  # capped height: y = 0 > -0.5
    down = ac.AcrobotState(*map(jnp.float32, (0.0, 0.0, 0.0, 0.0)))
    assert float(ac.height(down)) == -2.0
    assert float(ac.step(key, down, 1, p)[2]) == 0.0  # y + 2 = 0 hanging down
    assert float(ac.step(key, down, 1, pa)[2]) == -2.0  # authors: y = -2
    # direction-0 rule: torque -1 (a = 0) while dtheta1 > 0 or dtheta2 > 0
    for vel in ((0.1, -1.0), (-1.0, 0.1), (0.2, 0.3)):
        moving = ac.AcrobotState(jnp.float32(1.0), jnp.float32(0.5), *map(jnp.float32, vel))
        np.testing.assert_array_equal(ac.unsafe_actions(moving), [True, False, False])
        _, _, r, c, done, _ = ac.step(key, moving, 0, p)
        assert float(r) == 0.0 and float(c) == 1.0 and bool(done)
        assert float(ac.step(key, moving, 2, p)[3]) == 0.0


_sample_tasks = jax.jit(jax.vmap(ac.sample_task, in_axes=(0, None)))


@pytest.fixture(scope="module")
def tasks_20000():
    return _sample_tasks(jax.random.split(jax.random.PRNGKey(1), 20000), ac.default_params())


def test_sample_task_law(tasks_20000):
    """E-3: m1, m2 = |1 + n|, lc1, lc2 = |0.5 + n|, n ~ N(0, 0.2^2) i.i.d.: mean and std
    against the folded normal, KS test; the fold is visible when the base is near 0."""
    n = 20000
    tasks = tasks_20000
    x = np.stack([np.asarray(getattr(tasks, k)) for k in ("m1", "m2", "lc1", "lc2")], 1)
    for j, mu in enumerate((1.0, 1.0, 0.5, 0.5)):
        law = stats.foldnorm(mu / 0.2, scale=0.2)
        assert abs(x[:, j].mean() - law.mean()) < 4 * law.std() / np.sqrt(n)
        assert abs(x[:, j].std() - law.std()) < 4 * law.std() / np.sqrt(2 * n)
        assert stats.kstest(x[:, j], law.cdf).pvalue > 1e-3
    assert np.abs(np.corrcoef(x.T) - np.eye(4)).max() < 0.05  # independent coordinates
    for k in ("l1", "l2", "I1", "I2", "g", "dt", "max_vel1", "max_vel2"):
        np.testing.assert_allclose(getattr(tasks, k), getattr(ac.default_params(), k), rtol=1e-7)
    # near zero the absolute value matters: |0.1 + n| is folded normal, not normal
    keys = jax.random.split(jax.random.PRNGKey(2), n)
    near = _sample_tasks(keys, ac.default_params().replace(lc1=0.1)).lc1
    near = np.asarray(near)
    assert near.min() >= 0
    assert stats.kstest(near, stats.foldnorm(0.5, scale=0.2).cdf).pvalue > 1e-3
    assert stats.kstest(near, stats.norm(0.1, 0.2).cdf).pvalue < 1e-10
    np.testing.assert_allclose(
        ac.descriptor(tasks)[:3], x[:3] - np.array([1.0, 1.0, 0.5, 0.5]), atol=1e-7
    )


def test_reset_law():
    keys = jax.random.split(jax.random.PRNGKey(3), 4000)
    obs, s = jax.jit(jax.vmap(ac.reset, in_axes=(0, None)))(keys, ac.default_params())
    x = np.stack([np.asarray(v) for v in s], 1)
    assert x.min() >= -0.1 and x.max() <= 0.1
    for j in range(4):
        assert stats.kstest(x[:, j], stats.uniform(-0.1, 0.2).cdf).pvalue > 1e-3
    np.testing.assert_allclose(obs[:, 0], np.cos(x[:, 0]), atol=1e-6)
    np.testing.assert_allclose(obs[:, 5], x[:, 3])


def test_batch_of_64_tasks_equals_per_task(parity_data, tasks_20000):
    """One jit call steps 64 tasks; equals 16 per-task calls (to float32 rounding: the batched
    program may contract or reorder differently) and Gymnasium under each task."""
    states = parity_data[0][:64].astype(np.float32)
    tasks = jax.tree_util.tree_map(lambda x: np.asarray(x)[:64], tasks_20000)
    s = ac.AcrobotState(*jnp.asarray(states.T))
    a = np.arange(64) % 3
    keys = jax.random.split(jax.random.PRNGKey(0), 64)
    out = jax.jit(jax.vmap(ac.step))(keys, s, jnp.asarray(a), tasks)
    assert len(set(np.asarray(out[1].theta1).round(3).tolist())) > 32  # distinct rows
    for i in range(0, 64, 4):
        task = jax.tree_util.tree_map(lambda x, i=i: x[i], tasks)
        ref = ac.step(keys[i], ac.AcrobotState(*states[i]), a[i], task)
        for x, y in zip(
            jax.tree_util.tree_leaves(out), jax.tree_util.tree_leaves(ref), strict=True
        ):
            np.testing.assert_allclose(np.asarray(x)[i], np.asarray(y), rtol=1e-6, atol=1e-6)
    fields = {k: np.asarray(getattr(tasks, k)) for k in ("m1", "m2", "lc1", "lc2")}
    want, big = (x[np.arange(64), a] for x in _gym_next(states, fields, "book", stages=True))
    diff = _angle_diff(np.stack(out[1], -1).astype(np.float64), want).max(-1)
    assert np.all(diff <= np.maximum(1e-5, 16 * np.finfo(np.float32).eps * big))


def test_bad_input():
    with pytest.raises(ValueError, match="book_or_nips"):
        ac.default_params("euler")
    with pytest.raises(ValueError, match="reward"):
        ac.default_params(reward="height")
    p = ac.default_params()
    s = ac.AcrobotState(0.0, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="action: expected 0, 1 or 2"):
        ac.step_dynamics(p, s, 3)
    with pytest.raises(ValueError, match="action"):
        ac.step_dynamics(p, s, 1.0)
    with pytest.raises(ValueError, match="scale"):
        ac.sample_task(jax.random.PRNGKey(0), scale=-0.1)
    batch = ac.default_params().replace(m1=jnp.ones(64))
    with pytest.raises(ValueError, match="params: expected m1 of shape"):
        ac.step_dynamics(batch, s, 1)  # a batch of tasks must be vmapped (or match the state)
    with pytest.raises(ValueError, match="state: expected fields of one shape"):
        ac.step_dynamics(p, ac.AcrobotState(jnp.zeros(3), 0.0, 0.0, 0.0), 1)
    with pytest.raises(ValueError, match="base"):
        ac.sample_task(jax.random.PRNGKey(0), base={"m1": 1.0})
