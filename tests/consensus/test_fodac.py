"""FODAC (Zhu & Martinez 2010; Alg. 3 of Ch. 3): invariants, exact cases, tracking bound.

U5, U6 and U7 of the Ch. 3 spec. Indexing as in the fodac docstring: the step to time ``t``
mixes with ``A(t-1) = weights_at(W_seq, t - 1)``.
"""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax.consensus import bounds, fodac, graphs

TOL = {jnp.float32: 1e-4, jnp.float64: 1e-10}  # as in tests/conftest.py


@partial(jax.jit, static_argnames="per_step")
def _run(W_seq, R, per_step=False):
    """FODAC over ``R = (R(0), ..., R(T))``; returns ``X(0..T)``, ``(T+1, n, ...)``.

    ``W_seq`` is ``(P, n, n)`` periodic, or ``(T, n, n)`` with ``per_step=True`` holding
    ``A(0), ..., A(T-1)``.
    """
    state = fodac.init(R[0])

    def body(state, t):
        W = W_seq[t - 1] if per_step else graphs.weights_at(W_seq, t - 1)
        state = fodac.update(state, R[t], W)
        return state, state.estimate

    _, xs = jax.lax.scan(body, state, jnp.arange(1, R.shape[0]))
    return jnp.concatenate([R[:1], xs])


def _birkhoff(rng, n, k=3):
    lam = rng.dirichlet(np.ones(k))
    return sum(lam_i * np.eye(n)[rng.permutation(n)] for lam_i in lam)


def _disagreement(X):
    """``||(I - J/n) X(t)||_F`` per t for ``X`` of shape ``(T+1, n, ...)``."""
    X = np.asarray(X, np.float64)
    e = X - X.mean(axis=1, keepdims=True)
    return np.sqrt((e**2).reshape(e.shape[0], -1).sum(axis=1))


def _mh_ring_chords(n=8):
    adj = np.zeros((n, n))
    for i in range(n):
        adj[i, (i + 1) % n] = adj[(i + 1) % n, i] = 1
    for i, j in [(0, 4), (2, 6)]:
        adj[i, j] = adj[j, i] = 1
    return np.asarray(graphs.metropolis_hastings(adj), np.float64)


def test_u5_sum_invariant(dtype):
    rng = np.random.default_rng(0)
    T, n = 30, 6
    W = jnp.asarray(np.stack([_birkhoff(rng, n) for _ in range(T)]), dtype)
    R = jnp.asarray(rng.normal(size=(T + 1, n, 2)), dtype)
    X = _run(W, R, per_step=True)
    err = jnp.abs(X.sum(1) - R.sum(1)).max()
    assert float(err) <= TOL[dtype] * float(jnp.abs(R).sum(1).max())
    # The update is not trivial: the estimates differ from the references.
    assert float(jnp.abs(X - R).max()) > 0.1


def test_u5_delayed_form(x64):
    """The literal Alg. 3 (``+ r(t-1) - r(t-2)``, ``X(0) = 0``) = FODAC fed ``r'(t) = r(t-1)``."""
    rng = np.random.default_rng(1)
    T, n = 20, 5
    W = jnp.asarray(np.stack([_birkhoff(rng, n) for _ in range(T)]))
    R = rng.normal(size=(T + 1, n))
    R_delayed = jnp.asarray(np.concatenate([np.zeros((1, n)), R[:-1]]))
    X = np.asarray(_run(W, R_delayed, per_step=True))
    np.testing.assert_allclose(X[1:].sum(1), R[:-1].sum(1), rtol=0, atol=1e-10)
    np.testing.assert_allclose(X[1], R[0], rtol=0, atol=1e-15)  # X(1) = R(0)
    np.testing.assert_array_equal(X[0], 0.0)


def test_u6_exact_two_step_formula(x64):
    rng = np.random.default_rng(2)
    seq = graphs.lidgpr_sequence()
    T = 10
    R = rng.normal(size=(T + 1, 4, 3))
    X = np.asarray(_run(seq, jnp.asarray(R)))
    J4 = np.full((4, 4), 0.25)
    for t in range(2, T + 1):
        A_prev = np.asarray(graphs.lidgpr_alternating(t - 1))
        want = J4 @ R[t - 2] + A_prev @ (R[t - 1] - R[t - 2]) + R[t] - R[t - 1]
        np.testing.assert_allclose(X[t], want, rtol=0, atol=1e-12)
    # Constant for two steps -> exact average at every agent.
    R_const = np.concatenate([R[:4], np.repeat(R[4:5], 3, axis=0)])
    X = np.asarray(_run(seq, jnp.asarray(R_const)))
    np.testing.assert_allclose(X[6], np.broadcast_to(R[4].mean(0), (4, 3)), rtol=0, atol=1e-12)
    assert np.abs(X[5] - R[4].mean(0)).max() > 1e-3  # one step is not enough


