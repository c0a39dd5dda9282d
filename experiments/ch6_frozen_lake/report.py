"""``summarize`` of ``ch6_frozen_lake``: this experiment's title and notes on the shared Fig. 6.1
report (``experiments._ch6.report``)."""

from __future__ import annotations

from experiments._ch6 import report as ch6_report
from experiments.ch6_frozen_lake.problem import Config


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
