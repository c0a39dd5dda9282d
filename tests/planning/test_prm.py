"""GP-PRM (seed 2, Algorithms 2 and 3, weighted planner): spec §5 E checks against brute force
and networkx."""

import itertools

import jax
import networkx as nx
import numpy as np
import pytest

from safejax import geometry, gp
from safejax.planning import prm, prm_graph
from safejax.planning.options import EstimatorOptions

OPTS = EstimatorOptions(n_samples=500, num_candidates=32, eps=0.02)


@pytest.fixture(scope="module")
def world():
    """A disc obstacle in the unit square, implicit-surface data (surface 0, free 1)."""
    with jax.enable_x64(True):
        obs = geometry.make_obstacles(centers=[[0.5, 0.5]], radii=[0.2])
        ang = np.linspace(0, 2 * np.pi, 40, endpoint=False)
        surf = 0.5 + 0.2 * np.stack([np.cos(ang), np.sin(ang)], 1)
        rng = np.random.default_rng(0)
        free = rng.uniform(0, 1, (400, 2))
        free = free[np.asarray(geometry.signed_distance(obs, free)) > 0.05][:150]
        X = np.concatenate([surf, free])
        z = np.concatenate([np.zeros(len(surf)), np.ones(len(free))])
        post = gp.condition(gp.kernels.RBF(0.5, 0.08), X, z, 0.1**2)
        pool = rng.uniform(0, 1, (600, 2))
        pool = pool[np.asarray(geometry.signed_distance(obs, pool)) > 0.03]
        rm = prm.build(jax.random.PRNGKey(0), post, pool, n_vertices=40, k_nn=5, options=OPTS)
        yield obs, post, pool, rm


def test_farthest_point_sampling_matches_brute_force(x64):
    pool = np.random.default_rng(1).uniform(0, 1, (300, 2))
    idx = prm.farthest_point_sampling(pool, 25, first=7)
    chosen = [7]
    for _ in range(24):
        d = np.min(np.linalg.norm(pool[:, None] - pool[chosen][None], axis=-1), axis=1)
        chosen.append(int(np.argmax(d)))
    np.testing.assert_array_equal(idx, chosen)


def test_knn_pairs_are_each_unordered_neighbour_pair_once():
    V = np.random.default_rng(2).uniform(0, 1, (30, 2))
    got = {tuple(p) for p in prm_graph.knn_pairs(V, 4)}
    want = set()
    for i in range(30):
        d = np.linalg.norm(V - V[i], axis=1)
        d[i] = np.inf
        want |= {tuple(sorted((i, int(j)))) for j in np.argsort(d)[:4]}
    assert got == want and len(prm_graph.knn_pairs(V, 4)) == len(want)


def test_roadmap_invariants(x64, world):
    obs, post, pool, rm = world
    n = rm.vertices.shape[0]
    assert 2 <= n <= 40 and np.all(rm.p > 0.7)
    assert np.all(rm.edges[:, 0] < rm.edges[:, 1])
    degree = np.bincount(rm.edges.ravel(), minlength=n)
    assert np.all(degree >= 1)  # unconnected vertices removed
    np.testing.assert_allclose(
        rm.length, np.linalg.norm(rm.vertices[rm.edges[:, 0]] - rm.vertices[rm.edges[:, 1]], axis=1)
    )
    # kept edges avoid the disc; segments through it are rejected by the same estimator
    ends = rm.vertices[rm.edges]
    assert not np.asarray(geometry.segment_collides(obs, ends[:, 0], ends[:, 1])).any()
    ang = np.linspace(0, np.pi, 8, endpoint=False)
    u = np.stack([np.cos(ang), np.sin(ang)], 1)
    through = np.stack([0.5 - 0.3 * u, 0.5 + 0.3 * u], axis=1)
    p = np.asarray(prm.evaluate_paths(jax.random.PRNGKey(1), post, through, options=OPTS).prob)
    assert np.all(p < 0.05)


def test_edge_results_do_not_depend_on_batching(x64, world):
    _, post, _, rm = world
    polys = np.stack([rm.vertices[rm.edges[:6, 0]], rm.vertices[rm.edges[:6, 1]]], axis=1)
    ids = np.arange(100, 106)
    a = prm.evaluate_paths(jax.random.PRNGKey(3), post, polys, ids=ids, batch_size=1, options=OPTS)
    b = prm.evaluate_paths(jax.random.PRNGKey(3), post, polys, ids=ids, batch_size=4, options=OPTS)
    c = prm.evaluate_paths(jax.random.PRNGKey(3), post, polys[2:3], ids=ids[2:3], options=OPTS)
    np.testing.assert_array_equal(np.asarray(a.prob), np.asarray(b.prob))
    assert float(c.prob[0]) == float(a.prob[2])


