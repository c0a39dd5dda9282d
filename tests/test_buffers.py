"""safejax.buffers against a Python transcription of the ring rule, and its four users."""

import jax.numpy as jnp
import numpy as np

from safejax import buffers


def _python_ring(capacity, batches):
    """Slot j holds the last row r (counting all rows ever written) with r mod capacity == j."""
    slots, r = [None] * capacity, 0
    for batch in batches:
        for row in batch:
            slots[r % capacity] = row
            r += 1
    return slots, r


def test_write_matches_the_python_ring_including_wraparound():
    rng = np.random.default_rng(0)
    capacity = 5
    # 11 rows: wraps twice
    batches = [rng.normal(size=(m, 3)).astype(np.float32) for m in (2, 1, 3, 4, 1)]
    fields, size = (jnp.zeros((capacity, 3)), jnp.zeros((capacity,), jnp.int32)), 0
    for i, b in enumerate(batches):
        tags = np.full(len(b), i + 1, np.int32)
        fields = buffers.write(fields, size, (jnp.asarray(b), jnp.asarray(tags)))
        size += len(b)
    want, n = _python_ring(capacity, [list(b) for b in batches])
    assert n == size == 11
    np.testing.assert_allclose(np.asarray(fields[0]), np.stack(want), rtol=0, atol=0)
    tags_want = _python_ring(capacity, [[i + 1] * len(b) for i, b in enumerate(batches)])[0]
    assert np.asarray(fields[1]).tolist() == tags_want


def test_write_along_a_later_axis_and_push_one_row():
    fields = jnp.zeros((2, 3))  # batch of 2, capacity 3
    out = buffers.write(fields, 2, jnp.asarray([[1.0, 2.0], [3.0, 4.0]]), axis=1)
    assert np.asarray(out).tolist() == [[2.0, 0.0, 1.0], [4.0, 0.0, 3.0]]
    tree = {"a": jnp.zeros((3, 2)), "b": jnp.zeros((3,), bool)}
    tree = buffers.push(tree, 4, {"a": jnp.asarray([7.0, 8.0]), "b": True})
    assert np.asarray(tree["a"]).tolist() == [[0.0, 0.0], [7.0, 8.0], [0.0, 0.0]]
    assert np.asarray(tree["b"]).tolist() == [False, True, False]
    assert np.asarray(buffers.valid(2, 3)).tolist() == [True, True, False]


def test_the_users_share_the_rule():
    from safejax.lidgpr import agpr
    from safejax.rl import ftlpp

    buf = agpr.buffer_init((2,), 3, 1, jnp.float32)
    for t in range(4):  # the 4th row overwrites the oldest
        x = jnp.full((2, 1, 1), float(t))
        buf = agpr.buffer_push(buf, x, x[..., 0], jnp.ones((2, 1)))
    assert np.asarray(buf.y).tolist() == [[3.0, 1.0, 2.0]] * 2 and int(buf.count) == 4
    d = ftlpp.Buffer(
        jnp.zeros((2, 1)),
        jnp.zeros((2, 1)),
        jnp.zeros(2),
        jnp.zeros((2, 1)),
        jnp.zeros(2, bool),
        jnp.asarray(0, jnp.int32),
    )
    for k in range(3):
        d = ftlpp.buffer_push(d, jnp.ones(1) * k, jnp.ones(1), float(k), jnp.ones(1))
    assert np.asarray(d.ret).tolist() == [2.0, 1.0] and int(d.size) == 3
    assert np.asarray(d.valid).tolist() == [True, True]
