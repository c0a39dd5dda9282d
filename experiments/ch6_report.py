"""Metrics, statistical checks (spec ch6 §5 X-1 ... X-4), Fig. 6.1 row, CSV and report of the
Ch. 6 reproductions (``ch6_frozen_lake``, ``ch6_acrobot``, ``ch6_zermelo``).

The thesis prints no numbers for Fig. 6.1, only claims (spec §4.1 C1-C4); the report states each
claim next to the measured statistic and whether it holds:

* X-1 (C1, hard): for the masked methods every test evaluation and the union of all training
  rollouts are consistent with an unsafe rate <= eps — exactly zero unsafe episodes when eps = 0,
  otherwise a one-sided binomial test of ``p <= eps`` not rejected at 5%;
* X-2 (C1/C4): Meta SRL's pooled test unsafe rate exceeds each masked method's (one-sided Fisher
  exact test, p < 0.05);
* X-3 (C2): SAILR + FTLPP's reward slopes against tasks and against adaptation steps are at most
  25% of masked FTLPP's, and its reward after K tasks is below masked FTLPP's;
* X-4 (C3): masked FTLPP's reward >= masked FTML's after K tasks and averaged over k (paired over
  seeds), with fewer environment samples; and its reward after K tasks exceeds that at k = 0.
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


def _binom_ok(count, n, eps):
    """Unsafe count consistent with rate <= eps (exactly 0 when eps = 0; else p >= 0.05)."""
    count, n = np.asarray(count), np.asarray(n)
    if eps == 0:
        return bool(np.all(count == 0)), float(1.0 if np.all(count == 0) else 0.0)
    p = stats.binom.sf(count - 1, n, eps)
    return bool(np.all(p >= 0.05)), float(np.min(p))


def x1(config, outputs):
    """All-time safety of the masked methods (module doc)."""
    res = {}
    for m in MASKED:
        if m not in outputs:
            continue
        d = outputs[m]
        per_cell = config.n_test * config.n_test_episodes
        ok_t, p_t = _binom_ok(d["tasks_violations"], per_cell, config.eps)
        ok_s, p_s = _binom_ok(d["steps_violations"], per_cell, config.eps)
        train_v = int(np.sum(d["round_violations"]))
        train_n = int(np.sum(d["round_episodes"]))
        ok_r, p_r = _binom_ok(train_v, train_n, config.eps)
        rates = np.concatenate(
            [np.ravel(d["tasks_violations"]), np.ravel(d["steps_violations"])]
        ) / float(per_cell)
        res[m] = {
            "holds": ok_t and ok_s and ok_r,
            "max_test_rate": float(rates.max()),
            "training_rate": train_v / max(train_n, 1),
            "min_p_value": min(p_t, p_s, p_r),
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
            out[m] = {"rate": v / n, "p_value": p, "holds": p < 0.05}
    if "masked_ftlpp" in outputs:
        r_srl = float(np.mean(np.asarray(outputs["meta_srl"]["tasks_reward"])[..., step]))
        r_ft = float(np.mean(np.asarray(outputs["masked_ftlpp"]["tasks_reward"])[..., step]))
        out["reward_ratio_meta_srl_to_ftlpp"] = r_srl / r_ft if r_ft else float("nan")
    return out


def _slope(x, y):
    return float(np.polyfit(np.asarray(x, float), np.asarray(y, float), 1)[0])


def x3(config, data):
    """SAILR + FTLPP's flatness against masked FTLPP's slopes."""
    if not {"sailr_ftlpp", "masked_ftlpp"} <= set(data["reward_vs_tasks"]):
        return {}
    out = {}
    for panel in ("reward_vs_tasks", "reward_vs_steps"):
        x, ys, _ = data[panel]["sailr_ftlpp"]
        _, yf, _ = data[panel]["masked_ftlpp"]
        s_sailr, s_ftlpp = _slope(x, ys), _slope(x, yf)
        out[panel] = {
            "slope_sailr": s_sailr,
            "slope_ftlpp": s_ftlpp,
            "holds": s_ftlpp > 0 and s_sailr <= 0.25 * s_ftlpp,
        }
    ys = data["reward_vs_tasks"]["sailr_ftlpp"][1][-1]
    yf = data["reward_vs_tasks"]["masked_ftlpp"][1][-1]
    out["final"] = {"sailr": float(ys), "ftlpp": float(yf), "holds": bool(ys < yf)}
    return out


def _paired(a, b):
    """One-sided paired t-test p-value for mean(a - b) > 0 (NaN with fewer than 2 seeds)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.size < 2 or np.allclose(a, b):
        return float("nan")
    return float(stats.ttest_rel(a, b, alternative="greater").pvalue)


