"""Named workspaces: Fig. 2 analogues, the Sec. 7.1 thin wall, the Sec. 7.3 room and its sensor."""

import itertools

import numpy as np
import pytest

from safejax import geometry as G
from safejax.planning import scenarios as SC
from safejax.planning import surface as S


def _dense(path, per_segment=500):
    t = np.linspace(0.0, 1.0, per_segment)[:, None]
    return np.concatenate([a + t * (b - a) for a, b in zip(path[:-1], path[1:])])


def _winding(loop, p):
    """Winding number of the closed, densely sampled polyline ``loop`` around ``p``."""
    v = loop - p
    ang = np.arctan2(v[:, 1], v[:, 0])
    d = np.diff(np.append(ang, ang[0]))
    return round(float(np.sum((d + np.pi) % (2 * np.pi) - np.pi)) / (2 * np.pi))


def test_fig2_scenarios_geometry(x64):
    scs = SC.fig2_scenarios()
    assert [s.name for s in scs] == ["fig2b", "fig2c", "fig2d", "fig2e"]
    for sc in scs:
        obs = sc.obstacles
        n_obs = len(obs.radii) + len(obs.lo)
        assert 3 <= n_obs <= 6 and len(obs.radii) > 0 and len(obs.lo) > 0
        assert np.all(obs.hi - obs.lo >= 0.02)  # no thin obstacles here
        np.testing.assert_array_equal(sc.bounds, G.UNIT_SQUARE)
        assert sc.model == S.SCENARIOS
        # start and goal in free space, at opposite sides of the square
        assert np.all(G.host_signed_distance(obs, np.stack([sc.start, sc.goal])) > 0.05)
        assert np.linalg.norm(sc.goal - sc.start) > 0.75
        assert bool(G.segment_collides(obs, sc.start, sc.goal))  # the straight line is blocked
        # two hand-given routes, collision free (exact test and dense clearance)
        assert len(sc.routes) == 2
        for r in sc.routes:
            np.testing.assert_array_equal(r[0], sc.start)
            np.testing.assert_array_equal(r[-1], sc.goal)
            assert not bool(G.polyline_collides(obs, r))
            assert G.host_signed_distance(obs, _dense(r)).min() > 0.02
            assert np.all((r >= 0.0) & (r <= 1.0))
        # not homotopic: route 1 followed by route 2 backwards winds around an obstacle
        loop = _dense(np.concatenate([sc.routes[0], sc.routes[1][::-1]]))
        centres = np.concatenate([obs.centers, 0.5 * (obs.lo + obs.hi)])
        assert any(_winding(loop, c) != 0 for c in centres), sc.name


def test_fig2_data_and_fit(x64):
    sc = SC.fig2_scenarios()[0]
    X, z = SC.scenario_data(sc, 0)
    assert set(np.unique(z)) == {0.0, 1.0}
    post = S.fit_surface(sc.model, X, z)
    mu = np.asarray(S.posterior_mean(post, np.stack([sc.start, sc.goal, sc.obstacles.centers[0]])))
    assert mu[0] > 0.5 and mu[1] > 0.5 and mu[2] < 0.0


@pytest.fixture(scope="module")
def thin_posts():
    import jax

    sc = SC.thin_wall()
    with jax.enable_x64(True):
        posts = [S.fit_surface(sc.model, *SC.scenario_data(sc, seed)) for seed in (0, 1)]
    return sc, posts


def test_thin_wall_geometry(x64):
    sc = SC.thin_wall()
    obs = sc.obstacles
    wall_lo, wall_hi = obs.lo[0], obs.hi[0]
    thickness = wall_hi[0] - wall_lo[0]
    assert thickness < 0.011 and wall_hi[1] - wall_lo[1] > 0.5
    assert sc.model == S.THIN_OBSTACLE
    # start and goal free, on opposite sides of the wall; straight line blocked; a route around
    assert np.all(G.host_signed_distance(obs, np.stack([sc.start, sc.goal])) > 0.2)
    assert sc.start[0] < wall_lo[0] and sc.goal[0] > wall_hi[0]
    assert bool(G.segment_collides(obs, sc.start, sc.goal))
    assert not bool(G.polyline_collides(obs, sc.routes[0]))
    # the probe crosses the wall perpendicularly (horizontal segment through a vertical wall)
    a, b = sc.crossing
    assert a[1] == b[1] and wall_lo[1] < a[1] < wall_hi[1]
    assert a[0] < wall_lo[0] and b[0] > wall_hi[0]
    X, z = SC.scenario_data(sc, 0)
    n_axis = len(sc.data.medial.points())
    assert {-1.0, 0.0, 1.0} == set(np.unique(z[:-n_axis]))
    # the medial-axis observations come last, on the wall's centre line, never labelled free
    assert np.allclose(X[-n_axis:, 0], 0.5) and np.all(z[-n_axis:] <= 0.0)
    assert z[-n_axis:].min() < -0.1


