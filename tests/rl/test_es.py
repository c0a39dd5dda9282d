"""Antithetic NES estimator: moments on closed-form losses, hand-computed draws, evosax parity,
non-finite handling, updates and the global-clock schedule."""

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
import scipy.stats
from evosax.algorithms import Open_ES
from evosax.core.fitness_shaping import (
    centered_rank_fitness_shaping_fn,
    identity_fitness_shaping_fn,
)

from safejax.rl import es

MU = np.array([0.5, -1.0, 2.0])
C = np.array([1.0, 0.0, -1.0])
SIGMA = np.array([0.3, 0.1, 0.5])


def _quadratic(theta):
    return jnp.sum((theta - jnp.asarray(C)) ** 2)


def _draws(fitness, mu, sigma, n_draws, seed=0, **kw):
    keys = jax.random.split(jax.random.PRNGKey(seed), n_draws)
    run = jax.jit(jax.vmap(lambda k: es.nes_gradient(fitness, mu, sigma, k, **kw)))
    return run(keys)


def _assert_mean(samples, target, n_se=4.5):
    samples = np.asarray(samples)
    se = samples.std(axis=0, ddof=1) / np.sqrt(samples.shape[0])
    err = np.abs(samples.mean(axis=0) - target)
    assert np.all(err <= n_se * se), (samples.mean(axis=0), target, se)


def _eps(key, n_pairs, n):
    """The documented noise draw: eps = jax.random.normal(key, (n_pairs, n))."""
    return np.asarray(jax.random.normal(key, (n_pairs, n), jnp.float64))


def test_quadratic_moments(x64):
    """E[g_mu] = 2 (mu - c); E[g_sigma] = d/dsigma E||mu + sigma eps - c||^2 = 2 sigma."""
    P, n_draws = 8, 8000
    est = _draws(_quadratic, MU, SIGMA, n_draws, n_pairs=P)
    assert bool(np.all(est.finite))
    _assert_mean(est.g_mu, 2 * (MU - C))
    _assert_mean(est.g_sigma, 2 * SIGMA)
    # noise_var is the population variance over the P pairs divided by P, so
    # E[noise_var] = (P - 1)/P * E||g_mu - grad||^2.
    sq_err = np.sum((np.asarray(est.g_mu) - 2 * (MU - C)) ** 2, axis=1)
    _assert_mean(np.asarray(est.noise_var) * P / (P - 1) - sq_err, 0.0)
    # The test has power: a factor-2 error (the reference code's 2 g) would be >= 10 SE away.
    se = np.asarray(est.g_mu).std(axis=0) / np.sqrt(n_draws)
    assert np.all(np.abs(2 * (MU - C)) > 10 * se)


def test_constant_loss(x64):
    """Antithetic pairs cancel a constant in g_mu exactly; g_sigma = mean (eps^2 - 1) C / sigma."""
    key, P, value = jax.random.PRNGKey(5), 6, 2.5
    const = lambda t: jnp.asarray(value)
    est = es.nes_gradient(const, MU, SIGMA, key, n_pairs=P)
    np.testing.assert_array_equal(est.g_mu, 0.0)
    assert float(est.noise_var) == 0.0
    eps = _eps(key, P, 3)
    np.testing.assert_allclose(est.g_sigma, np.mean((eps**2 - 1) * value / SIGMA, 0), rtol=1e-13)
    assert np.all(np.abs(np.asarray(est.g_sigma)) > 0)
    # Rank and z-score shaping map a constant to 0, so both gradients vanish.
    for shaping in ("centered_ranks", "z_score"):
        est = es.nes_gradient(const, MU, SIGMA, key, n_pairs=P, shaping=shaping)
        np.testing.assert_array_equal(est.g_mu, 0.0)
        np.testing.assert_array_equal(est.g_sigma, 0.0)


