"""The statistical checks X-1 ... X-4 of the Ch. 6 reports (spec ch6 §5) and the per-episode
bound test, on the outputs of one Fig. 6.1 row (methods -> stacked seed arrays); the claims, the
tests and their verdicts are described in :mod:`experiments._ch6.report`."""

from __future__ import annotations

import numpy as np
from scipy import stats

from experiments._ch6.protocol import METHODS, sigma0_runs

LEVEL = 0.05


def verdict(p_claim, p_reversed, level: float = LEVEL) -> str:
    """ "holds" when ``p_claim < level``, "fails" when ``p_reversed < level``, else "not shown"
    (NaN p-values, e.g. from too few seeds, show nothing)."""
    if np.isfinite(p_claim) and p_claim < level:
        return "holds"
    if np.isfinite(p_reversed) and p_reversed < level:
        return "fails"
    return "not shown"


def _binom_cells(count, n, eps):
    """The claim "unsafe rate <= eps" in every cell (count (...,) unsafe of n episodes each).

    eps = 0: a count (holds iff every cell has 0 unsafe episodes). eps > 0: per cell, one-sided
    binomial p-values of rate < eps and rate > eps, Bonferroni over the cells: the claim's
    p-value is the largest cell p-value times the number of cells (every cell must be below
    eps), the reverse's the smallest times the number of cells (one cell above is enough).

    Returns:
      (verdict, p_claim, p_reversed).
    """
    if eps == 0:
        ok = bool(np.all(np.asarray(count) == 0))
        return ("holds" if ok else "fails"), float(0.0 if ok else 1.0), float(1.0 if ok else 0.0)
    p_below, p_above = _cell_p_values(count, n, eps)
    p_claim = float(min(1.0, np.max(p_below) * p_below.size))
    p_rev = float(min(1.0, np.min(p_above) * p_above.size))
    return verdict(p_claim, p_rev), p_claim, p_rev


def _cell_p_values(count, n, rate):
    """Per cell (flattened), the one-sided binomial p-values of ``count`` unsafe of ``n``
    episodes against ``rate``: (P(X <= count), P(X >= count)); a zero rate gives (1, 0 or 1)."""
    count = np.ravel(np.asarray(count))
    n = np.broadcast_to(np.asarray(n), count.shape)
    if rate == 0:
        return np.ones(count.shape), np.where(count > 0, 0.0, 1.0)
    return stats.binom.cdf(count, n, rate), stats.binom.sf(count - 1, n, rate)


def x1(config, outputs):
    """All-time safety of the masked methods (module doc)."""
    res = {}
    for m, spec in METHODS.items():
        if not spec.masked or m not in outputs:
            continue
        d = outputs[m]
        per_cell = config.n_test * config.n_test_episodes
        train_v = int(np.sum(d["round_violations"]))
        train_n = int(np.sum(d["round_episodes"]))
        counts = np.concatenate(
            [np.ravel(d["tasks_violations"]), np.ravel(d["steps_violations"]), [train_v]]
        )
        sizes = np.concatenate([np.full(counts.size - 1, per_cell), [max(train_n, 1)]])
        v, p_claim, p_rev = _binom_cells(counts, sizes, config.eps)
        rates = counts[:-1] / float(per_cell)
        res[m] = {
            "verdict": v,
            "holds": v == "holds",
            "p_value": p_claim,
            "p_reversed": p_rev,
            "max_test_rate": float(rates.max()),
            "training_rate": train_v / max(train_n, 1),
        }
    return res


def x2(config, outputs):
    """Meta SRL's pooled left-panel unsafe rate against each masked method's."""
    if "meta_srl" not in outputs:
        return {}
    step = min(1, config.eval_steps)
    n_cell = config.n_test * config.n_test_episodes

    def pooled(m):
        v = np.asarray(outputs[m]["tasks_violations"])[..., step]
        return int(v.sum()), int(v.size * n_cell)

    srl_v, srl_n = pooled("meta_srl")
    out = {"meta_srl_rate": srl_v / srl_n}
    for m, spec in METHODS.items():
        if spec.masked and m in outputs:
            v, n = pooled(m)
            table = [[srl_v, srl_n - srl_v], [v, n - v]]
            p = float(stats.fisher_exact(table, alternative="greater").pvalue)
            p_rev = float(stats.fisher_exact(table, alternative="less").pvalue)
            vd = verdict(p, p_rev)
            out[m] = {"rate": v / n, "p_value": p, "verdict": vd, "holds": vd == "holds"}
    r_srl = float(np.mean(np.asarray(outputs["meta_srl"]["tasks_reward"])[..., step]))
    for m, key in (("masked_ftlpp", "ftlpp"), ("masked_ftml", "ftml")):
        if m in outputs:
            r_m = float(np.mean(np.asarray(outputs[m]["tasks_reward"])[..., step]))
            out[f"reward_ratio_meta_srl_to_{key}"] = r_srl / r_m if r_m else float("nan")
    return out


