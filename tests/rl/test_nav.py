"""The navigation oracle of Ch. 5 (``rl.nav``): y is an unbiased estimate of the test cost, the
gradient uses common random numbers, the evaluation is chunk-invariant, non-finite fitness is
flagged, and bad input is refused."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax.rl import es, fedgen, nav, policies

SMALL = nav.nav_config("paper_code", "thesis", n_env=4, n_pairs=2, y_envs=0)


def _theta(seed=0, scale=0.0):
    """An initial policy: straight driving (scale 0) or turning (a random output layer)."""
    spec = policies.PolicySpec(init_scale=scale)
    return policies.init(spec, jax.random.PRNGKey(seed))


def test_y_is_unbiased_for_the_expected_cost_and_inside_the_hoeffding_radius():
    """Sec. 5.3.1: y_k is the mean of J over fresh courses, so E[y] = eta(theta) and
    |y - eta| <= b_gamma with probability >= 1 - gamma (Theorem 5.3.1, (5.7))."""
    theta = _theta()
    sigma = jnp.full_like(theta, 0.02)
    test = nav.sample_batch(jax.random.PRNGKey(123), 4000, 1, SMALL.course)
    ev = jax.jit(nav.evaluate, static_argnames=("cfg", "chunk"))(
        theta[None], *test, cfg=SMALL, chunk=4000
    )
    eta = float(ev.arrival_cost[0])
    assert 0.2 < eta < 0.99  # a non-trivial policy: some arrivals, some failures
    fn = jax.jit(jax.vmap(nav.oracle(SMALL), in_axes=(None, None, 0)))
    out = fn(theta, sigma, jax.random.split(jax.random.PRNGKey(7), 300))
    y = np.asarray(out.y)
    assert np.all((y >= 0) & (y <= 1))
    se = np.std(y) / np.sqrt(len(y))
    assert abs(y.mean() - eta) < 4 * se + 3 * np.sqrt(eta * (1 - eta) / 4000)
    b = np.sqrt(np.log(2 / 0.05) / (2 * SMALL.n_env))  # gamma = 0.05
    assert np.mean(np.abs(y - eta) > b) <= 0.05


def test_gradient_uses_common_random_numbers_and_the_surrogate():
    """z of the oracle equals ``es.nes_gradient`` of the batch-mean surrogate on ONE batch of
    courses and disturbances shared by all 2P perturbed policies (spec A13)."""
    theta = _theta(1, 0.05)
    sigma = jnp.full_like(theta, 0.05)
    key = jax.random.PRNGKey(3)
    out = jax.jit(nav.oracle(SMALL))(theta, sigma, key)
    k_batch, k_eps, _ = jax.random.split(key, 3)
    courses, dkeys = nav.sample_batch(k_batch, SMALL.n_env, SMALL.n_init, SMALL.course)
    eps = jax.random.normal(k_eps, (SMALL.n_pairs, theta.size))
    thetas = jnp.concatenate([theta[None], theta + sigma * eps, theta - sigma * eps])
    runs = jax.jit(jax.vmap(lambda th: nav.rollouts(th, courses, dkeys, SMALL)))(thetas)
    cost = np.asarray(runs.cost_code).mean(1)  # the code's surrogate (paper_code preset)
    dl = cost[1 : 1 + SMALL.n_pairs] - cost[1 + SMALL.n_pairs :]
    want = np.mean(np.asarray(eps) * dl[:, None], 0) / (2 * np.asarray(sigma))
    np.testing.assert_allclose(np.asarray(out.z), want, rtol=2e-4, atol=1e-6)
    y = np.mean(np.asarray(runs.J[0]))
    assert float(out.y) == pytest.approx(float(y), abs=1e-6)


def test_evaluate_is_chunk_invariant_and_matches_per_rollout_means():
    thetas = jnp.stack([_theta(2), _theta(3, 0.05)])
    courses, keys = nav.sample_batch(jax.random.PRNGKey(4), 64, 1, SMALL.course)
    a = nav.evaluate(thetas, courses, keys, SMALL, chunk=64)
    b = nav.evaluate(thetas, courses, keys, SMALL, chunk=16)
    for fa, fb in zip(a, b, strict=True):
        np.testing.assert_allclose(np.asarray(fa), np.asarray(fb), rtol=1e-6, atol=1e-7)
    r = nav.rollouts(thetas[0], courses, keys, SMALL)
    assert float(a.arrival_cost[0]) == pytest.approx(float(np.mean(r.J)), abs=1e-6)
    assert float(a.dist_cost[0]) == pytest.approx(0.1 * float(np.mean(r.rho)), abs=1e-6)
    assert float(a.cost_code[0]) == pytest.approx(float(np.mean(r.cost_code)), abs=1e-6)
    # spec §1.4 deterministic corollary: J <= 1 gives safe rate >= 1 - mean J
    assert np.all(np.asarray(a.safe_rate) >= 1 - np.asarray(a.arrival_cost) - 1e-6)
    total = np.asarray(a.safe_rate + a.collision_rate + a.timeout_rate)
    np.testing.assert_allclose(total, 1.0, atol=1e-6)


def test_init_learners_drive_straight_and_are_independent():
    theta0, sigma0 = nav.init_learners(jax.random.PRNGKey(0), 3, SMALL)
    assert theta0.shape == (3, policies.n_params()) == sigma0.shape
    assert np.all((np.asarray(sigma0) >= 0.016) & (np.asarray(sigma0) <= 0.02))
    assert not np.allclose(theta0[0], theta0[1])
    obs = jnp.concatenate([jnp.asarray(SMALL.course.x0[:2]), jnp.array([1.0, 0.0]), jnp.ones(20)])
    a = jax.vmap(lambda th: nav.act(th, obs, SMALL))(theta0)
    assert np.all(np.asarray(a) == 0.0)  # the initial policies drive straight (Table 5.2's Init)


def test_nonfinite_fitness_is_a_flag_not_a_nan_policy():
    theta = _theta(4).at[5].set(jnp.nan)
    sigma = jnp.full_like(theta, 0.02)
    out = jax.jit(nav.oracle(SMALL))(theta, sigma, jax.random.PRNGKey(0))
    assert not bool(out.finite)
    assert np.all(np.isfinite(np.asarray(out.z))) and float(out.y) == 1.0
    good = _theta(5)
    cfg = fedgen.FedGenConfig(K=2, q=0.0, r=0.01, step_exponent=0.0)
    state, logs = jax.jit(fedgen.run, static_argnames=("oracle", "cfg"))(
        jnp.stack([theta, good]),
        jnp.stack([sigma, sigma]),
        jax.random.PRNGKey(1),
        oracle=nav.oracle(SMALL),
        cfg=cfg,
    )
    assert np.asarray(logs.nonfinite)[:, 0].all() and not np.asarray(logs.nonfinite)[:, 1].any()
    assert np.all(np.isfinite(np.asarray(state.theta[1])))
    assert not np.allclose(np.asarray(state.theta[1]), np.asarray(good))  # learner 2 moved


def test_bad_input():
    with pytest.raises(ValueError, match="preset"):
        nav.nav_config("nope")
    with pytest.raises(ValueError, match="n_pairs"):
        nav.nav_config(n_pairs=0)
    with pytest.raises(ValueError, match="bogus"):
        nav.nav_config(bogus=1)
    with pytest.raises(ValueError, match="policy"):
        nav.nav_config(policy=policies.PolicySpec(out=2))
    with pytest.raises(ValueError, match="chunk"):
        courses, keys = nav.sample_batch(jax.random.PRNGKey(0), 10, 1, SMALL.course)
        nav.evaluate(_theta()[None], courses, keys, SMALL, chunk=4)
    with pytest.raises(ValueError, match="sigma"):  # es refuses sigma <= 0 before any rollout
        nav.oracle(SMALL)(_theta(), jnp.zeros(policies.n_params()), jax.random.PRNGKey(0))
    assert es.surrogate_cost(2.0, 0.5) == pytest.approx(0.7)


def test_code_network_is_the_references():
    """paper_code's network (spec §4.6): the 20 inverse depths 1 / (h + 0.1), one hidden layer
    of 20, every kernel U(-0.02, 0.02), biases 0: n_theta = 20*20 + 20 + 20*1 + 1 = 441."""
    cfg = nav.nav_config("paper_code")
    assert cfg.features == "inverse_depth" and cfg.policy == nav.NETWORKS["code"][0]
    assert policies.n_params(cfg.policy) == 441
    assert nav.nav_config("thesis").features == "state"
    assert policies.n_params(nav.nav_config("paper_code", "thesis").policy) == 1361
    theta = policies.init(cfg.policy, jax.random.PRNGKey(0))
    params = policies.unravel(cfg.policy, theta)["params"]
    kernels = np.concatenate([np.ravel(params[k]["kernel"]) for k in params])
    biases = np.concatenate([np.ravel(params[k]["bias"]) for k in params])
    assert np.all(np.abs(kernels) <= 0.02) and np.abs(kernels).max() > 0.019
    assert np.all(biases == 0)
    obs = jnp.concatenate([jnp.asarray([1.0, 2.0, 0.0, 1.0]), jnp.linspace(0.0, 5.0, 20)])
    np.testing.assert_allclose(
        np.asarray(nav.features(obs, cfg)), 1.0 / (np.linspace(0.0, 5.0, 20) + 0.1), rtol=1e-6
    )
    # the network by hand: relu(x W0 + b0) W1 + b1 on the inverse depths
    (W0, b0), (W1, b1) = ((np.asarray(params[k]["kernel"]), params[k]["bias"]) for k in params)
    x = 1.0 / (np.linspace(0.0, 5.0, 20) + 0.1)
    want = np.maximum(x @ W0 + b0, 0) @ W1 + b1
    np.testing.assert_allclose(np.asarray(nav.act(theta, obs, cfg)), want, rtol=1e-5, atol=1e-7)
    with pytest.raises(ValueError, match="network"):
        nav.nav_config("paper_code", "resnet")
    with pytest.raises(ValueError, match="obs_size 20"):
        nav.nav_config("paper_code", policy=policies.PolicySpec())
