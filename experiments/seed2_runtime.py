"""Reproduction of Table A.1 of seed 2: GP-PRM runtime, adaptive vs equidistant evaluation.

Four Sec. 7.2-like scenarios (``scenarios.fig2_scenarios()``: fig2b..fig2e, our geometry; the
paper's is not published), the A.4.1 hyper-parameters (sigma_g^2 0.5, l 0.08, noise std 0.1,
targets 0 on surfaces / 1 free), n_V = 100, k_NN = 5, p_min = 0.7, N = 3000, eps = 0.01 and the
waypoint planner (Algorithm 3) from the scenario's start to its goal. Per scenario (one chunk)
and run (a different key: first roadmap vertex and Monte Carlo draws), the wall-clock time of
roadmap creation (Algorithm 2) and of planning, with

* adaptive: Algorithm 1 on every edge and every candidate path;
* equidistant: the Table A.1 baseline, refining equally spaced points until the predictive
  covariance is numerically indefinite and keeping the last valid estimate
  (``path_safety.until_indefinite``, doubling levels, choices B3).

The first ``warmup`` calls of each method per scenario compile; they are timed separately
(``compile_s``) and excluded from the runs, as the paper's NumPy code had nothing to compile.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import numpy as np

from experiments import seed2_runtime_report
from experiments.config import check_at_least
from safejax import geometry
from safejax.planning import prm, scenarios, surface

DESCRIPTION = "Seed 2 Table A.1: GP-PRM creation and planning time, adaptive vs equidistant"
TRACED = ()
JIT_SIMULATE = False  # host-side roadmap and graph search; the estimators jit their own pieces
METHODS = ("adaptive", "equidistant")
MAX_PATH = 64  # capacity for the stored planned path (vertices)


@dataclasses.dataclass(frozen=True)
class Config:
    """Configuration of the Table A.1 study (defaults = paper scale).

    Attributes:
      scenarios: names from ``scenarios.fig2_scenarios()``.
      n_runs: timed repetitions per scenario and method (mean +- std reported).
      warmup: untimed runs per scenario and method before the timed ones (compilation).
      n_vertices, k_nn, p_min: Algorithm 2 (Sec. 7.2: 100, 5, 0.7).
      n_samples, eps: Monte Carlo samples and Eq. (5) tolerance (3000, 0.01).
      num_candidates: Algorithm 1 candidates per edge.
      max_level: last refinement level of the equidistant baseline (2**level + 1 points).
      pool_size: uniform configurations from which free ones (posterior mean > 0) are drawn.
      data_seed: seed of the implicit-surface data.
      x64: run in float64.
    """

    scenarios: tuple[str, ...] = ("fig2b", "fig2c", "fig2d", "fig2e")
    n_runs: int = 10
    warmup: int = 2
    n_vertices: int = 100
    k_nn: int = 5
    p_min: float = 0.7
    n_samples: int = 3000
    eps: float = 0.01
    num_candidates: int = 64
    max_level: int = 10
    pool_size: int = 4000
    data_seed: int = 0
    x64: bool = True

    def __post_init__(self):
        known = {s.name for s in scenarios.fig2_scenarios()}
        if not self.scenarios or not set(self.scenarios) <= known:
            raise ValueError(
                f"scenarios: expected names from {sorted(known)}, got {self.scenarios}"
            )
        check_at_least(
            self, ("n_runs", "n_vertices", "k_nn", "n_samples", "pool_size", "max_level")
        )
        if self.warmup < 0:
            raise ValueError(f"warmup: expected an integer >= 0, got {self.warmup}")
        if self.k_nn >= self.n_vertices:
            raise ValueError(f"k_nn: expected fewer than n_vertices, got {self.k_nn}")
        if not 0.0 <= self.p_min < 1.0:
            raise ValueError(f"p_min: expected a value in [0, 1), got {self.p_min}")
        if not 0.0 < self.eps < 1.0:
            raise ValueError(f"eps: expected a value in (0, 1), got {self.eps}")
        if self.num_candidates < 2:
            raise ValueError(f"num_candidates: expected >= 2, got {self.num_candidates}")


def num_chunks(config: Config) -> int:
    return len(config.scenarios)


def setup(config: Config, name: str):
    """Scenario, GP posterior and free pool (posterior mean > 0, choices B6)."""
    sc = {s.name: s for s in scenarios.fig2_scenarios()}[name]
    X, z = scenarios.scenario_data(sc, config.data_seed)
    post = surface.fit_surface(sc.model, X, z)
    pool = np.random.default_rng(config.data_seed).uniform(0, 1, (config.pool_size, 2))
    pool = pool[np.asarray(surface.posterior_mean(post, pool)) > 0]
    return sc, post, pool


def _options(config: Config, method: str) -> dict:
    if method == "adaptive":
        return dict(
            method="adaptive",
            eps=config.eps,
            n_samples=config.n_samples,
            num_candidates=config.num_candidates,
        )
    return dict(method="until_indefinite", n_samples=config.n_samples, max_level=config.max_level)


def _once(config, sc, post, pool, method, key, first):
    opts = _options(config, method)
    t0 = time.perf_counter()
    rm = prm.build(
        key,
        post,
        pool,
        n_vertices=config.n_vertices,
        k_nn=config.k_nn,
        p_min=config.p_min,
        first=first,
        **opts,
    )
    t1 = time.perf_counter()
    plan_opts = {k: v for k, v in opts.items() if k != "num_candidates"}
    plan = prm.plan_waypoint(jax.random.fold_in(key, 1), post, rm, sc.start, sc.goal, **plan_opts)
    t2 = time.perf_counter()
    return rm, plan, t1 - t0, t2 - t1


def simulate(config: Config, key, chunk, traced):
    sc, post, pool = setup(config, config.scenarios[int(chunk)])
    R, M = config.n_runs, len(METHODS)
    out = {
        "creation_s": np.zeros((R, M)),
        "planning_s": np.zeros((R, M)),
        "compile_s": np.zeros(M),
        "points_per_edge": np.zeros((R, M)),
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
            rm, plan, tc, tp = _once(
                config, sc, post, pool, method, jax.random.fold_in(key, r), first
            )
            out["creation_s"][r, m], out["planning_s"][r, m] = tc, tp
            out["points_per_edge"][r, m] = float(np.mean(rm.evaluated["n_points"]))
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


def summarize(config: Config, outputs, extras):
    return seed2_runtime_report.summarize(config, outputs, extras)
