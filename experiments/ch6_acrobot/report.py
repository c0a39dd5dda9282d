"""``summarize`` of ``ch6_acrobot``: this experiment's title and notes on the shared Fig. 6.1
report (``experiments._ch6.report``)."""

from __future__ import annotations

from experiments._ch6 import report as ch6_report
from experiments.ch6_acrobot.problem import Config


def summarize(config: Config, outputs, extras):
    notes = (
        f"Acrobot, eps = {config.eps:g}, H = {config.horizon}, direction-0 rule; reward = "
        "discounted return (gamma = 0.9) of y + 2 per step. The per-episode unsafe rate of any "
        f"masked policy is at most 1 - (1 - eps/(2H))^H = "
        f"{1 - (1 - config.eps / (2 * config.horizon)) ** config.horizon:.3f}."
    )
    return ch6_report.summarize(config, outputs, extras, title="Fig. 6.1 (b) Acrobot", notes=notes)
