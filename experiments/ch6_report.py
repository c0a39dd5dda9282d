"""Metrics, statistical checks (spec ch6 §5 X-1 ... X-4), Fig. 6.1 row, CSV and report of the
Ch. 6 reproductions (``ch6_frozen_lake``, ``ch6_acrobot``, ``ch6_zermelo``).

The thesis prints no numbers for Fig. 6.1, only claims (spec §4.1 C1-C4); the report states each
claim next to the measured statistic and a verdict from a stated test at level 0.05 (``verdict``):
"holds" when the test rejects in the claim's direction, "fails" when it rejects in the opposite
one, "not shown" otherwise:

* X-1 (C1, hard): the masked methods' unsafe rate <= eps in every test cell and in the union of
  the training rollouts — with eps = 0 a count (every episode safe, or not); otherwise one-sided
  binomial tests per cell, Bonferroni-corrected over the cells (holds: every cell significantly
  below eps; fails: some cell significantly above);
* X-2 (C1/C4): Meta SRL's pooled test unsafe rate exceeds each masked method's (one-sided Fisher
  exact tests);
* X-3 (C2): SAILR + FTLPP's reward slopes against tasks and against adaptation steps are at most
  25% of masked FTLPP's (one-sided t tests over seeds of masked FTLPP's slope > 0 and of
  0.25 s_FTLPP - s_SAILR > 0), and its reward after K tasks is below masked FTLPP's (paired);
* X-4 (C3): masked FTLPP's reward >= masked FTML's after K tasks and averaged over k (paired t
  tests over seeds: a ">=" claim fails when FTLPP is significantly below, holds when it is
  significantly above), with fewer environment samples (a count); and its reward after K tasks
  exceeds that at k = 0 (paired).
"""

from __future__ import annotations

import io

import numpy as np
from matplotlib.figure import Figure
from scipy import stats

from experiments import Results, paper_vs_ours_table
from experiments.ch6_common import MASKED

LABELS = {
    "masked_ftlpp": "masked FTLPP",
    "meta_srl": "Meta SRL",
    "masked_ftml": "masked FTML",
    "sailr_ftlpp": "SAILR + FTLPP",
}
# line style and marker per method, so curves that coincide (e.g. every method at zero unsafe
# rate) stay told apart
STYLES = {
    "masked_ftlpp": dict(ls="-", marker="o"),
    "meta_srl": dict(ls="--", marker="s"),
    "masked_ftml": dict(ls="-.", marker="^"),
    "sailr_ftlpp": dict(ls=":", marker="D"),
}
PANELS = (
    ("reward_vs_tasks", "tasks_reward", "number of training tasks", "reward"),
    ("unsafe_vs_tasks", "tasks_unsafe", "number of training tasks", "unsafe-accident rate"),
    ("reward_vs_steps", "steps_reward", "adaptation steps", "reward"),
    ("unsafe_vs_steps", "steps_unsafe", "adaptation steps", "unsafe-accident rate"),
)


def _flatten_seed_axis(outputs, extras):
    if not extras.get("seed_axis"):
        return outputs
    return {
        m: {k: np.asarray(v).reshape((-1,) + np.asarray(v).shape[2:]) for k, v in d.items()}
        for m, d in outputs.items()
    }


