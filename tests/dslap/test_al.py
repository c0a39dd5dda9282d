"""Active learning (Alg. 9, the MPC (4.3)) as a dynamic program against brute-force enumeration."""

import itertools

import jax.numpy as jnp
import numpy as np

from safejax.dslap import al, grid


def test_goal_distance_inf_equals_brute_force():
    rng = np.random.default_rng(0)
    goal, r = np.array([0.6, 0.4]), 0.15
    ang = np.linspace(0, 2 * np.pi, 20001)
    rim = goal + r * np.stack([np.cos(ang), np.sin(ang)], 1)
    q = rng.uniform(0, 1, (300, 2))
    got = np.asarray(al.goal_distance_inf(q, goal, r))
    inside = np.linalg.norm(q - goal, axis=1) <= r
    brute = np.where(inside, 0.0, np.abs(q[:, None] - rim[None]).max(-1).min(1))
    np.testing.assert_allclose(got, brute, atol=1e-4)


def _successors(g, lo, hi):
    N1, N2, N3 = g.shape
    out = []
    for i, j, k in itertools.product(*(range(a, b + 1) for a, b in zip(lo, hi))):
        if 0 <= i < N1 and 0 <= j < N2:
            out.append((i, j, k % N3))
    return sorted(set(out))


def _enumerate(g, rho, r, ok, lo, hi, w, phi, x0, first=None):
    """min over controls and optimistic successors of (4.3), by exhaustive search (the first
    control fixed to ``first`` when given)."""
    best = np.inf

    def rec(x, depth, acc):
        nonlocal best
        controls = np.flatnonzero(ok[x])
        if depth == 0 and first is not None:
            controls = [first] if ok[x + (first,)] else []
        for u in controls:
            cost = acc + w * r[x + (u,)]
            if depth == phi:
                best = min(best, cost + (1 - w) * rho[x])
                continue
            for y in _successors(g, lo[x + (u,)], hi[x + (u,)]):
                if ok[y].any():
                    rec(y, depth + 1, cost)

    rec(x0, 0, 0.0)
    return best


def test_dynamic_program_equals_enumeration_of_the_mpc():
    rng = np.random.default_rng(1)
    g = grid.make_grid(1)  # 3 x 3 x 4
    U = 3
    base = np.indices(g.shape).transpose(1, 2, 3, 0)[..., None, :]
    lo = base + rng.integers(-1, 1, g.shape + (U, 3))
    hi = lo + rng.integers(0, 2, g.shape + (U, 3))
    ok = rng.random(g.shape + (U,)) < 0.8
    rho = rng.uniform(0, 1, g.shape)
    r = -rng.uniform(0, 0.2, g.shape + (U,))
    for phi, w in ((1, 0.368), (2, 0.135), (2, 0.0)):
        V, policy = al.al_dynamic_program(
            g,
            jnp.asarray(rho),
            jnp.asarray(r),
            jnp.asarray(ok),
            jnp.asarray(lo),
            jnp.asarray(hi),
            w,
            phi=phi,
            widths=grid.width_range(lo, hi),
            pad=(2, 2, 2),
        )
        V, policy = np.asarray(V), np.asarray(policy)
        for x0 in itertools.product(*(range(n) for n in g.shape)):
            want = _enumerate(g, rho, r, ok, lo, hi, w, phi, x0)
            assert np.isclose(V[x0], want) or (np.isinf(V[x0]) and np.isinf(want)), x0
            if np.isfinite(want):  # the policy's first control attains the optimum
                first = int(policy[x0])
                assert np.isclose(_enumerate(g, rho, r, ok, lo, hi, w, phi, x0, first), want)
            if not ok[x0].any():
                assert policy[x0] == -1


