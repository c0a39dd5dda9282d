"""The Sec. 3.5 scenario: the spiral trajectories of :mod:`safejax.lidgpr.scenarios` against the
test oracle's ``spiral`` (itself checked against the dynamics as printed), and the observation
model eq. (3.1) with the sum-of-sines signal."""

import importlib.util
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax.lidgpr import scenarios

_SPEC = importlib.util.spec_from_file_location(
    "lidgpr_oracle", pathlib.Path(__file__).with_name("oracle.py")
)
oracle = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(oracle)

T = 50  # the default horizon (choices A6); robot 1 leaves [1, 10]^2 at t = 20
STARTS = np.array([[2.5, 2.5], [2.5, 7.5], [7.5, 7.5], [7.5, 2.5]])


def test_oracle_spiral_is_the_printed_dynamics():
    """Sec. 3.5: ``z(t) = z(t-1) + 0.05 t [sin(0.5 t), cos(0.5 t)]`` from the printed starts,
    samples at ``t >= 1`` (row ``t - 1`` holds ``z(t)``, ``z(0)`` is not sampled)."""
    Z = oracle.spiral(T, scale=1.0)
    assert Z.shape == (T, 4, 2)
    # z(1), z(2) of robot 1 by hand: sin .5 = 0.4794255386, cos .5 = 0.8775825619,
    # sin 1 = 0.8414709848, cos 1 = 0.5403023059
    np.testing.assert_allclose(Z[0, 0], [2.5239712769, 2.5438791281], atol=1e-10)
    np.testing.assert_allclose(Z[1, 0], [2.6081183754, 2.5979093587], atol=1e-10)
    prev = STARTS
    for t in range(1, T + 1):  # the recursion, step by step, for every robot
        step = 0.05 * t * np.array([np.sin(0.5 * t), np.cos(0.5 * t)])
        np.testing.assert_allclose(Z[t - 1], prev + step, rtol=0, atol=1e-12)
        prev = Z[t - 1]
    # the shrunk spiral the other tests use is the same dynamics scaled about the origin
    np.testing.assert_allclose(oracle.spiral(T, scale=0.5), 0.5 * Z, rtol=0, atol=1e-12)


def test_spiral_trajectories_match_the_oracle(dtype):
    got = scenarios.spiral_trajectories(T, dtype=dtype)
    assert got.dtype == dtype and got.shape == (T, 4, 2)
    np.testing.assert_allclose(np.asarray(scenarios.SPIRAL_STARTS), STARTS)
    # f32: |z| <= 20 and a running sum of 50 rounded steps (measured 9e-7; f64 5e-15)
    atol = 1e-5 if dtype == jnp.float32 else 1e-12
    np.testing.assert_allclose(np.asarray(got), oracle.spiral(T, scale=1.0), rtol=0, atol=atol)
    # other starts: the same offsets from each start
    starts = np.array([[0.0, 0.0], [1.0, -2.0]])
    got = scenarios.spiral_trajectories(7, starts, dtype=dtype)
    want = oracle.spiral(7, scale=1.0)[:, :1] - STARTS[0] + starts[None]
    np.testing.assert_allclose(np.asarray(got), want, rtol=0, atol=atol)


def _sines_by_hand(alpha, w, beta, Z):
    """``eta(z) = beta sum_m alpha_m sin(w_m1 z1 + w_m2 z2)`` by a loop over the terms."""
    out = np.zeros(Z.shape[:-1])
    for m in range(len(alpha)):
        out += alpha[m] * np.sin(w[m, 0] * Z[..., 0] + w[m, 1] * Z[..., 1])
    return beta * out


def test_observations_follow_eq_3_1(x64):
    """Eq. (3.1): ``y^i(t) = eta(z^i(t)) + e^i(t)``, ``e^i(t) ~ N(0, (s_e^i)^2)`` independent
    over agents and time; the signal of Sec. 3.5 with ``mean_{Z*} eta^2`` as requested."""
    ZS = np.asarray(scenarios.grid(10, dtype=jnp.float64))
    sig = scenarios.sine_signal(jax.random.key(0), ZS, mean_square=0.25)
    alpha, w, beta = (np.asarray(x) for x in sig)
    assert alpha.shape == (10,) and w.shape == (10, 2)
    np.testing.assert_allclose(np.mean(_sines_by_hand(alpha, w, beta, ZS) ** 2), 0.25, rtol=1e-12)
    steps = 4000
    Z = np.random.default_rng(0).uniform(1.0, 10.0, (steps, 4, 2))
    np.testing.assert_allclose(
        np.asarray(sig(jnp.asarray(Z))), _sines_by_hand(alpha, w, beta, Z), rtol=1e-12, atol=1e-12
    )
    noise = np.array([0.02, 0.2, 0.1, 0.05])
    y = np.asarray(scenarios.observations(jax.random.key(1), sig, jnp.asarray(Z), noise))
    e = y - _sines_by_hand(alpha, w, beta, Z)  # (steps, n)
    # 5 standard errors: mean s / sqrt(steps), variance s^2 sqrt(2 / steps), correlation 1/sqrt
    assert np.all(np.abs(e.mean(0)) < 5 * np.sqrt(noise / steps))
    np.testing.assert_allclose(e.var(0), noise, rtol=5 * np.sqrt(2 / steps))
    corr = np.corrcoef(e.T)
    assert np.all(np.abs(corr - np.eye(4)) < 5 / np.sqrt(steps))  # independent over agents
    lag = [np.corrcoef(e[1:, i], e[:-1, i])[0, 1] for i in range(4)]
    assert np.all(np.abs(lag) < 5 / np.sqrt(steps))  # and over time
    # a different key, a different noise sequence (same signal)
    y2 = np.asarray(scenarios.observations(jax.random.key(2), sig, jnp.asarray(Z), noise))
    assert np.abs(y2 - y).max() > 0.1


@pytest.mark.parametrize("side", [20, 40])
def test_grid_and_agg_subgrid(side):
    """Sec. 3.5 / choices A10: Z* uniform on [1, 10]^2, Z_agg = Z*[::2, ::2] (25 %)."""
    ZS = np.asarray(scenarios.grid(side))
    g = np.linspace(1.0, 10.0, side)
    assert ZS.shape == (side * side, 2)
    np.testing.assert_allclose(ZS.reshape(side, side, 2)[:, 0, 0], g, rtol=1e-6)
    np.testing.assert_allclose(ZS.reshape(side, side, 2)[0, :, 1], g, rtol=1e-6)
    agg = np.asarray(scenarios.subgrid_indices(side))
    assert len(agg) == side * side // 4
    np.testing.assert_allclose(ZS[agg].reshape(side // 2, side // 2, 2)[:, 0, 0], g[::2], rtol=1e-6)
