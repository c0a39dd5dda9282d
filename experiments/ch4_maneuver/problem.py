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

from experiments.framework.config import check_at_least
from safejax.envs import wind, zermelo
from safejax.planning import dslap

DESCRIPTION = "Ch.4 Figs. 4.4-4.5: dSLAP vs Robust / Vanilla / Known, multi-robot Monte Carlo"
TRACED = ()
NAN_METRICS = ("mean_arrival_time.*",)  # nan where no robot of a team size arrived

SLOTS = np.concatenate(zermelo.swap_layout(), axis=1)  # (8, 5): start (x, y, heading), goal


_DSLAP = dslap.Config()  # one source of each default: the library's config


@dataclasses.dataclass(frozen=True)
class Config:
    """The study's size (defaults = paper scale: 10 r_w x 60 fields x 5 sizes x 10 configs).

    Attributes:
      methods: subset of ``dslap.METHODS``.
      r_w: mean wind ratios.  n_fields: fields per r_w.  n_configs: configurations.
      team_sizes: numbers of robots (<= 8).
      k_max: iterations (the horizon is (k_max + 1) xi).
      eps, gamma: dSLAP's inner step and reliability factor.
      xi: the iteration length (s; the thesis's 8).
      baseline_m: the rate bound of Vanilla and Robust ("own_model", Alg. 5, or "true_wind";
        ``dslap.Config.baseline_m``).
      p_init, p_max: grid levels (the thesis: 4 and 5; we start at 5, choices C15: at p = 4
        ICA floods every lower-priority robot's grid; smaller for tests).
      batch: scenarios per device call.
      x64: run in float64.
    """

    methods: tuple[str, ...] = dslap.METHODS
    r_w: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
    n_fields: int = 60
    n_configs: int = 10
    team_sizes: tuple[int, ...] = (1, 2, 4, 6, 8)
    k_max: int = _DSLAP.k_max
    eps: float = _DSLAP.eps
    gamma: float = _DSLAP.gamma
    xi: float = _DSLAP.xi
    baseline_m: str = _DSLAP.baseline_m
    p_init: int = 5
    p_max: int = _DSLAP.p_max
    batch: int = 8
    x64: bool = True

    def __post_init__(self):
        for m in self.methods:
            if m not in dslap.METHODS:
                raise ValueError(f"methods: expected names from {dslap.METHODS}, got {m!r}")
        if not self.methods or not self.r_w or not self.team_sizes:
            raise ValueError("methods, r_w, team_sizes: expected non-empty tuples")
        if any(not r > 0 for r in self.r_w):
            raise ValueError(f"r_w: expected ratios > 0, got {self.r_w}")
        if any(not 1 <= n <= len(SLOTS) for n in self.team_sizes):
            raise ValueError(
                f"team_sizes: expected sizes in 1..{len(SLOTS)}, got {self.team_sizes}"
            )
        check_at_least(self, ("n_fields", "n_configs", "k_max", "batch"))
        dslap.check_config(self.planner("dslap"), zermelo.Params())

    def planner(self, method: str) -> dslap.Config:
        return dslap.Config(
            method=method,
            eps=self.eps,
            xi=self.xi,
            gamma=self.gamma,
            baseline_m=self.baseline_m,
            k_max=self.k_max,
            p_init=self.p_init,
            p_max=self.p_max,
        )


def num_chunks(config: Config) -> int:
    return len(config.methods) * len(config.r_w)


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
