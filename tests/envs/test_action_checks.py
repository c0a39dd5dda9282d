"""Bad actions at the environments' step: gymnax's jitted ``step`` and the brax Envs.

gymnax jits ``Environment.step``, so the modules' eager checks saw a tracer and an out-of-range
action gave an ordinary transition; the brax Envs took NaN actions and gave a raw ``reshape``
error for a wrong shape. Each case: the eager call raises a ``ValueError`` naming ``action``,
the traced call raises it in checked mode (``safejax.checked``), and a good action still gives
the hand-worked transition.
"""

import math
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import safejax
from safejax.envs import brax_boat, brax_course, wind, zermelo
from safejax.envs import courses as cs
from safejax.envs import gymnax_mdps as gm
from safejax.rl import brax_masked_boat, meta_tasks

KEY = jax.random.PRNGKey(0)
FL, AC = gm.FrozenLake(), gm.Acrobot()


def _reset(env):
    params = env.default_params
    return env.reset(KEY, params)[1], params


# --- gymnax: Frozen Lake and Acrobot -----------------------------------------------------------


@pytest.mark.parametrize(
    "env, bad, n", [(FL, 4, 4), (FL, -1, 4), (AC, 3, 3), (AC, np.int32(-2), 3)]
)
def test_gymnax_step_rejects_an_eager_out_of_range_action(env, bad, n):
    state, params = _reset(env)
    with pytest.raises(ValueError, match=rf"^action: expected an int in \[0, {n}\), got {bad}$"):
        env.step(KEY, state, bad, params)
    with pytest.raises(ValueError, match=rf"^action: expected an int in \[0, {n}\), got {bad}$"):
        env.step(KEY, state, jnp.asarray(bad, jnp.int32), params)  # a concrete jax array too


@pytest.mark.parametrize("env, bad", [(FL, 4), (AC, 3)])
def test_gymnax_traced_action_is_checked_in_checked_mode(env, bad):
    state, params = _reset(env)
    # under jit / vmap the action is a tracer: checked mode runs the module's own check
    batch = safejax.checked(jax.vmap(lambda a: env.step(KEY, state, a, params)))
    with pytest.raises(ValueError, match="^action: expected 0"):
        batch(jnp.asarray([0, bad], jnp.int32))
    obs = batch(jnp.asarray([1, 2], jnp.int32))[0]  # good actions pass checked mode
    assert obs.shape[0] == 2


def test_gymnax_good_actions_give_the_hand_worked_moves():
    # Gymnasium's 4x4 map, non-slippery: RIGHT (2) from S = 0 enters state 1, DOWN (1) state 4
    state, params = _reset(FL)
    assert int(state.inner.pos) == 0
    assert int(FL.step(KEY, state, 2, params)[0]) == 1
    assert int(FL.step(KEY, state, 1, params)[0]) == 4
    # Acrobot at rest: torque 0 (action 1) keeps it at rest, torque +1 (action 2) turns joint 2
    # positively (dtheta2 > 0) and joint 1 the other way (the coupled inertia)
    state, params = _reset(AC)
    rest = jax.tree.map(jnp.zeros_like, state.inner)  # theta = dtheta = 0: hanging at rest
    state = state.replace(inner=rest)
    still = np.asarray(AC.step(KEY, state, 1, params)[0])
    np.testing.assert_allclose(still, [1, 0, 1, 0, 0, 0], atol=1e-6)
    pushed = np.asarray(AC.step(KEY, state, 2, params)[0])
    assert pushed[5] > 0 and pushed[4] < 0


# --- brax Envs ---------------------------------------------------------------------------------

SPEC = wind.WindSpec(n_omega=4, n_theta=2, lattice=11)


@pytest.fixture(scope="module")
def boat():
    fields = jax.jit(jax.vmap(lambda k: wind.sample(k, 0.2, spec=SPEC)))(jax.random.split(KEY, 2))
    env = brax_boat.BoatEnv(fields, zermelo.Params(wind_spec=SPEC), substeps=1)
    return env, jax.jit(env.reset)(jax.random.PRNGKey(1))


@pytest.fixture(scope="module")
def course():
    cfg = cs.course_config("thesis")
    one = cs.make_course([[0.0, 5.5]], [0.2], cfg)  # one obstacle, built on the host
    env = brax_course.CourseEnv(jax.tree.map(lambda a: a[None], one), cfg)
    return env, jax.jit(env.reset)(jax.random.PRNGKey(1))


@pytest.fixture(scope="module")
def masked():
    family = meta_tasks.frozen_lake_env(4, horizon=10)
    tasks = meta_tasks.frozen_lake_chain(KEY, 2, 1)[0]
    env = brax_masked_boat.MaskedBoatEnv(family, tasks, obs_size=1)
    return env, jax.jit(env.reset)(jax.random.PRNGKey(1))


ENVS = ["boat", "course", "masked"]


@pytest.mark.parametrize("name", ENVS)
def test_brax_step_rejects_a_wrong_action_shape(name, request):
    env, state = request.getfixturevalue(name)
    n = env.action_size
    for bad in (jnp.zeros((n + 1,)), jnp.zeros((1, n)), jnp.zeros(())):
        want = re.escape(f"action: expected shape ({n},), got {bad.shape}")
        with pytest.raises(ValueError, match=f"^{want}$"):
            env.step(state, bad)
    # static: a wrong shape is refused under jit too, at trace time
    with pytest.raises(ValueError, match=rf"^action: expected shape \({n},\)"):
        jax.jit(env.step)(state, jnp.zeros((n + 1,)))


@pytest.mark.parametrize("name", ENVS)
@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_brax_step_rejects_a_non_finite_action(name, value, request):
    env, state = request.getfixturevalue(name)
    bad = jnp.zeros((env.action_size,)).at[0].set(value)
    with pytest.raises(ValueError, match=r"^action: contains non-finite values \(nan or inf\)$"):
        env.step(state, bad)
    with pytest.raises(ValueError, match=r"^action: contains non-finite values"):
        safejax.checked(env.step)(state, bad)  # traced: checked mode


def test_brax_good_actions_still_step(boat, course, masked):
    # the boat heads straight (a = 0) for one RK4 step of dt = 0.05 s at 0.5 m/s in a wind of
    # mean 0.1 m/s (r_w = 0.2): it moves 0.05 (0.5 -+ 0.25) m at most / at least, and the reward
    # (progress towards the goal) is at most the distance moved (triangle inequality)
    env, state = boat
    nxt = jax.jit(env.step)(state, jnp.zeros((1,)))
    moved = np.linalg.norm(np.asarray(nxt.obs[:2] - state.obs[:2])) * 100  # obs: x / 100
    assert 0.05 * 0.25 < moved < 0.05 * 0.75
    assert abs(float(nxt.reward)) <= moved + 1e-5
    # the course robot: one step, time advances by one
    env, state = course
    assert int(jax.jit(env.step)(state, jnp.zeros((1,))).pipeline_state["robot"].t) == 1
    # the masked family: the executed action is the argmax of the logits outside A^u
    env, state = masked
    logits = jnp.asarray([0.0, 0.0, 3.0, 0.0])
    au, active = np.asarray(state.info["au"]), bool(state.info["active"])
    want = int(np.argmax(np.where(active & au, -np.inf, np.asarray(logits))))
    assert int(jax.jit(env.step)(state, logits).metrics["action"]) == want
