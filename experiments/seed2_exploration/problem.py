"""Config, constants and the GP of ``seed2_exploration`` (seed 2, Sec. 7.3, A.4.2), shared by
simulate and the report (which refits the GP on a run's final data for its figure)."""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from experiments.framework.config import check_at_least, check_nested, get_path
from safejax import gp
from safejax.planning.options import EstimatorOptions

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
      options: the edge evaluator (``planning.options.EstimatorOptions``): eps and n_samples
        Algorithm 1's tolerance and MC samples (paper 0.02, 1000), num_candidates its candidate
        grid per edge, max_points the capacity of its discretization.
      path_candidates: the candidate grid per whole target path (else as ``options``).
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
    options: EstimatorOptions = EstimatorOptions(
        eps=0.02, n_samples=1000, num_candidates=64, max_points=64
    )
    path_candidates: int = 128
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
            self, ("n_runs", "n_iterations", "options.n_samples", "n_start", "n_directions")
        )
        check_at_least(self, ("bucket",))
        if self.n_vertices < N_TARGETS + 3:
            raise ValueError(f"n_vertices: expected >= {N_TARGETS + 3}, got {self.n_vertices}")
        if not 1 <= self.k_nn < self.n_vertices:
            raise ValueError(f"k_nn: expected 1..n_vertices - 1, got {self.k_nn}")
        for name in ("p_min_explore", "p_min_eval", "options.eps"):
            if not 0.0 < get_path(self, name) < 1.0:
                raise ValueError(f"{name}: expected a value in (0, 1), got {get_path(self, name)}")
        for name in ("start_radius", "sensor_step", "leg_length"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected a value > 0, got {getattr(self, name)}")
        for name in ("rho", "min_separation"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: expected a value >= 0, got {getattr(self, name)}")
        if self.options.num_candidates is None:
            raise ValueError("options.num_candidates: expected an integer >= 2, got None")
        cands = ("options.num_candidates", "path_candidates", "options.max_points", "pool_size")
        for name in cands:
            if get_path(self, name) < 2:
                raise ValueError(f"{name}: expected an integer >= 2, got {get_path(self, name)}")
        if self.max_data < self.n_start + 1:
            raise ValueError(f"max_data: expected > n_start, got {self.max_data}")
        check_nested("options", self.options)


# ----------------------------------------------------------------------------------------------
# GP on the masked data buffer (host-side, numpy in / numpy out)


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
    return gp.condition(model.kernel, Xp, zp, model.noise_var, mask=mask)


def predict(post, P):
    """Posterior mean and variance at (m, 2) points as numpy."""
    mu, var = gp.predict(post, jnp.asarray(P, post.X.dtype))
    return np.asarray(mu), np.asarray(var)
