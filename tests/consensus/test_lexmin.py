"""Lexicographic min-consensus against a Python transcription of the flooding rule."""

import jax.numpy as jnp
import numpy as np
import pytest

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
