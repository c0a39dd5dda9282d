"""``summarize`` of ``ch6_zermelo``: this experiment's title and notes on the shared Fig. 6.1
report (``experiments._ch6.report``)."""

from __future__ import annotations

from experiments._ch6 import report as ch6_report
from experiments.ch6_zermelo.problem import Config


def summarize(config: Config, outputs, extras):
    notes = (
        f"Zermelo boat (not in the thesis): r_w ~ U({config.r_w_lo:g}, {config.r_w_hi:g}) per "
        f"task, eps = {config.eps:g}, H = {config.horizon} steps of "
        f"{0.05 * config.boat.substeps:g} s, mask grid {2**config.boat.p + 1}^2 x "
        f"{config.boat.n_headings} headings; reward = metres of "
        "progress to the goal (+10 on arrival), undiscounted; unsafe = obstacle or leaving the "
        "domain. The thesis has no such experiment: there is no paper number to compare."
    )
    return ch6_report.summarize(
        config, outputs, extras, title="Masked FTLPP on the Zermelo boat", notes=notes
    )
