"""Weight matrices and the network assumptions of Sec. 3.2 (U12 of the Ch. 3 spec)."""

import itertools

import jax
import jax.numpy as jnp
import networkx as nx
import numpy as np
import pytest

from safejax.consensus import graphs

J4 = np.full((4, 4), 0.25)


def _literal_A(t):
    """``A(t) = (1 - (-1)^t)/2 A_1 + (1 + (-1)^t)/2 A_2`` as printed in Sec. 3.5."""
    a1 = np.array([[0.5, 0, 0.5, 0], [0, 0.5, 0, 0.5], [0.5, 0, 0.5, 0], [0, 0.5, 0, 0.5]])
    a2 = np.array(
        [[0.5, 0.25, 0, 0.25], [0.25, 0.5, 0.25, 0], [0, 0.25, 0.5, 0.25], [0.25, 0, 0.25, 0.5]]
    )
    return (1 - (-1) ** t) / 2 * a1 + (1 + (-1) ** t) / 2 * a2


def test_u12_lidgpr_graph(dtype):
    seq = graphs.lidgpr_sequence(dtype)
    a1, a2 = graphs.lidgpr_pair_matrix(dtype), graphs.lidgpr_ring_matrix(dtype)
    assert seq.dtype == dtype
    assert graphs.is_doubly_stochastic(a1) and graphs.is_doubly_stochastic(a2)
    assert graphs.nondegeneracy_alpha(seq) == 0.25
    assert graphs.is_periodically_strongly_connected(seq, 2)
    assert not graphs.is_periodically_strongly_connected(seq, 1)
    assert graphs.connectivity_period(seq) == 2
    # Assumption 3.3.6: A_1 A_2 = A_2 A_1 = J/4 (exact in binary floating point).
    np.testing.assert_array_equal(np.asarray(a1 @ a2), J4)
    np.testing.assert_array_equal(np.asarray(a2 @ a1), J4)
    assert graphs.has_product_invariance(seq)
    graphs.check_weights(seq, alpha=0.25)
    with pytest.raises(ValueError, match="W: violates non-degeneracy.*0.25"):
        graphs.check_weights(seq, alpha=0.3)


def test_alternating_matches_printed_formula(x64):
    seq = graphs.lidgpr_sequence()
    at = jax.jit(graphs.weights_at)
    for t in range(0, 7):
        np.testing.assert_array_equal(np.asarray(graphs.lidgpr_alternating(t)), _literal_A(t))
        np.testing.assert_array_equal(np.asarray(at(seq, t)), _literal_A(t))  # traced t


def test_weights_at_periodic_index():
    seq = jnp.arange(3 * 2 * 2.0).reshape(3, 2, 2)
    f = jax.jit(graphs.weights_at)
    for t in range(-2, 8):
        np.testing.assert_array_equal(np.asarray(f(seq, t)), np.asarray(seq[(t - 1) % 3]))
    np.testing.assert_array_equal(np.asarray(graphs.weights_at(seq[0], 5)), np.asarray(seq[0]))
    with pytest.raises(ValueError, match="W_seq"):
        graphs.weights_at(jnp.ones(3), 1)


def test_ring_and_complete():
    np.testing.assert_array_equal(
        np.asarray(graphs.ring(4, 0.5)), np.asarray(graphs.lidgpr_ring_matrix())
    )
    np.testing.assert_allclose(np.asarray(graphs.ring(2, 0.3)), [[0.3, 0.7], [0.7, 0.3]])
    np.testing.assert_array_equal(np.asarray(graphs.ring(1)), [[1.0]])
    r = np.asarray(graphs.ring(7, 0.2), np.float64)
    for i in range(7):  # hand transcription of the circulant
        expect = np.zeros(7)
        expect[i] += 0.2
        expect[(i + 1) % 7] += 0.4
        expect[(i - 1) % 7] += 0.4
        np.testing.assert_allclose(r[i], expect, atol=1e-7)
    assert graphs.connectivity_period(r) == 1
    c = graphs.complete(5)
    np.testing.assert_allclose(np.asarray(c), np.full((5, 5), 0.2))
    assert graphs.has_product_invariance(c)  # the example of Assumption 3.3.6
    # A constant ring is not product invariant (its powers keep changing).
    assert not graphs.has_product_invariance(r)
    with pytest.raises(ValueError, match="W_seq: the products"):
        graphs.check_product_invariance(r)
    with pytest.raises(ValueError, match="n: expected an integer >= 1"):
        graphs.ring(0)
    with pytest.raises(ValueError, match="self_weight"):
        graphs.ring(3, self_weight=1.5)


