"""simulate of ``seed2_exploration`` (seed 2, Sec. 7.3, A.4.2): one exploration run per chunk, and
its host-side pieces (roadmap thresholds, target paths, collision checks, exploration goal)."""

from __future__ import annotations

import time

import jax
import numpy as np
from scipy.sparse.csgraph import dijkstra

from experiments.seed2_exploration.problem import (
    BACKOFF,
    LEG_PROBES,
    N_TARGETS,
    PAIRS,
    Config,
    _round_up,
    fit,
    predict,
)
from safejax import geometry
from safejax.planning import prm, prm_graph, scenarios, surface

# ----------------------------------------------------------------------------------------------
# pieces (host-side, numpy in / numpy out)


def thin(points, existing, min_separation: float) -> np.ndarray:
    """Greedy thinning: keep a point (in order) if it is >= ``min_separation`` from every point
    of ``existing`` and every point kept before it. (k, 2), (n, 2) -> (k', 2)."""
    kept = []
    ref = np.asarray(existing, float).reshape(-1, 2)
    for p in np.asarray(points, float).reshape(-1, 2):
        others = np.concatenate([ref, np.asarray(kept).reshape(-1, 2)])
        if others.size == 0 or np.min(np.linalg.norm(others - p, axis=1)) >= min_separation:
            kept.append(p)
    return np.asarray(kept).reshape(-1, 2)


def evaluate(config: Config, key, post, polylines, masks, ids, num_candidates, cap):
    """``prm.evaluate_paths`` with the batch padded to ``cap`` rows (fixed shapes); (B,) p."""
    B = len(polylines)
    polys = np.concatenate([polylines, np.repeat(polylines[:1], cap - B, 0)])
    mk = np.concatenate([masks, np.repeat(masks[:1], cap - B, 0)])
    idp = np.concatenate([ids, ids.max() + 1 + np.arange(cap - B)])
    res = prm.evaluate_paths(
        key,
        post,
        polys,
        mk,
        idp,
        options=config.options._replace(num_candidates=num_candidates),
    )
    return np.asarray(res.prob)[:B]


def threshold(vertices, pairs, p, p_min: float) -> prm_graph.Roadmap:
    """Roadmap of the pairs with ``p > p_min``, keeping vertex indices (unconnected vertices stay,
    with no edges, so that the robot is vertex 0 and target t is vertex t + 1)."""
    keep = p > p_min
    e = pairs[keep]
    length = np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1)
    evaluated = {"pairs": pairs, "p": p, "n_points": np.zeros(len(p), int)}
    return prm_graph.Roadmap(vertices, e, p[keep], length, np.zeros(len(e), int), evaluated)


def target_paths(roadmap: prm_graph.Roadmap, rho: float, target_ids) -> list[list[int]]:
    """Weighted-planner vertex paths for every target pair of ``PAIRS`` (one Dijkstra per target,
    the trees serve all pairs); ``[]`` where no path exists."""
    _, pred = dijkstra(
        prm_graph.graph(roadmap, rho), directed=False, indices=target_ids, return_predecessors=True
    )
    return [prm_graph.tree_path(pred[i], target_ids[i], target_ids[j]) for i, j in PAIRS]


def collides(obs, polylines, masks) -> np.ndarray:
    """(B,) bool: padded polylines (B, P, 2) meet a true obstacle (exact, host-side)."""
    a, b = polylines[:, :-1], polylines[:, 1:]
    seg = masks[:, :-1] & masks[:, 1:]
    hit = np.isfinite(geometry.host_first_contact(obs, a, b)) & seg
    single = masks.sum(1) == 1
    point = geometry.host_signed_distance(obs, polylines[:, 0]) <= 0
    return np.where(single, point, hit.any(1))