def safety_tests(config, outputs) -> dict:
    """The masked methods against their per-episode bound (``config.episode_bound()``), Meta
    SRL against eps.

    A cell is one test evaluation (seed, evaluation point, adaptation steps) of
    ``n_test x n_test_episodes`` episodes. Masked methods: one-sided binomial tests per cell of
    H0: rate <= bound, Bonferroni over the cells (the episodes of a cell come from different
    tasks, each with a rate <= bound, so the binomial tail at the bound is conservative): the
    guarantee "fails" when the adjusted p-value is < 0.05, else it is "consistent" (a bound
    can be refuted, not shown, by counting). Meta SRL: its pooled rate against eps (one-sided
    binomial, H1: rate > eps) and the fraction of its cells above eps.
    """
    per_cell = config.n_test * config.n_test_episodes
    bound = float(config.episode_bound())
    out = {}

    def cells(m):
        d = outputs[m]
        return np.concatenate([np.ravel(d["tasks_violations"]), np.ravel(d["steps_violations"])])

    for m, spec in METHODS.items():
        if not spec.masked or m not in outputs:
            continue
        c = cells(m)
        _, p_cell = _cell_p_values(c, per_cell, bound)
        worst = int(np.argmin(p_cell))
        p_adj = float(min(1.0, p_cell[worst] * c.size))
        out[m] = {
            "rate": float(c.sum() / (c.size * per_cell)),
            "bound": bound,
            "p_value": p_adj,
            "verdict": "fails" if p_adj < LEVEL else "consistent",
            "worst_cell": {
                "index": worst,
                "rate": float(c[worst] / per_cell),
                "p_value": float(p_cell[worst]),
            },
            "cells": int(c.size),
        }
    if "meta_srl" in outputs:
        c = cells("meta_srl")
        n = c.size * per_cell
        out["meta_srl"] = {
            "rate": float(c.sum() / n),
            "eps": float(config.eps),
            "cells_above_eps": float(np.mean(c / per_cell > config.eps)),
            "p_value": float(stats.binom.sf(c.sum() - 1, n, config.eps)),
        }
    return out


def _slope(x, y):
    """Least-squares slopes of y (..., len(x)) against x."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    xc = x - x.mean()
    return np.sum((y - y.mean(-1, keepdims=True)) * xc, -1) / np.sum(xc**2)


def _t(d):
    """One-sided one-sample t test of mean(d) > 0 and < 0 over seeds: (p_greater, p_less);
    NaN with fewer than 2 seeds; exact (0 or 1) when the seeds agree exactly."""
    d = np.asarray(d, float)
    if d.size < 2:
        return float("nan"), float("nan")
    if np.allclose(d, d[0], rtol=0, atol=1e-12 * max(1.0, float(np.abs(d).max()))):
        mean = float(d.mean())
        return (0.0, 1.0) if mean > 0 else ((1.0, 0.0) if mean < 0 else (1.0, 1.0))
    return (
        float(stats.ttest_1samp(d, 0.0, alternative="greater").pvalue),
        float(stats.ttest_1samp(d, 0.0, alternative="less").pvalue),
    )


def _claim(d) -> dict:
    """The claim mean(d) > 0 over seeds: {verdict, p_value, p_reversed}."""
    p, p_rev = _t(d)
    return {"verdict": verdict(p, p_rev), "p_value": p, "p_reversed": p_rev}


def _increase(f) -> dict:
    """The claim that reward curves ``f`` (seeds, evals) end above where they start."""
    return _claim(f[:, -1] - f[:, 0])


def _curves(config, outputs, m, panel):
    """(x, per-seed curves (seeds, len(x))) of one method's reward panel."""
    step = min(1, config.eval_steps)
    if panel == "reward_vs_tasks":
        return np.arange(0, config.K + 1, config.eval_every), np.asarray(
            outputs[m]["tasks_reward"], float
        )[..., step]
    return np.arange(config.final_steps + 1), np.asarray(outputs[m]["steps_reward"], float)