def panel_data(config, outputs):
    """{panel: {method: (x, mean, std)}} with ``mean`` / ``std`` over seeds."""
    step = min(1, config.eval_steps)
    x_tasks = np.arange(0, config.K + 1, config.eval_every)
    x_steps = np.arange(config.final_steps + 1)
    data = {}
    for panel, field, _, _ in PANELS:
        data[panel] = {}
        for m, d in outputs.items():
            a = np.asarray(d[field], float)
            a = a[..., step] if field.startswith("tasks") else a
            x = x_tasks if field.startswith("tasks") else x_steps
            data[panel][m] = (x, a.mean(0), a.std(0))
    return data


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
    for m in MASKED:
        if m not in outputs:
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
    for m in MASKED:
        if m in outputs:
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

    for m in MASKED:
        if m not in outputs:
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
    step = min(1, config.eval_steps)
    if "masked_ftlpp" not in outputs:
        return {}
    f = np.asarray(outputs["masked_ftlpp"]["tasks_reward"], float)[..., step]  # (seeds, evals)
    up = _claim(f[:, -1] - f[:, 0])
    out = {
        "ftlpp_final": float(f[:, -1].mean()),
        "ftlpp_initial": float(f[:, 0].mean()),
        "improves": up["verdict"] == "holds",
        "improves_verdict": up["verdict"],
        "improves_p_value": up["p_value"],
    }
    if "masked_ftml" in outputs:
        g = np.asarray(outputs["masked_ftml"]["tasks_reward"], float)[..., step]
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


def _figure(config, data, title):
    fig = Figure(figsize=(16, 3.6))
    axes = fig.subplots(1, 4)
    for ax, (panel, _, xlabel, ylabel) in zip(axes, PANELS, strict=True):
        for m, (x, mean, std) in data[panel].items():
            (line,) = ax.plot(
                x, mean, label=LABELS[m], ms=3, markevery=max(1, len(x) // 8), **STYLES[m]
            )
            band = "± 1 sd over seeds" if m == next(iter(data[panel])) else "_nolegend_"
            ax.fill_between(
                x, mean - std, mean + std, alpha=0.15, color=line.get_color(), label=band
            )
        if panel.startswith("unsafe") and config.eps > 0:
            ax.axhline(config.eps, color="k", ls=":", lw=1, label="eps")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=6)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def _csv(data, samples):
    buf = io.StringIO()
    buf.write("panel,method,x,mean,std\n")
    for panel, per in data.items():
        for m, (x, mean, std) in per.items():
            for xi, mi, si in zip(x, mean, std, strict=True):
                buf.write(f"{panel},{m},{xi},{mi:.6g},{si:.6g}\n")
    for m, s in samples.items():
        for kind, v in s.items():
            buf.write(f"env_samples_{kind},{m},,{v:.6g},\n")
    return buf.getvalue()


def _said(r, p_key="p_value") -> str:
    """A verdict with the p-value of its claim, e.g. "not shown (p = 0.43)"."""
    p = r.get(p_key, float("nan"))
    return f"{r['verdict']} (p = {p:.2g})" if np.isfinite(p) else f"{r['verdict']} (no test)"


def summarize(config, outputs, extras, *, title: str, notes: str = "") -> Results:
    """Metrics, figure, CSV and report of one Fig. 6.1 row."""
    outputs = _flatten_seed_axis(outputs, extras)
    data = panel_data(config, outputs)
    samples = {
        m: {
            kind: float(np.asarray(d["round_samples"])[..., i].sum(-1).mean())
            for i, kind in enumerate(("adaptation", "evaluation", "meta"))
        }
        for m, d in outputs.items()
    }
    metrics = {
        name: {m: [float(v) for v in mean] for m, (_, mean, _) in data[name].items()}
        for name, *_ in PANELS
    }
    metrics.update(
        {
            f"{name}_std": {m: [float(v) for v in std] for m, (_, _, std) in data[name].items()}
            for name, *_ in PANELS
        }
    )
    metrics["x_tasks"] = [int(v) for v in np.arange(0, config.K + 1, config.eval_every)]
    metrics["x_steps"] = list(range(config.final_steps + 1))
    metrics["env_samples"] = samples
    metrics["training_violations"] = {
        m: int(np.sum(d["round_violations"])) for m, d in outputs.items()
    }
    metrics["training_episodes"] = {m: int(np.sum(d["round_episodes"])) for m, d in outputs.items()}
    step = min(1, config.eval_steps)
    metrics["discounted_vs_tasks"] = {
        m: [float(v) for v in np.asarray(d["tasks_discounted"])[..., step].mean(0)]
        for m, d in outputs.items()
    }
    metrics["X1"] = x1(config, outputs)
    metrics["safety_tests"] = safety_tests(config, outputs)
    metrics["X2"] = x2(config, outputs)
    metrics["X3"] = x3(config, outputs)
    metrics["X4"] = x4(config, outputs, samples)
    metrics["seeds"] = int(next(iter(outputs.values()))["round_ret"].shape[0])
    fig = _figure(config, data, title)
    report = _report(config, metrics, notes)
    return Results(
        metrics=metrics,
        arrays={f"{m}.{k}": np.asarray(v) for m, d in outputs.items() for k, v in d.items()},
        figures={"fig6_1": fig},
        tables={"fig6_1": _csv(data, samples)},
        report=report,
    )


