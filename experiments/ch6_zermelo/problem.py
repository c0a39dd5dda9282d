"""The problem of ``ch6_zermelo``: its ``Config`` (``BaseConfig`` with the Zermelo boat
defaults), the task family and the task sequences of one seed (``family``, ``tasks``, read
by ``experiments._ch6.run``)."""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax

from experiments._ch6 import protocol
from experiments.framework.config import check_nested
from safejax.rl import meta_zermelo
from safejax.rl.adapt import AdaptConfig
from safejax.rl.ftlpp import FTLPPConfig
from safejax.rl.meta_baselines.meta_srl import MetaSRLConfig
from safejax.rl.meta_zermelo import BoatConfig


@dataclasses.dataclass(frozen=True)
class Config(protocol.BaseConfig):
    """``BaseConfig`` with the boat defaults.

    Attributes:
      r_w_lo, r_w_hi: range of the tasks' mean wind ratio.
      boat: the family (``meta_zermelo.BoatConfig``): the mask grid (``p``: 2^p + 1 points
        per axis, ``n_headings`` heading cells), ``substeps`` RK4 steps of 0.05 s per
        environment step, start, goal, bonus, the tasks' wind caps.
    """

    methods: tuple[str, ...] = ("masked_ftlpp", "meta_srl")
    horizon: int = 60
    gamma: float = 0.95
    final_steps: int = 10
    condition_on: Literal["previous", "current"] = "current"
    adapt: AdaptConfig = AdaptConfig(rule="pg", episodes=10, lr=0.05, cost_limit=0.05)
    n_eval: int = 10
    ftlpp: FTLPPConfig = protocol.settings("ftlpp", FTLPPConfig(sigma0=1e-3, alpha0=1e-4))
    meta_srl: MetaSRLConfig = protocol.settings("meta_srl", MetaSRLConfig(meta_update="last"))
    r_w_lo: float = 0.2
    r_w_hi: float = 0.6
    boat: BoatConfig = BoatConfig()

    def __post_init__(self):
        super().__post_init__()
        if not 0 < self.r_w_lo <= self.r_w_hi:
            raise ValueError(f"r_w_lo: expected 0 < r_w_lo <= r_w_hi, got {self.r_w_lo}")
        if self.meta_srl.meta_update not in ("visitation", "last"):
            raise ValueError(
                "meta_srl.meta_update: expected 'visitation' or 'last', got "
                f"{self.meta_srl.meta_update!r}"
            )
        check_nested("boat", self.boat)


def family(config: Config):
    return meta_zermelo.zermelo_env(
        eps=config.eps, horizon=config.horizon, gamma=config.gamma, cfg=config.boat
    )


def tasks(config: Config, key):
    """(training tasks, test tasks, test tasks): i.i.d. wind fields."""
    k_train, k_test = jax.random.split(key)
    rng = (config.r_w_lo, config.r_w_hi)
    train = meta_zermelo.zermelo_tasks(k_train, config.K, r_w_range=rng, cfg=config.boat)
    test = meta_zermelo.zermelo_tasks(k_test, config.n_test, r_w_range=rng, cfg=config.boat)
    return train, test, test