def test_thin_wall_mean_negative_along_medial_axis(thin_posts, x64):
    sc, posts = thin_posts
    axis = SC.wall_axis(sc)
    assert axis[0, 1] == pytest.approx(0.12) and axis[-1, 1] == pytest.approx(0.746, abs=5e-4)
    for post in posts:
        mu = np.asarray(S.posterior_mean(post, axis))
        # negative at every height where the wall stands free, and held at the design level
        assert mu.max() < sc.data.medial.level + 2e-3
        # the designed width across the wall holds over the offset family's heights
        for y in np.linspace(0.3, 0.65, 8):
            width = SC.negative_interval_width(post, (0.4, y), (0.6, y), num=4001)
            assert 0.005 < width < 0.011


def test_wall_axis_rejects_other_scenarios():
    with pytest.raises(ValueError, match="scenario"):
        SC.wall_axis(SC.fig2_scenarios()[0])
    with pytest.raises(ValueError, match="step"):
        SC.wall_axis(SC.thin_wall(), step=0.0)


def test_thin_wall_negative_interval(thin_posts, x64):
    sc, posts = thin_posts
    a, b = sc.crossing
    wall_x = 0.5 * (sc.obstacles.lo[0, 0] + sc.obstacles.hi[0, 0])
    for post in posts:
        width = SC.negative_interval_width(post, a, b)
        assert 0.005 < width < 0.011
        # positive (> 0.2) at distance >= 0.03 from the wall along the crossing
        t = np.linspace(0.0, 1.0, 4001)[:, None]
        P = a + t * (b - a)
        far = np.abs(P[:, 0] - wall_x) >= 0.03 + 0.004
        assert np.asarray(S.posterior_mean(post, P[far])).min() > 0.2
        # consequence (Table 1 spacings): some 0.012 grid misses the dip, no 0.006 grid does
        L = float(np.linalg.norm(b - a))

        def hits(spacing, offset, post=post, L=L):
            s = np.arange(offset, L, spacing) / L
            return bool(np.any(np.asarray(S.posterior_mean(post, a + s[:, None] * (b - a))) < 0))

        assert not all(hits(0.012, o) for o in np.linspace(0.0, 0.012, 25))
        assert all(hits(0.006, o) for o in np.linspace(0.0, 0.006, 25))


def test_negative_interval_width_hand_worked(x64):
    # a GP through z = -1 at the origin only: mu(x) = -k(x, 0) alpha is negative everywhere
    from safejax import gp

    post = gp.condition(gp.kernels.RBF(0.5, 0.05), np.zeros((1, 2)), np.array([-1.0]), 1e-4)
    w = SC.negative_interval_width(post, np.array([-0.1, 0.0]), np.array([0.1, 0.0]), num=2001)
    assert w == pytest.approx(0.2, abs=1e-3)
    with pytest.raises(ValueError, match="^num:"):
        SC.negative_interval_width(post, np.zeros(2), np.ones(2), num=1)


def test_exploration_world():
    w = SC.exploration_world(0)
    assert w.targets.shape == (9, 2) and len(list(itertools.combinations(w.targets, 2))) == 36
    assert np.all(G.host_signed_distance(w.obstacles, w.targets) > 0.05)
    assert np.all((w.targets > 0.0) & (w.targets < 1.0))
    assert G.host_signed_distance(w.obstacles, w.start) >= 0.05
    assert w.model == S.EXPLORATION
    w2, w3 = SC.exploration_world(0), SC.exploration_world(1)
    np.testing.assert_array_equal(w.start, w2.start)
    assert not np.array_equal(w.start, w3.start)
    np.testing.assert_array_equal(w.targets, w3.targets)  # fixed geometry


