"""Max-consensus and Floodset (Sec. 3.3.4; U13 of the Ch. 3 spec)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax.consensus import floodset, graphs, max_consensus


def _brute_force(values, W_seq, steps, t0=0):
    """Transcription: per round t, agent i takes the set union of what it and its senders know."""
    n = W_seq.shape[-1]
    known = [{i} for i in range(n)]
    for t in range(t0 + 1, t0 + steps + 1):
        W = W_seq[(t - 2) % W_seq.shape[0]]  # A(t-1) = W_seq[(t-2) % P]
        known = [
            set().union(*(known[j] for j in range(n) if W[i, j] != 0 or j == i)) for i in range(n)
        ]
    mask = np.array([[j in known[i] for j in range(n)] for i in range(n)])
    return mask, np.array([max(values[j] for j in known[i]) for i in range(n)])


def test_u13_two_steps_on_the_lidgpr_graph(x64):
    seq = graphs.lidgpr_sequence()
    x0 = jnp.array([0.3, -1.0, 2.5, 0.7])
    # Starting at t0 = 0 the rounds use A(0) = A_2 (ring), then A(1) = A_1 (pairs).
    one = max_consensus(x0, seq, 1)
    # agent 1 is not a ring neighbour of agent 3 (which holds the max): max(0.3, -1.0, 0.7)
    np.testing.assert_array_equal(np.asarray(one), [0.7, 2.5, 2.5, 2.5])
    for steps in (2, 4):  # 2 suffice; n (b - 1) = 4 as stated in Sec. 3.3.4
        np.testing.assert_array_equal(np.asarray(max_consensus(x0, seq, steps)), np.full(4, 2.5))
    # Starting at odd time (pairs first) two rounds suffice as well.
    np.testing.assert_array_equal(np.asarray(max_consensus(x0, seq, 2, t0=1)), np.full(4, 2.5))
    known, vals = floodset(x0, seq, 2)
    assert bool(known.all())
    np.testing.assert_array_equal(np.asarray(vals), np.tile(np.asarray(x0), (4, 1)))
    known1, _ = floodset(x0, seq, 1)
    assert not bool(known1.all())


def test_against_brute_force_on_random_sequences():
    rng = np.random.default_rng(0)
    mc = jax.jit(max_consensus, static_argnums=2)
    fs = jax.jit(floodset, static_argnums=2, static_argnames="fill_value")
    P, n = 3, 5
    for trial in range(8):
        steps = 1 + trial % 3
        W = (rng.random((P, n, n)) < 0.3) * rng.random((P, n, n))
        x0 = rng.normal(size=n).astype(np.float32)
        mask, want = _brute_force(x0, W, steps, t0=trial)
        got = mc(jnp.asarray(x0), jnp.asarray(W), steps, t0=trial)
        np.testing.assert_array_equal(np.asarray(got), want)
        known, vals = fs(jnp.asarray(x0), jnp.asarray(W), steps, t0=trial, fill_value=-9)
        np.testing.assert_array_equal(np.asarray(known), mask)
        np.testing.assert_array_equal(np.asarray(vals), np.where(mask, x0[None], -9))


def test_flooding_bound_n_minus_1_times_b():
    """Every agent knows every value after (n - 1) b rounds; n (b - 1) is not enough for b = 1."""
    ring8 = graphs.ring(8, 0.5)
    assert graphs.connectivity_period(ring8) == 1
    values = jnp.arange(8.0)
    known3, _ = floodset(values, ring8, 3)
    known4, _ = floodset(values, ring8, 4)  # the ring's diameter
    assert not bool(known3.all()) and bool(known4.all())
    # Matchings of a 6-ring, b = 3: (n - 1) b = 15 rounds always suffice.
    mats = []
    for k in range(3):
        w = np.eye(6)
        for i in (k, k + 3):
            j = (i + 1) % 6
            w[[i, j], [i, j]] = 0.5
            w[i, j] = w[j, i] = 0.5
        mats.append(w)
    seq = jnp.asarray(np.stack(mats))
    b = graphs.connectivity_period(seq)
    for t0 in range(3):
        known, _ = floodset(jnp.arange(6.0), seq, 5 * b, t0=t0)
        assert bool(known.all())


def test_trailing_dims_and_integers():
    seq = graphs.lidgpr_sequence()
    x0 = jnp.asarray(np.random.default_rng(2).integers(-50, 50, size=(4, 3)), jnp.int32)
    got = max_consensus(x0, seq, 2)
    assert got.dtype == jnp.int32
    np.testing.assert_array_equal(np.asarray(got), np.tile(np.asarray(x0).max(0), (4, 1)))
    # jit with the number of rounds static
    f = jax.jit(max_consensus, static_argnums=2)
    np.testing.assert_array_equal(np.asarray(f(x0, seq, 2)), np.asarray(got))


def test_bad_input():
    seq = graphs.lidgpr_sequence()
    with pytest.raises(ValueError, match="steps"):
        max_consensus(jnp.zeros(4), seq, -1)
    with pytest.raises(ValueError, match="steps"):
        floodset(jnp.zeros(4), seq, 1.5)
    with pytest.raises(ValueError, match="W_seq"):
        max_consensus(jnp.zeros(5), seq, 2)
    with pytest.raises(ValueError, match="x0"):
        max_consensus(jnp.float32(1.0), seq, 2)
    with pytest.raises(ValueError, match="values"):
        floodset(jnp.float32(1.0), seq, 2)
