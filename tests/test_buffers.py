"""safejax.buffers against a Python transcription of the ring rule, its four users, and the
refusal of bad input (each a ``ValueError`` naming the argument)."""

import jax.numpy as jnp
import numpy as np
import pytest

import safejax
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


# --- bad input ---------------------------------------------------------------------------------


def test_capacity_zero_is_refused():
    with pytest.raises(ValueError, match=r"^capacity: expected an int >= 1, got 0$"):
        buffers.slots(0, 2, 0)  # was: an integer modulo by zero (all slots 0 or garbage)
    with pytest.raises(ValueError, match=r"^capacity: expected an int >= 1, got 0$"):
        buffers.valid(0, 0)
    with pytest.raises(ValueError, match=r"^fields: expected a slot axis 0 of length >= 1"):
        buffers.write(jnp.zeros((0, 3)), 0, jnp.zeros((1, 3)))


def test_more_rows_than_capacity_are_refused():
    # 4 rows into 3 slots: slots (0, 1, 2, 0) collide, and which row a scatter keeps in slot 0
    # is unspecified; the ring rule keeps the last one, so the batch must fit
    with pytest.raises(ValueError, match=r"^rows: expected at most 3 rows \(the capacity\) along"):
        buffers.write(jnp.zeros((3, 2)), 0, jnp.ones((4, 2)))
    out = buffers.write(jnp.zeros((3, 2)), 2, jnp.asarray([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0]]))
    assert np.asarray(out)[:, 0].tolist() == [2.0, 3.0, 1.0]  # exactly C rows: slots 2, 0, 1


def test_negative_or_float_size_is_refused():
    fields, row = jnp.zeros((3,)), jnp.ones((1,))
    with pytest.raises(ValueError, match=r"^size: expected an int >= 0, got -1$"):
        buffers.write(fields, -1, row)  # was: slot -1 mod 3 = 2, silently
    with pytest.raises(ValueError, match=r"^size: expected an int >= 0, got -1$"):
        buffers.valid(-1, 3)
    with pytest.raises(ValueError, match=r"^size: expected an int count of rows, got float32"):
        buffers.write(fields, 1.5, row)  # was: truncated to slot 1
    # traced: checked mode
    f = safejax.checked(lambda s: buffers.write(fields, s, row))
    with pytest.raises(ValueError, match=r"^size: expected an int >= 0, got -2$"):
        f(jnp.asarray(-2, jnp.int32))
    assert np.asarray(f(jnp.asarray(4, jnp.int32))).tolist() == [0.0, 1.0, 0.0]  # 4 mod 3 = 1


def test_lossy_dtypes_and_wrong_shapes_are_refused():
    fields = {"n": jnp.zeros((3,), jnp.int32), "x": jnp.zeros((3, 2)), "ok": jnp.zeros(3, bool)}
    rows = {"n": jnp.asarray([1.5]), "x": jnp.ones((1, 2)), "ok": jnp.asarray([True])}
    with pytest.raises(
        ValueError,
        match=r"^rows\['n'\]: expected values of the field's dtype int32 \(or one it holds "
        r"without loss\), got float32$",
    ):
        buffers.write(fields, 0, rows)  # was: 1.5 stored as 1
    with pytest.raises(ValueError, match=r"^rows\['ok'\]: expected values of the field's dtype"):
        buffers.write(fields, 0, {**rows, "n": jnp.asarray([1]), "ok": jnp.asarray([2])})
    with pytest.raises(
        ValueError, match=r"^rows\['x'\]: expected shape \(1, 2\) \(fields\['x'\] with 1 rows"
    ):
        buffers.write(fields, 0, {**rows, "n": jnp.asarray([1]), "x": jnp.ones((1, 1))})
    with pytest.raises(ValueError, match=r"^rows: expected the same number of rows along axis 0"):
        buffers.write(fields, 0, {**rows, "n": jnp.asarray([1, 2])})
    with pytest.raises(ValueError, match=r"^rows: expected the structure of fields"):
        buffers.write(fields, 0, {"n": jnp.asarray([1])})
    # widening casts are fine: ints into a float field, bools into an int field
    out = buffers.write(
        fields, 1, {"n": jnp.asarray([True]), "x": jnp.asarray([[1, 2]]), "ok": rows["ok"]}
    )
    assert np.asarray(out["n"]).tolist() == [0, 1, 0]
    assert np.asarray(out["x"]).tolist() == [[0.0, 0.0], [1.0, 2.0], [0.0, 0.0]]
