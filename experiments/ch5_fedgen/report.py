"""Figures, report and ``summarize`` of ``ch5_fedgen`` (Tables 5.2-5.3, Figs. 5.3-5.5); the
numbers come from :mod:`experiments.ch5_fedgen.metrics`."""

from __future__ import annotations

from matplotlib.figure import Figure

from experiments.ch5_fedgen.metrics import (
    CONVERGENCE_WINDOW,
    LABELS,
    PAPER_52,
    PAPER_53,
    POLICIES,
    ROWS,
    metrics,
    paper_row,
    timing,
)
from experiments.ch5_fedgen.problem import checkpoints
from experiments.framework.report import Results, first_seed, markdown_table, paper_vs_ours_table
from safejax.envs import courses


def _fig_course(outputs):
    fig = Figure(figsize=(4.2, 4.2))
    ax = fig.add_subplot()
    _draw_course(ax, outputs["traj_courses"][0][0])
    ax.set_title("Fig. 5.3: a sample course (top-down)")
    return fig


def _draw_course(ax, geom):
    from matplotlib.patches import Circle, Rectangle

    for lo, hi in zip(courses.WALLS.lo, courses.WALLS.hi):
        ax.add_patch(Rectangle(tuple(lo), *(hi - lo), color="0.3"))
    for cx, cy, r in geom:
        if r > 0:
            ax.add_patch(Circle((cx, cy), r, color="tab:red"))
    ax.axhline(10.1, color="tab:green")
    ax.plot([0], [1], "s", color="c", ms=8)
    ax.set_xlim(-5.5, 5.5)
    ax.set_ylim(-0.5, 10.8)
    ax.set_aspect("equal")


def _fig_curves(config, outputs, m):
    ks = checkpoints(config)
    y = outputs["y"][0][ks, 0]
    curve = outputs["curve"][0][:, 0]
    b = m["bound_b"]
    fig = Figure(figsize=(9, 3.4))
    a1, a2 = fig.subplots(1, 2)
    a1.plot(ks + 1, curve[:, 0], "o-", label="test E[J]")
    a1.plot(ks + 1, y + b, "--", label="(T1) y_k + b")
    a1.set_title("Fig. 5.4a: learner 1, arrival cost")
    a2.plot(ks + 1, curve[:, 1], "o-", label="test safe rate")
    a2.plot(ks + 1, (1 - config.fedgen.gamma) * (1 - y - b), "--", label="(T2) bound")
    a2.set_title("Fig. 5.4b: learner 1, safe arrival")
    for a in (a1, a2):
        a.set_xlabel("iteration k")
        a.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _fig_traj(outputs):
    """Fig. 5.5: rows = unseen courses, columns = theta_0, theta_kfs, theta_inf."""
    traj, geom = outputs["traj"][0], outputs["traj_courses"][0]  # (3, E, T, 3), (E, 30, 3)
    who = int(outputs["traj_learner"][0]) + 1
    n_e = traj.shape[1]
    fig = Figure(figsize=(9, 3.1 * n_e))
    axes = fig.subplots(n_e, 3, squeeze=False)
    names = ("theta_0", "theta_kfs", "theta_inf")
    for e in range(n_e):
        for p in range(3):
            ax = axes[e, p]
            _draw_course(ax, geom[e])
            ax.plot(traj[p, e, :, 0], traj[p, e, :, 1], color="tab:blue", lw=1.5)
            ax.set_title(f"Fig. 5.5{'abc'[p]}: learner {who}, {names[p]}", fontsize=8)
    fig.tight_layout()
    return fig


def _t52_rows(m, V):
    rows = []
    for c in ROWS:
        for p in POLICIES:
            for i in range(V):
                paper = PAPER_52[c][p][i] if i < 8 else None
                ours = m["table_5_2"][str(i + 1)][p][paper_row(c)]
                rows.append((f"{LABELS[c]} {p}, learner {i + 1}", paper, ours))
    return rows


