"""simulate of ``seed2_runtime`` (Table A.1 of seed 2): the timed roadmap creation and planning
runs of one scenario per chunk."""

from __future__ import annotations

import functools
import time

import jax
import numpy as np
from jax import monitoring

from experiments.seed2_runtime.problem import MAX_PATH, METHODS, Config, setup
from safejax import geometry
from safejax.planning import prm
from safejax.planning.options import EstimatorOptions

_COMPILE = []  # (end, seconds) of every compile phase (tracing, lowering, XLA) since listening


def _on_event(name: str, seconds: float, **_):
    if name.startswith("/jax/core/compile/"):
        _COMPILE.append((time.perf_counter(), seconds))


@functools.cache
def _listen():
    monitoring.register_event_duration_secs_listener(_on_event)


def _compile_clock():
    """Seconds of JAX compilation so far in this process (a duration listener, set once): the
    length of the union of the phases' time intervals, since phases nest (some JAX versions
    report a trace inside a trace, which a plain sum would count twice)."""
    _listen()
    total, reach = 0.0, -np.inf
    for start, end in sorted((end - s, end) for end, s in _COMPILE):
        if end > reach:
            total += end - max(start, reach)
            reach = end
    return total


def _options(config: Config, method: str) -> EstimatorOptions:
    o = config.options
    if method == "adaptive":
        return o._replace(method="adaptive")
    return EstimatorOptions(method="until_indefinite", n_samples=o.n_samples, max_level=o.max_level)


def effort(method: str, n_points, n_samples: int) -> tuple[float, float]:
    """Monte Carlo work per edge from the points each edge ended with: ``(samples, normals)``,
    the joint sample vectors drawn and their coordinates (standard normals).

    Algorithm 1 draws one set of N joint samples and conditions coordinate by coordinate: N
    samples, N m normals for m points. The equidistant baseline estimates every doubling level
    l = 0..L (2^l + 1 points) afresh: N (L + 1) samples and N (2^(L+1) + L) normals when it
    ended with m = 2^L + 1 points.
    """
    m = np.asarray(n_points, float)
    if method == "adaptive":
        return float(n_samples), float(n_samples * np.mean(m))
    L = np.log2(np.maximum(m - 1, 1))
    return float(n_samples * np.mean(L + 1)), float(n_samples * np.mean(2 ** (L + 1) + L))


def _once(config, sc, post, pool, method, key, first):
    opts = _options(config, method)
    c0 = _compile_clock()
    t0 = time.perf_counter()
    rm = prm.build(
        key,
        post,
        pool,
        n_vertices=config.n_vertices,
        k_nn=config.k_nn,
        p_min=config.p_min,
        first=first,
        options=opts,
    )
    t1 = time.perf_counter()
    c1 = _compile_clock()
    plan_opts = opts._replace(num_candidates=None)  # whole paths: prm.PATH_CANDIDATES
    plan = prm.plan_waypoint(
        jax.random.fold_in(key, 1), post, rm, sc.start, sc.goal, options=plan_opts
    )
    t2 = time.perf_counter()
    compiled = (c1 - c0, _compile_clock() - c1)
    return rm, plan, (t1 - t0, t2 - t1), compiled


def simulate(config: Config, key, chunk, traced):
    sc, post, pool = setup(config, chunk.value["scenario"])
    R, M = config.n_runs, len(METHODS)
    out = {
        "creation_s": np.zeros((R, M)),
        "planning_s": np.zeros((R, M)),
        "compile_s": np.zeros(M),
        "compile_in_run_s": np.zeros((R, M, 2)),
        "points_per_edge": np.zeros((R, M)),
        "samples_per_edge": np.zeros((R, M)),
        "normals_per_edge": np.zeros((R, M)),
        "edges_evaluated": np.zeros((R, M), np.int64),
        "edges_kept": np.zeros((R, M), np.int64),
        "candidates": np.zeros((R, M), np.int64),
        "plan_p": np.zeros((R, M)),
        "plan_collides": np.zeros((R, M), bool),
        "plan_path": np.full((M, MAX_PATH, 2), np.nan),
    }
    for m, method in enumerate(METHODS):
        t0 = time.perf_counter()
        for w in range(config.warmup):  # compiles (shapes vary a little with the roadmap)
            _once(config, sc, post, pool, method, jax.random.fold_in(key, 10**6 + w), w)
        out["compile_s"][m] = time.perf_counter() - t0
        for r in range(R):
            first = int(np.random.default_rng(r).integers(len(pool)))
            rm, plan, (tc, tp), compiled = _once(
                config, sc, post, pool, method, jax.random.fold_in(key, r), first
            )
            out["creation_s"][r, m], out["planning_s"][r, m] = tc, tp
            out["compile_in_run_s"][r, m] = compiled
            n_points = np.asarray(rm.evaluated["n_points"])
            out["points_per_edge"][r, m] = float(np.mean(n_points))
            samples, normals = effort(method, n_points, config.options.n_samples)
            out["samples_per_edge"][r, m], out["normals_per_edge"][r, m] = samples, normals
            out["edges_evaluated"][r, m] = len(rm.evaluated["pairs"])
            out["edges_kept"][r, m] = len(rm.edges)
            out["candidates"][r, m] = plan.candidates
            out["plan_p"][r, m] = plan.p
            if len(plan.path):
                out["plan_collides"][r, m] = bool(
                    geometry.polyline_collides(sc.obstacles, plan.path)
                )
                if r == R - 1:
                    k = min(len(plan.path), MAX_PATH)
                    out["plan_path"][m, :k] = plan.path[:k]
    return out
