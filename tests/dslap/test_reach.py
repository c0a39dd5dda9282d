"""OCA + UnsafeUpdate (Algorithms 6, 7) against a literal transcription on sets (C1, C3, C4)."""

import itertools

import jax.numpy as jnp
import numpy as np
import pytest

from safejax.dslap import grid, reach


def _literal_alg6_alg7(shape, lo, hi, seed, exit_value):
    """Algorithms 6-7 as written: BR lists, U(x) sets, the Flag loop of UnsafeUpdate."""
    N1, N2, N3, U = lo.shape[:4]
    cells = list(itertools.product(range(N1), range(N2), range(N3)))
    OUT = "out"  # one virtual cell for "outside the domain"
    BR, Uset = {}, {}
    unsafe = {x for x in cells if seed[x]}
    if exit_value:
        unsafe.add(OUT)
    for x in cells:
        if seed[x]:
            continue
        Uset[x] = set(range(U))
        for u in range(U):
            a, b = lo[x + (u,)], hi[x + (u,)]
            heads = {k % N3 for k in range(a[2], b[2] + 1)}
            for i, j in itertools.product(range(a[0], b[0] + 1), range(a[1], b[1] + 1)):
                for k in heads:
                    y = (i, j, k) if 0 <= i < N1 and 0 <= j < N2 else OUT
                    BR.setdefault((y, u), set()).add(x)
    flag = True
    while flag:
        flag = False
        for y in list(unsafe):
            for u in range(U):
                for x in BR.get((y, u), ()):
                    Uset[x].discard(u)
                    if not Uset[x] and x not in unsafe:
                        unsafe.add(x)
                        flag = True
    unsafe.discard(OUT)
    ok = np.zeros(lo.shape[:4], bool)
    for x, us in Uset.items():
        if x not in unsafe:
            for u in us:
                ok[x + (u,)] = True
    mask = np.zeros(shape, bool)
    for x in unsafe:
        mask[x] = True
    return mask, ok


def _random_problem(rng, g, U):
    shape = g.shape
    centre = (
        rng.integers(-1, 1, shape + (U, 3)) + np.indices(shape).transpose(1, 2, 3, 0)[..., None, :]
    )
    lo = centre - rng.integers(0, 2, shape + (U, 3))
    hi = centre + rng.integers(0, 2, shape + (U, 3))
    seed = rng.random(shape) < 0.08
    return lo, hi, seed


def test_fixed_point_equals_literal_algorithms_6_7_c4():
    rng = np.random.default_rng(0)
    g = grid.make_grid(1)  # 3 x 3 x 4
    grown = 0
    for trial in range(12):
        lo, hi, seed = _random_problem(rng, g, U=3)
        exit_value = bool(trial % 2)
        got = reach.oca_unsafe_update(
            g,
            jnp.asarray(lo),
            jnp.asarray(hi),
            jnp.asarray(seed),
            pad=(3, 3, 4),
            exit_value=exit_value,
        )
        mask, ok = _literal_alg6_alg7(g.shape, lo, hi, seed, exit_value)
        np.testing.assert_array_equal(np.asarray(got.unsafe), mask)
        np.testing.assert_array_equal(np.asarray(got.ok), ok)
        grown += int(mask.sum() > seed.sum()) * int(mask.sum() < mask.size)
    assert grown >= 3  # the propagation is exercised, not only the seeds


def test_invariance_and_maximality_c1_c3():
    rng = np.random.default_rng(1)
    g = grid.make_grid(2)  # 5 x 5 x 8
    lo, hi, seed = _random_problem(rng, g, U=5)
    pad = (3, 3, 4)
    res = reach.oca_unsafe_update(g, jnp.asarray(lo), jnp.asarray(hi), jnp.asarray(seed), pad=pad)
    unsafe, ok = np.asarray(res.unsafe), np.asarray(res.ok)
    table = grid.summed_area(jnp.asarray(unsafe), pad, True)
    hit = np.asarray(grid.box_count(table, pad, g.shape, jnp.asarray(lo), jnp.asarray(hi))) > 0
    safe = ~unsafe
    # C1: every safe cell keeps a control, and every kept control's box stays in the safe set
    assert np.all(ok.any(-1)[safe]) and not np.any(hit & ok)
    # C3: every unsafe cell that is not a seed has no control whose box avoids the unsafe set
    assert np.all(hit[unsafe & ~seed].all(-1))
    assert int(res.layers) >= 1 and seed.sum() <= unsafe.sum() < unsafe.size


