"""The Sec. 7.3 exploration reproduction (seed 2), reduced: a tiny config through the runner,
checked against the true geometry, brute-force thinning and networkx shortest paths."""

import json

import jax
import networkx as nx
import numpy as np
import pytest

from experiments.framework.config import build_config
from experiments.seed2_exploration import problem as ex
from experiments.seed2_exploration.run import collides, evaluate, target_paths, thin, threshold
from safejax import geometry
from safejax.planning import prm, prm_graph, scenarios, surface
from tests.experiments._run import reduced_run, saved_arrays

TINY = {
    "n_runs": 1,
    "n_iterations": 3,
    "n_vertices": 30,
    "options.n_samples": 300,
    "options.num_candidates": 32,
    "path_candidates": 64,
    "pool_size": 600,
    "bucket": 64,
    "max_data": 256,
}


run = reduced_run("seed2_exploration", TINY)
arrays = saved_arrays()


def _on_polyline(p, path, tol=1e-9):
    a, b = path[:-1], path[1:]
    d = b - a
    t = np.clip(np.sum((p - a) * d, 1) / np.maximum(np.sum(d * d, 1), 1e-300), 0, 1)
    return np.min(np.linalg.norm(a + t[:, None] * d - p, axis=1)) < tol


def test_metrics_and_counts(run, arrays):
    m = json.loads((run.out / "metrics.json").read_text())
    cf, planned = np.asarray(m["collision_free_paths"]), np.asarray(m["planned_paths"])
    assert cf.shape == (1, 3) and np.all((0 <= cf) & (cf <= planned) & (planned <= 36))
    # a path counts when it was planned and misses the true obstacles
    np.testing.assert_array_equal(cf, planned - arrays["target_collides"].sum(-1))
    np.testing.assert_array_equal(planned, np.isfinite(arrays["target_p"]).sum(-1))
    p = arrays["target_p"][np.isfinite(arrays["target_p"])]
    assert np.all((0 <= p) & (p <= 1))
    for name in ("fig_a4a_data", "fig_a4b_roadmap", "fig_a4c_success", "fig_a4d_safety"):
        assert (run.out / f"{name}.png").stat().st_size > 5_000


def test_data_grows_by_the_traversed_paths(run, arrays):
    obs = scenarios.exploration_world().obstacles
    X, z, added = arrays["X"][0], arrays["z"][0], arrays["added"][0]
    n = arrays["n_data"][0]
    assert n[0] == ex.Config().n_start and np.all(np.diff(n) > 0)
    for k in range(len(n)):
        assert n[k] == np.sum((added >= 0) & (added <= k))
    sd = geometry.host_signed_distance(obs, X[added >= 0])
    touched = z[added >= 0] < 0
    assert np.all(np.abs(sd[touched]) < 1e-9)  # touched points lie on obstacle surfaces
    assert np.all(sd[~touched] > 0)  # free observations are free
    for k in range(len(n) - 1):
        path = arrays["moves"][0, k]
        path = path[np.isfinite(path[:, 0])]
        new = X[added == k + 1]
        assert len(new) >= 1 and all(_on_polyline(p, path) for p in new)
        assert np.allclose(path[0], arrays["robot"][0, k])
    # thinning: stored free points of the moves are >= min_separation from earlier data
    sep = ex.Config().min_separation
    for i in np.flatnonzero((added > 0) & (z > 0)):
        earlier = np.flatnonzero((np.arange(len(z)) < i) & (added >= 0))
        assert np.min(np.linalg.norm(X[earlier] - X[i], axis=1)) >= sep - 1e-12


