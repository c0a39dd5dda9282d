"""The Sec. 3.5 scenario of ``ch3_lidgpr``: Config, the grid / trajectories / graphs, sigma_f^2.

Shared by :mod:`experiments.ch3_lidgpr.run` (simulate, measure) and the package ``__init__``.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax
import jax.numpy as jnp

from experiments.framework.config import check_at_least
from safejax import lidgpr
from safejax.consensus import graphs
from safejax.lidgpr import scenarios

DESCRIPTION = "Ch.3 Sec. 3.5: LiDGPR (NN) vs five benchmarks, 4 robots, Figs. 3.2-3.5"
TRACED = ("sigma_f2", "snr")
# E4 compares the variance gain near other robots' samples with the gain elsewhere; on a small
# grid (a reduced --set) one of the two sets can be empty and its mean is nan.
NAN_METRICS = ("checks.E4_gain_near_other_robots_vs_elsewhere.*",)

# fusion weights of the LiDGPR (NN) runs; agent-based GPR (NN) / (full) are the local parts of the
# LiDGPR (NN) / (full) runs.
NN_WEIGHTS = ("theory", "unit")


_LIDGPR = lidgpr.LiDGPRConfig()  # one source of each default: the library's config


@dataclasses.dataclass(frozen=True)
class Config:
    """Configuration of the Sec. 3.5 study (defaults = paper scale, T per choices A6).

    Attributes:
      n_signals: number of random signals (chunks).
      n_reps: noise repetitions per signal (vmapped).
      T: horizon (iterations = local data size).
      grid_per_side: Z* is a grid_per_side^2 grid on [1, 10]^2 (40 -> 1600 points).
      agg_stride: Z_agg = Z*[::agg_stride, ::agg_stride] (2 -> 400 points).
      snr: signal-to-noise ratio (choices A7).
      noise_max: noise variances ~ U(0, noise_max) per agent and run (choices A5).
      sigma_f2: signal variance (rule "fixed", choices A4).
      sigma_f2_rule: "fixed" uses sigma_f2; "eq3.4" / "eq3.4_minus" choose it per run by (3.4).
      lengthscale: RBF length scale (0.5: k = sigma_f2 exp(-2|z - z'|^2)).
      fodac_delay: 0 or 1 (choices A1).
      timing_points: local data sizes t at which the step time of LiDGPR (NN) is measured.
      timing_full_points: local data sizes for the LiDGPR (full) timing (cubic growth).
      timing_reps: repetitions per timing point (median taken).
    """

    n_signals: int = 10
    n_reps: int = 10
    T: int = 50
    grid_per_side: int = 40
    agg_stride: int = 2
    snr: float = 2.0
    noise_max: float = 0.25
    sigma_f2: float = 3.0
    sigma_f2_rule: Literal["fixed", "eq3.4", "eq3.4_minus"] = "fixed"
    lengthscale: float = 0.5
    fodac_delay: int = _LIDGPR.fodac_delay
    timing_points: tuple = (100, 250, 500, 1000)
    timing_full_points: tuple = (25, 50, 100, 200)
    timing_reps: int = 20

    def __post_init__(self):
        check_at_least(self, ("n_signals", "n_reps", "T", "timing_reps"))
        if self.T < 2:
            raise ValueError(f"T: expected at least 2 iterations, got {self.T}")
        if self.grid_per_side < 2:
            raise ValueError(f"grid_per_side: expected >= 2, got {self.grid_per_side}")
        if not 1 <= self.agg_stride <= self.grid_per_side:
            raise ValueError(f"agg_stride: expected 1..grid_per_side, got {self.agg_stride}")
        for name in ("snr", "noise_max", "sigma_f2", "lengthscale"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected a value > 0, got {getattr(self, name)}")
        if self.fodac_delay not in (0, 1):
            raise ValueError(f"fodac_delay: expected 0 or 1, got {self.fodac_delay}")
        for name in ("timing_points", "timing_full_points"):
            if len(getattr(self, name)) < 2 or min(getattr(self, name)) < 1:
                raise ValueError(f"{name}: expected at least two sizes >= 1")


def num_chunks(config: Config) -> int:
    return config.n_signals


def _problem(config: Config, dtype=jnp.float32):
    ZS = scenarios.grid(config.grid_per_side, dtype=dtype)
    agg = scenarios.subgrid_indices(config.grid_per_side, config.agg_stride)
    Z_traj = scenarios.spiral_trajectories(config.T, dtype=dtype)
    t = jnp.arange(config.T)  # step t + 1 mixes with A(t)
    W_seq = jax.vmap(lambda s: graphs.lidgpr_alternating(s, dtype))(t)
    return ZS, agg, Z_traj, W_seq


def _sigma_f2(config: Config, noise_var, sigma_f2):
    if config.sigma_f2_rule == "fixed":
        return jnp.asarray(sigma_f2, noise_var.dtype)
    return lidgpr.choose_sigma_f2(noise_var, config.sigma_f2_rule)
