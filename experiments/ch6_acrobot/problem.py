"""The problem of ``ch6_acrobot``: its ``Config`` (``BaseConfig`` with the Acrobot
defaults), the task family and the task sequences of one seed (``family``, ``tasks``, read
by ``experiments._ch6.run``)."""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax

from experiments._ch6 import protocol
from safejax.rl import meta_tasks
from safejax.rl.adapt import AdaptConfig
from safejax.rl.ftlpp import FTLPPConfig, Revisit
from safejax.rl.meta_baselines.ftml import FTMLConfig
from safejax.rl.meta_baselines.meta_srl import MetaSRLConfig


@dataclasses.dataclass(frozen=True)
class Config(protocol.BaseConfig):
    """``BaseConfig`` with the Acrobot defaults (spec §4.6).

    Attributes:
      task_scale: standard deviation of the task noise n.
    """

    eps: float = 0.5
    horizon: int = 200
    final_steps: int = 20
    condition_on: Literal["previous", "current"] = "current"
    adapt: AdaptConfig = AdaptConfig(rule="pg", episodes=10, lr=0.1, cost_limit=0.5)
    n_eval: int = 10
    ftlpp: FTLPPConfig = protocol.settings(
        "ftlpp", FTLPPConfig(sigma0=1e-3, alpha0=1e-4, q_hidden=(256, 128, 128))
    )
    ftml: FTMLConfig = protocol.settings("ftml", FTMLConfig(n_in=10, n_out=10, meta_lr=1e-3))
    meta_srl: MetaSRLConfig = protocol.settings("meta_srl", MetaSRLConfig(meta_update="average"))
    revisit: Revisit = Revisit(tasks=10, epochs=6)  # the authors' Acrobot schedule
    task_scale: float = 0.2

    def episode_bound(self) -> float:
        """The violation is the unsafe action itself (S-bar is empty): the mask gives it at most
        eps/(2H) per step, so an episode violates with probability <= 1 - (1 - eps/2H)^H."""
        return 1.0 - (1.0 - self.eps / (2 * self.horizon)) ** self.horizon

    def __post_init__(self):
        super().__post_init__()
        if not self.task_scale >= 0:
            raise ValueError(f"task_scale: expected >= 0, got {self.task_scale}")


def family(config: Config):
    return meta_tasks.acrobot_env(eps=config.eps, horizon=config.horizon, gamma=config.gamma)


def tasks(config: Config, key):
    """(training tasks, test tasks, test tasks): i.i.d. tasks, conditioned on themselves."""
    k_train, k_test = jax.random.split(key)
    train = meta_tasks.acrobot_tasks(k_train, config.K, config.task_scale)
    test = meta_tasks.acrobot_tasks(k_test, config.n_test, config.task_scale)
    return train, test, test
