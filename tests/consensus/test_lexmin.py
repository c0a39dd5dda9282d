"""Lexicographic min-consensus against a Python transcription of the flooding rule (NaN keys
ranked after every number)."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import safejax
from safejax.consensus import lexmin


def _python_rounds(score, it, owner, adj, rounds):
    views = list(zip(score, it, owner))
    for _ in range(rounds):
        views = [min(views[j] for j in range(len(views)) if adj[i][j]) for i in range(len(views))]
    return views


def test_matches_python_rounds_with_ties_on_a_path_graph():
    # Ties on the score are broken by the iteration, then by the owner.
    score = [3.0, 1.0, 2.0, 1.0, 1.0, 5.0]
    it = [0, 4, 1, 2, 2, 0]
    owner = [0, 1, 2, 5, 3, 4]
    V = len(score)
    adj = np.eye(V, dtype=bool) | np.eye(V, k=1, dtype=bool) | np.eye(V, k=-1, dtype=bool)
    views = {
        "score": jnp.asarray(score),
        "it": jnp.asarray(it, jnp.int32),
        "owner": jnp.asarray(owner, jnp.int32),
        "payload": jnp.arange(V * 2, dtype=jnp.float32).reshape(V, 2),
    }
    key = lambda v: (v["score"], v["it"], v["owner"])  # noqa: E731
    for rounds in (0, 1, 2, V - 1):
        out = lexmin.min_consensus(views, adj, rounds, key)
        want = _python_rounds(score, it, owner, adj, rounds)
        got = list(zip(out["score"].tolist(), out["it"].tolist(), out["owner"].tolist()))
        assert got == [(float(s), i, o) for s, i, o in want]
        # the payload travels with its entry: row = the owner's index in the input
        rows = [owner.index(o) for _, _, o in want]
        assert out["payload"].tolist() == views["payload"][np.asarray(rows)].tolist()
    assert got == [(1.0, 2, 3)] * V  # after diameter rounds everyone has the global lexmin


def test_lexmin_onehot_first_on_full_ties_and_empty_masks():
    keys = (jnp.asarray([1.0, 0.0, 0.0]), jnp.asarray([0, 1, 1]))
    mask = jnp.asarray([[True, True, True], [True, False, False], [False, False, False]])
    assert lexmin.lexmin_onehot(keys, mask).tolist() == [
        [False, True, False],
        [True, False, False],
        [False, False, False],
    ]
    with pytest.raises(ValueError, match="rounds"):
        lexmin.min_consensus({"s": jnp.zeros(2)}, np.eye(2, dtype=bool), -1, lambda v: (v["s"],))


# --- NaN keys and the adjacency ----------------------------------------------------------------


def _python_lexmin(entries, candidates):
    """Index of the lexicographic min over ``candidates`` with NaN ranked after every number
    (a float key ``x`` compares as ``(isnan(x), x)``), the first index on a full tie."""

    def rank(i):
        return tuple(
            (1, 0.0) if isinstance(x, float) and math.isnan(x) else (0, x) for x in entries[i]
        )

    return min(candidates, key=lambda i: (rank(i), i))


def test_a_nan_key_ranks_last_never_as_a_zero_entry():
    nan, inf = math.nan, math.inf
    rows = [
        ([nan, 2.0, 1.0], [0, 0, 0]),  # the finite minimum wins
        ([nan, inf], [0, 0]),  # +inf is still a number: it beats NaN
        ([nan, nan, nan], [2, 1, 1]),  # all NaN: a tie on the score, the next key decides
        ([1.0, nan, 1.0], [3, 0, 2]),  # NaN in the middle, ties on the score broken by it
    ]
    for score, it in rows:
        keys = (jnp.asarray(score, jnp.float32), jnp.asarray(it, jnp.int32))
        got = np.asarray(lexmin.lexmin_onehot(keys, jnp.ones(len(score), bool)))
        want = _python_lexmin(list(zip(score, it)), range(len(score)))
        assert got.tolist() == [i == want for i in range(len(score))], (score, it)


def test_min_consensus_floods_the_finite_minimum_past_nan_entries():
    # path graph 0 - 1 - 2 - 3; node 1 and node 3 hold NaN scores, node 2 the finite minimum
    score = [5.0, math.nan, 1.0, math.nan]
    V = len(score)
    adj = np.eye(V, dtype=bool) | np.eye(V, k=1, dtype=bool) | np.eye(V, k=-1, dtype=bool)
    views = {
        "score": jnp.asarray(score, jnp.float32),
        "owner": jnp.arange(V, dtype=jnp.int32),
        "payload": jnp.arange(1.0, V + 1.0),  # never 0: a zero would be an invented entry
    }
    key = lambda v: (v["score"], v["owner"])  # noqa: E731
    one = lexmin.min_consensus(views, adj, 1, key)
    # one round: node 0 sees {5, nan} -> 5 (its own), 1 sees {5, nan, 1} -> 1, 2 and 3 -> 1
    assert np.asarray(one["owner"]).tolist() == [0, 2, 2, 2]
    out = lexmin.min_consensus(views, adj, V - 1, key)
    assert np.asarray(out["owner"]).tolist() == [2] * V
    assert np.asarray(out["payload"]).tolist() == [3.0] * V
    np.testing.assert_allclose(np.asarray(out["score"]), 1.0)
    # a node whose whole neighbourhood is NaN keeps an entry of its neighbourhood (its own)
    alone = lexmin.min_consensus(views, np.eye(V, dtype=bool), 3, key)
    assert np.asarray(alone["owner"]).tolist() == list(range(V))


def test_min_consensus_rejects_a_bad_adjacency():
    views = {"s": jnp.zeros(3)}
    key = lambda v: (v["s"],)  # noqa: E731
    ring = np.eye(3, dtype=bool) | np.roll(np.eye(3, dtype=bool), 1, axis=1)
    no_loop = ring.copy()
    no_loop[1, 1] = False  # node 1 would drop its own entry (or, alone, hold a zero entry)
    with pytest.raises(
        ValueError,
        match=r"^adj: expected self-loops \(adj\[i, i\] True for every node\), "
        r"got 1 node\(s\) without one$",
    ):
        lexmin.min_consensus(views, no_loop, 1, key)
    with pytest.raises(ValueError, match=r"^adj: expected a \(3, 3\) adjacency"):
        lexmin.min_consensus(views, np.eye(4, dtype=bool), 1, key)
    # traced adjacency: the same check in checked mode
    f = safejax.checked(lambda a: lexmin.min_consensus(views, a, 1, key)["s"])
    with pytest.raises(ValueError, match=r"^adj: expected self-loops"):
        f(jnp.asarray(no_loop))
    np.testing.assert_array_equal(np.asarray(f(jnp.asarray(ring))), 0.0)
