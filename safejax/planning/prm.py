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

Graph search is ``scipy.sparse.csgraph.dijkstra``; ``to_networkx`` exports the roadmap.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from safejax import _checks
from safejax import gp as _gp
from safejax.planning import path_safety as _ps
from safejax.planning import paths as _paths
from safejax.planning import screen as _screen

__all__ = [
    "Roadmap",
    "Plan",
    "farthest_point_sampling",
    "knn_pairs",
    "evaluate_paths",
    "build",
    "plan_waypoint",
    "waypoint_candidates",
    "plan_weighted",
    "edge_weights",
    "graph",
    "tree_path",
    "pad_paths",
    "to_networkx",
]


# Candidates per whole path in the planners (a path across the unit square of ~1.3 gets a
# spacing of ~0.01, an eighth of the Sec. 7.2 length scale 0.08).
PATH_CANDIDATES = 128


# Batches of paths are padded to a power of two from PAD up to 128 rows, then to a multiple of
# 128, so that roadmaps of similar size share their compilations.
PAD = 32


def _padded_size(n: int) -> int:
    if n <= 128:
        return max(PAD, 1 << max(n - 1, 0).bit_length())
    return -(-n // 128) * 128


class Roadmap(NamedTuple):
    """A GP-PRM (host-side numpy arrays).

    Attributes:
      vertices: (n, d) configurations (only connected ones after ``build``).
      edges: (E, 2) int vertex indices, i < j, each undirected edge once.
      p: (E,) edge safety probabilities (all > p_min).
      length: (E,) Euclidean edge lengths d(x, x').
      n_points: (E,) discretization points the estimator used per kept edge.
      evaluated: dict with every evaluated pair before thresholding: ``pairs``, ``p``,
        ``n_points`` (for effort accounting, e.g. points per edge in Table A.1).
    """

    vertices: np.ndarray
    edges: np.ndarray
    p: np.ndarray
    length: np.ndarray
    n_points: np.ndarray
    evaluated: dict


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


def knn_pairs(vertices, k: int) -> np.ndarray:
    """Unordered pairs ``(i, j)``, i < j, with j among the k nearest neighbours of i or vice versa.

    Returns:
      (E, 2) int array sorted lexicographically (each pair once).
    """
    V = np.asarray(vertices, np.float64)
    k = _checks.count("k", k)
    if k >= V.shape[0]:
        raise ValueError(f"k: expected fewer neighbours than vertices ({V.shape[0]}), got {k}")
    D = np.linalg.norm(V[:, None] - V[None], axis=-1)
    np.fill_diagonal(D, np.inf)
    nn = np.argsort(D, axis=1, kind="stable")[:, :k]
    i = np.repeat(np.arange(V.shape[0]), k)
    pairs = np.sort(np.stack([i, nn.ravel()], axis=1), axis=1)
    return np.unique(pairs, axis=0)


# the keyword options of ``evaluate_paths`` (those of ``path_safety.path_safety`` and ``screen``)
_PATH_OPTIONS = (
    "method",
    "eps",
    "n_samples",
    "num_candidates",
    "max_points",
    "spacing",
    "gamma",
    "stop_rule",
    "selection",
    "estimator",
    "qmc",
    "replicas",
    "screen",
)
_UNTIL_OPTIONS = ("method", "n_samples", "max_level", "num_candidates")
_METHODS = ("adaptive", "equidistant", "union_bound", "tube", "until_indefinite")


def _check_options(opts, named=()):
    """Refuse an unknown keyword or method at once, before anything is traced or compiled; the
    message lists the accepted keywords (the options and a caller's own ``named`` ones)."""
    method = opts.get("method", "adaptive")
    if method not in _METHODS:
        raise ValueError(
            f"method: expected one of {', '.join(map(repr, _METHODS))}, got {method!r}"
        )
    accepted = _UNTIL_OPTIONS if method == "until_indefinite" else _PATH_OPTIONS
    for name in opts:
        if name not in accepted:
            listed = ", ".join(sorted({*accepted, *named}))
            raise ValueError(f"{name}: unknown keyword argument; expected one of {listed}")


def _safety_options(opts):
    """Defaults of Sec. 7.1/7.2 for the estimator; options are those of ``path_safety``."""
    out = dict(method="adaptive", eps=0.01, n_samples=3000, num_candidates=64, max_points=64)
    out.update(stop_rule="point", selection="greedy", estimator="indicator", qmc=False, replicas=8)
    out.update(opts)
    return out


@functools.partial(jax.jit, static_argnames=("opts", "batch_size"))
def _evaluate(key, post, polylines, masks, ids, *, opts, batch_size):
    kw = dict(opts)
    eps, spacing = kw.pop("eps"), kw.pop("spacing", 0.012)
    gamma = kw.pop("gamma", None)
    gamma = _ps.gaussian_tail_factor(eps) if gamma is None else gamma
    num_candidates = kw.pop("num_candidates")
    positions = functools.partial(
        _ps._positions,
        method=kw["method"],
        num_candidates=num_candidates,
        max_points=kw["max_points"],
    )
    s, valid, fits = jax.vmap(positions, in_axes=(0, 0, None))(polylines, masks, spacing)
    pts = jax.vmap(_paths.points_at)(polylines, jnp.where(valid, s, 0.0), masks)
    mean, cov = _gp.exact.predict_blocks(post, pts)  # one triangular solve for all paths

    def one(args):
        i, *rest = args
        return _ps._estimate(jax.random.fold_in(key, i), *rest, eps, gamma, **kw)

    return jax.lax.map(one, (ids, s, valid, fits, mean, cov), batch_size=batch_size)


def evaluate_paths(key, post, polylines, masks=None, ids=None, *, batch_size=None, **opts):
    """Safety of many padded polylines in one batched call (``lax.map`` over vmapped blocks).

    Args:
      key: PRNG key; path b uses ``fold_in(key, ids[b])``, so results do not depend on how the
        paths are batched.
      post: ``gp.Posterior`` of the safety field.
      polylines: (B, P, d); masks: optional (B, P) bool; ids: optional (B,) int (default 0..B-1).
      batch_size: paths vmapped together; default: none on CPU (a sequential map, where each
        path's loop stops on its own and the marginal certificate of ``adaptive_orthant`` skips
        the loop for real), 32 on accelerators.
      **opts: options of ``path_safety.path_safety`` (method, eps, n_samples, num_candidates,
        max_points, spacing, stop_rule, selection, estimator); defaults of Sec. 7.1/7.2. With
        ``method="until_indefinite"`` the Table A.1 baseline ``path_safety.until_indefinite``
        (options n_samples, max_level) runs instead; ``s`` then holds the final spacing.
        ``screen=True`` (adaptive only): paths certified by ``screen.screen`` (their marginals,
        bounded cheaply, already prove Eq. 5) skip the full posterior; the others run the full
        Algorithm 1. An unknown keyword or method is refused at once (``ValueError`` naming it
        and listing the accepted ones), before anything is compiled.

    Returns:
      ``path_safety.PathSafety`` with a leading (B,) axis.
    """
    _check_options(opts, ("batch_size", "ids", "masks"))
    if not isinstance(post, _gp.Posterior):
        raise ValueError(f"post: expected a safejax.gp.Posterior, got {type(post).__name__}")
    polylines = _checks.as_array("polylines", polylines, ndim=3)
    B = polylines.shape[0]
    masks = jnp.ones(polylines.shape[:2], bool) if masks is None else jnp.asarray(masks, bool)
    ids = jnp.arange(B) if ids is None else jnp.asarray(ids)
    if batch_size is None and jax.default_backend() != "cpu":
        batch_size = 32
    if opts.get("method") == "until_indefinite":
        return _until_indefinite(key, post, polylines, masks, ids, opts)
    opts = _safety_options(opts)
    _ps._check_eps(opts["eps"])
    _ps._check_sampling(opts["n_samples"], opts["estimator"], opts["qmc"], opts["replicas"])
    screen_paths = opts.pop("screen", True) and opts["method"] == "adaptive"
    frozen = tuple(sorted((k, float(v) if k == "eps" else v) for k, v in opts.items()))
    run = functools.partial(_evaluate_padded, key, post, opts=frozen, batch_size=batch_size)
    if not screen_paths:
        return run(polylines, masks, ids)
    certified, short = _screened(key, post, polylines, masks, ids, opts)
    todo = np.flatnonzero(~certified)
    if todo.size == 0:
        return short
    full = run(polylines[todo], masks[todo], ids[todo])
    return jax.tree.map(lambda a, b: a.at[todo].set(b.astype(a.dtype)), short, full)


def _pad_batch(x, extra):
    """Repeat the last row ``extra`` times (batches padded by ``_padded_size``)."""
    return jnp.concatenate([x, jnp.repeat(x[-1:], extra, axis=0)])


def _evaluate_padded(key, post, polylines, masks, ids, *, opts, batch_size):
    # pad the batch (``_padded_size``) so that roadmaps of similar size share one compilation
    B = polylines.shape[0]
    pad = functools.partial(_pad_batch, extra=_padded_size(B) - B)
    out = _evaluate(
        key, post, pad(polylines), pad(masks), pad(ids), opts=opts, batch_size=batch_size
    )
    return jax.tree.map(lambda x: x[:B], out)


def _screened(key, post, polylines, masks, ids, opts):
    """``screen.screen`` on every path; certified results in the ``PathSafety`` layout."""
    K, cap = opts["num_candidates"], opts["max_points"]
    B = polylines.shape[0]
    pad = functools.partial(_pad_batch, extra=_padded_size(B) - B)  # as _evaluate_padded
    s, pts = jax.vmap(lambda p, m: _paths.uniform(p, K, m))(pad(polylines), pad(masks))
    certified, res = _screen.screen(
        key,
        post,
        pts,
        pad(ids),
        opts["eps"],
        n_samples=opts["n_samples"],
        stop_rule=opts["stop_rule"],
        estimator=opts["estimator"],
        qmc=opts["qmc"],
        replicas=opts["replicas"],
    )
    certified, s = certified[:B], s[:B]
    res = jax.tree.map(lambda x: x[:B], res)
    s_used = jnp.full((B, cap), jnp.nan, s.dtype).at[:, 0].set(s[:, 0]).at[:, 1].set(s[:, -1])
    nugget = jnp.full_like(res.prob, _ps.SAMPLING_JITTER)  # the screen's sequential nugget
    out = _ps.PathSafety(
        res.prob, res.stderr, res.n_points, s_used, res.residual, res.converged, nugget
    )
    return np.asarray(certified), out


def _until_indefinite(key, post, polylines, masks, ids, opts):
    """The Table A.1 equidistant baseline in the ``PathSafety`` layout (s holds the spacing)."""
    keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(ids)
    out = _ps.until_indefinite(
        keys,
        post,
        polylines,
        masks,
        n_samples=opts.get("n_samples", 3000),
        max_level=opts.get("max_level", 10),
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
    key, post, pool, *, n_vertices=100, k_nn=5, p_min=0.7, first=0, batch_size=None, **opts
) -> Roadmap:
    """Second source, Alg. 2: GP-PRM construction.

    Args:
      key: PRNG key (edge (i, j) of the sampled vertices uses ``fold_in(key, i * n + j)``).
      post: ``gp.Posterior`` of the safety field.
      pool: (P, d) free configurations to sample vertices from (X_free; e.g. points where the
        posterior mean is positive, choices B6).
      n_vertices: n_V; k_nn: neighbours per vertex; p_min: edge threshold (edge kept if p > p_min).
      first: pool index of the first vertex.
      batch_size, **opts: as in ``evaluate_paths`` (defaults: adaptive, eps 0.01, N 3000); an
        unknown keyword is refused at once (``ValueError`` naming it), before any compilation.

    Returns:
      ``Roadmap`` (vertices re-indexed after removing unconnected ones).
    """
    _check_options(opts, ("n_vertices", "k_nn", "p_min", "first", "batch_size"))
    p_min = float(_checks.in_range("p_min", p_min, 0.0, 1.0))
    pool, d = _checks.as_array("pool", pool, ndim=2), _ps._gp_dims(post)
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
    res = evaluate_paths(
        key, post, segs, ids=pairs[:, 0] * n + pairs[:, 1], batch_size=batch_size, **opts
    )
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


def edge_weights(roadmap: Roadmap, rho: float | None = None) -> np.ndarray:
    """Edge weights: the length d, or ``d + rho (1 - p)`` for the weighted planner (A.3)."""
    if rho is None:
        return roadmap.length
    return roadmap.length + float(_checks.positive("rho", rho, allow_zero=True)) * (1 - roadmap.p)


def graph(roadmap: Roadmap, rho: float | None = None):
    """The roadmap as a scipy sparse matrix of ``edge_weights`` (upper triangle; search it with
    ``scipy.sparse.csgraph.dijkstra(..., directed=False)``)."""
    weights = edge_weights(roadmap, rho)
    n = roadmap.vertices.shape[0]
    i, j = roadmap.edges[:, 0], roadmap.edges[:, 1]
    # csgraph treats explicit zeros as missing edges; edge lengths are > 0 for distinct vertices
    return csr_matrix((weights, (i, j)), shape=(n, n))


def tree_path(pred, source: int, target: int) -> list[int]:
    """Vertex list source -> target from a csgraph predecessor row (empty if unreachable)."""
    if source == target:
        return [source]
    if pred[target] < 0:
        return []
    out = [target]
    while out[-1] != source:
        out.append(int(pred[out[-1]]))
    return out[::-1]


def _nearest(roadmap: Roadmap, x) -> int:
    x = np.asarray(x, np.float64)
    if x.shape != roadmap.vertices.shape[1:]:
        raise ValueError(f"start/goal: expected shape {roadmap.vertices.shape[1:]}, got {x.shape}")
    return int(np.argmin(np.linalg.norm(roadmap.vertices - x, axis=1)))


def pad_paths(paths_v, vertices, width: int | None = None):
    """Vertex-index paths -> ``(B, width, d)`` polylines (last vertex repeated) and masks.

    ``width`` defaults to the longest path rounded up to a multiple of 16 (fewer compilations);
    an empty path becomes vertex 0 alone (all of its mask but the first entry False).
    """
    paths_v = [list(p) if len(p) else [0] for p in paths_v]
    if width is None:
        width = -(-max(len(p) for p in paths_v) // 16) * 16
    polys = np.repeat(vertices[[p[-1] for p in paths_v]][:, None], width, axis=1)
    masks = np.zeros((len(paths_v), width), bool)
    for b, p in enumerate(paths_v):
        polys[b, : len(p)] = vertices[p]
        masks[b, : len(p)] = True
    return polys, masks


def waypoint_candidates(roadmap: Roadmap, start, goal, *, shuffle_seed=0) -> list[list[int]]:
    """Second source, Alg. 3: the distinct simple candidate paths of ``plan_waypoint`` (vertex
    lists from x'_s to x'_g, in the shuffled waypoint order)."""
    s, g = _nearest(roadmap, start), _nearest(roadmap, goal)
    _, pred = dijkstra(graph(roadmap), directed=False, indices=[s, g], return_predecessors=True)
    order = np.random.default_rng(shuffle_seed).permutation(roadmap.vertices.shape[0])
    seen, cands = set(), []
    for w in order:
        a, b = tree_path(pred[0], s, int(w)), tree_path(pred[1], g, int(w))
        path = a + b[::-1][1:]
        if not a or not b or len(set(path)) != len(path) or tuple(path) in seen:
            continue  # SimplePath, and each once
        seen.add(tuple(path))
        cands.append(path)
    return cands


def plan_waypoint(
    key,
    post,
    roadmap: Roadmap,
    start,
    goal,
    *,
    shuffle_seed=0,
    p_target=None,
    batch_size=None,
    **opts,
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
      batch_size, **opts: as in ``evaluate_paths``; for whole paths ``num_candidates`` is the
        candidate grid of every candidate path (default ``PATH_CANDIDATES``).

    Returns:
      ``Plan``.
    """
    _check_options(opts, ("shuffle_seed", "p_target", "batch_size"))
    cands = waypoint_candidates(roadmap, start, goal, shuffle_seed=shuffle_seed)
    if not cands:
        return Plan(np.zeros(0, np.int64), np.zeros((0, roadmap.vertices.shape[1])), 0.0, 0)
    if len(cands[0]) == 1:  # start and goal share their nearest vertex
        v = np.asarray(cands[0])
        return Plan(v, roadmap.vertices[v], 1.0, 1)
    polys, masks = pad_paths(cands, roadmap.vertices)
    opts = {"num_candidates": PATH_CANDIDATES, **opts}
    step = len(cands) if p_target is None else PAD
    p = np.zeros(0)
    for lo in range(0, len(cands), step):
        ids = np.arange(lo, min(lo + step, len(cands)))
        res = evaluate_paths(key, post, polys[ids], masks[ids], ids, batch_size=batch_size, **opts)
        p = np.concatenate([p, np.asarray(res.prob)])
        if p_target is not None and np.any(p >= p_target):
            first = int(np.flatnonzero(p >= p_target)[0])
            v = np.asarray(cands[first])
            return Plan(v, roadmap.vertices[v], float(p[first]), len(p), p)
    best = int(np.argmax(p))
    v = np.asarray(cands[best])
    return Plan(v, roadmap.vertices[v], float(p[best]), len(p), p)


def plan_weighted(key, post, roadmap: Roadmap, start, goal, *, rho=10.0, **opts) -> Plan:
    """Weighted planner of A.3: one shortest path under ``w = d + rho (1 - p)`` (Sec. 7.3: rho 10).

    The returned path is scored jointly like a waypoint candidate (``key``, ``**opts`` as in
    ``evaluate_paths``) so that both planners report comparable probabilities.
    """
    _check_options(opts, ("rho",))
    s, g = _nearest(roadmap, start), _nearest(roadmap, goal)
    G = graph(roadmap, rho)
    _, pred = dijkstra(G, directed=False, indices=s, return_predecessors=True)
    path = tree_path(pred, s, g)
    if not path:
        return Plan(np.zeros(0, np.int64), np.zeros((0, roadmap.vertices.shape[1])), 0.0, 0)
    v = np.asarray(path)
    if len(path) == 1:
        return Plan(v, roadmap.vertices[v], 1.0, 1)
    opts = {"num_candidates": PATH_CANDIDATES, **opts}
    res = evaluate_paths(key, post, roadmap.vertices[v][None], batch_size=1, **opts)
    return Plan(v, roadmap.vertices[v], float(res.prob[0]), 1)


def to_networkx(roadmap: Roadmap, rho: float | None = None):
    """The roadmap as an undirected ``networkx.Graph`` with edge attributes length, p, weight."""
    import networkx as nx

    G = nx.Graph()
    for i, x in enumerate(roadmap.vertices):
        G.add_node(i, pos=tuple(float(c) for c in x))
    for (i, j), d, p, w in zip(
        roadmap.edges, roadmap.length, roadmap.p, edge_weights(roadmap, rho)
    ):
        G.add_edge(int(i), int(j), length=float(d), p=float(p), weight=float(w))
    return G