def test_linear_loss_single_draw_and_mean(x64):
    """L = a.theta: per pair eps_i (sum_j a_j sigma_j eps_j) / sigma_i, so E[g_mu] = a."""
    a = np.array([1.5, -0.5, 2.0])
    key, P = jax.random.PRNGKey(11), 7
    fitness = lambda t: jnp.dot(jnp.asarray(a), t)
    est = es.nes_gradient(fitness, MU, SIGMA, key, n_pairs=P)
    eps = _eps(key, P, 3)
    per_pair = eps * (eps @ (a * SIGMA))[:, None] / SIGMA
    np.testing.assert_allclose(est.g_mu, per_pair.mean(0), rtol=1e-10)
    np.testing.assert_allclose(est.noise_var, per_pair.var(0).sum() / P, rtol=1e-10)
    L_sum = 2 * (a @ MU)  # L+ + L- for a linear loss
    want_sigma = np.mean((eps**2 - 1) * L_sum / (2 * SIGMA), 0)
    np.testing.assert_allclose(est.g_sigma, want_sigma, rtol=1e-10)
    np.testing.assert_allclose(est.loss_plus, (MU + SIGMA * eps) @ a, rtol=1e-12)
    np.testing.assert_allclose(est.loss_minus, (MU - SIGMA * eps) @ a, rtol=1e-12)
    # Uniform sigma: the closed form eps (eps . a).
    est = es.nes_gradient(fitness, MU, np.full(3, 0.2), key, n_pairs=P)
    np.testing.assert_allclose(est.g_mu, np.mean(eps * (eps @ a)[:, None], 0), rtol=1e-10)
    _assert_mean(_draws(fitness, MU, SIGMA, 3000, n_pairs=3).g_mu, a)


def test_sigma_grad_clip(x64):
    key, P = jax.random.PRNGKey(2), 8
    est = es.nes_gradient(_quadratic, MU, SIGMA, key, n_pairs=P, sigma_grad_clip=1.0)
    eps = _eps(key, P, 3)
    Lp = np.sum((MU + SIGMA * eps - C) ** 2, 1)
    Lm = np.sum((MU - SIGMA * eps - C) ** 2, 1)
    per = np.clip((eps**2 - 1) * (Lp + Lm)[:, None] / (2 * SIGMA), -1, 1)
    assert np.any(np.abs((eps**2 - 1) * (Lp + Lm)[:, None] / (2 * SIGMA)) > 1)
    np.testing.assert_allclose(est.g_sigma, per.mean(0), rtol=1e-10)


def test_maximize_negates(x64):
    key = jax.random.PRNGKey(3)
    fitness = lambda t: jnp.sin(t).sum() + t[0] * t[1]
    lo = es.nes_gradient(fitness, MU, SIGMA, key, n_pairs=5)
    hi = es.nes_gradient(fitness, MU, SIGMA, key, n_pairs=5, maximize=True)
    np.testing.assert_array_equal(hi.g_mu, -lo.g_mu)
    np.testing.assert_array_equal(hi.g_sigma, -lo.g_sigma)
    np.testing.assert_array_equal(hi.loss_plus, -lo.loss_plus)
    np.testing.assert_array_equal(hi.noise_var, lo.noise_var)


def test_shaping_against_scipy(x64):
    key, P = jax.random.PRNGKey(4), 6
    eps = _eps(key, P, 3)
    losses = np.concatenate(
        [np.sum((MU + SIGMA * eps - C) ** 2, 1), np.sum((MU - SIGMA * eps - C) ** 2, 1)]
    )
    shaped = {
        "centered_ranks": (scipy.stats.rankdata(losses) - 1) / (2 * P - 1) - 0.5,
        "z_score": scipy.stats.zscore(losses),
    }
    for name, s in shaped.items():
        est = es.nes_gradient(_quadratic, MU, SIGMA, key, n_pairs=P, shaping=name)
        want = np.mean(eps * (s[:P] - s[P:])[:, None] / (2 * SIGMA), 0)
        np.testing.assert_allclose(est.g_mu, want, rtol=1e-10, err_msg=name)
        np.testing.assert_allclose(est.loss_plus, losses[:P], rtol=1e-12)  # raw, not shaped


