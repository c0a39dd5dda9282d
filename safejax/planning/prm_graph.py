"""GP-PRM's roadmap as a graph (second source, Algorithms 2 and 3, A.3): the ``Roadmap`` record,
its k-nearest-neighbour pairs, edge weights, shortest-path trees and the waypoint candidates.

Graph search is ``scipy.sparse.csgraph.dijkstra`` on ``graph(roadmap)``; ``to_networkx`` exports
the roadmap. The safety estimates that build and score a roadmap are ``prm``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from safejax import _checks

__all__ = [
    "Roadmap",
    "knn_pairs",
    "edge_weights",
    "graph",
    "tree_path",
    "nearest_vertex",
    "pad_paths",
    "waypoint_candidates",
    "to_networkx",
]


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


def nearest_vertex(roadmap: Roadmap, x) -> int:
    """Index of the roadmap vertex nearest to a configuration ``x`` (d,) (x'_s, x'_g of Alg. 3;
    ``ValueError`` naming start/goal for another shape)."""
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
    s, g = nearest_vertex(roadmap, start), nearest_vertex(roadmap, goal)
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
