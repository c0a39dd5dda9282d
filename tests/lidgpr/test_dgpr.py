"""Distributed GPR by FODAC (Alg. 3): U5 (sum invariant), U6 (two-step consensus on the Sec. 3.5
graph), U7 (convergence), readout and the literal delayed form."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax.lidgpr import dgpr

A1 = np.array([[0.5, 0, 0.5, 0], [0, 0.5, 0, 0.5], [0.5, 0, 0.5, 0], [0, 0.5, 0, 0.5]])
A2 = np.array(
    [[0.5, 0.25, 0, 0.25], [0.25, 0.5, 0.25, 0], [0, 0.25, 0.5, 0.25], [0.25, 0, 0.25, 0.5]]
)
N, M, VARIANCE = 4, 5, 2.0


def _random_doubly_stochastic(rng, n):
    """Birkhoff: a convex combination of permutation matrices."""
    perms = list(itertools.permutations(range(n)))
    lam = rng.dirichlet(np.ones(4))
    picks = rng.choice(len(perms), 4)
    return sum(lam[q] * np.eye(n)[list(perms[picks[q]])] for q in range(4))


def _signals(rng, T):
    mu = rng.normal(size=(T, N, M))
    var = rng.uniform(0.1, VARIANCE, (T, N, M))
    return mu, var


def _run(mu, var, Ws, delay):
    state = dgpr.init(N, M, VARIANCE, jnp.float64, delay)
    ests, reads = [], []
    upd = jax.jit(dgpr.update, static_argnames="delay")
    for t in range(mu.shape[0]):
        state, rd = upd(state, mu[t], var[t], Ws[t], delay=delay)
        ests.append(np.asarray(state.fodac.estimate))
        reads.append([np.asarray(r) for r in rd])
    return np.stack(ests), reads


@pytest.mark.parametrize("delay", [0, 1])
def test_u5_sum_invariant(x64, delay):
    rng = np.random.default_rng(0)
    T = 15
    mu, var = _signals(rng, T)
    Ws = [_random_doubly_stochastic(rng, N) for _ in range(T)]
    X, _ = _run(mu, var, Ws, delay)
    R = np.asarray(dgpr.references(mu, var))  # (T, n, 3, M)
    R0 = np.asarray(dgpr.prior_references(N, M, VARIANCE, jnp.float64))
    R_prev = np.concatenate([R0[None], R[:-1]])  # R(t-1)
    target = R if delay == 0 else R_prev
    np.testing.assert_allclose(X.sum(axis=1), target.sum(axis=1), rtol=1e-10, atol=1e-10)
    if delay == 0:  # X(1) = R(1): each agent starts from its own values
        np.testing.assert_allclose(X[0], R[0], rtol=1e-12)
    else:  # literal Alg. 3: X(1) = R(0) = prior
        np.testing.assert_allclose(X[0], R0, rtol=1e-12)


def test_u6_two_step_exact_consensus(x64):
    rng = np.random.default_rng(1)
    T = 8
    mu, var = _signals(rng, T)
    mu[5:], var[5:] = mu[4], var[4]  # constant from t = 5 on
    Ws = [A1 if t % 2 else A2 for t in range(T)]  # the matrix used at step t + 1
    X, reads = _run(mu, var, Ws, 0)
    R = np.asarray(dgpr.references(mu, var))
    J4 = np.full((N, N), 1 / N)
    mix = lambda A, x: np.einsum("ij,jkm->ikm", A, x)  # noqa: E731
    for t in range(2, T):  # step t + 1 >= 2 in 1-based time
        want = mix(J4, R[t - 2]) + mix(Ws[t], R[t - 1] - R[t - 2]) + R[t] - R[t - 1]
        np.testing.assert_allclose(X[t], want, rtol=1e-12, atol=1e-12)
    # R constant for two steps -> exact average, and the readout is the PoE (3.2)-(3.3)
    mean_r = R[-1].mean(axis=0)
    np.testing.assert_allclose(X[-1], np.broadcast_to(mean_r, X[-1].shape), rtol=1e-12)
    mu_hat, var_hat, var_ave = reads[-1]
    prec = (1 / var[-1]).mean(axis=0)
    np.testing.assert_allclose(var_hat, np.broadcast_to(1 / prec, (N, M)), rtol=1e-12)
    poe_mu = (mu[-1] / var[-1]).mean(axis=0) / prec
    np.testing.assert_allclose(mu_hat, np.broadcast_to(poe_mu, (N, M)), rtol=1e-10)
    np.testing.assert_allclose(var_ave, np.broadcast_to(var[-1].mean(0), (N, M)), rtol=1e-12)


def test_u7_convergence_on_periodically_connected_graph(x64):
    """Two pair graphs, each disconnected, jointly connected (b = 2); converging signals."""
    B = np.array([[0.5, 0.5, 0, 0], [0.5, 0.5, 0, 0], [0, 0, 0.5, 0.5], [0, 0, 0.5, 0.5]])
    rng = np.random.default_rng(2)
    T = 200
    a = rng.uniform(0.5, 1.5, (N, M))
    b = rng.normal(size=(N, M))
    ts = np.arange(1, T + 1)[:, None, None]
    var = a[None] + b[None] / ts**2 * 0.1
    mu = np.sin(ts + a[None]) / ts
    Ws = [A1 if t % 2 else B for t in range(T)]
    X, _ = _run(mu, var, Ws, 0)
    R = np.asarray(dgpr.references(mu, var))
    err = np.abs(X - R.mean(axis=1, keepdims=True)).max(axis=(1, 2, 3))
    assert err[-1] < 1e-2
    assert err[-1] < err[19] / 5