def test_parity_with_evosax_open_es(x64):
    """evosax Open_ES (antithetic) on a quadratic, raw and centered-rank fitness.

    Conventions: evosax minimizes, draws z_plus = normal(key, (P, n)) and uses
    grad = sum_i f_i z_i / (2P std) over the 2P members, i.e. exactly our g_mu for a scalar std;
    its update with optax.sgd(lr) is mean - lr * grad, i.e. our es_step.
    """
    P, n, lr, s, n_draws = 5, 3, 0.1, 0.3, 1000
    shape_fns = {
        "none": identity_fitness_shaping_fn,
        "centered_ranks": centered_rank_fitness_shaping_fn,
    }
    mu, sigma = jnp.asarray(MU), jnp.full(n, s)

    def evosax_update(shaping, key):
        algo = Open_ES(
            2 * P,
            jnp.zeros(n),
            optimizer=optax.sgd(lr),
            std_schedule=optax.constant_schedule(s),
            fitness_shaping_fn=shape_fns[shaping],
        )
        state = algo.init(key, mu, algo.default_params)
        pop, state = algo.ask(key, state, algo.default_params)
        state, _ = algo.tell(key, pop, jax.vmap(_quadratic)(pop), state, algo.default_params)
        return state.mean - mu

    def ours_update(shaping, key):
        est = es.nes_gradient(_quadratic, mu, sigma, key, n_pairs=P, shaping=shaping)
        return es.es_step(mu, sigma, est, lr, 0.0)[0] - mu

    @jax.jit  # one compilation for both libraries and both shapings
    def draws(k_evo, k_ours):
        ke, ko = jax.random.split(k_evo, n_draws), jax.random.split(k_ours, n_draws)
        return {
            name: (
                jax.vmap(lambda k, m=name: evosax_update(m, k))(ke),
                jax.vmap(lambda k, m=name: ours_update(m, k))(ko),
            )
            for name in shape_fns
        }

    key = jax.random.PRNGKey(9)
    k1, k2 = jax.random.split(jax.random.PRNGKey(10))
    for name, (evo, ours) in draws(k1, k2).items():
        # Same key: the same noise, hence the same update to rounding.
        np.testing.assert_allclose(
            ours_update(name, key), evosax_update(name, key), rtol=1e-12, atol=1e-14, err_msg=name
        )
        # Independent key streams: the mean updates agree within their standard errors.
        evo, ours = np.asarray(evo), np.asarray(ours)
        se = np.sqrt(evo.var(0) / n_draws + ours.var(0) / n_draws)
        assert np.all(np.abs(evo.mean(0) - ours.mean(0)) <= 4.5 * se), name
        if name == "none":
            _assert_mean(ours, -lr * 2 * (MU - C))


def _nan_above(theta):
    return jnp.where(theta[0] > MU[0], jnp.nan, jnp.sum(theta**2))


def test_non_finite_fitness():
    key = jax.random.PRNGKey(0)
    mu, sigma = jnp.asarray(MU, jnp.float32), jnp.asarray(SIGMA, jnp.float32)

    @jax.jit  # one compilation for every case
    def run(k):
        nan = {
            s: es.nes_gradient(_nan_above, mu, sigma, k, n_pairs=4, shaping=s) for s in es.SHAPINGS
        }
        inf = es.nes_gradient(lambda t: jnp.inf * t[0], mu, sigma, k, n_pairs=4)
        ok = es.nes_gradient(_quadratic, mu, sigma, k, n_pairs=4)
        return nan, inf, ok

    nan, inf, ok = run(key)
    for shaping, est in {**nan, "inf": inf}.items():
        assert not bool(est.finite), shaping
        np.testing.assert_array_equal(est.g_mu, 0.0, err_msg=shaping)
        np.testing.assert_array_equal(est.g_sigma, 0.0, err_msg=shaping)
        assert float(est.noise_var) == 0.0
    # Raw losses are returned as they are (about half the perturbations have theta_0 > mu_0).
    n_nan = np.isnan(np.concatenate([nan["none"].loss_plus, nan["none"].loss_minus])).sum()
    assert n_nan == 4  # antithetic: exactly one of mu +- sigma eps exceeds mu_0 per pair
    # Finite losses give finite=True and non-zero gradients under jit.
    assert bool(ok.finite) and np.all(np.asarray(ok.g_mu) != 0.0)
    with pytest.raises(ValueError, match="fitness: returned non-finite values"):
        es.nes_gradient(_nan_above, mu, sigma, key, n_pairs=4)


