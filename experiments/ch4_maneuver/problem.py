"""The scenarios of ``ch4_maneuver`` (spec ch4 §4.7): Config, the eight ring slots, the
configurations (slot orders) and the wind fields of each r_w.

Shared by :mod:`experiments.ch4_maneuver.run`, :mod:`experiments.ch4_maneuver.report` and
``experiments.ch4_timing`` (configuration 0 of the 8-robot ring).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from experiments.framework.config import FIXED, check_at_least, check_nested
from safejax import dslap
from safejax.dslap.config import Config as PlannerConfig
from safejax.envs import wind, zermelo

SLOTS = np.concatenate(zermelo.swap_layout(), axis=1)  # (8, 5): start (x, y, heading), goal


@dataclasses.dataclass(frozen=True)
class Config:
    """The study's size (defaults = paper scale: 10 r_w x 60 fields x 5 sizes x 10 configs).

    Attributes:
      methods: subset of ``dslap.config.METHODS``.
      r_w: mean wind ratios.  n_fields: fields per r_w.  n_configs: configurations.
      team_sizes: numbers of robots (<= 8).
      planner: the constants of every method's planner (``dslap.config.Config``; its method is
        the chunk's): k_max iterations (the horizon is (k_max + 1) xi), eps and gamma dSLAP's
        inner step and reliability factor, xi the iteration length (s; the thesis's 8),
        baseline_m the rate bound of Vanilla and Robust ("own_model", Alg. 5, or
        "true_wind"), p_init and p_max the grid levels (the thesis: 4 and 5; we start at 5,
        choices C15: at p = 4 ICA floods every lower-priority robot's grid; smaller for tests).
      batch: scenarios per device call.
      x64: run in float64.
    """

    methods: tuple[str, ...] = dslap.config.METHODS
    r_w: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
    n_fields: int = 60
    n_configs: int = 10
    team_sizes: tuple[int, ...] = (1, 2, 4, 6, 8)
    planner: PlannerConfig = dataclasses.field(
        default=PlannerConfig(p_init=5),
        metadata={FIXED: {"method": "set per chunk from methods"}},
    )
    batch: int = 8
    x64: bool = True

    def __post_init__(self):
        for m in self.methods:
            if m not in dslap.config.METHODS:
                raise ValueError(f"methods: expected names from {dslap.config.METHODS}, got {m!r}")
        if not self.methods or not self.r_w or not self.team_sizes:
            raise ValueError("methods, r_w, team_sizes: expected non-empty tuples")
        if any(not r > 0 for r in self.r_w):
            raise ValueError(f"r_w: expected ratios > 0, got {self.r_w}")
        if any(not 1 <= n <= len(SLOTS) for n in self.team_sizes):
            raise ValueError(
                f"team_sizes: expected sizes in 1..{len(SLOTS)}, got {self.team_sizes}"
            )
        check_at_least(self, ("n_fields", "n_configs", "planner.k_max", "batch"))
        object.__setattr__(self, "planner", self.planner._replace(method="dslap"))
        check_nested("planner", self.planner, zermelo.Params())


def configuration(c: int) -> np.ndarray:
    """Slot order of configuration c (identity for c = 0)."""
    if c == 0:
        return np.arange(len(SLOTS))
    return np.random.default_rng(c).permutation(len(SLOTS))


def fields(config: Config, r_index: int, seed: int = 0):
    """The ``n_fields`` wind fields of one r_w (a batched ``WindField``)."""
    base = jax.random.fold_in(jax.random.PRNGKey(seed), r_index)
    keys = jnp.stack([jax.random.fold_in(base, f) for f in range(config.n_fields)])
    r_w = config.r_w[r_index]
    return jax.vmap(lambda k: wind.sample(k, r_w))(keys)
