"""simulate of ``seed2_thin_obstacle`` (seed 2, Sec. 7.1): one evaluator per chunk, along the
crossing, the offset family and the synthetic dip, then GP-PRM."""

from __future__ import annotations

import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from experiments.seed2_thin_obstacle.problem import (
    METHODS,
    PROBE_SPACING,
    Config,
    capacity,
    fits_capacity,
    offset_family,
    options,
    problem,
    synthetic,
    synthetic_capacity,
    synthetic_equidistant,
)
from safejax import geometry
from safejax.planning import path_safety as ps
from safejax.planning import prm, prm_graph, surface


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
    opts = options(config, method, kind)
    res = prm.evaluate_paths(key, post, jnp.asarray(segments), options=opts)
    res = jax.tree.map(np.asarray, jax.block_until_ready(res))
    return res, time.perf_counter() - t0


def synthetic_row(config, key, method):
    """One method's estimate on the synthetic crossing: ``(probability, number of points, the
    points' positions)``."""
    if method == "adaptive":
        t, mean, cov = synthetic(config)
        res = ps.adaptive(key, mean, cov, config.options)
        s = np.where(res.order >= 0, np.asarray(t)[np.maximum(res.order, 0)], np.nan)
        return float(res.prob), int(res.n_points), s
    spacing = config.fine_spacing if method == "fine" else config.coarse_spacing
    t, mean, cov = synthetic_equidistant(config, spacing)
    p, _ = ps.mc_orthant(key, mean, cov, config.options.n_samples)
    return float(p), int(t.shape[0]), np.asarray(t)


def simulate(config: Config, key, chunk, traced):
    """One method (a chunk, host-side: GP-PRM uses numpy / scipy, each piece jits itself):
    crossing, offsets, synthetic, GP-PRM."""
    del traced
    method = chunk.value["method"]
    k_cross, k_off, k_syn, k_build, k_plan = jax.random.split(key, 5)
    sc, _, _, post, pool = problem(config)

    # 1. along one path
    res, _ = _along(config, k_cross, post, sc.crossing[None], method, "crossing")
    res, t_cross = _along(config, k_cross, post, sc.crossing[None], method, "crossing")  # warm
    cap = max(config.options.max_points, *(capacity(config, m, "crossing") for m in METHODS))
    fam = offset_family(config, sc.crossing)
    off, _ = _along(config, k_off, post, fam, method, "crossing")
    syn_p, syn_m, syn_s = synthetic_row(config, k_syn, method)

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
        options=opts_e,
    )
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    plan = prm.plan_waypoint(
        k_plan, post, rm, sc.start, sc.goal, shuffle_seed=config.shuffle_seed, options=opts_p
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
    # every scored candidate of Algorithm 3: called safe, and through the true obstacles
    cands = prm_graph.waypoint_candidates(rm, sc.start, sc.goal, shuffle_seed=config.shuffle_seed)
    scores = np.zeros(0) if plan.scores is None else np.asarray(plan.scores)
    cand_hits = np.array(
        [bool(geometry.polyline_collides(sc.obstacles, rm.vertices[c])) for c in cands], bool
    )[: len(scores)]
    safe = scores > config.p_min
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
            "fits_capacity": np.asarray(fits_capacity(config, method, plan_len)),
            "seconds": np.asarray(t_plan),
            "safe_candidates": np.asarray(int(safe.sum())),
            "safe_candidates_colliding": np.asarray(int((safe & cand_hits).sum())),
        },
    }