def test_validation():
    key, mu, sigma = jax.random.PRNGKey(0), jnp.zeros(3), jnp.ones(3)
    with pytest.raises(ValueError, match="mu"):
        es.nes_gradient(_quadratic, jnp.zeros((3, 1)), sigma, key)
    with pytest.raises(ValueError, match="sigma"):
        es.nes_gradient(_quadratic, mu, jnp.ones(4), key)
    with pytest.raises(ValueError, match="sigma"):
        es.nes_gradient(_quadratic, mu, jnp.array([1.0, 0.0, 1.0]), key)
    with pytest.raises(ValueError, match="n_pairs"):
        es.nes_gradient(_quadratic, mu, sigma, key, n_pairs=0)
    with pytest.raises(ValueError, match="shaping"):
        es.nes_gradient(_quadratic, mu, sigma, key, shaping="ranks")
    with pytest.raises(ValueError, match="sigma_grad_clip"):
        es.nes_gradient(_quadratic, mu, sigma, key, sigma_grad_clip=0.0)
    with pytest.raises(ValueError, match="fitness"):
        es.nes_gradient(lambda t: t, mu, sigma, key)


def test_surrogate_and_es_step():
    cost = es.surrogate_cost(jnp.array([0.0, 2.0]), jnp.array([0.3, 1.0]))
    np.testing.assert_allclose(cost, [0.3, 1.2], rtol=1e-6)
    np.testing.assert_allclose(es.surrogate_cost(2.0, 1.0, weight=0.5), 2.0)
    est = es.NESEstimate(
        g_mu=jnp.array([1.0, -2.0]),
        g_sigma=jnp.array([10.0, -1.0]),
        noise_var=jnp.array(0.0),
        loss_plus=jnp.zeros(1),
        loss_minus=jnp.zeros(1),
        finite=jnp.array(True),
    )
    mu, sigma = es.es_step(jnp.array([0.0, 1.0]), jnp.array([0.02, 0.02]), est, 0.1, 0.001)
    np.testing.assert_allclose(mu, [-0.1, 1.2], rtol=1e-6)
    # sigma: 0.02 - 0.01 = 0.01 and 0.02 + 0.001 = 0.021; the floor only bites below 1e-4.
    np.testing.assert_allclose(sigma, [0.01, 0.021], rtol=1e-6)
    _, sigma = es.es_step(jnp.zeros(2), jnp.array([0.005, 0.02]), est, 0.1, 0.001)
    np.testing.assert_allclose(sigma, [1e-4, 0.021], rtol=1e-6)


@pytest.mark.parametrize("r, rho", [(0.01, 0.75), (0.5, 0.9), (0.2, 0.0)])
def test_scheduled_update_uses_global_k(r, rho, x64):
    opt = es.optimizer(r, rho)
    g = jnp.array([1.0, -3.0, 0.25])
    jitted = jax.jit(lambda g, k: es.scheduled_update(opt, g, k))
    for k in (1, 2, 7, 150):
        want = -r / k**rho * np.asarray(g)
        np.testing.assert_allclose(es.scheduled_update(opt, g, k), want, rtol=1e-14)
        np.testing.assert_allclose(jitted(g, k), want, rtol=1e-14)
    # A fresh optax state instead would be at count 0, i.e. step r for every k.
    updates, _ = opt.update(g, opt.init(g))
    np.testing.assert_allclose(updates, -r * np.asarray(g), rtol=1e-14)
    with pytest.raises(ValueError, match="r"):
        es.optimizer(0.0, 0.75)
    with pytest.raises(ValueError, match="rho"):
        es.optimizer(0.01, -1.0)
