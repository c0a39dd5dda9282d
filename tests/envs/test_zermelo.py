"""Zermelo boats in a wind field (dissertation Sec. 4.5): RK4 against scipy, events, batching."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from safejax.envs import wind, zermelo

SPEC = wind.WindSpec(n_omega=16, n_theta=8, lattice=41)
PARAMS = zermelo.Params(wind_spec=SPEC)


@pytest.fixture(scope="module")
def field():
    with jax.enable_x64(True):
        yield wind.sample(jax.random.PRNGKey(0), 0.4, spec=SPEC)


def _scan(params, x, u, field, steps):
    def body(x, _):
        x = zermelo.rk4(params, x, u, field)
        return x, x

    return jax.lax.scan(body, x, None, length=steps)[1]


def test_rk4_matches_scipy(x64, field):
    x0, u = np.array([10.0, 30.0, 0.3]), 0.15 * math.pi
    traj = np.asarray(_scan(PARAMS, jnp.asarray(x0), u, field, 400))  # 20 s

    def rhs(_, x):
        return np.asarray(zermelo.dynamics(PARAMS, jnp.asarray(x), u, field))

    ref = solve_ivp(rhs, (0, 20), x0, t_eval=[20.0], rtol=1e-10, atol=1e-10).y[:, -1]
    got = traj[-1].copy()
    got[2] = ref[2] + (got[2] - ref[2] + math.pi) % (2 * math.pi) - math.pi  # wrapped heading
    np.testing.assert_allclose(got, ref, atol=1e-7)
    assert np.all((traj[:, 2] >= -math.pi) & (traj[:, 2] < math.pi))


def test_dynamics_by_hand(x64, field):
    x = jnp.array([20.0, 40.0, math.pi / 3])
    nu = float(wind.speed(field, x[:2], SPEC))
    f = np.asarray(zermelo.dynamics(PARAMS, x, 0.3 * math.pi, field))
    np.testing.assert_allclose(
        f, [0.5 * 0.5 + nu, 0.5 * math.sqrt(3) / 2, (0.5 / 1.5) * math.tan(0.3 * math.pi)]
    )
    assert abs(f[2] - 0.4588) < 1e-4  # the maximum turn rate of the text


def _run(state, controls, field, steps, params=PARAMS):
    def body(s, _):
        s, _ = zermelo.step(params, s, controls, field)
        return s, None

    return jax.lax.scan(body, state, None, length=steps)[0]


def test_events_and_retirement(x64, field):
    starts = np.array(
        [
            [40.0, 50.0, 0.0],  # heads into the obstacle at x = 47.5
            [10.0, 10.0, 0.0],  # goal 8 m ahead -> arrives
            [20.0, 80.0, 0.0],  # two robots heading at each other
            [30.0, 80.0, math.pi],
            [98.0, 20.0, 0.0],  # leaves the domain
        ]
    )
    goals = np.array([[90.0, 90.0], [14.0, 10.0], [90.0, 80.0], [5.0, 80.0], [50.0, 20.0]])
    s = _run(zermelo.reset(PARAMS, starts, goals), jnp.zeros(5), field, 600)  # 30 s
    assert list(np.asarray(s.status)) == [
        zermelo.OBSTACLE,
        zermelo.ARRIVED,
        zermelo.ROBOT,
        zermelo.ROBOT,
        zermelo.EXIT,
    ]
    x = np.asarray(s.x)
    assert 47.5 <= x[0, 0] <= 47.5 + 0.05 * 1.0  # stopped on entering the box
    assert np.linalg.norm(x[1, :2] - goals[1]) <= 6.0  # retired inside the goal disk
    assert np.linalg.norm(x[2, :2] - x[3, :2]) < 3.0
    # retired robots do not move any more
    later = _run(s, jnp.zeros(5), field, 20)
    np.testing.assert_array_equal(np.asarray(later.x), x)


def test_vmap_over_scenarios_equals_loop(x64):
    keys = jax.random.split(jax.random.PRNGKey(1), 3)
    fields = jax.vmap(lambda k: wind.sample(k, 0.3, spec=SPEC))(keys)
    starts = jnp.array([[10.0, 10.0, 0.5], [20.0, 60.0, -0.2]])
    goals = jnp.array([[80.0, 80.0], [80.0, 20.0]])
    s0 = zermelo.reset(PARAMS, starts, goals)
    u = jnp.array([0.0, 0.15 * math.pi])
    batch = jax.vmap(lambda f: _run(s0, u, f, 100).x)(fields)
    for i in range(3):
        one = _run(s0, u, jax.tree.map(lambda a, i=i: a[i], fields), 100).x
        np.testing.assert_allclose(np.asarray(batch[i]), np.asarray(one), atol=1e-12)
    assert not np.allclose(np.asarray(batch[0]), np.asarray(batch[1]))  # the wind matters


def test_bad_input():
    goals = np.array([[80.0, 80.0]])
    with pytest.raises(ValueError, match="^starts"):
        zermelo.reset(PARAMS, np.array([[50.0, 50.0, 0.0]]), goals)  # inside the obstacle
    with pytest.raises(ValueError, match="^goals"):
        zermelo.reset(PARAMS, np.array([[10.0, 10.0, 0.0]]), np.array([[120.0, 50.0]]))
    with pytest.raises(ValueError, match="^starts"):
        zermelo.reset(PARAMS, np.array([[10.0, 10.0]]), goals)
