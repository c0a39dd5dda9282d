"""The Fig. 4.3 scenario of ``ch4_safe_grid``: Config, the start, goal, headings, wind field and
the initial states of the rollouts.

Shared by :mod:`experiments.ch4_safe_grid.run` and :mod:`experiments.ch4_safe_grid.report`.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import numpy as np

from experiments.framework.config import check_at_least, check_nested
from safejax.dslap import grid as _grid
from safejax.dslap.config import Config as PlannerConfig
from safejax.envs import wind, zermelo

HEADINGS = (0.0, math.pi / 2, -math.pi / 2, math.pi)
HEADING_NAMES = ("0", "pi/2", "-pi/2", "pi")
START = (20.0, 80.0, math.pi / 2)  # robot 1 of the base layout (spec §4.7)
GOAL = (80.0, 20.0)
SEGMENTS_PER_CALL = 5  # Execute steps per device call between refills of the rollout slots


@dataclasses.dataclass(frozen=True)
class Config:
    """Configuration of the Fig. 4.3 study (defaults = paper scale, spec §4.6).

    Attributes:
      planner: dSLAP's constants (``dslap.config.Config``, Sec. 4.5 defaults): its method is the
        disturbance provider (``dslap.config.METHODS``; "dslap" or "known" for the figure;
        "robust" is also sound, "vanilla" ignores the wind), its exit_rule "grid" (default) or
        "position" (a box that leaves the domain by position is an exit; choices C16); its eps
        is the Execute step.
      r_w: mean wind as a fraction of the boat speed; wind_seed: PRNG seed of the field.
      n_region: initial positions per axis of the safe-region lattice (paper 100).
      t_roll: rollout horizon (s), a multiple of the Execute step eps = 2 s (choice 800).
      batch: rollouts per device call.
      p: grid level of the frozen plan X_safe,1 (paper 5).
      x64: run in float64.
    """

    planner: PlannerConfig = PlannerConfig()
    r_w: float = 0.2
    wind_seed: int = 0
    n_region: int = 100
    t_roll: float = 800.0
    batch: int = 2048
    p: int = 5
    x64: bool = True

    def __post_init__(self):
        check_nested("planner", self.planner, zermelo.Params())
        if not 0.0 < self.r_w <= 1.0:
            raise ValueError(f"r_w: expected a value in (0, 1], got {self.r_w}")
        if self.wind_seed < 0:
            raise ValueError(f"wind_seed: expected an integer >= 0, got {self.wind_seed}")
        check_at_least(self, ("n_region",), 2)
        check_at_least(self, ("batch",))
        eps = self.planner.eps
        steps = self.t_roll / eps
        if not (self.t_roll > 0 and abs(steps - round(steps)) < 1e-9):
            raise ValueError(f"t_roll: expected a positive multiple of {eps} s, got {self.t_roll}")
        if not 3 <= self.p <= 6:
            raise ValueError(f"p: expected a grid level in 3..6, got {self.p}")


def field_of(config: Config) -> wind.WindField:
    """The wind field of the study."""
    return wind.sample(jax.random.PRNGKey(config.wind_seed), config.r_w)


def heading_index(g: _grid.Grid, theta: float) -> int:
    """Grid index of a heading (rad) on the periodic axis (pi is the cell of -pi)."""
    k = (theta / math.pi - g.origin[2]) / g.h
    return int(round(k)) % g.shape[2]


def in_obstacle(params: zermelo.Params, q):
    """Whether positions q (..., 2) (m) lie in the closed obstacle box (NumPy, float64)."""
    return zermelo.in_obstacle(params, np.asarray(q))


def initial_states(config: Config, chunk: int):
    """Grid states (N1 N2, 3) and region lattice states (n_region^2, 3) of one heading (m, rad)."""
    g = _grid.make_grid(config.p)
    k = heading_index(g, HEADINGS[chunk])
    pts = np.asarray(_grid.points(g))[:, :, k].reshape(-1, 3)
    grid_x = np.concatenate([pts[:, :2] * zermelo.Params().domain, pts[:, 2:] * math.pi], axis=1)
    n, D = config.n_region, zermelo.Params().domain
    c = (np.arange(n) + 0.5) * D / n
    X1, X2 = np.meshgrid(c, c, indexing="ij")
    region_x = np.stack([X1.ravel(), X2.ravel(), np.full(n * n, HEADINGS[chunk])], axis=1)
    return grid_x, region_x, k
