"""The problem of ``ch6_acrobot``: its ``Config`` (``BaseConfig`` with the Acrobot
defaults), the task family and the task sequences of one seed (``family``, ``tasks``, read
by ``experiments._ch6.run``)."""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax

from experiments._ch6 import protocol
from safejax.rl import meta_tasks

DESCRIPTION = "Ch.6 Fig. 6.1(b): masked FTLPP vs Meta SRL, masked FTML, SAILR on Acrobot"
TRACED = ()
NAN_METRICS = protocol.NAN_METRICS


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
    adapt_rule: Literal["tabular", "pg"] = "pg"
    adapt_episodes: int = 10
    adapt_lr: float = 0.1
    adapt_cost_limit: float = 0.5
    n_eval: int = 10
    ftlpp_sigma0: float = 1e-3
    ftlpp_alpha0: float = 1e-4
    ftlpp_q_hidden: tuple[int, ...] = (256, 128, 128)
    ftml_n_in: int = 10
    ftml_n_out: int = 10
    ftml_meta_lr: float = 1e-3
    meta_srl_update: Literal["visitation", "average", "last"] = "average"
    revisit_tasks: int = 10  # the authors' Acrobot schedule: 10 past tasks x 6 epochs
    revisit_epochs: int = 6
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


num_chunks = protocol.num_chunks