def test_u7_convergence(x64):
    rng = np.random.default_rng(3)
    ring8 = np.asarray(graphs.ring(8, 0.5), np.float64)
    perm = np.eye(8)[rng.permutation(8)]
    seq = jnp.asarray(np.stack([ring8, perm.T @ _mh_ring_chords() @ perm]))
    T = 200
    t = np.arange(T + 1)[:, None]
    c = rng.normal(size=8)
    # Constant signals: every agent -> the average.
    R = np.broadcast_to(c, (T + 1, 8))
    err = np.abs(np.asarray(_run(seq, jnp.asarray(R))) - c.mean()).max(axis=1)
    assert err[0] > 0.5 and err[-1] < 1e-10
    # Converging signals r_i(t) = c_i + d_i / (t + 1) + sin(t) 0.9^t.
    R = c + rng.normal(size=8) / (t + 1) + np.sin(t + rng.normal(size=8)) * 0.9**t
    err = np.abs(np.asarray(_run(seq, jnp.asarray(R))) - R.mean(1, keepdims=True)).max(axis=1)
    assert err[-1] < 1e-3 * err[0]
    assert err[-1] < err[T // 2] < err[T // 4]


@pytest.mark.parametrize("graph", ["constant_mh", "lidgpr", "mh_ring_period2"])
def test_tracking_error_bound(x64, graph):
    """Slowly varying sinusoids: measured disagreement <= the bound, and >= 1% of it."""
    if graph == "constant_mh":
        seq = _mh_ring_chords()
    elif graph == "lidgpr":
        seq = np.asarray(graphs.lidgpr_sequence())
    else:
        seq = np.stack([_mh_ring_chords(), np.asarray(graphs.ring(8, 0.5), np.float64)])
    n = seq.shape[-1]
    rng = np.random.default_rng(4)
    T = 300
    t = np.arange(T + 1)[:, None, None]
    R = rng.normal(size=(n, 2)) * np.sin(np.array([0.05, 0.03]) * t + rng.uniform(0, 6, (n, 2)))
    X = _run(jnp.asarray(seq), jnp.asarray(R))
    e = _disagreement(X)
    delta = _disagreement(np.diff(R, axis=0)).max()  # sup ||(I - J/n) dR||_F
    bound = bounds.tracking_error_bound(seq, delta, np.arange(T + 1), initial_error=e[0])
    assert np.all(e <= bound * (1 + 1e-12))
    tail = slice(T // 2, None)
    ratio = e[tail].max() / bounds.tracking_error_bound(seq, delta)
    assert 0.01 <= ratio <= 1.0
    assert ratio > 0.3  # measured 0.71, 0.75, 0.59: the bound is tight here


def _disconnected_weights():
    """Doubly stochastic weights whose disagreement does not contract (sigma = 1 exactly), whose
    computed ``||W - J/n||_2`` LAPACK may round to just below 1."""
    rng = np.random.default_rng(0)
    cases = [np.eye(n) for n in range(2, 9)]
    for _ in range(8):
        a, b = rng.uniform(0.1, 0.9, 2)
        W = np.zeros((4, 4))
        W[:2, :2] = [[a, 1 - a], [1 - a, a]]
        W[2:, 2:] = [[b, 1 - b], [1 - b, b]]
        cases.append(W)
    # a period of two factors, each mixing one pair only: the product never mixes the pairs
    A1, A2 = np.eye(4), np.eye(4)
    A1[:2, :2] = [[0.3, 0.7], [0.7, 0.3]]
    A2[2:, 2:] = [[0.6, 0.4], [0.4, 0.6]]
    cases.append(np.stack([A1, A2]))
    return cases


@pytest.mark.parametrize("W", _disconnected_weights())
def test_no_contraction_is_exact(W):
    # Decided from the weights' support, not from a rounded norm compared with 1.
    assert bounds.disagreement_contraction(W) == 1.0
    assert bounds.tracking_error_bound(W, 1.0) == np.inf
    # sigma = 1: ||e(t)|| <= delta * (P q + r) = delta * t from e(0) = 0
    t = np.arange(4)
    np.testing.assert_allclose(bounds.tracking_error_bound(W, 1.0, t), t, rtol=1e-12)


def test_tracking_bound_hand_values():
    # Sec. 3.5 graph: sigma = ||A_1 A_2 - J/4|| = 0, so the bound is delta * P = 2 delta.
    seq = graphs.lidgpr_sequence()
    assert bounds.disagreement_contraction(seq) < 1e-12
    assert abs(bounds.tracking_error_bound(seq, 0.5) - 1.0) < 1e-12
    # t = 0..3: e0, e0*1 + delta*1 (q=0, r=1), 0 + 2 delta, 0 + 2 delta.
    np.testing.assert_allclose(
        bounds.tracking_error_bound(seq, 0.5, [0, 1, 2, 3], initial_error=3.0), [3, 3.5, 1, 1]
    )
    # Constant W = ring(4, 0.5): s = ||W - J/4|| = 1/2, bound s^t e0 + delta (1 - s^t)/(1 - s).
    W = graphs.ring(4, 0.5)
    assert abs(bounds.disagreement_contraction(W) - 0.5) < 1e-6
    t = np.arange(5)
    np.testing.assert_allclose(
        bounds.tracking_error_bound(W, 1.0, t, initial_error=2.0),
        0.5**t * 2 + (1 - 0.5**t) / 0.5,
        rtol=1e-6,
    )
    # Disconnected: no uniform bound.
    assert bounds.tracking_error_bound(np.eye(3), 1.0) == np.inf
    with pytest.raises(ValueError, match="W_seq: not doubly stochastic"):
        bounds.tracking_error_bound(np.array([[0.5, 0.5], [1.0, 0.0]]), 1.0)
    with pytest.raises(ValueError, match="max_increment"):
        bounds.tracking_error_bound(W, -1.0)
    with pytest.raises(ValueError, match="t: expected nonnegative integer"):
        bounds.tracking_error_bound(W, 1.0, [-1])


def test_bad_input():
    state = fodac.init(jnp.zeros((4, 2)))
    with pytest.raises(ValueError, match="weights"):
        fodac.update(state, jnp.zeros((4, 2)), jnp.eye(5))
    with pytest.raises(ValueError, match="r: expected shape"):
        fodac.update(state, jnp.zeros((3, 2)), jnp.eye(4))
    with pytest.raises(ValueError, match="r0"):
        fodac.init(jnp.float32(0.0))