def _collision_free_target_paths(config, world, start, free, touched, seed=0):
    """Steps 1-3 of an iteration (docstring of ``experiments.seed2_exploration``) on given data
    with the robot at ``start``: the GP, the vertex set, the 0.8 roadmap, the 36 target paths
    checked against the true obstacles. Returns the planned paths' padded polylines and masks,
    their collision flags (``collides``) and the number of edges of the 0.8 roadmap."""
    X, z = surface.stack_observations(world.model, free=free, surface=touched)
    post = ex.fit(config, world.model, X, z)
    rng = np.random.default_rng(seed)
    pool = rng.uniform(0.0, 1.0, (config.pool_size, 2))
    pool = pool[ex.predict(post, pool)[0] > 0.0]
    fps = pool[prm.farthest_point_sampling(pool, config.n_vertices - ex.N_TARGETS - 1)]
    V = np.concatenate([start[None], world.targets, fps])
    pairs = prm_graph.knn_pairs(V, config.k_nn)
    segs = np.stack([V[pairs[:, 0]], V[pairs[:, 1]]], 1)
    ids = pairs[:, 0] * len(V) + pairs[:, 1]
    cap = -(-len(pairs) // TINY["bucket"]) * TINY["bucket"]  # the run's edge batch sizes
    ones = np.ones((len(pairs), 2), bool)
    p = evaluate(config, jax.random.PRNGKey(seed), post, segs, ones, ids, 32, cap)
    rm = threshold(V, pairs, p, config.p_min_eval)
    paths = target_paths(rm, config.rho, np.arange(1, ex.N_TARGETS + 1))
    found = np.array([len(q) > 1 for q in paths])
    polys, masks = prm_graph.pad_paths(paths, V, 32)
    hit = collides(world.obstacles, polys[found], masks[found])
    return polys[found], masks[found], hit, len(rm.edges)


def test_success_grows_with_data(x64, arrays):
    """Sec. 7.3's trend: collision-free target paths rise (to 36/36) as the robot collects data.

    The quick run cannot show it: its 3 iterations end with 18 data points and plan no target
    path. So its first iteration (D0: the start circle every run begins with) is extended by
    hand-made nested data sets, evaluated by the same steps with the robot at the run's start:
    D1, D0 plus free points on a 0.07 grid of the true free space (signed distance > 0.03) and
    touched points every 0.05 on the obstacle boundaries, in the left half of the room; D2, D1
    plus the same in the right half. With data only at the start, the posterior far from it is
    the prior (mean 0: P(safe) = 1/2 at every point), so no edge between targets passes
    p_min = 0.8; with the whole free room observed, every pair must connect around the
    furniture."""
    world = scenarios.exploration_world()
    obs = world.obstacles
    start, d0 = arrays["robot"][0, 0], arrays["X"][0][arrays["added"][0] == 0]
    assert len(d0) == ex.Config().n_start and np.all(arrays["z"][0][: len(d0)] > 0)
    cf0 = int(arrays["collision_free"][0, 0])  # the run's iteration 0, on D0
    cfg = build_config(ex.Config, {**TINY, "bucket": 256, "max_data": 256})  # one GP size
    g = np.arange(0.035, 1.0, 0.07)
    grid = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    grid = grid[geometry.host_signed_distance(obs, grid) > 0.03]
    surf = geometry.surface_points(obs, 0.05)
    surf = surf[np.all((surf >= 0) & (surf <= 1), 1)]
    lg, ls = grid[:, 0] < 0.5, surf[:, 0] < 0.5
    data = [
        (np.concatenate([d0, grid[lg]]), surf[ls]),
        (np.concatenate([d0, grid[lg], grid[~lg]]), np.concatenate([surf[ls], surf[~ls]])),
    ]
    assert len(data[-1][0]) + len(data[-1][1]) <= cfg.bucket
    (_, _, hit1, e1), (polys, masks, hit2, e2) = (
        _collision_free_target_paths(cfg, world, start, f, s) for f, s in data
    )
    cf1, cf2 = int(np.sum(~hit1)), int(np.sum(~hit2))
    assert cf0 == 0 < cf1 <= cf2 == 36  # none from the start circle, all with the whole room
    assert e1 < e2  # the 0.8 roadmap grows with the data
    # the host-side collision flags of the 36 planned paths agree with the exact geometry
    exact = jax.vmap(geometry.polyline_collides, in_axes=(None, 0, 0))(obs, polys, masks)
    np.testing.assert_array_equal(np.asarray(exact), hit2)


def test_final_paths_collision_flags_match_geometry(arrays):
    """A pair without a path never counts as colliding; the planned ones (none in the quick run;
    36 in ``test_success_grows_with_data``) are flagged as the exact geometry says."""
    obs = scenarios.exploration_world().obstacles
    flags = arrays["target_collides"][0, -1]
    planned = np.isfinite(arrays["final_paths"][0]).all(axis=(1, 2))
    assert planned.shape == flags.shape == (36,) and not np.any(flags[~planned])
    for b in np.flatnonzero(planned):
        path = arrays["final_paths"][0, b]
        assert bool(geometry.polyline_collides(obs, path)) == flags[b]


def test_collides_hand_cases():
    obs = scenarios.exploration_world().obstacles
    # (0.1, 0.1) -> (0.5, 0.2) passes 0.109 from the disc of radius 0.08 at (0.25, 0.25)
    safe = np.array([[0.1, 0.1], [0.5, 0.2], [0.5, 0.2]])
    # (0.1, 0.45) -> (0.75, 0.45) crosses the table [0.38, 0.62] x [0.4, 0.58]
    hit = np.array([[0.1, 0.45], [0.3, 0.45], [0.75, 0.45]])
    masks = np.array([[True, True, False], [True, True, True]])
    np.testing.assert_array_equal(collides(obs, np.stack([safe, hit]), masks), [False, True])


def test_thin_hand_worked():
    pts = np.array([[0.0, 0.0], [0.01, 0.0], [0.05, 0.0], [0.9, 0.9]])
    kept = thin(pts, np.array([[0.91, 0.9]]), 0.03)
    np.testing.assert_array_equal(kept, [[0.0, 0.0], [0.05, 0.0]])


def test_target_paths_match_networkx():
    rng = np.random.default_rng(3)
    V = rng.uniform(0, 1, (25, 2))
    pairs = prm_graph.knn_pairs(V, 4)
    p = rng.uniform(0.5, 1.0, len(pairs))
    rm = threshold(V, pairs, p, 0.6)
    assert np.all(rm.p > 0.6) and len(rm.edges) == np.sum(p > 0.6)
    G = nx.Graph()
    G.add_nodes_from(range(25))
    for (i, j), d, q in zip(rm.edges, rm.length, rm.p):
        G.add_edge(int(i), int(j), w=d + 10.0 * (1 - q))
    ids = np.arange(1, 10)
    for (a, b), path in zip(ex.PAIRS, target_paths(rm, 10.0, ids)):
        s, t = int(ids[a]), int(ids[b])
        if not nx.has_path(G, s, t):
            assert path == []
            continue
        assert path[0] == s and path[-1] == t
        cost = sum(G[u][v]["w"] for u, v in zip(path[:-1], path[1:]))
        assert cost == pytest.approx(nx.dijkstra_path_length(G, s, t, weight="w"), rel=1e-12)


@pytest.mark.parametrize(
    "bad", [{"n_vertices": 5}, {"options.eps": 0.0}, {"leg_length": -1.0}, {"options.eps": "x"}]
)
def test_config_range_checks(bad):
    key = next(iter(bad))
    with pytest.raises(ValueError, match=f"^{key}:"):
        build_config(ex.Config, bad)