def test_fr_boxes_of_a_drift_by_hand():
    g = grid.make_grid(2)  # h = 1/4
    controls = jnp.array([-1.0, 0.0, 1.0])

    def centre(s, u):  # drift 0.25 in x_1, turn u * 0.25 in heading
        return s + jnp.array([0.25, 0.0, 0.25 * u])

    lo, hi = reach.fr_boxes(g, centre, controls, jnp.array([0.1, 0.1, 0.1]))
    assert lo.shape == (5, 5, 8, 3, 3)
    # cell (1, 2, 3) is s = (0.25, 0.5, -0.25); control +1: c = (0.5, 0.5, 0.0)
    np.testing.assert_array_equal(np.asarray(lo[1, 2, 3, 2]), [2, 2, 4])
    np.testing.assert_array_equal(np.asarray(hi[1, 2, 3, 2]), [2, 2, 4])
    # control -1 from the last heading cell wraps below: c_3 = 0.75 - 0.25 = 0.5 -> index 6
    np.testing.assert_array_equal(np.asarray(lo[0, 0, 7, 0]), [1, 0, 6])


def test_obstacle_and_ica_seeds_by_hand_and_clearance_c2():
    g = grid.make_grid(3)  # h = 1/8, positions 0, 0.125, ..., 1
    seed = np.asarray(reach.obstacle_seed(g, [0.45, 0.4], [0.55, 0.6], 0.1))
    q = np.asarray(grid.points(g))[..., :2]
    gap = np.maximum(np.abs(q - [0.5, 0.5]) - [0.05, 0.1], 0).max(-1)
    np.testing.assert_array_equal(seed, gap <= 0.1)
    assert seed[4, 4].all() and not seed[2, 4].any()  # (0.5, 0.5) inside; (0.25, 0.5) 0.2 away
    assert seed[3, 4].all()  # (0.375, 0.5): 0.075 from the box
    ica = np.asarray(reach.ica_seed(g, [[0.25, 0.25], [0.75, 0.75]], [0.125, 0.3], [True, False]))
    assert ica[2, 2].all() and ica[3, 3].all() and not ica[4, 4].any()  # robot 2 is inactive
    # C2: after the fixed point, safe cells keep the clearance of the seed margin
    lo = hi = np.broadcast_to(
        np.indices(g.shape).transpose(1, 2, 3, 0)[..., None, :], g.shape + (1, 3)
    )
    res = reach.oca_unsafe_update(
        g, jnp.asarray(lo), jnp.asarray(hi), jnp.asarray(seed | ica), pad=(1, 1, 1)
    )
    safe = ~np.asarray(res.unsafe)
    assert np.all(gap[safe] > 0.1)


def test_radii_and_margins_reproduce_the_spec_numbers():
    # spec ch4 §6 A1 (scaled units): h = 1/32, eps = 2 s, m_q = 1.05 / 100, m_theta = 0.146,
    # Lam_q,theta = 0.5 pi / 100, wind gradient 1e-3, sigma_bar = 0.05 m/s on x_q1 only
    h, eps = 1 / 32, 2.0
    m = np.array([1.05 / 100, 1.05 / 100, 0.146])
    Lam = np.zeros((3, 3))
    Lam[0, :2] = 1e-3
    Lam[0, 2] = Lam[1, 2] = 0.5 * np.pi / 100
    R = np.asarray(reach.fr_radius(h, eps, 1.0, [0.05 / 100, 0, 0], m, Lam))
    assert abs(R[0] - 0.106) < 5e-4 and R[2] == 3 * h  # 10.6 m; 3h = 0.295 rad
    # by hand: 2h + 2 eps h (2e-3 + 0.0157) + eps^2 (2e-3 * 0.0105 + 0.0157 * 0.146) + eps sigma + h
    want = (
        2 * h + 2 * eps * h * (2e-3 + 0.005 * np.pi) + 4 * (2e-3 * 0.0105 + 0.005 * np.pi * 0.146)
    )
    assert R[0] == pytest.approx(want + eps * 0.0005 + h, rel=1e-12)
    assert float(reach.oca_margin(h, eps, 0.0105)) * 100 == pytest.approx(5.225)  # "5.2 m"
    assert float(reach.ica_radius(h, eps, 8.0, 0.0105, 0.015)) * 100 == pytest.approx(28.15)


def test_sequential_ica_equals_one_fixed_point_with_the_union_of_seeds():
    """Alg. 8 adds each higher-priority robot's set and runs UnsafeUpdate again on the same U
    sets; by order independence (Lemma 4.4.15) that equals one fixed point of the union."""
    rng = np.random.default_rng(5)
    g = grid.make_grid(1)
    for _ in range(6):
        lo, hi, seed0 = _random_problem(rng, g, U=3)
        robots = [rng.random(g.shape) < 0.1 for _ in range(3)]
        # literal and sequential: the set form of UnsafeUpdate on cumulative seeds; removals
        # only grow, so re-running it from the union of what is unsafe so far is the same
        mask = seed0.copy()
        for S in robots:
            mask, ok = _literal_alg6_alg7(g.shape, lo, hi, mask | S, True)
        union = seed0 | np.any(robots, axis=0)
        got = reach.oca_unsafe_update(
            g, jnp.asarray(lo), jnp.asarray(hi), jnp.asarray(union), pad=(3, 3, 4)
        )
        np.testing.assert_array_equal(np.asarray(got.unsafe), mask)
        np.testing.assert_array_equal(np.asarray(got.ok), ok)
