"""Claim C3 at matched budgets: test reward against the cumulative environment samples a method
has spent.

Masked FTLPP as printed (Alg. 11) adds one tuple per round, so its meta samples are few; masked
FTML re-queries past tasks' simulators; FTLPP + revisits (``ftlpp_revisits``, the authors'
schedule, ``ftlpp.Revisit``) re-runs past tasks and counts every step as a meta sample. The
left-panel reward at ``k = 0, eval_every, ..., K`` training tasks is placed at the samples (all
kinds: adaptation, evaluation, meta) spent in the first ``k`` rounds. For each pair of
``PAIRS`` both methods are read at the smaller of their two total budgets (so both spent it),
each off its own curve by linear interpolation per seed, and a paired one-sided t test over
seeds decides "holds" / "fails" / "not shown" (``checks.verdict``).
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from experiments._ch6.checks import _claim, _curves
from experiments._ch6.protocol import METHODS

COMPARED = ("masked_ftlpp", "ftlpp_revisits", "masked_ftml")  # the methods of the panel


def curves(config, outputs) -> dict:
    """{method: (samples (seeds, E), reward (seeds, E))} at the left-panel points."""
    out = {}
    for m in COMPARED:
        if m not in outputs:
            continue
        ks, reward = _curves(config, outputs, m, "reward_vs_tasks")
        per_round = np.asarray(outputs[m]["round_samples"], float).sum(-1)  # (seeds, K)
        cum = np.concatenate([np.zeros(per_round.shape[:1] + (1,)), per_round.cumsum(-1)], -1)
        out[m] = (cum[:, ks], reward)
    return out


def at_budget(samples, reward, budget):
    """Per-seed reward at ``budget`` samples (linear interpolation; nan past the curve's end)."""
    return np.array(
        [
            np.interp(budget, s, r) if budget <= s[-1] else np.nan
            for s, r in zip(samples, reward, strict=True)
        ]
    )


# (a, b, claim): the paired claim "a's reward >= b's at the smaller of their two budgets"
PAIRS = (
    ("masked_ftlpp", "masked_ftml", "masked FTLPP >= masked FTML at equal samples (C3)"),
    ("ftlpp_revisits", "masked_ftml", "FTLPP + revisits >= masked FTML at equal samples (C3)"),
    ("ftlpp_revisits", "masked_ftlpp", "revisits help FTLPP at equal samples (ours)"),
)


def reward_vs_samples(config, outputs) -> dict:
    """The ``reward_vs_samples`` metrics: per method the mean curve (``samples``, ``reward``),
    and under ``matched`` per pair of ``PAIRS`` both rewards at the smaller of the two methods'
    total budgets (mean over seeds), their paired difference and its one-sided t test."""
    cur = curves(config, outputs)
    out = {
        m: {"samples": [float(v) for v in s.mean(0)], "reward": [float(v) for v in r.mean(0)]}
        for m, (s, r) in cur.items()
    }
    matched = {}
    for a, b, claim in PAIRS:
        if a not in cur or b not in cur:
            continue
        budget = float(min(cur[a][0][:, -1].min(), cur[b][0][:, -1].min()))  # every seed spent it
        ra, rb = at_budget(*cur[a], budget), at_budget(*cur[b], budget)
        test = _claim(ra - rb)
        matched[f"{a}_vs_{b}"] = {
            "claim": claim,
            "budget": budget,
            a: float(ra.mean()),
            b: float(rb.mean()),
            "diff": float(np.mean(ra - rb)),
            "p_value": test["p_value"],
            "verdict": test["verdict"],
        }
    out["matched"] = matched
    return out


def figure(config, outputs, title):
    """Reward against cumulative environment samples (log x), mean over seeds."""
    cur = curves(config, outputs)
    fig = Figure(figsize=(5.5, 3.6))
    ax = fig.subplots()
    for m, (s, r) in cur.items():
        x = np.maximum(s.mean(0), 1.0)
        ax.plot(x, r.mean(0), label=METHODS[m].label, ms=3, **METHODS[m].style)
    ax.set_xscale("log")
    ax.set_xlabel("cumulative environment samples (all kinds; k = 0 drawn at 1)")
    ax.set_ylabel("test reward")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig
