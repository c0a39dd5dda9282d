"""Reproduction of Fig. 6.1 (a): online safe meta-RL on Frozen Lake maps from a Markov chain.

4x4 maps of the flip chain (keep 0.2, validity check), non-slippery by default (``slippery``
for the eps > 0 variants), tabular logits, the tabular CRPO step as ``U``, hard masking
(eps = 0) — spec ch6 §4.2. Each seed draws its own training chain and a test chain that
continues from the last training map; the meta policies are conditioned on the previous map.
The four methods share the seed's maps and keys (``experiments.ch6_common``).
"""

from __future__ import annotations

import dataclasses

from experiments import ch6_common, ch6_report
from safejax.rl import meta_tasks

DESCRIPTION = "Ch.6 Fig. 6.1(a): masked FTLPP vs Meta SRL, masked FTML, SAILR on Frozen Lake"
TRACED = ()
NAN_METRICS = ch6_common.NAN_METRICS
JIT_SIMULATE = False


@dataclasses.dataclass(frozen=True)
class Config(ch6_common.BaseConfig):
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


num_chunks = ch6_common.num_chunks
simulate = ch6_common.simulate_for(__name__)


def summarize(config: Config, outputs, extras):
    dyn = "slippery" if config.slippery else "non-slippery"
    notes = (
        f"Frozen Lake {config.size}x{config.size}, {dyn}, eps = {config.eps:g}, H = "
        f"{config.horizon}; reward = undiscounted episode return (2 at the goal), the "
        "discounted return is in metrics.json (`discounted_vs_tasks`)."
    )
    return ch6_report.summarize(
        config, outputs, extras, title="Fig. 6.1 (a) Frozen Lake", notes=notes
    )