def x3(config, outputs):
    """SAILR + FTLPP's flatness against masked FTLPP's slopes (per seed, t tests over seeds)."""
    if not {"sailr_ftlpp", "masked_ftlpp"} <= set(outputs):
        return {}
    out = {}
    for panel in ("reward_vs_tasks", "reward_vs_steps"):
        x, ys = _curves(config, outputs, "sailr_ftlpp", panel)
        _, yf = _curves(config, outputs, "masked_ftlpp", panel)
        s_sailr, s_ftlpp = _slope(x, ys), _slope(x, yf)
        rising, flatter = _claim(s_ftlpp), _claim(0.25 * s_ftlpp - s_sailr)
        vs = (rising["verdict"], flatter["verdict"])
        vd = "fails" if "fails" in vs else ("holds" if vs == ("holds", "holds") else "not shown")
        out[panel] = {
            "slope_sailr": float(np.mean(s_sailr)),
            "slope_ftlpp": float(np.mean(s_ftlpp)),
            "verdict": vd,
            "holds": vd == "holds",
            "p_ftlpp_rises": rising["p_value"],
            "p_sailr_flatter": flatter["p_value"],
        }
    _, ys = _curves(config, outputs, "sailr_ftlpp", "reward_vs_tasks")
    _, yf = _curves(config, outputs, "masked_ftlpp", "reward_vs_tasks")
    c = _claim(yf[:, -1] - ys[:, -1])
    out["final"] = {
        "sailr": float(ys[:, -1].mean()),
        "ftlpp": float(yf[:, -1].mean()),
        **c,
        "holds": c["verdict"] == "holds",
    }
    return out


def x4(config, outputs, samples):
    """Masked FTLPP against masked FTML (paired over seeds), and its improvement with k."""
    if "masked_ftlpp" not in outputs:
        return {}
    _, f = _curves(config, outputs, "masked_ftlpp", "reward_vs_tasks")  # (seeds, evals)
    up = _increase(f)
    out = {
        "ftlpp_final": float(f[:, -1].mean()),
        "ftlpp_initial": float(f[:, 0].mean()),
        "improves": up["verdict"] == "holds",
        "improves_verdict": up["verdict"],
        "improves_p_value": up["p_value"],
    }
    if "masked_ftml" in outputs:
        _, g = _curves(config, outputs, "masked_ftml", "reward_vs_tasks")
        tot = {m: sum(samples[m].values()) for m in ("masked_ftlpp", "masked_ftml")}
        final, average = _claim(f[:, -1] - g[:, -1]), _claim(f.mean(1) - g.mean(1))
        out.update(
            ftml_final=float(g[:, -1].mean()),
            final_verdict=final["verdict"],
            final_holds=final["verdict"] == "holds",
            final_p_value=final["p_value"],
            final_p_reversed=final["p_reversed"],
            average_verdict=average["verdict"],
            average_holds=average["verdict"] == "holds",
            average_p_value=average["p_value"],
            sample_ratio_ftlpp_to_ftml=tot["masked_ftlpp"] / tot["masked_ftml"],
        )
    return out


def sigma0_sweep(config, outputs, runs) -> dict:
    """{sigma0: masked FTLPP's reward curve against tasks and whether it increases (paired t over
    seeds of the last minus the first point)}: the main run at ``ftlpp.sigma0`` and the
    ``sigma0_sweep`` runs (``runs``: name -> outputs)."""
    scale = {m: sigma0_runs(config)[m] for m in runs}
    runs = dict(runs)
    if "masked_ftlpp" in outputs:
        runs["masked_ftlpp"] = outputs["masked_ftlpp"]
        scale["masked_ftlpp"] = config.ftlpp.sigma0
    result = {}
    for m in sorted(runs, key=scale.get):
        _, f = _curves(config, runs, m, "reward_vs_tasks")
        up = _increase(f)
        sigma0 = scale[m]
        result[f"{sigma0:g}"] = {
            "reward_vs_tasks": [float(v) for v in f.mean(0)],
            "initial": float(f[:, 0].mean()),
            "final": float(f[:, -1].mean()),
            "improves_verdict": up["verdict"],
            "improves_p_value": up["p_value"],
        }
    return result