def _pm(mean, std):
    return f"{mean:.4f}" if std == 0 else f"{mean:.4f} +- {std:.4f}"


def _t53_rows(m):
    rows = []
    for c in ROWS:
        for v, vals in m["table_5_3"].items():
            paper = PAPER_53[c].get(int(v))
            mean, std = vals[paper_row(c)]
            rows.append(
                (
                    f"{LABELS[c]}, |V| = {v}",
                    None if paper is None else _pm(*paper),
                    f"{mean:.4f} +- {std:.4f}",
                    f"{vals['runs']} run(s)",
                )
            )
    return rows


def report(config, m) -> str:
    V = config.n_learners
    cal = m["init_calibration"]
    col = m["collaboration"]
    adopters = [k for k, v in m["adoptions"].items() if v]
    q, q_sched = config.stop_q()
    ncfg = config.nav_config()
    sp, st, tr, cv = (
        m["final_spread"],
        m["stalled_fraction"],
        m["table_5_3_trend"],
        m["convergence"],
    )
    lines = [
        f"Environment preset **{config.preset}**, network "
        f"{config.network or 'of the preset'} ({ncfg.features} inputs, "
        f"n_theta = {m['n_theta']}); stop threshold q = {q:.4g}"
        f"{' = 2 sqrt(n_theta) q_c' if config.q is None else ''}, schedule "
        f"{[[k, round(v, 4)] for k, v in q_sched]}; Cloud bias b = "
        f"{config.fedgen.bias_scale:.4g} x b_gamma (b_gamma = {m['bias']['b_gamma']:.4f}), "
        f"schedule {m['bias']['bias_schedule']}; {config.fedgen.K} iterations, "
        f"{config.n_pairs} antithetic pairs, {config.test_envs} test courses. Every table and "
        "figure below comes from these settings.",
        "",
        'The paper\'s "0.1 E[rho]" rows are compared with our `cost_code` (0.1 rho_code + 0.1 '
        "collided): the number the table prints (spec §4.9.3 fact 5). Our thesis-definition "
        "`dist_cost` = 0.1 E[rho] is in metrics.json.",
        "",
        "## Checks",
        "",
        markdown_table(
            ("check", "result"),
            [
                (
                    "Init calibration (|ours - paper| <= 0.01)",
                    ", ".join(
                        f"{LABELS[c]} {cal[c]['ours']:.4f} vs {cal[c]['paper']:.4f}"
                        f" ({'ok' if cal[c]['within_tol'] else 'off'})"
                        for c in ROWS
                    ),
                ),
                (
                    "T1 violations (test E[J] > y + b)",
                    f"{m['bound_violations_T1']} of {m['bound_checks']} (b = {m['bound_b']:.4f})",
                ),
                (
                    "T2 violations (test safe < (1-gamma)(1-y-b))",
                    f"{m['bound_violations_T2']} of {m['bound_checks']}",
                ),
                (
                    "Pareto: Final no worse than Local, every learner, every run",
                    f"{m['pareto_final_vs_local']} (tolerance {m['pareto_tolerance']:.4f})",
                ),
                (
                    f"Collaboration: mean Final E[J] with {V} learners < isolated mean",
                    f"{col['final_arrival_cost_8']:.4f} vs {col['isolated_arrival_cost']:.4f} "
                    f"({'lower' if col['helps'] else 'not lower'} on {col['seeds']} seed(s): a "
                    "comparison of means, not a test)",
                ),
                (
                    "Final spread max - min Final E[J] (paper 0.0084)",
                    f"{sp['ours']:.4f} ({'misses' if sp['misses'] else 'within'} the paper's "
                    f"+ {sp['tolerance']:.4f}; per seed "
                    f"{', '.join(f'{v:.4f}' for v in sp['per_seed'])})",
                ),
                (
                    "Stalled learners (stopped, Local < half the run's best gain; paper 4 of 8)",
                    f"{st['ours']:.3f} of the learners (per seed {st['per_seed']}; seed 0: "
                    f"{st['learners_seed_0'] or 'none'})",
                ),
                (
                    f"Fig. 5.4 convergence: |test E[J] change| over iterations {cv['window'][0]}"
                    f"-{cv['window'][1]} <= {cv['tolerance']}",
                    f"{cv['converged_learners']} of {V} learners; theta constant over the last "
                    f"{CONVERGENCE_WINDOW} iterations: {cv['theta_constant_learners']} of {V} "
                    "(a numeric check, not a test)",
                ),
                (
                    "Table 5.3 trend: slope of Final E[J] in |V| < 0 "
                    f"(paper slope {tr['paper_slope']:.4f})",
                    _trend_text(tr),
                ),
                ("learners that adopted", ", ".join(adopters) or "none"),
                ("non-finite fitness iterations", m["nonfinite_fitness_iterations"]),
            ],
        ),
        "",
        "## Table 5.2",
        "",
        paper_vs_ours_table(_t52_rows(m, V)),
        "",
        "## Table 5.3",
        "",
        paper_vs_ours_table(_t53_rows(m)),
        "",
        *_sweep_section(m),
        "![Fig. 5.3](fig5_3.png)",
        "",
        "![Fig. 5.4](fig5_4.png)",
        "",
        "![Fig. 5.5](fig5_5.png)",
    ]
    return "\n".join(lines)