def test_waypoint_planner_is_the_best_simple_candidate(x64, world):
    obs, post, _, rm = world
    start, goal = np.array([0.1, 0.5]), np.array([0.9, 0.5])
    plan = prm.plan_waypoint(jax.random.PRNGKey(4), post, rm, start, goal, options=OPTS)
    again = prm.plan_waypoint(jax.random.PRNGKey(4), post, rm, start, goal, options=OPTS)
    np.testing.assert_array_equal(plan.vertices, again.vertices)  # deterministic
    assert len(set(plan.vertices)) == len(plan.vertices)  # simple
    G = prm_graph.to_networkx(rm)
    s = int(np.argmin(np.linalg.norm(rm.vertices - start, axis=1)))
    g = int(np.argmin(np.linalg.norm(rm.vertices - goal, axis=1)))
    assert plan.vertices[0] == s and plan.vertices[-1] == g
    # brute force: the distinct simple start -> w -> goal shortest paths, in shuffled order
    cands = []
    for w in np.random.default_rng(0).permutation(len(rm.vertices)):
        a = nx.dijkstra_path(G, s, int(w), weight="length")
        b = nx.dijkstra_path(G, int(w), g, weight="length")
        path = a + b[1:]
        if len(set(path)) == len(path) and path not in cands:
            cands.append(path)
    assert plan.candidates == len(cands)
    P = max(map(len, cands))
    polys = np.stack(
        [
            np.concatenate([rm.vertices[c], np.repeat(rm.vertices[c[-1:]], P - len(c), 0)])
            for c in cands
        ]
    )
    masks = np.stack([np.arange(P) < len(c) for c in cands])
    # the planner's own options (OPTS sets its num_candidates), scored outside the planner
    p = np.asarray(prm.evaluate_paths(jax.random.PRNGKey(4), post, polys, masks, options=OPTS).prob)
    assert plan.p == p.max() and list(plan.vertices) == cands[int(np.argmax(p))]
    assert not bool(geometry.polyline_collides(obs, plan.path)) and plan.p > 0.7
    # the scores of every candidate, in the order of waypoint_candidates (the brute force's)
    assert prm_graph.waypoint_candidates(rm, start, goal) == cands
    np.testing.assert_array_equal(plan.scores, p)


def test_weighted_planner_equals_networkx_dijkstra(x64, world):
    _, post, _, rm = world
    rho = 10.0
    G = prm_graph.to_networkx(rm, rho=rho)
    for (i, j), d, p in zip(rm.edges, rm.length, rm.p):
        assert G.edges[int(i), int(j)]["weight"] == pytest.approx(d + rho * (1 - p), rel=1e-12)
    for start, goal in itertools.islice(itertools.permutations(rm.vertices[[0, 5, 11, 17]], 2), 6):
        plan = prm.plan_weighted(
            jax.random.PRNGKey(0), post, rm, start, goal, rho=rho, options=OPTS
        )
        s = int(np.argmin(np.linalg.norm(rm.vertices - start, axis=1)))
        g = int(np.argmin(np.linalg.norm(rm.vertices - goal, axis=1)))
        assert list(plan.vertices) == nx.dijkstra_path(G, s, g, weight="weight")
        assert 0.0 <= plan.p <= 1.0


def test_bad_inputs():
    with pytest.raises(ValueError, match="^n"):
        prm.farthest_point_sampling(np.zeros((3, 2)), 4)
    with pytest.raises(ValueError, match="^k"):
        prm_graph.knn_pairs(np.zeros((3, 2)), 3)


def test_waypoint_early_exit_returns_a_path_above_the_target(x64, world):
    _, post, _, rm = world
    start, goal = np.array([0.1, 0.5]), np.array([0.9, 0.5])
    full = prm.plan_waypoint(jax.random.PRNGKey(4), post, rm, start, goal, options=OPTS)
    early = prm.plan_waypoint(
        jax.random.PRNGKey(4), post, rm, start, goal, p_target=0.5, options=OPTS
    )
    assert early.p >= 0.5 and early.candidates <= full.candidates
    assert len(set(early.vertices)) == len(early.vertices)