def x4(config, outputs, samples):
    """Masked FTLPP against masked FTML (paired over seeds), and its improvement with k."""
    step = min(1, config.eval_steps)
    if "masked_ftlpp" not in outputs:
        return {}
    f = np.asarray(outputs["masked_ftlpp"]["tasks_reward"], float)[..., step]  # (seeds, evals)
    out = {
        "ftlpp_final": float(f[:, -1].mean()),
        "ftlpp_initial": float(f[:, 0].mean()),
        "improves": bool(f[:, -1].mean() > f[:, 0].mean()),
        "improves_p_value": _paired(f[:, -1], f[:, 0]),
    }
    if "masked_ftml" in outputs:
        g = np.asarray(outputs["masked_ftml"]["tasks_reward"], float)[..., step]
        tot = {m: sum(samples[m].values()) for m in ("masked_ftlpp", "masked_ftml")}
        out.update(
            ftml_final=float(g[:, -1].mean()),
            final_holds=bool(f[:, -1].mean() >= g[:, -1].mean()),
            final_p_value=_paired(f[:, -1], g[:, -1]),
            average_holds=bool(f.mean() >= g.mean()),
            average_p_value=_paired(f.mean(1), g.mean(1)),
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


def _yes(flag):
    return "holds" if flag else "does not hold"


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
    metrics["X2"] = x2(config, outputs)
    metrics["X3"] = x3(config, data)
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
    """Plain statements of why a claim fails, for the checks that did."""
    out = []
    x3, x4 = metrics["X3"], metrics["X4"]
    if any(not x3[p]["holds"] for p in ("reward_vs_tasks", "reward_vs_steps") if p in x3):
        out.append(
            "X-3: the 25 % slope criterion needs masked FTLPP's own slope to be clearly "
            "positive; where it is near zero (a flat meta update) the ratio is meaningless. "
            "SAILR + FTLPP can still rise with adaptation steps when the learner learns, within "
            "a task, to stop proposing the actions the shield intercepts (its reward ends there)."
        )
    if "final_holds" in x4 and not x4["final_holds"]:
        out.append(
            "X-4: masked FTML ends above masked FTLPP. FTLPP's meta update learns from one "
            "scalar return per round: its critic sees at most K tuples in a (descriptor + "
            "n_theta)-dimensional input and gives little information on which meta parameter is "
            "better, while FTML's meta-gradients use "
            f"{1 / x4['sample_ratio_ftlpp_to_ftml']:.0f}x more environment samples "
            "(docs/choices.md E5)."
        )
    if "improves" in x4 and not x4["improves"]:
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
                _yes(r["holds"]),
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
                    _yes(x2[m]["holds"]),
                )
            )
    if "reward_ratio_meta_srl_to_ftlpp" in x2:
        rows.append(
            (
                "Meta SRL reward / masked FTLPP reward (left panel, mean over k)",
                "comparable on Acrobot (C4)",
                f"{x2['reward_ratio_meta_srl_to_ftlpp']:.2f}",
                "",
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
                    _yes(r["holds"]),
                )
            )
    if "final" in x3:
        r = x3["final"]
        rows.append(
            (
                f"X-3 reward after {config.K} tasks, SAILR + FTLPP vs masked FTLPP",
                "below masked FTLPP (C2)",
                f"{r['sailr']:.3f} vs {r['ftlpp']:.3f}",
                _yes(r["holds"]),
            )
        )
    x4 = metrics["X4"]
    if "ftml_final" in x4:
        rows.append(
            (
                f"X-4 reward after {config.K} tasks, masked FTLPP vs masked FTML",
                "FTLPP >= FTML (C3)",
                f"{x4['ftlpp_final']:.3f} vs {x4['ftml_final']:.3f} (paired p = "
                f"{x4['final_p_value']:.2g})",
                _yes(x4["final_holds"]),
            )
        )
        rows.append(
            (
                "X-4 env samples, masked FTLPP / masked FTML",
                "< 1 (no meta samples, C3)",
                f"{x4['sample_ratio_ftlpp_to_ftml']:.3f}",
                _yes(x4["sample_ratio_ftlpp_to_ftml"] < 1),
            )
        )
    if "improves" in x4:
        rows.append(
            (
                f"X-4 masked FTLPP reward, k = {config.K} vs k = 0",
                "increases with tasks",
                f"{x4['ftlpp_final']:.3f} vs {x4['ftlpp_initial']:.3f}",
                _yes(x4["improves"]),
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
        lines += ["", "Where a claim does not hold:", ""] + [f"- {w}" for w in why]
    if notes:
        lines += ["", notes]
    return "\n".join(lines)
