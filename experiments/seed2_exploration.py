"""Reproduction of seed 2, Sec. 7.3 and A.4.2 (Figs. A.4-A.12): a vacuum-cleaning robot explores a
room with a contact sensor, learns a GP implicit surface and plans the 36 target-pair paths.

World: ``scenarios.exploration_world`` (our furniture and targets; the paper's geometry is not
published). One run per chunk (10 in the paper, different seeds), ``n_iterations`` iterations (51).
Iteration k, with the data D_k of the first k moves:

1. GP (``surface.EXPLORATION``: l = 0.07, noise std 0.05, z = 0.3 free / -0.2 touched) on D_k;
   D_0 is ``n_start`` free points on a circle of radius ``start_radius`` around the start.
2. One vertex set: the robot, the 9 targets and farthest-point samples of a pool (``pool_size``
   uniform points of the room with posterior mean > 0, i.e. P(g > 0) > 0.5). Every kNN pair is
   evaluated once (Algorithm 1, N = 1000, eps = 0.02); the exploration roadmap keeps p > 0.7, the
   evaluation roadmap p > 0.8 (same vertices and edge probabilities, two thresholds).
3. Evaluation: weighted-planner paths (w = d + rho (1 - p), rho = 10, one Dijkstra tree per
   target) between the 36 target pairs on the 0.8 roadmap, scored jointly in one batched call,
   checked against the TRUE obstacles; the metric counts paths that exist and are collision-free.
4. Exploration (not after the last iteration): probes ``q = v + leg_length (cos a, sin a)`` for
   every vertex v reachable from the robot on the 0.7 roadmap and ``n_directions`` angles; the
   goal is the probe of largest posterior variance (the most unexplored place next to the safe
   region; probes within 1 % of the best variance tie and the one of least weighted roadmap cost
   wins). The robot follows the weighted path to v and then the straight leg to q with
   ``scenarios.traverse`` (free points every ``sensor_step``, a touched point at the first
   contact), stops at its last free point (after a contact: ``BACKOFF`` free points back), and
   the free points at least ``min_separation`` away from all stored data are added (touched
   points always).

All random draws derive from the chunk key; the GP data live in a fixed-capacity masked buffer
(sizes rounded up to ``bucket`` to bound recompilation). Host-side (numpy / scipy) between the
jitted pieces, hence ``JIT_SIMULATE = False``; ``--seeds`` is not supported.
"""

from __future__ import annotations

import dataclasses
import math
import time

import jax
import jax.numpy as jnp
import numpy as np
from scipy.sparse.csgraph import dijkstra

from experiments import seed2_exploration_report
from experiments.config import check_at_least
from safejax import geometry, gp
from safejax.planning import prm, scenarios, surface

DESCRIPTION = "Seed 2 Sec. 7.3 / A.4.2: GP-PRM exploration robot, 36 target paths, Figs. A.4-A.12"
TRACED = ()
JIT_SIMULATE = False

N_TARGETS = 9
# sensor steps the robot backs off after a contact
BACKOFF = 2
# points per exploratory leg at which the posterior variance is averaged (the goal score)
LEG_PROBES = 8
PAIRS = np.array([(i, j) for i in range(N_TARGETS) for j in range(i + 1, N_TARGETS)])