def test_metropolis_hastings_hand_case_and_networkx():
    # Path 0 - 1 - 2: degrees (1, 2, 1), a_01 = a_12 = 1/(1 + 2).
    path = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]])
    expect = np.array([[2 / 3, 1 / 3, 0], [1 / 3, 1 / 3, 1 / 3], [0, 1 / 3, 2 / 3]])
    np.testing.assert_allclose(np.asarray(graphs.metropolis_hastings(path)), expect, atol=1e-7)
    # Random graph: brute-force transcription with networkx degrees.
    g = nx.gnp_random_graph(9, 0.4, seed=3)
    adj = nx.to_numpy_array(g)
    w = np.asarray(graphs.metropolis_hastings(adj), np.float64)
    deg = dict(g.degree())
    for i, j in itertools.product(range(9), repeat=2):
        if i != j:
            want = 1.0 / (1 + max(deg[i], deg[j])) if g.has_edge(i, j) else 0.0
            assert abs(w[i, j] - want) < 1e-7
    assert graphs.is_doubly_stochastic(w) and np.allclose(w, w.T)
    assert np.all(np.diag(w) > 0)
    with pytest.raises(ValueError, match="adjacency: expected a symmetric"):
        graphs.metropolis_hastings(np.triu(adj))


def _birkhoff(rng, n, k=3):
    """A random doubly stochastic matrix: convex combination of permutation matrices."""
    lam = rng.dirichlet(np.ones(k))
    return sum(lam_i * np.eye(n)[rng.permutation(n)] for lam_i in lam)


def test_connectivity_against_networkx():
    rng = np.random.default_rng(0)
    for _ in range(20):
        P, n = int(rng.integers(1, 4)), int(rng.integers(2, 6))
        W = (rng.random((P, n, n)) < 0.25) * rng.random((P, n, n))
        E = graphs.edge_sets(W)
        for b in range(1, P + 2):
            want = True
            for start in range(P):
                union = np.any([E[(start + k) % P] for k in range(b)], axis=0)
                want &= nx.is_strongly_connected(
                    nx.from_numpy_array(union, create_using=nx.DiGraph)
                )
            assert graphs.is_periodically_strongly_connected(W, b) == want


def test_connectivity_period_three():
    # A 6-ring whose edges are split into three matchings {k, k+3}: any two steps miss two
    # opposite edges (disconnected), three steps cover the ring.
    n = 6
    mats = []
    for k in range(3):
        w = np.eye(n)
        for i in (k, k + 3):
            j = (i + 1) % n
            w[[i, j], [i, j]] = 0.5
            w[i, j] = w[j, i] = 0.5
        mats.append(w)
    seq = graphs.periodic(mats)
    graphs.check_weights(seq, alpha=0.5)
    assert graphs.connectivity_period(seq) == 3
    assert not graphs.is_periodically_strongly_connected(seq, 2)
    # Disconnected over a whole period: no b exists.
    assert graphs.connectivity_period(seq[:2]) is None


def test_transition_product_order():
    a = np.array([[0.5, 0.5, 0], [0.5, 0.5, 0], [0, 0, 1.0]])
    b = np.array([[1.0, 0, 0], [0, 0.5, 0.5], [0, 0.5, 0.5]])
    prods = graphs.transition_products(np.stack([a, b]), 3)
    np.testing.assert_allclose(prods[1], b @ a)  # A(2) A(1): later factors on the left
    np.testing.assert_allclose(prods[2], a @ b @ a)
    assert not np.allclose(b @ a, a @ b)


def test_doubly_stochastic_tolerance_and_errors(dtype):
    rng = np.random.default_rng(1)
    W = jnp.asarray(_birkhoff(rng, 6), dtype)
    assert graphs.is_doubly_stochastic(W)
    graphs.check_weights(W)
    assert not graphs.is_doubly_stochastic(W + 1e-3 * jnp.eye(6, dtype=dtype))
    row_only = np.array([[0.5, 0.5], [1.0, 0.0]])  # rows sum to 1, columns do not
    with pytest.raises(ValueError, match="W: not doubly stochastic.*columns"):
        graphs.check_weights(row_only)
    with pytest.raises(ValueError, match="W: not doubly stochastic.*rows"):
        graphs.check_weights(row_only.T * 0.9)
    with pytest.raises(ValueError, match="nonnegative"):
        graphs.check_weights(np.array([[1.5, -0.5], [-0.5, 1.5]]))
    with pytest.raises(ValueError, match="W: expected square"):
        graphs.check_weights(np.ones((2, 3)) / 3)
    with pytest.raises(ValueError, match="A_seq"):
        graphs.check_weights(np.ones((2, 3)), name="A_seq")
    with pytest.raises(ValueError, match=r"matrices: expected equal shapes"):
        graphs.periodic([np.eye(2), np.eye(3)])


def test_check_weights_under_jit_is_shape_only():
    f = jax.jit(lambda w: graphs.check_weights(w) * 2)
    np.testing.assert_array_equal(np.asarray(f(jnp.eye(2) * 3)), np.eye(2) * 6)
    with pytest.raises(ValueError, match="W: expected square"):
        f(jnp.ones((2, 3)))
