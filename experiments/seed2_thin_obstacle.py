"""Reproduction of the thin-obstacle study of seed 2 (Sec. 7.1, Table 1, Fig. A.3).

The scenario is ``scenarios.thin_wall()`` (a wall 0.008 thick), its implicit-surface data and the
GP of ``surface.THIN_OBSTACLE`` (sigma_g^2 0.5, l 0.05, noise std 0.01; z = 0 on the surface,
1 free, -1 inside). Three path-safety evaluators are compared, one chunk each (``METHODS``):

* ``coarse``: equidistant points at most 0.012 apart (Table 1 "equidistant coarse");
* ``adaptive``: Algorithm 1 (eps 0.01, N 3000) on a dense candidate grid;
* ``fine``: equidistant at most 0.006 apart (Table 1 "equidistant fine").

Per method (one chunk):

1. **Along one path (the mechanism).** ``xi`` of the scenario's perpendicular ``crossing``; the
   fraction of a family of parallel crossings, shifted along the wall and along their own
   direction, that the method calls safe (``p > p_min``); the GP-free synthetic dip of spec §5 C.14.
2. **GP-PRM (Algorithms 2 and 3).** Vertices by farthest-point sampling from a pool of uniform
   points whose posterior mean is positive (the planner sees the GP only, not the signed
   distance); every k-NN pair evaluated with the method and kept when ``p > p_min``; kept edges that
   cross the true obstacles (``geometry.segment_collides``); the waypoint plan (Algorithm 3,
   whole path scored with the same method) from start to goal and whether it collides.

The vertex set and the pairs are the same for every method (they depend on the data only). Each
pair is also probed densely for its smallest posterior mean: a crossing where the GP mean never
goes negative is "GP-invisible" (a model limit: every evaluator of this posterior calls it safe),
one where it does is "GP-visible" (an evaluator that misses it has failed).

Timings are wall-clock on the host, compilation included, so they are noisy and only comparable
within one run.
"""

from __future__ import annotations

import dataclasses
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from experiments import seed2_thin_obstacle_report
from experiments.config import check_at_least
from safejax import geometry
from safejax.planning import path_safety as ps
from safejax.planning import prm, scenarios, surface

DESCRIPTION = "Seed 2 Sec. 7.1: thin obstacle, adaptive vs equidistant coarse / fine, GP-PRM"
TRACED = ()
JIT_SIMULATE = False  # host-side: GP-PRM uses numpy / scipy, each piece jits itself

METHODS = ("coarse", "adaptive", "fine")
# spec §5 C.14: the GP-free synthetic dip along t in [0, 0.6]
SYNTHETIC = {"length": 0.6, "centre": 0.306, "width": 0.003, "depth": 0.4, "level": 0.3}
SYNTHETIC_COV = {"variance": 4e-4, "lengthscale": 0.05}
PROBE_SPACING = 5e-4  # dense probe of the posterior mean along each roadmap pair