def exploration_goal(config: Config, post, roadmap: prm_graph.Roadmap):
    """Goal of the next move: ``(vertex path robot -> v, probe q (2,))`` (module docstring)."""
    g = prm_graph.graph(roadmap, config.rho)
    cost, pred = dijkstra(g, directed=False, indices=0, return_predecessors=True)
    reach = np.flatnonzero(np.isfinite(cost))
    ang = 2 * np.pi * np.arange(config.n_directions) / config.n_directions
    dirs = np.stack([np.cos(ang), np.sin(ang)], 1)
    q = roadmap.vertices[reach][:, None] + config.leg_length * dirs[None]
    q = np.clip(q, 0.01, 0.99).reshape(-1, 2)
    frac = (np.arange(LEG_PROBES) + 1.0) / LEG_PROBES
    v0 = np.repeat(roadmap.vertices[reach], config.n_directions, axis=0)
    legs = v0[:, None] + frac[None, :, None] * (q - v0)[:, None]
    var = predict(post, legs.reshape(-1, 2))[1].reshape(len(q), LEG_PROBES).mean(1)
    vcost = np.repeat(cost[reach], config.n_directions)
    tie = var >= var.max() - 0.01 * var.max()
    best = np.flatnonzero(tie)[np.argmin(vcost[tie])]
    v = int(reach[best // config.n_directions])
    return prm_graph.tree_path(pred, 0, v), q[best]


# ----------------------------------------------------------------------------------------------
# one run


def simulate(config: Config, key, chunk, traced):
    """One exploration run (chunk); host-side loop over iterations."""
    del chunk, traced
    rng = surface.as_rng(key)
    world = scenarios.exploration_world(int(rng.integers(2**31)))
    model, obs, T, I = world.model, world.obstacles, config.n_iterations, config.n_vertices
    ang = 2 * np.pi * np.arange(config.n_start) / config.n_start
    free = world.start + config.start_radius * np.stack([np.cos(ang), np.sin(ang)], 1)
    X, z = surface.stack_observations(model, free=free)
    added = np.zeros(len(X), int)
    robot = world.start.copy()
    out = {
        "collision_free": np.zeros(T, np.int32),
        "planned": np.zeros(T, np.int32),
        "target_p": np.full((T, len(PAIRS)), np.nan),
        "target_collides": np.zeros((T, len(PAIRS)), bool),
        "n_data": np.zeros(T, np.int32),
        "n_touched": np.zeros(T, np.int32),
        "n_edges": np.zeros((T, 2), np.int32),
        "robot": np.zeros((T, 2)),
        "goal": np.full((T, 2), np.nan),
        "move": np.full((T, I + 1, 2), np.nan),
        "seconds": np.zeros(T),
    }
    for k in range(T):
        t0 = time.perf_counter()
        kk = jax.random.fold_in(key, k)
        post = fit(config, model, X, z)
        pool = rng.uniform(0.0, 1.0, (config.pool_size, 2))
        pool = pool[predict(post, pool)[0] > 0.0]
        n_fps = min(I - N_TARGETS - 1, len(pool))
        fps = pool[prm.farthest_point_sampling(pool, n_fps)] if n_fps else np.zeros((0, 2))
        V = np.concatenate([robot[None], world.targets, fps])
        pairs = prm_graph.knn_pairs(V, min(config.k_nn, len(V) - 1))
        segs = np.stack([V[pairs[:, 0]], V[pairs[:, 1]]], 1)
        p = evaluate(
            config,
            jax.random.fold_in(kk, 0),
            post,
            segs,
            np.ones((len(pairs), 2), bool),
            pairs[:, 0] * len(V) + pairs[:, 1],
            config.options.num_candidates,
            _round_up(len(pairs), config.bucket),
        )
        explore = threshold(V, pairs, p, config.p_min_explore)
        rm = threshold(V, pairs, p, config.p_min_eval)

        paths = target_paths(rm, config.rho, np.arange(1, N_TARGETS + 1))
        found = np.array([len(q) > 1 for q in paths])
        if found.any():
            width = _round_up(max(len(q) for q in paths), 8)
            polys, masks = prm_graph.pad_paths(paths, V, width)
            ids = np.arange(len(PAIRS))
            pp = evaluate(
                config,
                jax.random.fold_in(kk, 1),
                post,
                polys[found],
                masks[found],
                ids[found],
                config.path_candidates,
                len(PAIRS),
            )
            out["target_p"][k, found] = pp
            out["target_collides"][k] = collides(obs, polys, masks) & found
        out["planned"][k] = found.sum()
        out["collision_free"][k] = (found & ~out["target_collides"][k]).sum()
        out["n_data"][k], out["n_touched"][k] = len(X), np.sum(z == model.surface_target)
        out["n_edges"][k] = len(explore.edges), len(rm.edges)
        out["robot"][k] = robot
        if k == T - 1:
            final = (rm, paths)
        else:
            vpath, goal = exploration_goal(config, post, explore)
            move = np.concatenate([V[vpath], goal[None]])
            free, touched = scenarios.traverse(obs, move, config.sensor_step)
            new = thin(free, X, config.min_separation)
            new = new[: max(0, config.max_data - len(X) - 1)]
            touch = np.zeros((0, 2)) if touched is None else touched[None]
            Xn, zn = surface.stack_observations(model, free=new, surface=touch)
            X, z = np.concatenate([X, Xn]), np.concatenate([z, zn])
            added = np.concatenate([added, np.full(len(Xn), k + 1)])
            if len(free):  # after a contact, back off BACKOFF sensor steps
                robot = free[-1] if touched is None else free[max(0, len(free) - 1 - BACKOFF)]
            out["goal"][k] = goal
            out["move"][k, : min(len(move), I + 1)] = move[: I + 1]
        out["seconds"][k] = time.perf_counter() - t0

    rm, paths = final
    D = config.max_data
    out["X"] = np.full((D, 2), np.nan)
    out["X"][: len(X)] = X
    out["z"] = np.full(D, np.nan)
    out["z"][: len(z)] = z
    out["added"] = np.full(D, -1, np.int32)
    out["added"][: len(added)] = added
    out["targets"] = world.targets
    out["start"] = world.start
    E = I * config.k_nn
    out["roadmap_vertices"] = np.full((I, 2), np.nan)
    out["roadmap_vertices"][: len(rm.vertices)] = rm.vertices
    out["roadmap_edges"] = np.full((E, 2), -1, np.int32)
    out["roadmap_edges"][: len(rm.edges)] = rm.edges
    out["final_paths"] = prm_graph.pad_paths(paths, rm.vertices, I)[0]
    out["final_paths"][[len(q) < 2 for q in paths]] = np.nan
    return out
