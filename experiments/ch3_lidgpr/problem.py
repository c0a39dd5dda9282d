"""The Sec. 3.5 scenario of ``ch3_lidgpr``: Config, the grid / trajectories / graphs, the signal
variance (the chapter's sigma_f^2).

Shared by :mod:`experiments.ch3_lidgpr.run` (simulate, measure) and the package's record.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax
import jax.numpy as jnp

from experiments.framework.config import FIXED, check_at_least
from safejax import lidgpr
from safejax.consensus import graphs
from safejax.lidgpr import LiDGPRConfig, scenarios

# fusion weights of the LiDGPR (NN) runs; agent-based GPR (NN) / (full) are the local parts of the
# LiDGPR (NN) / (full) runs.
NN_WEIGHTS = ("theory", "unit")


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
      variance: signal variance, the chapter's sigma_f^2 (rule "fixed", choices A4).
      variance_rule: "fixed" uses variance; "eq3.4" / "eq3.4_minus" choose it per run by (3.4).
      lengthscale: RBF length scale (0.5: k = sigma_f^2 exp(-2|z - z'|^2)).
      lidgpr: LiDGPR's settings (``lidgpr.LiDGPRConfig``): its fodac_delay, 0 or 1 (choices
        A1); the fusion weight and the local part are set per run (``NN_WEIGHTS``, full).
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
    variance: float = 3.0
    variance_rule: Literal["fixed", "eq3.4", "eq3.4_minus"] = "fixed"
    lengthscale: float = 0.5
    lidgpr: LiDGPRConfig = dataclasses.field(
        default=LiDGPRConfig(),
        metadata={
            FIXED: {
                "fusion_weight": "set per run: LiDGPR (NN) with each of NN_WEIGHTS",
                "local": "set per run: LiDGPR (NN) and LiDGPR (full)",
                "capacity": "set from T for LiDGPR (full)",
            }
        },
    )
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
        for name in ("snr", "noise_max", "variance", "lengthscale"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected a value > 0, got {getattr(self, name)}")
        for name in ("timing_points", "timing_full_points"):
            if len(getattr(self, name)) < 2 or min(getattr(self, name)) < 1:
                raise ValueError(f"{name}: expected at least two sizes >= 1")
        # the FIXED keys at the library's defaults; each run sets its own (run.py)
        base = dataclasses.replace(self.lidgpr, fusion_weight="theory", local="nn", capacity=None)
        object.__setattr__(self, "lidgpr", base)


def _problem(config: Config, dtype=jnp.float32):
    ZS = scenarios.grid(config.grid_per_side, dtype=dtype)
    agg = scenarios.subgrid_indices(config.grid_per_side, config.agg_stride)
    Z_traj = scenarios.spiral_trajectories(config.T, dtype=dtype)
    t = jnp.arange(config.T)  # step t + 1 mixes with A(t)
    W_seq = jax.vmap(lambda s: graphs.lidgpr_alternating(s, dtype))(t)
    return ZS, agg, Z_traj, W_seq


def _variance(config: Config, noise_var, variance):
    if config.variance_rule == "fixed":
        return jnp.asarray(variance, noise_var.dtype)
    return lidgpr.choose_variance(noise_var, config.variance_rule)