@dataclasses.dataclass(frozen=True)
class Config:
    """Configuration of the Sec. 7.1 study (defaults = the paper's hyper-parameters).

    Attributes:
      data_seed: seed of the implicit-surface data (the free points are random).
      pool_seed: seed of the uniform candidates of the vertex pool.
      pool_size: uniform candidates; those with positive posterior mean form the pool.
      n_vertices: n_V; k_nn: neighbours per vertex; p_min: edge / path threshold.
      eps: tolerance of Eq. (5); n_samples: Monte Carlo samples N.
      coarse_spacing, fine_spacing: the equidistant spacings of Table 1.
      crossing_candidates: candidates of Algorithm 1 on a crossing (length 0.2).
      edge_candidates: candidates of Algorithm 1 per roadmap edge.
      path_candidates: candidates of Algorithm 1 per whole waypoint path.
      synthetic_candidates: candidates of Algorithm 1 on the synthetic path (spec: 1201).
      max_points: capacity of Algorithm 1's discretization.
      edge_capacity, path_capacity: capacity (points) of the equidistant methods per edge / path
        at the fine spacing (the coarse one gets half); a longer path is evaluated more coarsely,
        which the report flags.
      n_offsets: parallel crossings of the offset family.
      offset_heights: (low, high) heights of the family along the wall (where the GP dip exists).
      shuffle_seed: seed of Shuffle(V) in Algorithm 3.
      x64: run in float64.
    """

    data_seed: int = 0
    pool_seed: int = 0
    pool_size: int = 4000
    n_vertices: int = 100
    k_nn: int = 10
    p_min: float = 0.7
    eps: float = 0.01
    n_samples: int = 3000
    coarse_spacing: float = 0.012
    fine_spacing: float = 0.006
    crossing_candidates: int = 256
    edge_candidates: int = 256
    path_candidates: int = 512
    synthetic_candidates: int = 1201
    max_points: int = 64
    edge_capacity: int = 256
    path_capacity: int = 512
    n_offsets: int = 20
    offset_heights: tuple[float, float] = (0.3, 0.65)
    shuffle_seed: int = 0
    x64: bool = True

    def __post_init__(self):
        check_at_least(self, ("pool_size", "n_samples", "n_offsets"))
        for name in ("data_seed", "pool_seed", "shuffle_seed"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: expected an integer >= 0, got {getattr(self, name)}")
        if not 2 <= self.k_nn + 1 <= self.n_vertices:
            raise ValueError(
                f"n_vertices: expected more than k_nn = {self.k_nn} (k_nn >= 1), "
                f"got {self.n_vertices}"
            )
        cands = ("crossing_candidates", "edge_candidates", "path_candidates")
        for name in (*cands, "synthetic_candidates"):
            if getattr(self, name) < self.max_points:
                raise ValueError(f"{name}: expected at least max_points = {self.max_points}")
        if self.max_points < 2:
            raise ValueError(f"max_points: expected an integer >= 2, got {self.max_points}")
        for name in ("edge_capacity", "path_capacity"):
            if getattr(self, name) < 4:
                raise ValueError(f"{name}: expected an integer >= 4, got {getattr(self, name)}")
        for name in ("p_min", "eps"):
            if not 0.0 < getattr(self, name) < 1.0:
                raise ValueError(f"{name}: expected a value in (0, 1), got {getattr(self, name)}")
        if not 0.0 < self.fine_spacing < self.coarse_spacing:
            raise ValueError(
                f"fine_spacing: expected 0 < fine_spacing < coarse_spacing, got {self.fine_spacing}"
            )
        lo, hi = self.offset_heights
        if not 0.0 < lo <= hi < 1.0:
            raise ValueError(f"offset_heights: expected 0 < low <= high < 1, got {(lo, hi)}")


def num_chunks(config: Config) -> int:
    return len(METHODS)


# ----------------------------------------------------------------------------------------------
# problem


def problem(config: Config):
    """Scenario, data, GP posterior and vertex pool (the same for every method).

    Returns:
      ``(scenario, X (n, 2), z (n,), post, pool (P, 2))``; the pool is the ``pool_size`` uniform
      points of the unit square with positive posterior mean.
    """
    sc = scenarios.thin_wall()
    X, z = scenarios.scenario_data(sc, config.data_seed)
    post = surface.fit_surface(sc.model, X, z)
    cand = np.random.default_rng(config.pool_seed).random((config.pool_size, 2))
    mean = np.asarray(surface.posterior_mean(post, cand))
    return sc, X, z, post, cand[mean > 0.0]


def options(config: Config, method: str, kind: str) -> dict:
    """``path_safety`` options of a method for a ``kind`` of path ("crossing", "edge", "path").

    Equidistant capacities: ``edge_capacity`` / ``path_capacity`` at the fine spacing, half of it
    at the coarse spacing (same maximum length); a crossing (length 0.2) uses the edge capacity.
    """
    common = {"eps": config.eps, "n_samples": config.n_samples}
    if method == "adaptive":
        cands = {
            "crossing": config.crossing_candidates,
            "edge": config.edge_candidates,
            "path": config.path_candidates,
        }[kind]
        return {
            **common,
            "method": "adaptive",
            "num_candidates": cands,
            "max_points": config.max_points,
        }
    cap = config.path_capacity if kind == "path" else config.edge_capacity
    spacing = config.fine_spacing if method == "fine" else config.coarse_spacing
    if method == "coarse":
        cap = max(4, math.ceil(cap * config.fine_spacing / config.coarse_spacing))
    return {**common, "method": "equidistant", "spacing": spacing, "max_points": cap}


def capacity(config: Config, method: str, kind: str) -> int:
    """Largest number of points a method returns for a kind of path (the padding width)."""
    return options(config, method, kind)["max_points"]


def offset_family(config: Config, crossing):
    """(n_offsets, 2, 2) crossings parallel to ``crossing``.

    Crossing k is shifted to height ``y_k`` (equally spaced over ``offset_heights``) and along its
    own direction by ``coarse_spacing * k / n_offsets``, so the coarse grid's phase relative to the
    wall runs through one full spacing over the family.
    """
    crossing = np.asarray(crossing, float)
    n = config.n_offsets
    y = np.linspace(*config.offset_heights, n) if n > 1 else np.array([config.offset_heights[0]])
    direction = (crossing[1] - crossing[0]) / np.linalg.norm(crossing[1] - crossing[0])
    shift = config.coarse_spacing * np.arange(n) / n
    out = np.repeat(crossing[None], n, axis=0)
    out[:, :, 1] = y[:, None]
    return out + (shift[:, None] * direction)[:, None, :]


def synthetic(config: Config, dtype=jnp.float64):
    """The GP-free path of spec §5 C.14 on ``synthetic_candidates`` equally spaced t.

    ``mean(t) = 0.3 - 0.4 exp(-(t - 0.306)^2 / (2 0.003^2))``, SE covariance ``4e-4
    exp(-(t - t')^2 / (2 0.05^2))``, t in [0, 0.6].

    Returns:
      ``(t (K,), mean (K,), cov (K, K))``.
    """
    S, C = SYNTHETIC, SYNTHETIC_COV
    t = jnp.linspace(0.0, S["length"], config.synthetic_candidates, dtype=dtype)
    mean = S["level"] - S["depth"] * jnp.exp(-((t - S["centre"]) ** 2) / (2 * S["width"] ** 2))
    cov = C["variance"] * jnp.exp(-((t[:, None] - t[None]) ** 2) / (2 * C["lengthscale"] ** 2))
    return t, mean, cov


def synthetic_equidistant(config: Config, spacing: float, dtype=jnp.float64):
    """Equidistant points of the synthetic path at most ``spacing`` apart: (t, mean, cov)."""
    m = math.ceil(SYNTHETIC["length"] / spacing - 1e-9) + 1
    cfg = dataclasses.replace(config, synthetic_candidates=m, max_points=2)
    return synthetic(cfg, dtype)


def synthetic_capacity(config: Config) -> int:
    """Padding width of the synthetic row's points (the fine grid or Algorithm 1's capacity)."""
    return max(config.max_points, math.ceil(SYNTHETIC["length"] / config.fine_spacing - 1e-9) + 1)


def mean_minimum(post, segments, spacing: float = PROBE_SPACING) -> np.ndarray:
    """(E,) smallest posterior mean along each segment, probed at most ``spacing`` apart."""
    segments = np.asarray(segments, float)
    longest = float(np.max(np.linalg.norm(segments[:, 1] - segments[:, 0], axis=-1)))
    t = np.linspace(0.0, 1.0, max(2, math.ceil(longest / spacing) + 1))
    pts = segments[:, None, 0] + t[None, :, None] * (segments[:, None, 1] - segments[:, None, 0])
    mean = np.asarray(surface.posterior_mean(post, pts.reshape(-1, 2)))
    return mean.reshape(len(segments), -1).min(axis=1)


def _pad(x, n, fill=np.nan):
    x = np.asarray(x, float)
    out = np.full((n, *x.shape[1:]), fill)
    out[: len(x)] = x[:n]
    return out


def _along(config, key, post, segments, method, kind):
    """Evaluate (B, 2, 2) segments with a method; returns (PathSafety, seconds)."""
    t0 = time.perf_counter()
    res = prm.evaluate_paths(key, post, jnp.asarray(segments), **options(config, method, kind))
    res = jax.tree.map(np.asarray, jax.block_until_ready(res))
    return res, time.perf_counter() - t0


def _synthetic_row(config, key, method):
    if method == "adaptive":
        t, mean, cov = synthetic(config)
        res = ps.adaptive(
            key, mean, cov, config.eps, n_samples=config.n_samples, max_points=config.max_points
        )
        s = np.where(res.order >= 0, np.asarray(t)[np.maximum(res.order, 0)], np.nan)
        return float(res.prob), int(res.n_points), s
    spacing = config.fine_spacing if method == "fine" else config.coarse_spacing
    t, mean, cov = synthetic_equidistant(config, spacing)
    p, _ = ps.mc_orthant(key, mean, cov, config.n_samples)
    return float(p), int(t.shape[0]), np.asarray(t)


def simulate(config: Config, key, chunk, traced):
    """One method (chunk index into ``METHODS``): crossing, offsets, synthetic, GP-PRM."""
    del traced
    method = METHODS[int(chunk)]
    k_cross, k_off, k_syn, k_build, k_plan = jax.random.split(key, 5)
    sc, _, _, post, pool = problem(config)

    # 1. along one path
    res, _ = _along(config, k_cross, post, sc.crossing[None], method, "crossing")
    res, t_cross = _along(config, k_cross, post, sc.crossing[None], method, "crossing")  # warm
    cap = max(config.max_points, *(capacity(config, m, "crossing") for m in METHODS))
    fam = offset_family(config, sc.crossing)
    off, _ = _along(config, k_off, post, fam, method, "crossing")
    syn_p, syn_m, syn_s = _synthetic_row(config, k_syn, method)

    # 2. GP-PRM
    opts_e, opts_p = options(config, method, "edge"), options(config, method, "path")
    t0 = time.perf_counter()
    rm = prm.build(
        k_build,
        post,
        pool,
        n_vertices=config.n_vertices,
        k_nn=config.k_nn,
        p_min=config.p_min,
        **opts_e,
    )
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    plan = prm.plan_waypoint(
        k_plan, post, rm, sc.start, sc.goal, shuffle_seed=config.shuffle_seed, **opts_p
    )
    t_plan = time.perf_counter() - t0

    V = np.asarray(pool)[prm.farthest_point_sampling(pool, config.n_vertices)]
    pairs = rm.evaluated["pairs"]
    seg = np.stack([V[pairs[:, 0]], V[pairs[:, 1]]], axis=1)
    a, b = jnp.asarray(seg[:, 0]), jnp.asarray(seg[:, 1])
    collides = np.asarray(geometry.segment_collides(sc.obstacles, a, b))
    contact = np.asarray(geometry.first_contact(sc.obstacles, a, b))
    entry = np.where(
        np.isfinite(contact), seg[:, 0, 1] + contact * (seg[:, 1, 1] - seg[:, 0, 1]), np.nan
    )
    if len(plan.path) >= 2:
        plan_hits = np.asarray(
            geometry.segment_collides(
                sc.obstacles, jnp.asarray(plan.path[:-1]), jnp.asarray(plan.path[1:])
            )
        )
        plan_len = float(np.sum(np.linalg.norm(np.diff(plan.path, axis=0), axis=1)))
    else:
        plan_hits, plan_len = np.zeros(0, bool), 0.0
    # which pairs the planned path uses (pair indices into `pairs`, -1 padding)
    lookup = {tuple(p): i for i, p in enumerate(pairs.tolist())}
    used = np.unique(rm.evaluated["pairs"][np.asarray(rm.evaluated["p"]) > config.p_min])
    vid = used[plan.vertices] if len(plan.vertices) else np.zeros(0, int)
    plan_pairs = [lookup[tuple(sorted((int(u), int(w))))] for u, w in zip(vid[:-1], vid[1:])]
    n_v = config.n_vertices
    return {
        "crossing": {
            "prob": np.asarray(res.prob[0]),
            "stderr": np.asarray(res.stderr[0]),
            "n_points": np.asarray(res.n_points[0]),
            "s": _pad(res.s[0], cap),
            "converged": np.asarray(res.converged[0]),
            "seconds": np.asarray(t_cross),
        },
        "offsets": {
            "segments": fam,
            "prob": off.prob,
            "n_points": off.n_points,
            "mean_min": mean_minimum(post, fam),
        },
        "synthetic": {
            "prob": np.asarray(syn_p),
            "n_points": np.asarray(syn_m),
            "s": _pad(syn_s, synthetic_capacity(config)),
        },
        "roadmap": {
            "vertices": V,
            "pairs": pairs,
            "p": np.asarray(rm.evaluated["p"]),
            "n_points": np.asarray(rm.evaluated["n_points"]),
            "collides": collides,
            "entry_height": entry,
            "mean_min": mean_minimum(post, seg),
            "seconds": np.asarray(t_build),
        },
        "plan": {
            "path": _pad(plan.path, n_v),
            "length": np.asarray(len(plan.path)),
            "pairs": _pad(plan_pairs, n_v, -1).astype(int),
            "p": np.asarray(plan.p),
            "candidates": np.asarray(plan.candidates),
            "collides": np.asarray(bool(plan_hits.any())),
            "arc_length": np.asarray(plan_len),
            "fits_capacity": np.asarray(
                method == "adaptive" or plan_len <= (opts_p["max_points"] - 1) * opts_p["spacing"]
            ),
            "seconds": np.asarray(t_plan),
        },
    }


def summarize(config: Config, outputs, extras) -> seed2_thin_obstacle_report.Results:
    return seed2_thin_obstacle_report.summarize(config, outputs, extras)
