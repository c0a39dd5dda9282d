"""Metrics, figure and report of the ``ch4_timing`` reproduction (Tables 4.1 and 4.2).

Imports :mod:`experiments.ch4_timing.problem` only, never its simulate module (run.py).
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from experiments.ch4_timing.problem import PHASES
from experiments.framework.report import Results, first_seed, paper_vs_ours_table

# Table 4.1: robot -> (total, SL, Discrete+OCA, ICA, AL) as (mean, std) seconds
PAPER_41 = {
    1: ((5.71, 0.45), (0.84, 7.87e-3), (4.26, 0.12), (6.03e-3, 1.85e-3), (0.61, 0.32)),
    2: ((5.93, 0.47), (0.81, 0.01), (4.21, 0.06), (0.06, 0.03), (0.85, 0.41)),
    3: ((5.69, 0.34), (0.82, 1.43e-3), (4.14, 0.04), (0.14, 0.01), (0.58, 0.32)),
    4: ((5.18, 0.14), (0.82, 2.03e-3), (4.01, 0.04), (0.16, 0.09), (0.20, 0.15)),
    5: ((5.90, 0.35), (0.82, 0.01), (4.30, 0.08), (0.23, 0.03), (0.54, 0.27)),
    6: ((5.66, 1.29), (0.88, 0.16), (4.55, 1.08), (0.13, 0.11), (0.10, 0.13)),
    7: ((5.94, 0.99), (0.88, 0.10), (4.49, 0.65), (0.19, 0.10), (0.38, 0.38)),
    8: ((5.94, 1.14), (0.88, 0.13), (4.65, 0.83), (0.29, 0.07), (0.12, 0.22)),
}
# Table 4.2: team size -> wall time per iteration per robot (mean, std)
PAPER_42 = {
    1: (5.837, 0.085),
    2: (5.843, 0.118),
    4: (5.830, 0.102),
    6: (5.832, 0.129),
    8: (5.839, 0.119),
}


def _ms(x):
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if not x.size:
        return [float("nan"), float("nan")]
    return [float(np.mean(x)), float(np.std(x, ddof=1)) if x.size > 1 else 0.0]


def metrics(config, outputs) -> dict:
    times = outputs["times"]  # (T, K, 8, 4); p = 5 from iteration 2 on
    big = config.team_sizes.index(max(config.team_sizes))
    t = times[big, 2:]
    n = max(config.team_sizes)
    phase = {
        str(i + 1): {ph: _ms(t[:, i, j]) for j, ph in enumerate(PHASES)}
        | {"total": _ms(t[:, i].sum(-1))}
        for i in range(n)
    }
    share = {}
    tot = np.nansum(t)
    for j, ph in enumerate(PHASES):
        share[ph] = float(np.nansum(t[..., j]) / tot) if tot else float("nan")
    by_n = {str(m): _ms(times[c, 2:].sum(-1).ravel()) for c, m in enumerate(config.team_sizes)}
    first, last = by_n[str(min(config.team_sizes))][0], by_n[str(n)][0]
    ica = [phase[str(i + 1)]["ICA"][0] for i in range(n)]
    slope = float(np.polyfit(np.arange(1, n + 1), ica, 1)[0]) if n > 1 else 0.0
    return {
        "phase_seconds": phase,
        "phase_share": share,
        "total_seconds_by_n": by_n,
        "ratio_n_max_over_n_min": float(last / first),
        "ica_seconds_slope_per_priority": slope,
        "largest_phase": max(share, key=share.get),
        "per_robot_iteration_under_xi": bool(last < 8.0),
    }


def _figure(config, met) -> Figure:
    fig = Figure(figsize=(11, 4))
    ax = fig.add_subplot(1, 2, 1)
    n = max(config.team_sizes)
    robots = np.arange(1, n + 1)
    bottom = np.zeros(n)
    for ph in PHASES:
        vals = np.asarray([met["phase_seconds"][str(i)][ph][0] for i in robots])
        ax.bar(robots, vals, bottom=bottom, label=ph)
        bottom += vals
    ax.set_xlabel("robot (priority)")
    ax.set_ylabel("seconds per iteration")
    ax.set_title(f"Table 4.1 analogue: {n} robots, p = 5")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(1, 2, 2)
    ns = list(config.team_sizes)
    m = [met["total_seconds_by_n"][str(k)] for k in ns]
    ax.errorbar(ns, [a for a, _ in m], yerr=[b for _, b in m], fmt="o-", label="ours")
    ax.set_xlabel("number of robots")
    ax.set_ylabel("seconds per robot and iteration")
    ax.set_title("Table 4.2 analogue (paper: 5.83-5.84 s, flat)")
    ax.set_ylim(bottom=0)
    fig.tight_layout()
    return fig


def summarize(config, outputs, extras) -> Results:
    outputs = first_seed(outputs, extras)
    met = metrics(config, outputs)
    ps = met["phase_seconds"]
    rows = []
    for i in range(1, max(config.team_sizes) + 1):
        p = PAPER_41[i]
        rows.append(
            (
                f"robot {i}: total / SL / D+OCA / ICA / AL (s)",
                " / ".join(f"{a:.3g}" for a, _ in p),
                " / ".join(f"{ps[str(i)][k][0]:.3g}" for k in ("total",) + PHASES),
            )
        )
    for n in config.team_sizes:
        a, b = PAPER_42[n]
        m, s = met["total_seconds_by_n"][str(n)]
        rows.append((f"n = {n}: per robot and iteration (s)", f"{a} ± {b}", f"{m:.3f} ± {s:.3f}"))
    share = met["phase_share"]
    rows += [
        (
            "largest share",
            "Discrete+OCA (71-80 %)",
            f"{met['largest_phase']} ({100 * share[met['largest_phase']]:.0f} %)",
        ),
        ("time against n", "flat", f"ratio n = 8 / n = 1: {met['ratio_n_max_over_n_min']:.2f}"),
    ]
    body = "\n".join(
        [
            "Per-robot, per-iteration time of each phase of dSLAP's computation module at p = 5 "
            f"(iterations 2 to {config.iterations - 1} or until every robot is done), the 8-robot "
            f"configuration of Fig. 4.4b in an r_w = {config.r_w} field; each phase jitted and "
            "timed on its own after a warm-up. The paper's numbers are Python on a Xeon Silver "
            "4112 at 2.6 GHz; ours are JAX on this machine's CPU, so compare shares and trends.",
            "",
            paper_vs_ours_table(rows),
            "",
            "Shares of the total (ours): "
            + ", ".join(f"{k} {100 * v:.0f} %" for k, v in share.items())
            + f". ICA time grows by {met['ica_seconds_slope_per_priority'] * 1e3:.2f} ms per "
            "priority index (more higher-priority broadcasts to seed).",
            "",
            "![Phase times per robot and total against n](timing.png)",
        ]
    )
    return Results(
        metrics=met,
        arrays={"times": outputs["times"]},
        figures={"timing": _figure(config, met)},
        report=body,
    )