def test_nearest_safe_cell_with_heading_wrap(x64):
    rng = np.random.default_rng(2)
    g = grid.make_grid(2)  # h = 1/4, headings -1, -0.75, ..., 0.75
    pts = np.asarray(grid.points(g)).reshape(-1, 3)
    for _ in range(20):
        safe = rng.random(g.shape) < 0.2
        s = np.array([rng.uniform(0, 1), rng.uniform(0, 1), rng.uniform(-1, 1)])
        idx, dist = al.nearest_safe(g, jnp.asarray(safe), jnp.asarray(s))
        d = np.abs(pts - s)
        d[:, 2] = np.minimum(d[:, 2], 2 - d[:, 2])
        d = np.where(safe.ravel(), d.max(1), np.inf)
        assert float(dist) == d.min()
        assert np.ravel_multi_index(tuple(np.asarray(idx)), g.shape) == int(np.argmin(d))
    # a heading of 0.95 is 0.05 from the cell at -1 (wrap), not 0.2 from 0.75
    safe = np.zeros(g.shape, bool)
    safe[0, 0, 0] = safe[0, 0, 7] = True
    idx, dist = al.nearest_safe(g, jnp.asarray(safe), jnp.array([0.0, 0.0, 0.95]))
    assert list(np.asarray(idx)) == [0, 0, 0] and abs(float(dist) - 0.05) < 1e-12


def test_interpolation_matches_scipy_with_periodic_heading(x64):
    from scipy.interpolate import RegularGridInterpolator

    rng = np.random.default_rng(4)
    g = grid.make_grid(2)
    V = rng.uniform(0, 1, g.shape)
    axes = [o + g.h * np.arange(n) for o, n in zip(g.origin, g.shape)]
    axes[2] = np.append(axes[2], axes[2][-1] + g.h)  # close the heading circle
    closed = np.concatenate([V, V[:, :, :1]], axis=2)
    ref = RegularGridInterpolator(axes, closed)
    pts = np.column_stack([rng.uniform(0, 1, 200), rng.uniform(0, 1, 200), rng.uniform(-1, 1, 200)])
    got = np.asarray(al.interpolate(g, jnp.asarray(V), jnp.asarray(pts)))
    np.testing.assert_allclose(got, ref(pts), rtol=0, atol=1e-12)
    shifted = pts + np.array([0, 0, 2.0])  # one full turn later: the same value
    np.testing.assert_allclose(
        np.asarray(al.interpolate(g, jnp.asarray(V), jnp.asarray(shifted))), got, atol=1e-12
    )


def test_nominal_program_equals_recursion_by_hand(x64):
    rng = np.random.default_rng(5)
    g = grid.make_grid(1)  # 3 x 3 x 4
    U = 2
    pts = np.asarray(grid.points(g))
    centres = pts[..., None, :] + rng.uniform(-0.3, 0.3, g.shape + (U, 3)) * np.array([1, 1, 1])
    centres[..., :2] = np.clip(centres[..., :2], 0, 1)
    ok = rng.random(g.shape + (U,)) < 0.9
    rho = rng.uniform(0, 1, g.shape)
    r = -rng.uniform(0, 0.2, g.shape + (U,))
    w, phi = 0.3, 2
    V, policy = al.al_nominal_program(
        g, jnp.asarray(rho), jnp.asarray(r), jnp.asarray(ok), jnp.asarray(centres), w, phi=phi
    )
    # by hand: V_phi = (1 - w) rho + w min_ok r ; V_j = min_ok [w r + interp(V_{j+1}, c)]
    Vh = (1 - w) * rho + np.where(ok, w * r, np.inf).min(-1)
    for _ in range(phi):
        succ = np.asarray(al.interpolate(g, jnp.asarray(Vh), jnp.asarray(centres)))
        q = np.where(ok, w * r + succ, np.inf)
        Vh = q.min(-1)
    np.testing.assert_allclose(np.asarray(V)[ok.any(-1)], Vh[ok.any(-1)], rtol=1e-12)
    want = np.where(ok.any(-1), q.argmin(-1), -1)
    np.testing.assert_array_equal(np.asarray(policy), want)
