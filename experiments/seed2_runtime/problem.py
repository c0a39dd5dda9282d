"""Config and scenario set-up of ``seed2_runtime`` (Table A.1 of seed 2), shared by simulate and
the report."""

from __future__ import annotations

import dataclasses

import numpy as np

from experiments.framework.config import FIXED, check_at_least, check_nested
from safejax.planning import scenarios, surface
from safejax.planning.options import EstimatorOptions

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
      options: the estimator settings (``planning.options.EstimatorOptions``) of Algorithm 1:
        n_samples and eps the Monte Carlo samples and Eq. (5) tolerance (3000, 0.01),
        num_candidates its candidates per edge, and the others of the adaptive method; the
        equidistant baseline (until indefinite) takes n_samples and max_level, its last
        refinement level (2**level + 1 points).
      pool_size: uniform configurations from which free ones (posterior mean > 0) are drawn.
      data_seed: seed of the implicit-surface data.
      x64: run in float64.
      min_radius: discs of the scenarios are raised to at least this radius (ours: 0.08, the
        length scale of A.4.1, so that the GP can resolve every obstacle; 0 keeps the analogues'
        discs of radius 0.05-0.07, which planned paths clip).
    """

    scenarios: tuple[str, ...] = ("fig2b", "fig2c", "fig2d", "fig2e")
    n_runs: int = 10
    warmup: int = 2
    n_vertices: int = 100
    k_nn: int = 5
    p_min: float = 0.7
    options: EstimatorOptions = dataclasses.field(
        default=EstimatorOptions(eps=0.01, n_samples=3000, num_candidates=64, max_level=10),
        metadata={
            FIXED: {
                "method": "set per method: 'adaptive' and the baseline's 'until_indefinite'",
                "spacing": "not read by either method",
                "gamma": "not read by either method",
            }
        },
    )
    pool_size: int = 4000
    data_seed: int = 0
    x64: bool = True
    min_radius: float = 0.08

    def __post_init__(self):
        known = {s.name for s in scenarios.fig2_scenarios()}
        if not self.scenarios or not set(self.scenarios) <= known:
            raise ValueError(
                f"scenarios: expected names from {sorted(known)}, got {self.scenarios}"
            )
        check_at_least(self, ("n_runs", "n_vertices", "k_nn", "pool_size"))
        check_at_least(self, ("options.n_samples", "options.max_level"))
        if self.warmup < 0:
            raise ValueError(f"warmup: expected an integer >= 0, got {self.warmup}")
        if self.k_nn >= self.n_vertices:
            raise ValueError(f"k_nn: expected fewer than n_vertices, got {self.k_nn}")
        if not 0.0 <= self.p_min < 1.0:
            raise ValueError(f"p_min: expected a value in [0, 1), got {self.p_min}")
        if not 0.0 < self.options.eps < 1.0:
            raise ValueError(f"options.eps: expected a value in (0, 1), got {self.options.eps}")
        if not self.min_radius >= 0:
            raise ValueError(f"min_radius: expected a value >= 0, got {self.min_radius}")
        if self.options.num_candidates is None or self.options.num_candidates < 2:
            raise ValueError(
                f"options.num_candidates: expected >= 2, got {self.options.num_candidates}"
            )
        check_nested("options", self.options)


def scenario(config: Config, name: str) -> scenarios.Scenario:
    """The named Fig. 2 analogue with its discs raised to ``config.min_radius``."""
    sc = {s.name: s for s in scenarios.fig2_scenarios()}[name]
    return scenarios.resolvable(sc, config.min_radius)


def setup(config: Config, name: str):
    """Scenario, GP posterior and free pool (posterior mean > 0, choices B6)."""
    sc = scenario(config, name)
    X, z = scenarios.scenario_data(sc, config.data_seed)
    post = surface.fit_surface(sc.model, X, z)
    pool = np.random.default_rng(config.data_seed).uniform(0, 1, (config.pool_size, 2))
    pool = pool[np.asarray(surface.posterior_mean(post, pool)) > 0]
    return sc, post, pool
