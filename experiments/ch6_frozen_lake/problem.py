"""The problem of ``ch6_frozen_lake``: its ``Config`` (``BaseConfig`` with the Frozen Lake
defaults), the task family and the task sequences of one seed (``family``, ``tasks``, read
by ``experiments._ch6.run``)."""

from __future__ import annotations

import dataclasses

from experiments._ch6 import protocol
from safejax.rl import meta_tasks


@dataclasses.dataclass(frozen=True)
class Config(protocol.BaseConfig):
    """``BaseConfig`` with the Frozen Lake defaults (spec §4.6) and the map settings.

    Attributes:
      size: map side; slippery: Gymnasium's slippery dynamics; keep: flip-chain keep probability.
    """

    size: int = 4
    slippery: bool = False
    keep: float = 0.2

    def __post_init__(self):
        super().__post_init__()
        if self.size < 2:
            raise ValueError(f"size: expected an integer >= 2, got {self.size}")
        if not 0.0 <= self.keep <= 1.0:
            raise ValueError(f"keep: expected a probability, got {self.keep}")


def family(config: Config):
    return meta_tasks.frozen_lake_env(
        config.size, eps=config.eps, horizon=config.horizon, gamma=config.gamma
    )


def tasks(config: Config, key):
    """(training maps, test maps, the test maps' predecessors)."""
    return meta_tasks.frozen_lake_chain(
        key,
        config.K,
        config.n_test,
        size=config.size,
        is_slippery=config.slippery,
        keep=config.keep,
    )
