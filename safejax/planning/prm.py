"""GP-PRM (seed 2, Section 6 and A.3): a probabilistic roadmap whose edges are checked against a
GP safety field with the path-safety estimators.

* ``farthest_point_sampling``: Sample(X_free) of Algorithm 2 as in the experiments: each new
  configuration has the maximum distance to those already in V (greedy farthest point, from a
  pool of free configurations).
* ``build``: Algorithm 2. k-nearest-neighbour pairs (each unordered pair once), every edge
  evaluated in one vmapped batch, edges kept when ``p > p_min``, unconnected vertices removed.
* ``plan_waypoint``: Algorithm 3. For every waypoint the shortest path start -> waypoint ->
  goal (two shortest-path trees in total), simple paths only, each scored jointly as one
  polyline; the best is returned.
* ``plan_weighted``: one shortest path under ``w = d + rho (1 - p)``.

Every estimate takes one ``options.EstimatorOptions`` (``options=``); the graph side (the
``Roadmap`` record, neighbour pairs, shortest paths, networkx export) is ``prm_graph``.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from scipy.sparse.csgraph import dijkstra

from safejax import _checks
from safejax import gp as _gp
from safejax.planning import path_safety as _ps
from safejax.planning import paths as _paths
from safejax.planning import screen as _screen
from safejax.planning.options import EstimatorOptions, resolve
from safejax.planning.prm_graph import (
    Roadmap,
    graph,
    knn_pairs,
    nearest_vertex,
    pad_paths,
    tree_path,
    waypoint_candidates,
)

__all__ = [
    "PATH_CANDIDATES",
    "EDGE_CANDIDATES",
    "Plan",
    "farthest_point_sampling",
    "evaluate_paths",
    "build",
    "plan_waypoint",
    "plan_weighted",
]


# Candidates per whole path in the planners (a path across the unit square of ~1.3 gets a
# spacing of ~0.01, an eighth of the Sec. 7.2 length scale 0.08).
PATH_CANDIDATES = 128

# Candidates per roadmap edge (Sec. 7.1/7.2), the default of ``evaluate_paths`` and ``build``.
EDGE_CANDIDATES = 64


# Batches of paths are padded to a power of two from PAD up to 128 rows, then to a multiple of
# 128, so that roadmaps of similar size share their compilations.
PAD = 32


def _padded_size(n: int) -> int:
    if n <= 128:
        return max(PAD, 1 << max(n - 1, 0).bit_length())
    return -(-n // 128) * 128


class Plan(NamedTuple):
    """A planned path.

    Attributes:
      vertices: (k,) int roadmap vertex indices from the start's to the goal's nearest vertex
        (empty when no path exists).
      path: (k, d) the corresponding configurations.
      p: joint safety probability of the whole path (0.0 when none).
      candidates: number of distinct simple candidate paths that were scored (fewer than all
        with an early exit).
      scores: (candidates,) joint safety of each scored candidate, in the order of
        ``waypoint_candidates`` (``plan_waypoint``; None from ``plan_weighted``).
    """

    vertices: np.ndarray
    path: np.ndarray
    p: float
    candidates: int
    scores: np.ndarray | None = None


# ----------------------------------------------------------------------------------------------
# Algorithm 2


@functools.partial(jax.jit, static_argnames=("n",))
def _fps(pool, n: int, first):
    d = jnp.linalg.norm(pool - pool[first], axis=-1)

    def body(i, c):
        idx, d = c
        j = jnp.argmax(d)
        return idx.at[i].set(j.astype(jnp.int32)), jnp.minimum(
            d, jnp.linalg.norm(pool - pool[j], axis=-1)
        )

    idx = jnp.zeros((n,), jnp.int32).at[0].set(first)
    return jax.lax.fori_loop(1, n, body, (idx, d))[0]


def farthest_point_sampling(pool, n: int, first: int = 0) -> np.ndarray:
    """Greedy farthest-point selection of ``n`` configurations from a pool of free ones.

    Vertex ``i`` maximises its minimum distance to vertices ``0..i-1`` (ties: lowest index).

    Args:
      pool: (P, d) free configurations.
      n: number of vertices, 1 <= n <= P.
      first: pool index of the first vertex.

    Returns:
      (n,) int pool indices.
    """
    pool = _checks.as_array("pool", pool, ndim=2)
    n = _checks.count("n", n)
    if n > pool.shape[0]:
        raise ValueError(f"n: expected at most the pool size {pool.shape[0]}, got {n}")
    if not 0 <= int(first) < pool.shape[0]:
        raise ValueError(f"first: expected an index into the pool, got {first}")
    return np.asarray(_fps(pool, n, int(first)))


@functools.partial(jax.jit, static_argnames=("eps", "spacing", "gamma", "options", "batch_size"))
def _evaluate(key, post, polylines, masks, ids, *, eps, spacing, gamma, options, batch_size):
    # eps, spacing and gamma are Python numbers here (static), ``options`` the static part
    gamma = _ps.gaussian_tail_factor(eps) if gamma is None else gamma
    positions = functools.partial(_ps.positions, options=options)
    s, valid, fits = jax.vmap(positions, in_axes=(0, 0, None))(polylines, masks, spacing)
    pts = jax.vmap(_paths.points_at)(polylines, jnp.where(valid, s, 0.0), masks)
    mean, cov = _gp.exact.predict_blocks(post, pts)  # one triangular solve for all paths

    def one(args):
        i, *rest = args
        return _ps.estimate(jax.random.fold_in(key, i), *rest, eps, gamma, options)

    return jax.lax.map(one, (ids, s, valid, fits, mean, cov), batch_size=batch_size)


def evaluate_paths(
    key,
    post,
    polylines,
    masks=None,
    ids=None,
    *,
    options: EstimatorOptions = EstimatorOptions(),
    batch_size=None,
):
    """Safety of many padded polylines in one batched call (``lax.map`` over vmapped blocks).

    Args:
      key: PRNG key; path b uses ``fold_in(key, ids[b])``, so results do not depend on how the
        paths are batched.
      post: ``gp.Posterior`` of the safety field.
      polylines: (B, P, d); masks: optional (B, P) bool; ids: optional (B,) int (default 0..B-1).
      options: ``options.EstimatorOptions`` (defaults of Sec. 7.1/7.2: adaptive, eps 0.01,
        N 3000, ``EDGE_CANDIDATES`` candidates where ``num_candidates`` is None; ``eps``,
        ``spacing`` and ``gamma`` concrete numbers). With ``method="until_indefinite"`` the
        Table A.1 baseline ``path_safety.until_indefinite`` (``n_samples``, ``max_level``)
        runs instead; ``s`` then holds the final spacing. ``screen=True`` (adaptive only):
        paths certified by ``screen.screen`` (their marginals, bounded cheaply, already prove
        Eq. 5) skip the full posterior; the others run the full Algorithm 1. Bad options are
        refused at once (``ValueError`` naming the field), before anything is compiled.
      batch_size: paths vmapped together; default: none on CPU (a sequential map, where each
        path's loop stops on its own and the marginal certificate of ``adaptive_orthant`` skips
        the loop for real), 32 on accelerators.

    Returns:
      ``path_safety.PathSafety`` with a leading (B,) axis.
    """
    options = resolve(options, num_candidates=EDGE_CANDIDATES)
    _ps.input_dim(post)
    polylines = _checks.as_array("polylines", polylines, ndim=3)
    B = polylines.shape[0]
    masks = jnp.ones(polylines.shape[:2], bool) if masks is None else jnp.asarray(masks, bool)
    ids = jnp.arange(B) if ids is None else jnp.asarray(ids)
    if batch_size is None and jax.default_backend() != "cpu":
        batch_size = 32
    if options.method == "until_indefinite":
        return _until_indefinite(key, post, polylines, masks, ids, options)
    screen_paths = options.screen and options.method == "adaptive"
    run = functools.partial(
        _evaluate_padded,
        key,
        post,
        eps=float(options.eps),
        spacing=options.spacing,
        gamma=options.gamma,
        options=options.static(),
        batch_size=batch_size,
    )
    if not screen_paths:
        return run(polylines, masks, ids)
    certified, short = _screened(key, post, polylines, masks, ids, options)
    todo = np.flatnonzero(~certified)
    if todo.size == 0:
        return short
    full = run(polylines[todo], masks[todo], ids[todo])
    return jax.tree.map(lambda a, b: a.at[todo].set(b.astype(a.dtype)), short, full)


def _pad_batch(x, extra):
    """Repeat the last row ``extra`` times (batches padded by ``_padded_size``)."""
    return jnp.concatenate([x, jnp.repeat(x[-1:], extra, axis=0)])


def _evaluate_padded(key, post, polylines, masks, ids, **static):
    # pad the batch (``_padded_size``) so that roadmaps of similar size share one compilation
    B = polylines.shape[0]
    pad = functools.partial(_pad_batch, extra=_padded_size(B) - B)
    out = _evaluate(key, post, pad(polylines), pad(masks), pad(ids), **static)
    return jax.tree.map(lambda x: x[:B], out)


def _screened(key, post, polylines, masks, ids, options):
    """``screen.screen`` on every path; certified results in the ``PathSafety`` layout."""
    K, cap = options.num_candidates, options.max_points
    B = polylines.shape[0]
    pad = functools.partial(_pad_batch, extra=_padded_size(B) - B)  # as _evaluate_padded
    s, pts = jax.vmap(lambda p, m: _paths.uniform(p, K, m))(pad(polylines), pad(masks))
    certified, res = _screen.screen(key, post, pts, pad(ids), options)
    certified, s = certified[:B], s[:B]
    res = jax.tree.map(lambda x: x[:B], res)
    s_used = jnp.full((B, cap), jnp.nan, s.dtype).at[:, 0].set(s[:, 0]).at[:, 1].set(s[:, -1])
    nugget = jnp.full_like(res.prob, _ps.SAMPLING_JITTER)  # the screen's sequential nugget
    out = _ps.PathSafety(
        res.prob, res.stderr, res.n_points, s_used, res.residual, res.converged, nugget
    )
    return np.asarray(certified), out


def _until_indefinite(key, post, polylines, masks, ids, options):
    """The Table A.1 equidistant baseline in the ``PathSafety`` layout (s holds the spacing)."""
    keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(ids)
    out = _ps.until_indefinite(
        keys,
        post,
        polylines,
        masks,
        n_samples=options.n_samples,
        max_level=options.max_level,
        keys_per_path=True,
    )
    length = np.asarray(jax.vmap(_paths.length)(polylines, masks))
    spacing = length / np.maximum(out["n_points"] - 1, 1)
    return _ps.PathSafety(
        jnp.asarray(out["prob"]),
        jnp.asarray(out["stderr"]),
        jnp.asarray(out["n_points"]),
        jnp.asarray(spacing)[:, None],
        jnp.full(len(length), jnp.nan),
        jnp.asarray(out["levels"] > 0),
        jnp.zeros(len(length)),  # no jitter: an indefinite covariance stops the refinement
    )


def build(
    key,
    post,
    pool,
    *,
    n_vertices=100,
    k_nn=5,
    p_min=0.7,
    first=0,
    options: EstimatorOptions = EstimatorOptions(),
    batch_size=None,
) -> Roadmap:
    """Second source, Alg. 2: GP-PRM construction.

    Args:
      key: PRNG key (edge (i, j) of the sampled vertices uses ``fold_in(key, i * n + j)``).
      post: ``gp.Posterior`` of the safety field.
      pool: (P, d) free configurations to sample vertices from (X_free; e.g. points where the
        posterior mean is positive, choices B6).
      n_vertices: n_V; k_nn: neighbours per vertex; p_min: edge threshold (edge kept if p > p_min).
      first: pool index of the first vertex.
      options, batch_size: as in ``evaluate_paths`` (defaults: adaptive, eps 0.01, N 3000,
        ``EDGE_CANDIDATES`` per edge); bad options are refused at once (``ValueError`` naming
        the field), before any compilation.

    Returns:
      ``prm_graph.Roadmap`` (vertices re-indexed after removing unconnected ones).
    """
    options = resolve(options, num_candidates=EDGE_CANDIDATES)
    p_min = float(_checks.in_range("p_min", p_min, 0.0, 1.0))
    pool, d = _checks.as_array("pool", pool, ndim=2), _ps.input_dim(post)
    if pool.shape[1] != d:
        raise ValueError(
            f"pool: expected (P, {d}) configurations to match the GP, got {pool.shape}"
        )
    if _checks.count("n_vertices", n_vertices) > pool.shape[0]:
        raise ValueError(
            f"n_vertices: expected at most {pool.shape[0]} (the pool), got {n_vertices}"
        )
    idx = farthest_point_sampling(pool, n_vertices, first)
    V = np.asarray(pool, np.float64)[idx]
    pairs = knn_pairs(V, k_nn)
    n = V.shape[0]
    segs = np.stack([V[pairs[:, 0]], V[pairs[:, 1]]], axis=1)
    ids = pairs[:, 0] * n + pairs[:, 1]
    res = evaluate_paths(key, post, segs, ids=ids, options=options, batch_size=batch_size)
    p, n_points = np.asarray(res.prob), np.asarray(res.n_points)
    keep = p > p_min
    kept = pairs[keep]
    used = np.unique(kept)
    remap = -np.ones(n, np.int64)
    remap[used] = np.arange(used.size)
    edges = remap[kept]
    length = np.linalg.norm(V[kept[:, 0]] - V[kept[:, 1]], axis=1)
    evaluated = {"pairs": pairs, "p": p, "n_points": n_points}
    return Roadmap(V[used], edges, p[keep], length, n_points[keep], evaluated)


# ----------------------------------------------------------------------------------------------
# planning


def plan_waypoint(
    key,
    post,
    roadmap: Roadmap,
    start,
    goal,
    *,
    shuffle_seed=0,
    p_target=None,
    options: EstimatorOptions = EstimatorOptions(),
    batch_size=None,
) -> Plan:
    """Second source, Alg. 3: waypoint planning; every waypoint's simple path scored jointly.

    For each waypoint ``x_w`` (in a shuffled order) the candidate is ShortestPath(x'_s, x_w)
    followed by ShortestPath(x_w, x'_g) (Euclidean edge lengths), kept when no vertex repeats.
    Distinct candidates are evaluated as whole polylines in one batch (candidate b uses
    ``fold_in(key, b)`` in shuffled order); the first best in shuffled order is returned.

    Args:
      key: PRNG key; post: ``gp.Posterior``; roadmap: from ``build``.
      start, goal: (d,) configurations; x'_s / x'_g are their nearest roadmap vertices.
      shuffle_seed: seed of Shuffle(V).
      p_target: optional early exit (A.3): candidates are scored in blocks of ``PAD`` in
        shuffled order and the first one with ``p >= p_target`` is returned; default (as in the
        experiments) every candidate is scored.
      options, batch_size: as in ``evaluate_paths``; for whole paths ``num_candidates`` is
        the candidate grid of every candidate path (default ``PATH_CANDIDATES``).

    Returns:
      ``Plan``.
    """
    options = resolve(options, num_candidates=PATH_CANDIDATES)
    cands = waypoint_candidates(roadmap, start, goal, shuffle_seed=shuffle_seed)
    if not cands:
        return Plan(np.zeros(0, np.int64), np.zeros((0, roadmap.vertices.shape[1])), 0.0, 0)
    if len(cands[0]) == 1:  # start and goal share their nearest vertex
        v = np.asarray(cands[0])
        return Plan(v, roadmap.vertices[v], 1.0, 1)
    polys, masks = pad_paths(cands, roadmap.vertices)
    step = len(cands) if p_target is None else PAD
    p = np.zeros(0)
    for lo in range(0, len(cands), step):
        ids = np.arange(lo, min(lo + step, len(cands)))
        paths_b = (polys[ids], masks[ids], ids)
        res = evaluate_paths(key, post, *paths_b, options=options, batch_size=batch_size)
        p = np.concatenate([p, np.asarray(res.prob)])
        if p_target is not None and np.any(p >= p_target):
            first = int(np.flatnonzero(p >= p_target)[0])
            v = np.asarray(cands[first])
            return Plan(v, roadmap.vertices[v], float(p[first]), len(p), p)
    best = int(np.argmax(p))
    v = np.asarray(cands[best])
    return Plan(v, roadmap.vertices[v], float(p[best]), len(p), p)


def plan_weighted(
    key,
    post,
    roadmap: Roadmap,
    start,
    goal,
    *,
    rho=10.0,
    options: EstimatorOptions = EstimatorOptions(),
) -> Plan:
    """Weighted planner of A.3: one shortest path under ``w = d + rho (1 - p)`` (Sec. 7.3: rho 10).

    The returned path is scored jointly like a waypoint candidate (``key``, ``options`` as in
    ``plan_waypoint``) so that both planners report comparable probabilities.
    """
    options = resolve(options, num_candidates=PATH_CANDIDATES)
    s, g = nearest_vertex(roadmap, start), nearest_vertex(roadmap, goal)
    G = graph(roadmap, rho)
    _, pred = dijkstra(G, directed=False, indices=s, return_predecessors=True)
    path = tree_path(pred, s, g)
    if not path:
        return Plan(np.zeros(0, np.int64), np.zeros((0, roadmap.vertices.shape[1])), 0.0, 0)
    v = np.asarray(path)
    if len(path) == 1:
        return Plan(v, roadmap.vertices[v], 1.0, 1)
    res = evaluate_paths(key, post, roadmap.vertices[v][None], options=options, batch_size=1)
    return Plan(v, roadmap.vertices[v], float(res.prob[0]), 1)