@dataclasses.dataclass(frozen=True)
class Config:
    """Configuration of the Sec. 7.3 exploration study (defaults = paper scale, A.4.1).

    Attributes:
      n_runs: runs (chunks; paper 10). n_iterations: iterations per run (paper 51).
      n_vertices: |V| of both roadmaps (paper 230; robot and targets included).
      k_nn: neighbours per vertex (paper 5). rho: weighted-planner factor (paper 10).
      p_min_explore / p_min_eval: edge thresholds of the two roadmaps (paper 0.7 / 0.8).
      eps, n_samples: Algorithm 1 tolerance and MC samples (paper 0.02, 1000).
      num_candidates: candidate grid per edge; path_candidates: per whole target path.
      max_points: capacity of Algorithm 1's discretization.
      pool_size: uniform room samples per iteration (kept where the posterior mean is > 0).
      n_start, start_radius: initial free observations around the start.
      sensor_step: arc-length step of the free observations along a move.
      min_separation: a free observation is stored only this far from all stored data.
      leg_length, n_directions: the exploratory leg beyond the roadmap (see module docstring).
      max_data: capacity of the GP data buffer; bucket: sizes are rounded up to multiples of it.
      x64: run in float64.
    """

    n_runs: int = 10
    n_iterations: int = 51
    n_vertices: int = 230
    k_nn: int = 5
    rho: float = 10.0
    p_min_explore: float = 0.7
    p_min_eval: float = 0.8
    eps: float = 0.02
    n_samples: int = 1000
    num_candidates: int = 64
    path_candidates: int = 128
    max_points: int = 64
    pool_size: int = 4000
    n_start: int = 8
    start_radius: float = 0.04
    sensor_step: float = 0.03
    min_separation: float = 0.03
    leg_length: float = 0.4
    n_directions: int = 16
    max_data: int = 1536
    bucket: int = 128
    x64: bool = True

    def __post_init__(self):
        check_at_least(
            self, ("n_runs", "n_iterations", "n_samples", "n_start", "n_directions", "bucket")
        )
        if self.n_vertices < N_TARGETS + 3:
            raise ValueError(f"n_vertices: expected >= {N_TARGETS + 3}, got {self.n_vertices}")
        if not 1 <= self.k_nn < self.n_vertices:
            raise ValueError(f"k_nn: expected 1..n_vertices - 1, got {self.k_nn}")
        for name in ("p_min_explore", "p_min_eval", "eps"):
            if not 0.0 < getattr(self, name) < 1.0:
                raise ValueError(f"{name}: expected a value in (0, 1), got {getattr(self, name)}")
        for name in ("start_radius", "sensor_step", "leg_length"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected a value > 0, got {getattr(self, name)}")
        for name in ("rho", "min_separation"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: expected a value >= 0, got {getattr(self, name)}")
        for name in ("num_candidates", "path_candidates", "max_points", "pool_size"):
            if getattr(self, name) < 2:
                raise ValueError(f"{name}: expected an integer >= 2, got {getattr(self, name)}")
        if self.max_data < self.n_start + 1:
            raise ValueError(f"max_data: expected > n_start, got {self.max_data}")


def num_chunks(config: Config) -> int:
    return config.n_runs


# ----------------------------------------------------------------------------------------------
# pieces (host-side, numpy in / numpy out)


def _round_up(n: int, b: int) -> int:
    return max(b, b * math.ceil(n / b))


def fit(config: Config, model, X, z):
    """GP on the first rows of a buffer padded to a multiple of ``bucket`` (masked rows)."""
    n = len(X)
    cap = _round_up(n, config.bucket)
    Xp = np.zeros((cap, 2))
    zp = np.zeros(cap)
    Xp[:n], zp[:n] = X, z
    mask = np.arange(cap) < n
    return gp.condition(model.kernel(), Xp, zp, model.noise_variance, mask=mask)


def predict(post, P):
    """Posterior mean and variance at (m, 2) points as numpy."""
    mu, var = gp.predict(post, jnp.asarray(P, post.X.dtype))
    return np.asarray(mu), np.asarray(var)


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
        eps=config.eps,
        n_samples=config.n_samples,
        num_candidates=num_candidates,
        max_points=config.max_points,
    )
    return np.asarray(res.prob)[:B]


def threshold(vertices, pairs, p, p_min: float) -> prm.Roadmap:
    """Roadmap of the pairs with ``p > p_min``, keeping vertex indices (unconnected vertices stay,
    with no edges, so that the robot is vertex 0 and target t is vertex t + 1)."""
    keep = p > p_min
    e = pairs[keep]
    length = np.linalg.norm(vertices[e[:, 0]] - vertices[e[:, 1]], axis=1)
    evaluated = {"pairs": pairs, "p": p, "n_points": np.zeros(len(p), int)}
    return prm.Roadmap(vertices, e, p[keep], length, np.zeros(len(e), int), evaluated)


def target_paths(roadmap: prm.Roadmap, rho: float, target_ids) -> list[list[int]]:
    """Weighted-planner vertex paths for every target pair of ``PAIRS`` (one Dijkstra per target,
    the trees serve all pairs); ``[]`` where no path exists."""
    _, pred = dijkstra(
        prm.graph(roadmap, rho), directed=False, indices=target_ids, return_predecessors=True
    )
    return [prm.tree_path(pred[i], target_ids[i], target_ids[j]) for i, j in PAIRS]


def collides(obs, polylines, masks) -> np.ndarray:
    """(B,) bool: padded polylines (B, P, 2) meet a true obstacle (exact, host-side)."""
    a, b = polylines[:, :-1], polylines[:, 1:]
    seg = masks[:, :-1] & masks[:, 1:]
    hit = np.isfinite(geometry.host_first_contact(obs, a, b)) & seg
    single = masks.sum(1) == 1
    point = geometry.host_signed_distance(obs, polylines[:, 0]) <= 0
    return np.where(single, point, hit.any(1))


def exploration_goal(config: Config, post, roadmap: prm.Roadmap):
    """Goal of the next move: ``(vertex path robot -> v, probe q (2,))`` (module docstring)."""
    g = prm.graph(roadmap, config.rho)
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
    return prm.tree_path(pred, 0, v), q[best]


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
        pairs = prm.knn_pairs(V, min(config.k_nn, len(V) - 1))
        segs = np.stack([V[pairs[:, 0]], V[pairs[:, 1]]], 1)
        p = evaluate(
            config,
            jax.random.fold_in(kk, 0),
            post,
            segs,
            np.ones((len(pairs), 2), bool),
            pairs[:, 0] * len(V) + pairs[:, 1],
            config.num_candidates,
            _round_up(len(pairs), config.bucket),
        )
        explore = threshold(V, pairs, p, config.p_min_explore)
        rm = threshold(V, pairs, p, config.p_min_eval)

        paths = target_paths(rm, config.rho, np.arange(1, N_TARGETS + 1))
        found = np.array([len(q) > 1 for q in paths])
        if found.any():
            width = _round_up(max(len(q) for q in paths), 8)
            polys, masks = prm.pad_paths(paths, V, width)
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
    out["final_paths"] = prm.pad_paths(paths, rm.vertices, I)[0]
    out["final_paths"][[len(q) < 2 for q in paths]] = np.nan
    return out


def summarize(config: Config, outputs, extras):
    return seed2_exploration_report.summarize(config, outputs, extras)