def _trend_text(tr) -> str:
    if tr["slope"] is None:
        return f"not shown ({tr['runs']} runs: too few for a slope)"
    lo, hi = tr["ci"]
    return (
        f"**{tr['verdict']}**: slope {tr['slope']:.4f} per learner, 95% CI [{lo:.4f}, {hi:.4f}], "
        f"one-sided p = {tr['p_value']:.3g} ({tr['runs']} runs; {tr['test']})"
    )


def _sweep_section(m) -> list[str]:
    if not m["q_sweep"]:
        return []
    rows = [
        (
            f"{r['q']:.3g}",
            f"{r['stopped']} of {len(r['first_stop'])}",
            ", ".join("-" if k is None else str(k) for k in r["first_stop"]),
            f"{r['adoptions']} ({r['adopters']} learners)",
            f"{r['stalled_fraction']:.3f}",
            f"{r['local_arrival_cost']:.4f}",
            f"{r['final_arrival_cost']:.4f}",
            f"{r['final_safe_rate']:.4f}",
        )
        for r in m["q_sweep"]
    ]
    header = (
        "q",
        "stopped",
        "first stop (per learner)",
        "adoptions",
        "stalled",
        "mean Local E[J]",
        "mean Final E[J]",
        "mean Final safe",
    )
    return [
        "## Stop threshold sweep",
        "",
        f"The {m['q_sweep_network']} network; seed 0's learners and streams for every q (common "
        f"random numbers), {m['q_sweep_K']} iterations, evaluated on the first "
        f"{m['q_sweep_envs']} test courses. Stalled: the rule of the checks table.",
        "",
        markdown_table(header, rows),
        "",
    ]


def summarize(config, outputs, extras) -> Results:
    """Tables 5.2-5.3 and the checks (``metrics``), Figs. 5.3-5.5, the arrays and the report."""
    outputs = first_seed(outputs, extras)
    m = metrics(config, outputs)
    figures = {
        "fig5_3": _fig_course(outputs),
        "fig5_4": _fig_curves(config, outputs, m),
        "fig5_5": _fig_traj(outputs),
    }
    names = ("y", "z_norm", "stop", "adopt", "curve", "k_fs", "last_change")
    arrays = {name: outputs[name][0] for name in names}
    arrays["table"] = outputs["table"][0, -1]
    arrays["table_runs"] = outputs["table"]
    arrays["sizes"] = outputs["sizes"][0]
    return Results(
        metrics=m, arrays=arrays, figures=figures, report=report(config, m), timing=timing(outputs)
    )