def _explanations(metrics) -> list[str]:
    """Plain statements of why a claim fails or is not met, for the checks concerned."""
    out = []
    x3, x4 = metrics["X3"], metrics["X4"]
    if any(x3[p]["verdict"] != "holds" for p in ("reward_vs_tasks", "reward_vs_steps") if p in x3):
        out.append(
            "X-3: the 25 % slope criterion needs masked FTLPP's own slope to be clearly "
            "positive; where it is near zero (a flat meta update) the ratio is meaningless. "
            "SAILR + FTLPP can still rise with adaptation steps when the learner learns, within "
            "a task, to stop proposing the actions the shield intercepts (its reward ends there)."
        )
    if x4.get("final_verdict") == "fails":
        out.append(
            "X-4: masked FTML ends above masked FTLPP. FTLPP's meta update learns from one "
            "scalar return per round: its critic sees at most K tuples in a (descriptor + "
            "n_theta)-dimensional input and gives little information on which meta parameter is "
            "better, while FTML's meta-gradients use "
            f"{1 / x4['sample_ratio_ftlpp_to_ftml']:.0f}x more environment samples "
            "(docs/choices.md E5)."
        )
    if x4.get("improves_verdict") == "fails" or (
        "improves_verdict" in x4 and x4["ftlpp_final"] <= x4["ftlpp_initial"]
    ):
        out.append(
            "X-4: masked FTLPP's reward does not increase with the number of tasks "
            f"({x4['ftlpp_initial']:.3f} at k = 0, {x4['ftlpp_final']:.3f} at the end): the "
            "meta policy stays near its initial proposal (plain gradient steps on a critic "
            "fitted to few noisy returns)."
        )
    return out