def test_traverse_hand_worked():
    obs = G.make_obstacles(centers=[[0.5, 0.5]], radii=[0.1], lo=[[0.8, 0.0]], hi=[[0.9, 0.3]])
    # straight into the circle: contact at x = 0.4; free steps 0.1, 0.15, ..., 0.35
    free, touched = SC.traverse(obs, np.array([[0.1, 0.5], [0.9, 0.5]]), 0.05)
    np.testing.assert_allclose(touched, [0.4, 0.5], atol=1e-12)
    np.testing.assert_allclose(free[:, 0], 0.1 + 0.05 * np.arange(6), atol=1e-12)
    np.testing.assert_allclose(free[:, 1], 0.5)
    # second leg hits the box side x = 0.8 at y = 0.2; the corner of the path is not a step
    free, touched = SC.traverse(obs, np.array([[0.6, 0.05], [0.6, 0.2], [1.0, 0.2]]), 0.1)
    np.testing.assert_allclose(touched, [0.8, 0.2], atol=1e-12)
    np.testing.assert_allclose(free, [[0.6, 0.05], [0.6, 0.15], [0.65, 0.2], [0.75, 0.2]])
    # no contact: the end point is recorded
    free, touched = SC.traverse(obs, np.array([[0.1, 0.1], [0.1, 0.32]]), 0.1)
    assert touched is None
    np.testing.assert_allclose(free[:, 1], [0.1, 0.2, 0.3, 0.32])
    # starting inside: nothing free, touched at the start
    free, touched = SC.traverse(obs, np.array([[0.5, 0.5], [0.1, 0.1]]), 0.1)
    assert free.shape == (0, 2)
    np.testing.assert_allclose(touched, [0.5, 0.5])


def test_traverse_stops_at_first_contact(x64):
    w = SC.exploration_world(0)
    rng = np.random.default_rng(4)
    n_touch = 0
    for _ in range(40):
        path = rng.random((4, 2))
        while G.host_signed_distance(w.obstacles, path[0]) <= 0.0:  # start in free space
            path[0] = rng.random(2)
        free, touched = SC.traverse(w.obstacles, path, 0.02)
        dense = _dense(path, 4000)
        sd = G.host_signed_distance(w.obstacles, dense)
        assert np.all(G.host_signed_distance(w.obstacles, free) > 0.0)
        if touched is None:
            assert sd.min() > -1e-6
            continue
        n_touch += 1
        assert abs(G.host_signed_distance(w.obstacles, touched)) < 1e-9
        # brute force: the first dense sample in collision is next to the touched point
        first = dense[np.argmax(sd <= 0.0)]
        assert np.linalg.norm(first - touched) < 2e-3
        # consecutive free points are one step apart along the path
        if len(free) > 1:
            assert np.all(np.linalg.norm(np.diff(free, axis=0), axis=1) <= 0.02 + 1e-12)
    assert n_touch >= 10


def test_traverse_validation():
    obs = G.make_obstacles(centers=[[0.5, 0.5]], radii=[0.1])
    with pytest.raises(ValueError, match="^step:"):
        SC.traverse(obs, np.zeros((2, 2)), 0.0)
    with pytest.raises(ValueError, match="^path:"):
        SC.traverse(obs, np.zeros((2, 3)), 0.1)
    with pytest.raises(ValueError, match="^scenario:"):
        SC.scenario_data("fig2b")


def test_resolvable_raises_discs_and_keeps_the_ends_free():
    sc = SC.fig2_scenarios()[3]  # fig2e: discs 0.12, 0.06, 0.05
    r = SC.resolvable(sc, 0.08)
    np.testing.assert_allclose(np.asarray(r.obstacles.radii), [0.12, 0.08, 0.08])
    np.testing.assert_array_equal(np.asarray(r.obstacles.lo), np.asarray(sc.obstacles.lo))
    # the data recipe follows the new geometry: no free point inside a raised disc
    X, z = SC.scenario_data(r, 0)
    d = G.host_signed_distance(r.obstacles, X)
    assert np.all(d[z == 1.0] > 0)
    with pytest.raises(ValueError, match="min_radius"):
        SC.resolvable(sc, 0.5)  # would cover the start
    with pytest.raises(ValueError, match="min_radius"):
        SC.resolvable(sc, -1.0)
