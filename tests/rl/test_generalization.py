"""Bounds of Theorem 5.3.1 / Lemma 5.4.5 / Theorems 5.3.6-5.3.7, the synthetic oracle, and the
statistical checks of spec 5.2 on FedGen runs over 200 seeds."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.special

from safejax.rl import fedgen as fg
from safejax.rl import generalization as gen
from safejax.rl import synthetic as syn

# ----------------------------------------------------------------------------------------------
# closed-form bounds


@pytest.mark.parametrize(
    "n,b01,b05",
    [
        (10, 0.5147, 0.4295),
        (20, 0.3639, 0.3037),
        (100, 0.1628, 0.1358),
        (200, 0.1151, 0.0960),
        (1000, 0.0515, 0.0429),
        (10000, 0.0163, 0.0136),
    ],
)
def test_hoeffding_table(n, b01, b05):  # spec 1.4 table
    assert abs(gen.hoeffding_bias(0.01, n) - b01) < 5e-5
    assert gen.thm531_bias is gen.hoeffding_bias  # the theorem's name and the inequality's
    assert abs(gen.hoeffding_bias(0.05, n) - b05) < 5e-5


def test_inversions():
    assert gen.samples_needed(0.05, 0.01) == 1060
    for b, g in [(0.05, 0.01), (0.1, 0.05), (0.0163, 0.01), (0.3, 0.2)]:
        n = gen.samples_needed(b, g)
        assert gen.hoeffding_bias(g, n) <= b < gen.hoeffding_bias(g, n - 1)  # the smallest N
    for n, g in [(10, 0.01), (200, 0.05), (1000, 0.3)]:
        assert math.isclose(gen.gamma_for(n, gen.hoeffding_bias(g, n)), g, rel_tol=1e-12)
    assert gen.gamma_for(1, 0.01) == 1.0  # vacuous, capped


def test_t1_t2_thesis_example():
    # spec 1.4: y = 0.37 with the thesis setting N = 10: UB = 0.885, LB_safe = 0.114
    b = gen.hoeffding_bias(0.01, 10)
    assert abs(gen.t1_upper(0.37, b) - 0.885) < 5e-4
    assert abs(gen.t2_lower(0.37, b, 0.01) - 0.114) < 5e-4
    y = np.array([0.0, 0.5, 1.0])
    np.testing.assert_allclose(gen.t2_lower(y, 0.1, 0.2), 0.8 * (0.9 - y))
    np.testing.assert_allclose(gen.t1_upper(jnp.asarray(y), 0.1), y + 0.1)


def test_max_adoptions_and_stopping_constants():
    assert gen.max_adoptions(gen.hoeffding_bias(0.01, 10)) == 1  # 1 / 0.5147
    assert gen.max_adoptions(gen.hoeffding_bias(0.01, 10) / 7.5) == 14  # the code's b = 0.0686
    assert gen.max_adoptions(0.25) == 4
    assert gen.q_auto(0.0025) == pytest.approx(0.2)
    assert gen.thm536_conditions(0.2, 0.1, 2.5, 0.025) == (True, True, True)
    assert gen.thm536_conditions(0.21, 0.1, 2.5, 0.025) == (False, True, False)
    assert gen.thm536_conditions(0.1, 0.09, 2.5, 0.025) == (True, False, False)


def test_thm537():
    for s in (1.4, 1.5, 2.0, 1.9):  # the Gamma series sum_k k^(-2 rho)
        assert gen.riemann_zeta(s) == pytest.approx(scipy.special.zeta(s), rel=1e-10)
    e0, sig, lip, r, rho = 0.04, 0.5, 0.1, 0.01, 0.75
    want = (
        (lip**2 + (1 + (4 * e0 + 2 * math.sqrt(e0)) ** 2) * sig**2)
        * r
        * scipy.special.zeta(1.5)
        / e0
    )
    assert gen.thm537_kappa(r, rho, lip, sig, e0) == pytest.approx(want, rel=1e-10)
    out = gen.thm537_bound(0.1, 2.0, 0.04, 0.5147, 0.01, 0.3, 8, 0.01, 0.1, 1.0, 10.0)
    assert out.gap == pytest.approx(0.1 * 0.14 / 2.0 + 1.0 + 20 * 0.5147)
    want_p = 1 - 0.01 - 2 * math.exp(-2.0) - 0.1 - 0.7**8 - 0.01
    assert out.probability == pytest.approx(want_p)
    # more learners -> higher probability ((1 - beta)^|V| term), everything else fixed
    probs = [
        gen.thm537_bound(0.1, 2, 0.04, 0.1, 0.01, 0.3, v, 0, 0.1, 1, 10).probability
        for v in (1, 2, 4, 8)
    ]
    assert np.all(np.diff(probs) > 0)


@pytest.mark.parametrize("gamma", [0.0, 1.0, 1.5, -0.1])
def test_gamma_outside_unit_interval(gamma):
    with pytest.raises(ValueError, match="gamma"):
        gen.hoeffding_bias(gamma, 10)
    with pytest.raises(ValueError, match="gamma"):
        gen.samples_needed(0.05, gamma)
    with pytest.raises(ValueError, match="gamma"):
        gen.t2_lower(0.3, 0.1, gamma)


def test_other_validation():
    with pytest.raises(ValueError, match="n_samples"):
        gen.hoeffding_bias(0.01, 0)
    with pytest.raises(ValueError, match="b_min"):
        gen.max_adoptions(0.0)
    with pytest.raises(ValueError, match="beta_bar"):
        gen.thm537_bound(0.1, 2, 0.04, 0.1, 0.01, 1.5, 8, 0, 0.1, 1, 10)
    with pytest.raises(ValueError, match="step_exponent"):
        gen.thm537_kappa(0.01, 0.5, 0.1, 0.5, 0.04)
    with pytest.raises(ValueError, match="depths"):
        syn.make_problem([[0.0]], [1.0], [1.0])


# ----------------------------------------------------------------------------------------------
# synthetic oracle


@pytest.mark.parametrize("dim", [1, 2])
def test_synthetic_objective(x64, dim):
    p = syn.two_wells(dim)
    rng = np.random.default_rng(0)
    xs = rng.uniform(-5, 5, (500, dim))
    e = syn.eta(p, xs)
    assert np.all((e >= 0) & (e <= 1))
    # analytic gradient against autodiff and central differences
    auto = jax.jit(jax.vmap(jax.grad(lambda t: syn.eta(p, t))))(jnp.asarray(xs))
    np.testing.assert_allclose(syn.grad_eta(p, xs), auto, rtol=1e-9, atol=1e-12)
    h = 1e-6
    fd = np.stack(
        [(syn.eta(p, xs + h * u) - syn.eta(p, xs - h * u)) / (2 * h) for u in np.eye(dim)], -1
    )
    np.testing.assert_allclose(syn.grad_eta(p, xs), fd, atol=1e-7)
    # global minimum against a dense grid along the axis of the wells
    theta_star, eta_star = syn.global_min(p)
    grid = np.zeros((200001, dim))
    grid[:, 0] = np.linspace(-5, 5, 200001)
    assert eta_star <= syn.eta(p, grid).min() + 1e-12
    assert eta_star == pytest.approx(syn.eta(p, grid).min(), abs=1e-8)
    assert np.linalg.norm(syn.grad_eta(p, theta_star)) < 1e-10
    assert theta_star[0] == pytest.approx(1.5, abs=0.01)


def test_oracle_unbiased(x64):
    # Lemma 5.3.5: E z = grad eta; Assumption 5.3.4: E||z - grad||^2 = d s^2; E y = eta
    p = syn.two_wells(2)
    oracle = syn.make_oracle(p, 50, 0.3)
    theta = jnp.array([1.0, -0.4])
    draw = jax.jit(
        jax.vmap(lambda k: oracle(theta, theta, jax.random.fold_in(jax.random.key(1), k)))
    )
    out = draw(jnp.arange(4000))
    g = syn.grad_eta(p, np.asarray(theta))
    se_z = 0.3 / math.sqrt(4000)
    np.testing.assert_array_less(np.abs(np.asarray(out.z).mean(0) - g), 4 * se_z)
    e = float(syn.eta(p, np.asarray(theta)))
    assert abs(float(out.y.mean()) - e) < 4 * math.sqrt(e * (1 - e) / (50 * 4000))
    sq = np.sum((np.asarray(out.z) - g) ** 2, 1).mean()
    assert sq == pytest.approx(float(out.noise_var[0]), rel=0.1)
    assert float(out.noise_var[0]) == pytest.approx(2 * 0.09)
    assert np.all(out.finite)


# ----------------------------------------------------------------------------------------------
# spec 5.2: statistics of FedGen runs on 200 seeds (Theorems 5.3.1, 5.3.6, 5.3.7)

PROBLEM = syn.two_wells(1)
NOISE = 0.025  # sigma_noise = 0.025 (d = 1): q >= 4 sigma = 0.1
ORACLE = syn.make_oracle(PROBLEM, 100, NOISE)  # b = 0.1628
STAT_CFG = fg.FedGenConfig(K=200, n_env=100, r=0.19, step_exponent=0.7, q=0.25)
N_SEEDS = 200


def _jit_run(f, *args):
    """jit, compile and call ``f``; the programs are small and their compilation dominates the
    test time, so the expensive LLVM passes are skipped."""
    opts = {"xla_llvm_disable_expensive_passes": True}
    return jax.jit(f).lower(*args).compile(compiler_options=opts)(*args)


@functools.cache
def _runs(v, topology="star"):
    """|V| = v runs on N_SEEDS seeds; learner i has the same theta_0 and key stream for all v."""
    cfg = STAT_CFG._replace(topology=topology)
    keys = jax.random.split(jax.random.key(2024), N_SEEDS)
    th0 = jax.vmap(lambda k: jax.random.uniform(k, (8, 1), minval=-4.5, maxval=4.5))(keys)
    roots = jax.vmap(lambda k: jax.random.fold_in(k, 1))(keys)
    one = lambda th, root: fg.run(th, jnp.ones_like(th), root, ORACLE, cfg)
    out = _jit_run(lambda *a: jax.lax.map(lambda b: one(*b), a), th0[:, :v], roots)
    return jax.tree_util.tree_map(np.asarray, out)


def _lipschitz_grad():
    xs = np.linspace(-8, 8, 400001)[:, None]
    g = syn.grad_eta(PROBLEM, xs)[:, 0]
    return np.max(np.abs(np.diff(g)) / np.diff(xs[:, 0]))


def test_theorem_531_coverage(x64):
    _, logs = _runs(8)
    b = gen.hoeffding_bias(STAT_CFG.gamma, STAT_CFG.n_env)
    m = logs.measured  # fresh measurements (y paired with the theta it was measured at)
    eta = syn.eta(PROBLEM, logs.theta_measured)  # (seed, K, V)
    n = m.sum()
    se = math.sqrt(STAT_CFG.gamma * (1 - STAT_CFG.gamma) / n)
    one_sided = np.mean((eta <= logs.y + b)[m])
    two_sided = np.mean((np.abs(logs.y - eta) <= b)[m])
    assert n > 10000
    assert one_sided >= 1 - STAT_CFG.gamma - 3 * se
    assert two_sided >= 1 - STAT_CFG.gamma - 3 * se


def test_theorem_536(x64):
    lip = _lipschitz_grad()
    assert gen.thm536_conditions(STAT_CFG.r, STAT_CFG.q, lip, NOISE).ok
    state, logs = _runs(8)
    b = gen.hoeffding_bias(STAT_CFG.gamma, STAT_CFG.n_env)
    # (T3): every learner stopped with theta constant over the last 20 iterations
    th = np.concatenate([logs.theta_measured[:, -20:], state.theta[:, None]], axis=1)
    converged = np.all(state.stop, 1) & np.all(th == th[:, -1:], axis=(1, 2, 3))
    assert converged.mean() >= 0.99
    eta_inf = syn.eta(PROBLEM, state.theta)
    eta_fs = syn.eta(PROBLEM, state.theta_fs)
    # (T4) almost consensus
    assert np.mean(eta_inf.max(1) - eta_inf.min(1)) <= 2 * b
    # (T5) Pareto improvement of the adopters (tolerance: 3 standard errors)
    adopted = state.n_adopt > 0
    gain = (eta_inf - eta_fs)[adopted]
    assert adopted.sum() > 100
    assert gain.mean() <= -2 * b + 3 * gain.std() / math.sqrt(gain.size)


def test_theorem_537_trend(x64):
    _, eta_star = syn.global_min(PROBLEM)
    p = []
    for v in (1, 2, 4, 8):
        state, _ = _runs(v, "isolated" if v == 1 else "star")  # the same algorithm for |V| = 1
        best = syn.eta(PROBLEM, state.theta).min(1)
        p.append(np.mean(best - eta_star < 0.02))
    assert np.all(np.diff(p) >= 0), p
    assert p[-1] - p[0] > 0.3, p


def test_collaboration_helps(x64):
    # spec 5.3 item 6 on the synthetic task: learner 0 in FedGen (|V| = 8) against learner 0
    # alone without a Cloud (same theta_0 and key stream)
    state, _ = _runs(8)
    iso, iso_logs = _runs(1, "isolated")
    assert not iso_logs.adopt.any()
    # identical up to the first stop, and the isolated learner ends at theta_{k_fs}
    np.testing.assert_array_equal(iso.k_fs[:, 0], state.k_fs[:, 0])
    np.testing.assert_array_equal(iso.theta_fs[:, 0], state.theta_fs[:, 0])
    assert iso.stop.mean() > 0.99
    np.testing.assert_array_equal(iso.theta[iso.stop], iso.theta_fs[iso.stop])
    eta_fed = syn.eta(PROBLEM, state.theta[:, 0]).mean()
    eta_iso = syn.eta(PROBLEM, iso.theta[:, 0]).mean()
    assert eta_fed < eta_iso - 2 * gen.hoeffding_bias(STAT_CFG.gamma, STAT_CFG.n_env)
