"""The problem of ``ch6_zermelo``: its ``Config`` (``BaseConfig`` with the Zermelo boat
defaults), the task family and the task sequences of one seed (``family``, ``tasks``, read
by ``experiments._ch6.run``)."""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax

from experiments._ch6 import protocol
from safejax.rl import meta_zermelo

DESCRIPTION = "Ch.6 extension: masked FTLPP vs Meta SRL on the Zermelo boat (masks from dSLAP)"
TRACED = ()
NAN_METRICS = protocol.NAN_METRICS


@dataclasses.dataclass(frozen=True)
class Config(protocol.BaseConfig):
    """``BaseConfig`` with the boat defaults.

    Attributes:
      r_w_lo, r_w_hi: range of the tasks' mean wind ratio.
      grid_p, n_headings: the mask grid (2^p + 1 points per axis, heading cells).
      substeps: RK4 steps of 0.05 s per environment step.
    """

    methods: tuple[str, ...] = ("masked_ftlpp", "meta_srl")
    horizon: int = 60
    gamma: float = 0.95
    final_steps: int = 10
    condition_on: Literal["previous", "current"] = "current"
    adapt_rule: Literal["tabular", "pg"] = "pg"
    adapt_episodes: int = 10
    adapt_lr: float = 0.05
    adapt_cost_limit: float = 0.05
    n_eval: int = 10
    ftlpp_sigma0: float = 1e-3
    ftlpp_alpha0: float = 1e-4
    meta_srl_update: Literal["visitation", "last"] = "last"
    r_w_lo: float = 0.2
    r_w_hi: float = 0.6
    grid_p: int = 5
    n_headings: int = 32
    substeps: int = 40

    def __post_init__(self):
        super().__post_init__()
        if not 0 < self.r_w_lo <= self.r_w_hi:
            raise ValueError(f"r_w_lo: expected 0 < r_w_lo <= r_w_hi, got {self.r_w_lo}")

    def boat(self) -> meta_zermelo.BoatConfig:
        return meta_zermelo.boat_config(
            p=self.grid_p, n_headings=self.n_headings, substeps=self.substeps
        )


def family(config: Config):
    return meta_zermelo.zermelo_env(
        eps=config.eps, horizon=config.horizon, gamma=config.gamma, cfg=config.boat()
    )


def tasks(config: Config, key):
    """(training tasks, test tasks, test tasks): i.i.d. wind fields."""
    k_train, k_test = jax.random.split(key)
    rng = (config.r_w_lo, config.r_w_hi)
    train = meta_zermelo.zermelo_tasks(k_train, config.K, r_w_range=rng, cfg=config.boat())
    test = meta_zermelo.zermelo_tasks(k_test, config.n_test, r_w_range=rng, cfg=config.boat())
    return train, test, test


num_chunks = protocol.num_chunks
