"""The dSLAP multi-grid and its summed-area box queries against brute force."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax.dslap import grid


def test_grid_levels_and_points():
    g = grid.make_grid(5)
    assert g.shape == (33, 33, 64) and g.h == 1 / 32
    pts = np.asarray(grid.points(grid.make_grid(2)))
    assert pts.shape == (5, 5, 8, 3)
    np.testing.assert_allclose(pts[-1, -1, -1], [1.0, 1.0, 1.0 - 0.25])
    np.testing.assert_allclose(pts[0, 0, 0], [0.0, 0.0, -1.0])
    with pytest.raises(ValueError, match="^p"):
        grid.make_grid(0)


def test_box_bounds_round_outward():
    g = grid.make_grid(3)  # h = 1/8
    lo, hi = grid.box_bounds(g, jnp.array([0.5, 0.5, 0.0]), jnp.array([0.125, 0.1, 0.3]))
    np.testing.assert_array_equal(np.asarray(lo), [3, 4, 6])  # 0.375 -> 3; 0.4 -> ceil 3.2 = 4
    np.testing.assert_array_equal(np.asarray(hi), [5, 4, 10])  # 0.6 -> 4.8 -> 4; 0.3 -> 10.4
    # a box edge exactly on a grid point includes it (tolerance)
    lo, hi = grid.box_bounds(g, jnp.array([0.25, 0.25, 0.0]), jnp.array([0.125, 0.125, 0.125]))
    np.testing.assert_array_equal(np.asarray(lo), [1, 1, 7])
    np.testing.assert_array_equal(np.asarray(hi), [3, 3, 9])


def _brute(mask, lo, hi, exit_value):
    N1, N2, N3 = mask.shape
    ks = range(lo[2], hi[2] + 1)
    heads = sorted({k % N3 for k in ks})  # a set: a full turn counts each heading once
    total = 0
    for i, j in itertools.product(range(lo[0], hi[0] + 1), range(lo[1], hi[1] + 1)):
        for k in heads:
            if 0 <= i < N1 and 0 <= j < N2:
                total += int(mask[i, j, k])
            else:
                total += int(exit_value)
    return total


def test_box_count_equals_brute_force_with_wrap_and_exit():
    rng = np.random.default_rng(0)
    g = grid.make_grid(2)  # 5 x 5 x 8
    pad = (3, 3, 9)
    for exit_value in (True, False):
        mask = rng.random(g.shape) < 0.3
        table = grid.summed_area(jnp.asarray(mask), pad, exit_value)
        lo = np.stack(
            [rng.integers(-3, 5, 400), rng.integers(-3, 5, 400), rng.integers(-12, 12, 400)], 1
        )
        size = np.stack(
            [rng.integers(0, 4, 400), rng.integers(0, 4, 400), rng.integers(0, 10, 400)], 1
        )
        hi = lo + size
        hi[:, :2] = np.minimum(hi[:, :2], 4 + 3)  # stay inside the padding
        got = np.asarray(grid.box_count(table, pad, g.shape, jnp.asarray(lo), jnp.asarray(hi)))
        want = [_brute(mask, lo[b], hi[b], exit_value) for b in range(400)]
        np.testing.assert_array_equal(got, want)


def test_empty_mask_and_domain_exit():
    g = grid.make_grid(2)
    table = grid.summed_area(jnp.zeros(g.shape, bool), (2, 2, 2), exit_value=True)
    inside = grid.box_count(table, (2, 2, 2), g.shape, jnp.array([0, 0, 0]), jnp.array([4, 4, 7]))
    leaving = grid.box_count(table, (2, 2, 2), g.shape, jnp.array([3, 0, 0]), jnp.array([5, 1, 1]))
    assert int(inside) == 0 and int(leaving) == 2 * 2  # row i = 5 is outside: 2 x 2 cells


def test_box_reduce_equals_brute_force_min_and_max(x64):
    rng = np.random.default_rng(3)
    g = grid.make_grid(2)  # 5 x 5 x 8
    V = rng.uniform(0, 1, g.shape)
    base = np.indices(g.shape).transpose(1, 2, 3, 0)
    lo = base + rng.integers(-2, 1, g.shape + (3,))
    hi = lo + rng.integers(0, 3, g.shape + (3,))  # widths 1..3, some boxes leave the domain
    widths = grid.width_range(lo, hi)
    for op, fill in ((jax.lax.min, np.inf), (jax.lax.max, -1.0)):
        got = np.asarray(
            grid.box_reduce(
                g,
                jnp.asarray(V),
                jnp.asarray(lo),
                jnp.asarray(hi),
                pad=(3, 3, 0),
                widths=widths,
                fill=fill,
                op=op,
            )
        )
        for idx in itertools.product(*(range(n) for n in g.shape)):
            a, b = lo[idx], hi[idx]
            vals = []
            for i, j, k in itertools.product(*(range(a[d], b[d] + 1) for d in range(3))):
                inside = 0 <= i < g.shape[0] and 0 <= j < g.shape[1]
                vals.append(V[i, j, k % g.shape[2]] if inside else fill)
            want = min(vals) if op is jax.lax.min else max(vals)
            assert got[idx] == want, idx


def test_box_exits_by_position_where_the_index_box_stays_inside():
    # p = 2: points 0, 0.25, ..., 1 per position axis. A box ending at x = 1.1 rounds to the
    # border point (index 4, inside), but its continuous extent leaves the domain.
    g = grid.make_grid(2)
    centre = jnp.asarray([[1.0, 0.5, 0.0], [0.8, 0.5, 0.0], [0.05, 0.5, 0.0], [0.5, 0.5, 0.95]])
    R = jnp.asarray([0.1, 0.1, 0.1])
    lo, hi = grid.box_bounds(g, centre, R)
    assert int(hi[0, 0]) == 4 and int(lo[2, 0]) == 0  # the index boxes stay inside
    np.testing.assert_array_equal(np.asarray(grid.box_exits(g, centre, R)), [1, 0, 1, 0])
    # the per-axis form agrees, and the lookup of a flagged box takes the outside value
    parts = tuple(centre[:, d] for d in range(3))
    np.testing.assert_array_equal(grid.box_exits(g, parts, R), grid.box_exits(g, centre, R))
    widths = grid.width_range(lo, hi)
    exits = grid.box_exits(g, centre, R)
    for flag, want in ((None, [0, 0, 0, 0]), (exits, [1, 0, 1, 0])):
        index = grid.box_index(g, lo, hi, pad=(1, 1, 0), widths=widths, exits=flag)
        zeros = jnp.zeros(g.shape, jnp.int8)
        tables = grid.box_tables(g, zeros, pad=(1, 1, 0), widths=widths, fill=1, op=jax.lax.max)
        got = grid.box_lookup(tables, index, jax.lax.max, fill=1)
        np.testing.assert_array_equal(np.asarray(got), want)