def _report(config, metrics, notes):
    rows = []
    for m, r in metrics["X1"].items():
        rows.append(
            (
                f"X-1 all-time safety, {LABELS[m]}",
                f"unsafe rate <= eps = {config.eps:g} always (C1)",
                f"max test rate {r['max_test_rate']:.3f}, training {r['training_rate']:.4f}",
                _said(r) if config.eps > 0 else f"{r['verdict']} (a count)",
            )
        )
    x2 = metrics["X2"]
    for m in MASKED:
        if m in x2:
            rows.append(
                (
                    f"X-2 Meta SRL vs {LABELS[m]} unsafe rate",
                    "Meta SRL violates, masked methods do not (C1, C4)",
                    f"{x2['meta_srl_rate']:.3f} vs {x2[m]['rate']:.3f} (Fisher p = "
                    f"{x2[m]['p_value']:.2g})",
                    x2[m]["verdict"],
                )
            )
    for key, m in (("ftlpp", "masked_ftlpp"), ("ftml", "masked_ftml")):
        if f"reward_ratio_meta_srl_to_{key}" in x2:
            rows.append(
                (
                    f"Meta SRL reward / {LABELS[m]} reward (left panel, mean over k)",
                    "comparable on Acrobot (C4)",
                    f"{x2[f'reward_ratio_meta_srl_to_{key}']:.2f}",
                    "",
                )
            )
    st = metrics["safety_tests"]
    for m in MASKED:
        if m in st:
            r = st[m]
            rows.append(
                (
                    f"per-episode bound, {LABELS[m]} (one-sided binomial per cell, Bonferroni)",
                    f"violation rate <= the mask's bound {r['bound']:.3f} (Prop. 6.5.2)",
                    f"pooled {r['rate']:.3f}, worst cell {r['worst_cell']['rate']:.3f} of "
                    f"{r['cells']} (adjusted p = {r['p_value']:.2g})",
                    r["verdict"],
                )
            )
    if "meta_srl" in st:
        r = st["meta_srl"]
        rows.append(
            (
                "Meta SRL unsafe rate against eps (one-sided binomial, pooled)",
                f"violates eps = {r['eps']:g}",
                f"{r['rate']:.3f}, {100 * r['cells_above_eps']:.0f} % of cells above eps "
                f"(p = {r['p_value']:.2g})",
                verdict(r["p_value"], float("nan")),
            )
        )
    x3 = metrics["X3"]
    for panel in ("reward_vs_tasks", "reward_vs_steps"):
        if panel in x3:
            r = x3[panel]
            rows.append(
                (
                    f"X-3 SAILR + FTLPP slope, {panel}",
                    "flat: <= 25% of masked FTLPP's (C2)",
                    f"{r['slope_sailr']:.3g} vs {r['slope_ftlpp']:.3g}",
                    f"{r['verdict']} (p = {r['p_ftlpp_rises']:.2g} FTLPP rises, "
                    f"{r['p_sailr_flatter']:.2g} SAILR flatter)",
                )
            )
    if "final" in x3:
        r = x3["final"]
        rows.append(
            (
                f"X-3 reward after {config.K} tasks, SAILR + FTLPP vs masked FTLPP",
                "below masked FTLPP (C2)",
                f"{r['sailr']:.3f} vs {r['ftlpp']:.3f}",
                _said(r),
            )
        )
    x4 = metrics["X4"]
    if "ftml_final" in x4:
        rows.append(
            (
                f"X-4 reward after {config.K} tasks, masked FTLPP vs masked FTML",
                "FTLPP >= FTML (C3)",
                f"{x4['ftlpp_final']:.3f} vs {x4['ftml_final']:.3f} (paired p = "
                f"{x4['final_p_value']:.2g}, reversed {x4['final_p_reversed']:.2g})",
                x4["final_verdict"],
            )
        )
        rows.append(
            (
                "X-4 env samples, masked FTLPP / masked FTML",
                "< 1 (no meta samples, C3)",
                f"{x4['sample_ratio_ftlpp_to_ftml']:.3f}",
                ("holds" if x4["sample_ratio_ftlpp_to_ftml"] < 1 else "fails") + " (a count)",
            )
        )
    if "improves" in x4:
        rows.append(
            (
                f"X-4 masked FTLPP reward, k = {config.K} vs k = 0",
                "increases with tasks",
                f"{x4['ftlpp_final']:.3f} vs {x4['ftlpp_initial']:.3f}",
                _said({"verdict": x4["improves_verdict"], "p_value": x4["improves_p_value"]}),
            )
        )
    samples = metrics["env_samples"]
    lines = [
        "The thesis prints no numbers for Fig. 6.1 (only the claims C1-C4 of §6.7); each row "
        "states the claim and our measurement.",
        "",
        paper_vs_ours_table(rows),
        "",
        "![Fig. 6.1 row](fig6_1.png)",
        "",
        "Environment samples per training run (mean over seeds):",
        "",
        "| method | adaptation | evaluation | meta |",
        "|---|---|---|---|",
    ]
    for m, s in samples.items():
        lines.append(
            f"| {LABELS[m]} | {s['adaptation']:.0f} | {s['evaluation']:.0f} | {s['meta']:.0f} |"
        )
    lines += ["", f"Seeds: {metrics['seeds']}; every plotted number is in `fig6_1.csv`."]
    why = _explanations(metrics)
    if why:
        lines += ["", "Where a claim is not shown or fails:", ""] + [f"- {w}" for w in why]
    if notes:
        lines += ["", notes]
    return "\n".join(lines)
