"""Exact soft policy iteration on the meta-MDP M_Theta (update (6.4), Theorem 6.4.1): spec C-1.

Oracles: a literal NumPy value iteration of the fixed policy's soft Bellman equations, NumPy /
``jax.nn.softmax`` of ``R / alpha`` (the contextual-bandit limit, spec §2.1), the closed-form
soft value ``(I - gamma P)^{-1} alpha LSE(R / alpha)``, SAC's soft policy improvement, the
bounds of Theorem 6.4.1 and a brute-force propagation of the task distribution for the regret.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.special

from safejax.rl import soft_pi as S

N_TASKS, N_THETA = 8, 16
GAMMAS = (0.0, 0.5, 0.8, 0.95)
ALPHAS = (1.0, 0.1, 0.01)


def toy(seed=0):
    """8 tasks, random Markov kernel (some zero entries), |Theta| = 16, R uniform in [0, 1]."""
    rng = np.random.default_rng(seed)
    R = rng.random((N_TASKS, N_THETA))
    P = rng.random((N_TASKS, N_TASKS)) * (rng.random((N_TASKS, N_TASKS)) < 0.6)
    P[np.arange(N_TASKS), rng.integers(0, N_TASKS, N_TASKS)] += 0.1  # no empty row
    P /= P.sum(1, keepdims=True)
    return R, P


def random_policy(rng, zeros=False):
    z = rng.random((N_TASKS, N_THETA)) ** 3
    if zeros:
        z[rng.random(z.shape) < 0.3] = 0.0
        z[:, 0] += 0.1
    return z / z.sum(1, keepdims=True)


def np_softmax(x):
    e = np.exp(x - x.max(1, keepdims=True))
    return e / e.sum(1, keepdims=True)


def literal_soft_evaluation(R, P, zeta, alpha, gamma):
    """Value iteration of the soft Bellman equations above (6.4), one entry at a time."""
    n_tasks, n = R.shape
    iters = 10 if gamma == 0 else int(math.ceil(math.log(1e-15) / math.log(gamma))) + 50
    V = np.zeros(n_tasks)
    for _ in range(iters):
        Q = np.zeros((n_tasks, n))
        for tau in range(n_tasks):
            ev = 0.0
            for nxt in range(n_tasks):
                ev += P[tau, nxt] * V[nxt]
            for th in range(n):
                Q[tau, th] = R[tau, th] + gamma * ev
        V_new = np.zeros(n_tasks)
        for tau in range(n_tasks):
            for th in range(n):
                z = zeta[tau, th]
                if z > 0:
                    V_new[tau] += z * (Q[tau, th] - alpha * math.log(z))
        V = V_new
    return Q, V


# ----------------------------------------------------------------------------------------------
# soft_q: the soft Bellman equations


@pytest.mark.parametrize("gamma", GAMMAS)
def test_soft_q_solves_bellman_equations(x64, gamma):
    R, P = toy(1)
    rng = np.random.default_rng(2)
    for alpha, zeros in ((1.0, False), (0.1, True)):
        zeta = random_policy(rng, zeros=zeros)
        Q = np.asarray(S.soft_q(R, P, zeta, alpha, gamma))
        Q_ref, _ = literal_soft_evaluation(R, P, zeta, alpha, gamma)
        np.testing.assert_allclose(Q, Q_ref, rtol=0, atol=1e-9)
        # residual of the Bellman equations with soft_q's own Q, entry by entry
        V = np.zeros(N_TASKS)
        for t in range(N_TASKS):
            for j in range(N_THETA):
                if zeta[t, j] > 0:
                    V[t] += zeta[t, j] * (Q[t, j] - alpha * math.log(zeta[t, j]))
        for t in range(N_TASKS):
            ev = sum(P[t, u] * V[u] for u in range(N_TASKS))
            for j in range(N_THETA):
                assert abs(Q[t, j] - (R[t, j] + gamma * ev)) < 1e-9


def test_soft_q_hand_worked(x64):
    # one task, P = [[1]]: V = (E R + alpha H) / (1 - gamma); zeta = (1/2, 1/2), R = (0, 1)
    R, P, zeta, alpha, gamma = [[0.0, 1.0]], [[1.0]], [[0.5, 0.5]], 0.5, 0.5
    V = (0.5 + 0.5 * math.log(2.0)) / (1 - gamma)
    Q = S.soft_q(R, P, zeta, alpha, gamma)
    np.testing.assert_allclose(np.asarray(Q), [[gamma * V, 1.0 + gamma * V]], rtol=0, atol=1e-14)


def test_soft_q_jit_and_vmap(x64):
    R, P = toy(3)
    zeta = random_policy(np.random.default_rng(4))
    gammas = jnp.asarray(GAMMAS)
    batched = jax.jit(jax.vmap(S.soft_q, in_axes=(None, None, None, None, 0)))(
        R, P, zeta, 0.3, gammas
    )
    for i, g in enumerate(GAMMAS):
        Q_ref, _ = literal_soft_evaluation(R, P, zeta, 0.3, g)
        np.testing.assert_allclose(np.asarray(batched[i]), Q_ref, rtol=0, atol=1e-9)


# ----------------------------------------------------------------------------------------------
# soft policy iteration: convergence and the bandit limit


@pytest.mark.parametrize("alpha", ALPHAS)
def test_limit_is_softmax_of_R_for_every_gamma(x64, alpha):
    R, P = toy(0)
    ref = jax.nn.softmax(jnp.asarray(R) / alpha, axis=-1)
    out = jax.vmap(lambda g: S.soft_policy_iteration(R, P, alpha, g))(jnp.asarray(GAMMAS))
    for i, gamma in enumerate(GAMMAS):
        zeta = np.asarray(out.zeta[i])
        assert bool(out.converged[i])
        # the first update already reaches softmax(R / alpha); the second confirms it
        assert int(out.iterations[i]) == 2
        # one more update (6.4), computed here from soft_q, moves it by < 1e-8
        nxt = np_softmax(np.asarray(S.soft_q(R, P, zeta, alpha, gamma)) / alpha)
        assert np.max(np.abs(nxt - zeta)) < 1e-8
        np.testing.assert_allclose(zeta, np.asarray(ref), rtol=0, atol=1e-9)
        np.testing.assert_allclose(zeta, np_softmax(R / alpha), rtol=0, atol=1e-9)


def test_limit_from_random_start_and_soft_optimality(x64):
    R, P = toy(5)
    rng = np.random.default_rng(6)
    alpha, gamma = 0.2, 0.9
    zeta0 = random_policy(rng)
    out = S.soft_policy_iteration(R, P, alpha, gamma, zeta0=zeta0)
    assert bool(out.converged) and float(out.delta) < 1e-10
    np.testing.assert_allclose(np.asarray(out.zeta), np_softmax(R / alpha), rtol=0, atol=1e-9)

    def soft_v(zeta):
        Q = np.asarray(S.soft_q(R, P, zeta, alpha, gamma))
        return np.sum(zeta * (Q - alpha * np.log(np.where(zeta > 0, zeta, 1.0))), axis=1)

    # closed form V* = (I - gamma P)^{-1} alpha LSE(R / alpha)
    v_star = np.linalg.solve(
        np.eye(N_TASKS) - gamma * P, alpha * scipy.special.logsumexp(R / alpha, axis=1)
    )
    np.testing.assert_allclose(soft_v(np.asarray(out.zeta)), v_star, rtol=0, atol=1e-10)
    # SAC Lemma 2 (soft policy improvement): Q^{zeta_1} >= Q^{zeta_0} entrywise
    zeta1 = np_softmax(np.asarray(S.soft_q(R, P, zeta0, alpha, gamma)) / alpha)
    Q0 = np.asarray(S.soft_q(R, P, zeta0, alpha, gamma))
    Q1 = np.asarray(S.soft_q(R, P, zeta1, alpha, gamma))
    assert np.all(Q1 >= Q0 - 1e-12) and np.max(Q1 - Q0) > 1e-3
    # the limit's soft value dominates that of any other policy
    for _ in range(20):
        assert np.all(soft_v(random_policy(rng, zeros=True)) <= v_star + 1e-12)


def test_float32_default_tol_converges():
    R, P = toy(0)
    for alpha, gamma in ((1.0, 0.0), (0.01, 0.5), (0.01, 0.95)):
        out = S.soft_policy_iteration(R, P, alpha, gamma)
        assert out.zeta.dtype == jnp.float32 and bool(out.converged)
        np.testing.assert_allclose(np.asarray(out.zeta), np_softmax(R / alpha), atol=1e-3)


# ----------------------------------------------------------------------------------------------
# Theorem 6.4.1's gap


def test_optimality_gap_hand_worked(x64):
    R = [[0.0, 1.0], [2.0, 2.0]]
    zeta = [[0.25, 0.75], [0.5, 0.5]]
    np.testing.assert_allclose(np.asarray(S.optimality_gap(R, zeta)), [0.25, 0.0], atol=1e-15)


@pytest.mark.parametrize("gamma", GAMMAS)
def test_gap_below_alpha_log_n(x64, gamma):
    R, P = toy(7)
    gaps = []
    for alpha in ALPHAS:
        zeta = np.asarray(S.soft_policy_iteration(R, P, alpha, gamma).zeta)
        gap = np.asarray(S.optimality_gap(R, zeta))
        ref = [
            sum(zeta[t, j] * (max(R[t]) - R[t, j]) for j in range(N_THETA)) for t in range(N_TASKS)
        ]
        np.testing.assert_allclose(gap, ref, rtol=0, atol=1e-12)
        entropy = -np.sum(zeta * np.log(zeta), axis=1)
        assert np.all(gap <= alpha * entropy + 1e-12)  # E R + alpha H >= max R at the optimum
        assert np.all(alpha * entropy <= alpha * math.log(N_THETA) + 1e-12)
        # Theorem 6.4.1 in value form on the library's zeta_alpha (inequality (12) of [197]):
        # with V_hard(zeta) = (I - gamma P)^{-1} E_zeta R and V* the greedy policy's value,
        # 0 <= V* - V_hard(zeta_alpha) <= alpha log n / (1 - gamma), and the library's soft
        # value of zeta_alpha lies in [V*, V* + alpha log n / (1 - gamma)]
        solve = lambda r: np.linalg.solve(np.eye(N_TASKS) - gamma * P, r)  # noqa: E731
        v_star, v_hard = solve(R.max(1)), solve(np.sum(zeta * R, axis=1))
        Q = np.asarray(S.soft_q(R, P, zeta, alpha, gamma))
        v_soft = np.sum(zeta * (Q - alpha * np.log(zeta)), axis=1)
        bound = alpha * math.log(N_THETA) / (1 - gamma)
        np.testing.assert_allclose(v_star - v_hard, solve(gap), rtol=0, atol=1e-12)
        assert np.all(v_star - v_hard > 0) and np.all(v_star - v_hard <= bound)
        assert np.all(v_soft >= v_star - 1e-12) and np.all(v_soft <= v_star + bound + 1e-12)
        if alpha == 1.0:  # the soft side is nearly attained: E R + alpha H ~ max R + alpha log n
            assert np.max((v_soft - v_star) / bound) > 0.8
        gaps.append(gap)
    # the gap shrinks with the temperature (d E_beta[R] / d beta = Var >= 0, beta = 1 / alpha)
    assert np.all(gaps[0] > gaps[1]) and np.all(gaps[1] > gaps[2])
    assert np.all(gaps[0] > 0.05)  # non-vacuous at alpha = 1


# ----------------------------------------------------------------------------------------------
# regret


def test_regret_bounds_closed_forms(x64):
    log16 = math.log(16.0)
    got = float(S.regret_bound([1.0, 1 / 2, 1 / 3], 16, 0.5, 0.1))
    assert got == pytest.approx(11 / 6 * log16 / 0.5 + 0.1, rel=1e-13)
    got = float(S.regret_bound_harmonic(4, 16, 0.5, 0.1))
    assert got == pytest.approx((1 + math.log(3.0)) * log16 / 0.5 + 0.1, rel=1e-13)
    for K in (2, 3, 10, 100, 1000, 5000):
        harmonic = float(S.regret_bound(1.0 / np.arange(1, K), 16, 0.8, 0.0))
        assert harmonic <= float(S.regret_bound_harmonic(K, 16, 0.8, 0.0)) + 1e-12
    # the printed constant (log K - 1) is below the actual sum, so it is not a bound (spec F5)
    K = 10
    printed = (math.log(K) - 1) * log16 / 0.2
    assert float(S.regret_bound(1.0 / np.arange(1, K), 16, 0.8, 0.0)) > printed + 1.0


def brute_force_expected_regret(R, P, alphas, tau0, zeta_init):
    """sum_k (e_{tau0} P^{k-1}) . gap_k with gap_k the gap of softmax(R / alpha_{k-1})."""
    policies = [zeta_init] + [np_softmax(R / a) for a in alphas]
    dist = np.eye(R.shape[0])[tau0]
    total = 0.0
    for zeta in policies:
        total += dist @ np.sum(zeta * (R.max(1, keepdims=True) - R), axis=1)
        dist = dist @ P
    return total


@pytest.mark.parametrize("K", [10, 100, 1000])
def test_simulated_regret_below_theorem_bound(x64, K):
    R, P = toy(8)
    gamma, tau0, n_chains = 0.8, 3, 512
    alphas = 1.0 / np.arange(1, K)  # alpha_1 .. alpha_{K-1}
    sim = S.simulate_regret(jax.random.key(K), R, P, alphas, gamma, tau0, n_chains=n_chains)
    init_gap = np.mean(R[tau0].max() - R[tau0])  # uniform theta_hat_1
    assert float(sim.init_gap) == pytest.approx(init_gap, abs=1e-14)
    np.testing.assert_allclose(np.asarray(sim.zetas[-1]), np_softmax(R / alphas[-1]), atol=1e-9)
    exact = brute_force_expected_regret(R, P, alphas, tau0, np.full(R.shape, 1 / N_THETA))
    assert float(sim.exact) == pytest.approx(exact, rel=1e-11)
    # Monte-Carlo chains agree with the exact expectation (4 standard errors)
    for draws in (np.asarray(sim.per_chain), np.asarray(sim.realized)):
        se = draws.std() / math.sqrt(n_chains)
        assert abs(draws.mean() - exact) <= 4 * se + 1e-12
    assert float(sim.mean) == pytest.approx(np.mean(np.asarray(sim.per_chain)), rel=1e-12)
    # Theorem 6.4.1 with alpha_k = 1/k and the corrected constant (spec F5)
    bound = (1 + math.log(K - 1)) * math.log(N_THETA) / (1 - gamma) + init_gap
    assert float(sim.mean) <= bound
    assert float(S.regret_bound_harmonic(K, N_THETA, gamma, sim.init_gap)) == pytest.approx(bound)
    # the bandit structure gives the tighter, per-chain bound without 1 / (1 - gamma)
    tight = float(np.sum(alphas)) * math.log(N_THETA) + init_gap
    assert np.all(np.asarray(sim.per_chain) <= tight + 1e-12)


def test_simulated_regret_with_given_round_one_policy(x64):
    R, P = toy(9)
    alphas = 1.0 / np.arange(1, 20)
    greedy = np.eye(N_THETA)[R.argmax(1)]  # theta_hat_1 = the comparator: zero round-1 gap
    sim = S.simulate_regret(jax.random.key(0), R, P, alphas, 0.5, 0, zeta_init=greedy)
    assert float(sim.init_gap) == 0.0
    exact = brute_force_expected_regret(R, P, alphas, 0, greedy)
    assert float(sim.exact) == pytest.approx(exact, rel=1e-11)
    uniform = S.simulate_regret(jax.random.key(0), R, P, alphas, 0.5, 0)
    assert float(uniform.exact - sim.exact) == pytest.approx(float(uniform.init_gap), rel=1e-11)


# ----------------------------------------------------------------------------------------------
# validation


def test_bad_inputs_raise():
    R, P = toy(0)
    zeta = np.full(R.shape, 1 / N_THETA)
    bad_P = P.copy()
    bad_P[0] *= 0.9
    neg_P = P.copy()
    neg_P[0, :2] = [-0.1, P[0, 0] + P[0, 1] + 0.1]
    cases = [
        (lambda: S.soft_q(R[0], P, zeta, 0.1, 0.5), "R:"),
        (lambda: S.soft_q(R[None], P, zeta, 0.1, 0.5), "R:"),
        (lambda: S.soft_q(R, bad_P, zeta, 0.1, 0.5), "P:"),
        (lambda: S.soft_q(R, neg_P, zeta, 0.1, 0.5), "P:"),
        (lambda: S.soft_q(R, P[:4, :4], zeta, 0.1, 0.5), "P:"),
        (lambda: S.soft_q(R, P, zeta * 2, 0.1, 0.5), "zeta:"),
        (lambda: S.soft_q(R, P, zeta[:, :4], 0.1, 0.5), "zeta:"),
        (lambda: S.soft_policy_iteration(R, P, 0.0, 0.5), "alpha:"),
        (lambda: S.soft_policy_iteration(R, P, -1.0, 0.5), "alpha:"),
        (lambda: S.soft_policy_iteration(R, P, [0.1, 0.2], 0.5), "alpha:"),
        (lambda: S.soft_policy_iteration(R, P, 0.1, 1.0), "gamma:"),
        (lambda: S.soft_policy_iteration(R, P, 0.1, -0.1), "gamma:"),
        (lambda: S.soft_policy_iteration(R, P, 0.1, 0.5, tol=-1.0), "tol:"),
        (lambda: S.soft_policy_iteration(R, P, 0.1, 0.5, max_iter=0), "max_iter:"),
        (lambda: S.optimality_gap(R, zeta[:4]), "zeta:"),
        (lambda: S.regret_bound([1.0, 0.0], 16, 0.5, 0.0), "alphas:"),
        (lambda: S.regret_bound([], 16, 0.5, 0.0), "alphas:"),
        (lambda: S.regret_bound([1.0], 0, 0.5, 0.0), "n:"),
        (lambda: S.regret_bound([1.0], 16, 0.5, -1.0), "init_gap:"),
        (lambda: S.regret_bound_harmonic(1, 16, 0.5, 0.0), "K:"),
        (lambda: S.simulate_regret(jax.random.key(0), R, P, [1.0], 0.5, 8), "tau0:"),
        (lambda: S.simulate_regret(jax.random.key(0), R, P, [1.0], 0.5, 1.5), "tau0:"),
        (lambda: S.simulate_regret(jax.random.key(0), R, bad_P, [1.0], 0.5, 0), "P:"),
        (lambda: S.simulate_regret(jax.random.key(0), R, P, [1.0], 0.5, 0, n_chains=0), "n_"),
    ]
    for fn, name in cases:
        with pytest.raises(ValueError, match=name):
            fn()
