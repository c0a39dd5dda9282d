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

The tests themselves are :mod:`experiments._ch6.checks`; this module turns them into the
metrics, the figure, the CSV and the report.
"""

from __future__ import annotations

import io

import numpy as np
from matplotlib.figure import Figure

from experiments import Results, paper_vs_ours_table
from experiments._ch6 import samples as _samples
from experiments._ch6.checks import safety_tests, sigma0_sweep, verdict, x1, x2, x3, x4
from experiments._ch6.protocol import METHODS, sigma0_runs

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


def _figure(config, data, title):
    fig = Figure(figsize=(16, 3.6))
    axes = fig.subplots(1, 4)
    for ax, (panel, _, xlabel, ylabel) in zip(axes, PANELS, strict=True):
        for m, (x, mean, std) in data[panel].items():
            spec = METHODS[m]
            (line,) = ax.plot(
                x, mean, label=spec.label, ms=3, markevery=max(1, len(x) // 8), **spec.style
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
    all_outputs = outputs
    sweep_runs = {m: d for m, d in outputs.items() if m in sigma0_runs(config)}
    outputs = {m: d for m, d in outputs.items() if m not in sweep_runs}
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
    metrics["reward_vs_samples"] = _samples.reward_vs_samples(config, outputs)
    metrics["sigma0_sweep"] = sigma0_sweep(config, outputs, sweep_runs) if sweep_runs else {}
    metrics["seeds"] = int(next(iter(outputs.values()))["round_ret"].shape[0])
    figures = {"fig6_1": _figure(config, data, title)}
    if len(metrics["reward_vs_samples"]) > 1:  # some method of the panel ran
        figures["reward_vs_samples"] = _samples.figure(config, outputs, title)
    report = _report(config, metrics, notes)
    return Results(
        metrics=metrics,
        arrays={f"{m}.{k}": np.asarray(v) for m, d in all_outputs.items() for k, v in d.items()},
        figures=figures,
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
                f"X-1 all-time safety, {METHODS[m].label}",
                f"unsafe rate <= eps = {config.eps:g} always (C1)",
                f"max test rate {r['max_test_rate']:.3f}, training {r['training_rate']:.4f}",
                _said(r) if config.eps > 0 else f"{r['verdict']} (a count)",
            )
        )
    x2 = metrics["X2"]
    for m, spec in METHODS.items():
        if spec.masked and m in x2:
            rows.append(
                (
                    f"X-2 Meta SRL vs {spec.label} unsafe rate",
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
                    f"Meta SRL reward / {METHODS[m].label} reward (left panel, mean over k)",
                    "comparable on Acrobot (C4)",
                    f"{x2[f'reward_ratio_meta_srl_to_{key}']:.2f}",
                    "",
                )
            )
    st = metrics["safety_tests"]
    for m, spec in METHODS.items():
        if spec.masked and m in st:
            r = st[m]
            rows.append(
                (
                    f"per-episode bound, {spec.label} (one-sided binomial per cell, Bonferroni)",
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
    for pair, r in metrics["reward_vs_samples"]["matched"].items():
        a, b = pair.split("_vs_")
        rows.append(
            (
                f"{METHODS[a].label} vs {METHODS[b].label} at {r['budget']:.3g} env samples "
                "(paired t over "
                "seeds, each read off its own reward-vs-samples curve)",
                r["claim"],
                f"{r[a]:.3f} vs {r[b]:.3f}",
                _said(r),
            )
        )
    for sigma0, r in metrics["sigma0_sweep"].items():
        rows.append(
            (
                f"masked FTLPP reward, k = {config.K} vs k = 0, sigma0 = {sigma0} (ours)",
                "(flat if the exploration scale forces it)",
                f"{r['final']:.3f} vs {r['initial']:.3f}",
                _said({"verdict": r["improves_verdict"], "p_value": r["improves_p_value"]}),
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
        *(
            ["![reward against cumulative environment samples](reward_vs_samples.png)", ""]
            if len(metrics["reward_vs_samples"]) > 1
            else []
        ),
        "Environment samples per training run (mean over seeds):",
        "",
        "| method | adaptation | evaluation | meta |",
        "|---|---|---|---|",
    ]
    for m, s in samples.items():
        lines.append(
            f"| {METHODS[m].label} | {s['adaptation']:.0f} | {s['evaluation']:.0f} | "
            f"{s['meta']:.0f} |"
        )
    lines += ["", f"Seeds: {metrics['seeds']}; every plotted number is in `fig6_1.csv`."]
    why = _explanations(metrics)
    if why:
        lines += ["", "Where a claim is not shown or fails:", ""] + [f"- {w}" for w in why]
    if notes:
        lines += ["", notes]
    return "\n".join(lines)
