"""The single-boat step (``envs.boat``) by hand in a uniform wind: progress, arrival, the unsafe
set, the frozen end, bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax.envs import boat, wind, zermelo

SPEC = wind.WindSpec(n_omega=4, n_theta=2, lattice=11)
# scale 0: nu = offset = 0.2 m/s everywhere, so the boat heading east moves at 0.7 m/s
CALM = wind.from_phases(jnp.zeros((4, 2)), 0.2, 0.0, SPEC)
BSPEC = boat.BoatSpec(zermelo.Params(wind_spec=SPEC), substeps=40, penalty=10.0)  # 2 s a step
STEP = jax.jit(boat.step)


def _params(x1):
    return boat.BoatParams(CALM, jnp.asarray([x1, 50.0, 0.0], jnp.float32), BSPEC)


def test_a_free_step_pays_its_progress():
    params = _params(20.0)
    obs, s = boat.reset(None, params)
    np.testing.assert_allclose(np.asarray(obs), [0.2, 0.5, 1.0, 0.0, 0.6, 0.0], atol=1e-6)
    obs, s, reward, cost, done, info = STEP(None, s, 0.0, params)
    np.testing.assert_allclose(np.asarray(s.x[0]), [21.4, 50.0, 0.0], atol=1e-4)
    assert abs(float(reward) - 1.4) < 1e-4 and float(cost) == 0.0 and not bool(done)
    assert not bool(info["arrived"]) and not bool(info["unsafe"])
    assert abs(float(obs[0]) - 0.214) < 1e-6


def test_arrival_pays_the_bonus_and_freezes():
    # from 7 m before the goal at 0.035 m per RK4 step: inside the 6 m disk after 29 of them
    params = _params(73.0)
    _, s = boat.reset(None, params)
    _, s, reward, cost, done, info = STEP(None, s, 0.0, params)
    assert bool(done) and bool(info["arrived"]) and float(cost) == 0.0
    # float32 positions near 74 m: 29 RK4 steps accumulate ~1e-4 m of round-off
    assert abs(float(s.x[0, 0]) - (73.0 + 29 * 0.035)) < 5e-4
    assert abs(float(reward) - (7.0 - (80.0 - 74.015) + 10.0)) < 5e-4
    _, s2, reward, cost, done, info = STEP(None, s, 0.3, params)
    assert (float(reward), float(cost), bool(done), bool(info["arrived"])) == (0, 0, True, False)
    np.testing.assert_array_equal(np.asarray(s2.x), np.asarray(s.x))


def test_the_obstacle_costs_one_and_the_penalty():
    # the box starts at x1 = 47.5: entered on the 29th RK4 step from 46.5
    params = _params(46.5)
    _, s = boat.reset(None, params)
    _, s, reward, cost, done, info = STEP(None, s, 0.0, params)
    assert bool(done) and bool(info["unsafe"]) and float(cost) == 1.0
    assert int(s.status[0]) == zermelo.OBSTACLE
    assert abs(float(reward) - (29 * 0.035 - 10.0)) < 5e-4


def test_bad_input_raises():
    params = _params(20.0)
    _, s = boat.reset(None, params)
    with pytest.raises(ValueError, match="action: expected a scalar steering angle"):
        boat.step(None, s, jnp.zeros(1), params)
    with pytest.raises(ValueError, match="params: expected BoatParams, got WindField"):
        boat.step(None, s, 0.0, CALM)
    with pytest.raises(ValueError, match=r"params.start: expected shape \(3,\)"):
        boat.reset(None, params.replace(start=jnp.zeros(2)))
    with pytest.raises(ValueError, match="starts"):
        boat.reset(None, _params(50.0))  # inside the obstacle
