"""Config and problem of ``seed2_thin_obstacle`` (seed 2, Sec. 7.1): the thin-wall scenario, its
data and GP posterior, the evaluators' options, the offset family and the GP-free synthetic dip,
shared by simulate and the report (which refits the GP and redraws the synthetic path)."""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from experiments.framework.config import FIXED, check_at_least, check_nested, get_path
from safejax.planning import scenarios, surface
from safejax.planning.options import EstimatorOptions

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
      options: the estimators' settings (``planning.options.EstimatorOptions``): eps the
        tolerance of Eq. (5), n_samples the Monte Carlo samples N, max_points the capacity of
        Algorithm 1's discretization (the method, candidates and spacing are set per
        evaluator from the keys below).
      coarse_spacing, fine_spacing: the equidistant spacings of Table 1.
      crossing_candidates: candidates of Algorithm 1 on a crossing (length 0.2).
      edge_candidates: candidates of Algorithm 1 per roadmap edge.
      path_candidates: candidates of Algorithm 1 per whole waypoint path.
      synthetic_candidates: candidates of Algorithm 1 on the synthetic path (spec: 1201).
      edge_capacity, path_capacity: capacity (points) of the equidistant methods per edge / path
        at the fine spacing (the coarse one gets half); a longer path is evaluated more coarsely,
        which the report flags.
      n_offsets: parallel crossings of the offset family.
      offset_heights: (low, high) heights of the family along the wall (where the dip has its
        designed width 0.0075-0.0095; near the base and the free end it is wider).
      shuffle_seed: seed of Shuffle(V) in Algorithm 3.
      x64: run in float64.
    """

    data_seed: int = 0
    pool_seed: int = 0
    pool_size: int = 4000
    n_vertices: int = 100
    k_nn: int = 10
    p_min: float = 0.7
    options: EstimatorOptions = dataclasses.field(
        default=EstimatorOptions(eps=0.01, n_samples=3000, max_points=64),
        metadata={
            FIXED: {
                "method": "set per evaluator: coarse and fine equidistant, adaptive Algorithm 1",
                "num_candidates": "set from crossing_candidates, edge_candidates, path_candidates",
                "spacing": "set from coarse_spacing and fine_spacing",
            }
        },
    )
    coarse_spacing: float = 0.012
    fine_spacing: float = 0.006
    crossing_candidates: int = 256
    edge_candidates: int = 256
    path_candidates: int = 512
    synthetic_candidates: int = 1201
    edge_capacity: int = 256
    path_capacity: int = 512
    n_offsets: int = 20
    offset_heights: tuple[float, float] = (0.3, 0.65)
    shuffle_seed: int = 0
    x64: bool = True

    def __post_init__(self):
        check_at_least(self, ("pool_size", "options.n_samples", "n_offsets"))
        for name in ("data_seed", "pool_seed", "shuffle_seed"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: expected an integer >= 0, got {getattr(self, name)}")
        if not 2 <= self.k_nn + 1 <= self.n_vertices:
            raise ValueError(
                f"n_vertices: expected more than k_nn = {self.k_nn} (k_nn >= 1), "
                f"got {self.n_vertices}"
            )
        max_points = self.options.max_points
        if max_points < 2:
            raise ValueError(f"options.max_points: expected an integer >= 2, got {max_points}")
        cands = ("crossing_candidates", "edge_candidates", "path_candidates")
        for name in (*cands, "synthetic_candidates"):
            if getattr(self, name) < max_points:
                raise ValueError(f"{name}: expected at least options.max_points = {max_points}")
        for name in ("edge_capacity", "path_capacity"):
            if getattr(self, name) < 4:
                raise ValueError(f"{name}: expected an integer >= 4, got {getattr(self, name)}")
        for name in ("p_min", "options.eps"):
            if not 0.0 < get_path(self, name) < 1.0:
                raise ValueError(f"{name}: expected a value in (0, 1), got {get_path(self, name)}")
        if not 0.0 < self.fine_spacing < self.coarse_spacing:
            raise ValueError(
                f"fine_spacing: expected 0 < fine_spacing < coarse_spacing, got {self.fine_spacing}"
            )
        lo, hi = self.offset_heights
        if not 0.0 < lo <= hi < 1.0:
            raise ValueError(f"offset_heights: expected 0 < low <= high < 1, got {(lo, hi)}")
        check_nested("options", self.options)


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


def options(config: Config, method: str, kind: str) -> EstimatorOptions:
    """The estimator options of a method for a ``kind`` of path ("crossing", "edge", "path").

    Equidistant capacities: ``edge_capacity`` / ``path_capacity`` at the fine spacing, half of it
    at the coarse spacing (same maximum length); a crossing (length 0.2) uses the edge capacity.
    """
    common = config.options
    if method == "adaptive":
        cands = {
            "crossing": config.crossing_candidates,
            "edge": config.edge_candidates,
            "path": config.path_candidates,
        }[kind]
        return common._replace(method="adaptive", num_candidates=cands)
    cap = config.path_capacity if kind == "path" else config.edge_capacity
    spacing = config.fine_spacing if method == "fine" else config.coarse_spacing
    if method == "coarse":
        cap = max(4, math.ceil(cap * config.fine_spacing / config.coarse_spacing))
    return common._replace(method="equidistant", spacing=spacing, max_points=cap)


def fits_capacity(config: Config, method: str, length: float) -> bool:
    """Whether a planned path of arc length ``length`` fits the method's path capacity: always
    for "adaptive"; an equidistant method's ``max_points`` points at its ``spacing`` cover an arc
    length of ``(max_points - 1) * spacing``."""
    if method == "adaptive":
        return True
    opts = options(config, method, "path")
    return bool(length <= (opts.max_points - 1) * opts.spacing)


def capacity(config: Config, method: str, kind: str) -> int:
    """Largest number of points a method returns for a kind of path (the padding width)."""
    return options(config, method, kind).max_points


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
    options = config.options._replace(max_points=2)
    cfg = dataclasses.replace(config, synthetic_candidates=m, options=options)
    return synthetic(cfg, dtype)


def synthetic_capacity(config: Config) -> int:
    """Padding width of the synthetic row's points (the fine grid or Algorithm 1's capacity)."""
    fine = math.ceil(SYNTHETIC["length"] / config.fine_spacing - 1e-9) + 1
    return max(config.options.max_points, fine)
