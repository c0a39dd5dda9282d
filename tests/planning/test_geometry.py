"""Obstacle geometry: hand-worked signed distances, brute-force segment tests, boundary points."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax import geometry as G


def _world():
    return G.make_obstacles(
        centers=[[0.5, 0.5], [0.2, 0.75]],
        radii=[0.1, 0.08],
        lo=[[0.1, 0.1], [0.6, 0.7], [0.65, 0.2]],
        hi=[[0.2, 0.3], [0.9, 0.72], [0.8, 0.35]],
    )


def _dense_sd(obs, a, b, num=4001):
    t = np.linspace(0.0, 1.0, num)
    pts = a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]
    return t, G.host_signed_distance(obs, pts)


def test_signed_distance_hand_worked(x64):
    circ = G.make_obstacles(centers=[[0.5, 0.5]], radii=[0.1])
    box = G.make_obstacles(lo=[[0.1, 0.1]], hi=[[0.2, 0.3]])
    # outside a circle: |x - c| - r
    np.testing.assert_allclose(G.signed_distance(circ, jnp.array([0.5, 0.8])), 0.2, atol=1e-12)
    np.testing.assert_allclose(G.signed_distance(circ, jnp.array([0.5, 0.45])), -0.05, atol=1e-12)
    # inside a box: minus the distance to the nearest side (x-sides are 0.05 away, y-sides 0.1)
    np.testing.assert_allclose(G.signed_distance(box, jnp.array([0.15, 0.2])), -0.05, atol=1e-12)
    # corner region: Euclidean distance to the corner (0.2, 0.3)
    np.testing.assert_allclose(
        G.signed_distance(box, jnp.array([0.25, 0.36])), math.hypot(0.05, 0.06), atol=1e-12
    )
    # side region: distance to the side y = 0.3
    np.testing.assert_allclose(G.signed_distance(box, jnp.array([0.15, 0.4])), 0.1, atol=1e-12)
    # union: minimum over obstacles; empty set: +inf
    both = G.make_obstacles([[0.5, 0.5]], [0.1], [[0.1, 0.1]], [[0.2, 0.3]])
    x = jnp.array([[0.5, 0.8], [0.25, 0.36]])
    np.testing.assert_allclose(G.signed_distance(both, x), [0.2, math.hypot(0.05, 0.06)])
    assert np.isinf(G.signed_distance(G.make_obstacles(), x)).all()
    np.testing.assert_array_equal(G.inside(both, x), [False, False])
    assert bool(G.inside(both, jnp.array([0.15, 0.3])))  # on the boundary: closed set


def test_signed_distance_matches_host_and_jit_vmap(x64):
    obs = _world()
    x = np.random.default_rng(0).random((7, 5, 2))
    ref = G.host_signed_distance(obs, x)
    np.testing.assert_allclose(G.signed_distance(obs, x), ref, atol=1e-12)
    np.testing.assert_allclose(jax.jit(G.signed_distance)(obs, jnp.asarray(x)), ref, atol=1e-12)
    vm = jax.vmap(lambda p: G.signed_distance(obs, p))(jnp.asarray(x.reshape(-1, 2)))
    np.testing.assert_allclose(vm, ref.reshape(-1), atol=1e-12)


def test_segment_collides_matches_dense_sampling(x64):
    obs = _world()
    rng = np.random.default_rng(1)
    a, b = rng.random((600, 2)), rng.random((600, 2))
    _, sd = _dense_sd(obs, a, b)
    bf = sd.min(axis=1) <= 0.0
    clear = np.abs(sd.min(axis=1)) > 2e-3  # away from tangency, dense sampling is exact
    got = np.asarray(G.segment_collides(obs, a, b))
    assert clear.sum() > 500 and 100 < bf[clear].sum() < clear.sum() - 100
    np.testing.assert_array_equal(got[clear], bf[clear])
    # vmap over segments gives the broadcast result
    vm = jax.vmap(lambda p, q: G.segment_collides(obs, p, q))(jnp.asarray(a), jnp.asarray(b))
    np.testing.assert_array_equal(vm, got)


def test_segment_collides_degenerate_and_axis_parallel(x64):
    box = G.make_obstacles(lo=[[0.4, 0.4]], hi=[[0.6, 0.6]])
    a = jnp.array([[0.0, 0.6], [0.0, 0.61], [0.5, 0.5], [0.7, 0.7], [0.5, 0.0], [0.61, 0.0]])
    b = jnp.array([[1.0, 0.6], [1.0, 0.61], [0.5, 0.5], [0.7, 0.7], [0.5, 1.0], [0.61, 1.0]])
    # grazing the top side (closed box), just above it, a point inside, a point outside,
    # vertical through, vertical beside
    np.testing.assert_array_equal(
        G.segment_collides(box, a, b), [True, False, True, False, True, False]
    )
    circ = G.make_obstacles(centers=[[0.5, 0.5]], radii=[0.1])
    # tangent at distance exactly r (closed) and a segment that ends before the circle
    assert bool(G.segment_collides(circ, jnp.array([0.0, 0.6]), jnp.array([1.0, 0.6])))
    assert not bool(G.segment_collides(circ, jnp.array([0.0, 0.5]), jnp.array([0.39, 0.5])))


def test_first_contact_matches_dense_sampling(x64):
    obs = _world()
    rng = np.random.default_rng(2)
    a, b = rng.random((400, 2)), rng.random((400, 2))
    t, sd = _dense_sd(obs, a, b)
    got = np.asarray(G.first_contact(obs, a, b))
    hit = sd.min(axis=1) < -2e-3
    miss = sd.min(axis=1) > 2e-3
    assert hit.sum() > 50 and miss.sum() > 50
    assert np.isinf(got[miss]).all()
    t_bf = t[np.argmax(sd <= 0.0, axis=1)]
    np.testing.assert_allclose(got[hit], t_bf[hit], atol=1.0 / 4000)
    # the contact point lies on the boundary unless the segment starts inside
    outside = hit & (sd[:, 0] > 0)
    p = a + got[:, None] * (b - a)
    np.testing.assert_allclose(G.host_signed_distance(obs, p[outside]), 0.0, atol=1e-9)
    # host and jnp versions agree
    np.testing.assert_allclose(G.host_first_contact(obs, a, b), got, atol=1e-12)


def test_polyline_collides_with_mask(x64):
    obs = G.make_obstacles(centers=[[0.5, 0.5]], radii=[0.1])
    path = jnp.array([[0.1, 0.1], [0.9, 0.1], [0.9, 0.9], [0.1, 0.9]])
    assert not bool(G.polyline_collides(obs, path))
    through = jnp.concatenate([path, jnp.array([[0.9, 0.1]])])  # last leg crosses the circle
    assert bool(G.polyline_collides(obs, through))
    mask = jnp.array([True, True, True, True, False])
    assert not bool(G.polyline_collides(obs, through, mask))
    assert bool(G.polyline_collides(obs, jnp.array([[0.5, 0.45]])))  # a single point inside
    jitted = jax.jit(lambda p, m: G.polyline_collides(obs, p, m))
    assert bool(jitted(through, jnp.ones(5, bool))) and not bool(jitted(through, mask))


def test_surface_points_on_boundary_and_spacing(x64):
    obs = _world()
    pts = G.surface_points(obs, 0.01)
    np.testing.assert_allclose(G.host_signed_distance(obs, pts), 0.0, atol=1e-9)
    # a lone circle: ceil(2 pi r / s) points, neighbours 2 r sin(pi / n) apart
    circ = G.make_obstacles(centers=[[0.5, 0.5]], radii=[0.1])
    p = G.surface_points(circ, 0.01)
    n = math.ceil(2 * math.pi * 0.1 / 0.01)
    assert p.shape == (n, 2)
    gaps = np.linalg.norm(np.diff(np.vstack([p, p[:1]]), axis=0), axis=1)
    np.testing.assert_allclose(gaps, 2 * 0.1 * math.sin(math.pi / n), atol=1e-12)
    # a lone box: perimeter 0.6 in pieces of <= 0.01: 10 + 20 + 10 + 20 points
    box = G.make_obstacles(lo=[[0.1, 0.1]], hi=[[0.2, 0.3]])
    q = G.surface_points(box, 0.01)
    assert q.shape == (60, 2) and len(np.unique(q.round(12), axis=0)) == 60
    # offset level sets: points at signed distance exactly d, max gap about the spacing
    for d in (0.02, 0.05):
        r = G.surface_points(obs, 0.01, offset=d)
        np.testing.assert_allclose(G.host_signed_distance(obs, r), d, atol=1e-9)
    lone = G.surface_points(box, 0.01, offset=0.03)
    nn = np.sort(np.linalg.norm(lone[:, None] - lone[None], axis=-1), axis=1)[:, 1]
    assert nn.max() <= 0.0101


def test_hidden_surface_points_dropped(x64):
    obs = G.make_obstacles(lo=[[0.1, 0.1], [0.15, 0.15]], hi=[[0.3, 0.3], [0.4, 0.2]])
    pts = G.surface_points(obs, 0.01)
    # every kept point is on the union's boundary; the hidden part of box 2 (x < 0.3) is gone
    np.testing.assert_allclose(G.host_signed_distance(obs, pts), 0.0, atol=1e-9)
    assert not np.any((pts[:, 0] > 0.15) & (pts[:, 0] < 0.3) & (np.abs(pts[:, 1] - 0.175) < 0.02))
    assert len(G.surface_points(obs, 0.01, drop_hidden=False)) > len(pts)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(centers=[[0.5, 0.5]], radii=[0.0]), "radii"),
        (dict(centers=[[0.5, 0.5]], radii=[-0.1]), "radii"),
        (dict(centers=[[0.5, 0.5, 0.1]], radii=[0.1]), "centers"),
        (dict(centers=[[0.5, 0.5]], radii=[0.1, 0.2]), "radii"),
        (dict(centers=[[0.5, 0.5]]), "radii"),
        (dict(lo=[[0.2, 0.1]], hi=[[0.1, 0.3]]), "hi"),
        (dict(lo=[[0.1, 0.1]], hi=[[0.2, 0.3], [0.4, 0.5]]), "hi"),
        (dict(lo=[0.1, 0.1], hi=[0.2, 0.3]), "lo"),
    ],
)
def test_make_obstacles_validation(kwargs, name):
    with pytest.raises(ValueError, match=f"^{name}:"):
        G.make_obstacles(**kwargs)


def test_function_validation():
    obs = _world()
    with pytest.raises(ValueError, match="^x:"):
        G.signed_distance(obs, np.zeros((4, 3)))
    with pytest.raises(ValueError, match="^b:"):
        G.segment_collides(obs, np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match="^obs:"):
        G.signed_distance((np.zeros((1, 2)), np.ones(1)), np.zeros(2))
    with pytest.raises(ValueError, match="^mask:"):
        G.polyline_collides(obs, np.zeros((3, 2)), np.ones(4, bool))
    with pytest.raises(ValueError, match="^spacing:"):
        G.surface_points(obs, 0.0)
    with pytest.raises(ValueError, match="^bounds:"):
        G.check_bounds([[0.0, 0.0], [1.0, -1.0]])
