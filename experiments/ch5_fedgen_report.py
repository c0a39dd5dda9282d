"""Metrics, figures and report of ``ch5_fedgen`` (Tables 5.2-5.3, Figs. 5.3-5.5)."""

from __future__ import annotations

import math

import numpy as np
from matplotlib.figure import Figure

from experiments.report import Results, first_seed, markdown_table, paper_vs_ours_table
from safejax.envs import obstacle_course
from safejax.rl import generalization

POLICIES = ("init", "local", "final")
# columns of the per-policy evaluation (rl.nav.EvalMetrics order)
COLUMNS = ("dist_cost", "arrival_cost", "safe_rate", "cost_code", "collision_rate", "timeout_rate")
ROWS = ("dist_cost", "arrival_cost", "safe_rate")
LABELS = {"dist_cost": "0.1 E[rho]", "arrival_cost": "E[J]", "safe_rate": "safe arrival"}
# Table 5.2 (learners 1..8): {row: {policy: values}}
PAPER_52 = {
    "dist_cost": {
        "init": (0.5198, 0.5170, 0.5208, 0.5210, 0.5148, 0.5231, 0.5237, 0.5167),
        "local": (0.0436, 0.0396, 0.0331, 0.4810, 0.4105, 0.0341, 0.3992, 0.4989),
        "final": (0.0374, 0.0396, 0.0331, 0.0335, 0.0353, 0.0341, 0.0363, 0.0335),
    },
    "arrival_cost": {
        "init": (0.8743, 0.8761, 0.8744, 0.8782, 0.8692, 0.8748, 0.8797, 0.8732),
        "local": (0.3759, 0.3763, 0.3701, 0.8385, 0.7815, 0.3700, 0.7622, 0.8569),
        "final": (0.3748, 0.3763, 0.3701, 0.3679, 0.3711, 0.3700, 0.3716, 0.3704),
    },
    "safe_rate": {
        "init": (0.1802, 0.1776, 0.1800, 0.1746, 0.1876, 0.1794, 0.1724, 0.1818),
        "local": (0.9320, 0.9408, 0.9522, 0.2314, 0.3172, 0.9450, 0.3426, 0.2054),
        "final": (0.9386, 0.9408, 0.9522, 0.9452, 0.9432, 0.9450, 0.9428, 0.9468),
    },
}
# Table 5.3: {row: {|V|: (mean, std)}}
PAPER_53 = {
    "dist_cost": {
        1: (0.4989, 0.0),
        2: (0.1548, 0.0132),
        4: (0.1391, 0.0247),
        6: (0.0760, 0.0126),
        8: (0.0354, 0.0021),
    },
    "arrival_cost": {
        1: (0.8569, 0.0),
        2: (0.4997, 0.0158),
        4: (0.4910, 0.0234),
        6: (0.4111, 0.0169),
        8: (0.3715, 0.0027),
    },
    "safe_rate": {
        1: (0.2054, 0.0),
        2: (0.7325, 0.0225),
        4: (0.7563, 0.0338),
        6: (0.8717, 0.0256),
        8: (0.9442, 0.0038),
    },
}
CALIBRATION_TOL = 0.01  # spec §5.3 item 1


def checkpoints(config) -> np.ndarray:
    """Log indices (k - 1) of the Fig. 5.4 evaluations: 0, eval_every, ..., and K - 1."""
    return np.unique(np.r_[np.arange(0, config.K, config.eval_every), config.K - 1])


def _col(name):
    return COLUMNS.index(name)


def _paper_row(name):
    """The column compared with the paper's row: the paper's "0.1 E[rho]" is the code's cost."""
    return "cost_code" if name == "dist_cost" else name


def y_samples(config) -> int:
    ncfg = config.nav_config()
    return ncfg.y_envs or config.n_env * config.n_init


def _events(flags, first_only=False):
    """{learner: [iterations k (1-based) where the flag turned on]}."""
    flags = np.asarray(flags, bool)  # (K, V)
    prev = np.vstack([np.zeros((1, flags.shape[1]), bool), flags[:-1]])
    on = flags & ~prev
    out = {}
    for i in range(flags.shape[1]):
        ks = (np.flatnonzero(on[:, i]) + 1).tolist()
        out[str(i + 1)] = ks[:1] if first_only else ks
    return out


def _chunk_rows(outputs):
    """(|V|, seed, table (V, 3, 6)) of every run."""
    tables, sizes = outputs["table"], outputs["sizes"]  # (seeds, S, V, 3, 6), (seeds, S)
    return [
        (int(sizes[c, j]), c, tables[c, j])
        for c in range(tables.shape[0])
        for j in range(tables.shape[1])
    ]


def metrics(config, outputs) -> dict:
    main = outputs["table"][0, -1]  # (V, 3, 6): seed 0, the main run
    V = config.n_learners
    t52 = {
        str(i + 1): {
            p: {c: float(main[i, j, _col(c)]) for c in COLUMNS} for j, p in enumerate(POLICIES)
        }
        for i in range(V)
    }
    t53 = {}
    for v in sorted(set(config.team_sizes)):
        rows = [t[:v, 2] for n, _, t in _chunk_rows(outputs) if n == v]
        allf = np.concatenate(rows)
        t53[str(v)] = {
            c: [float(np.mean(allf[:, _col(c)])), float(np.std(allf[:, _col(c)]))] for c in COLUMNS
        }
        t53[str(v)]["runs"] = len(rows)
    # Fig. 5.4: every learner's test curve against the bounds of its own y
    ks = checkpoints(config)
    b = generalization.hoeffding_bias(config.gamma, y_samples(config))
    y = outputs["y"][0][ks]  # (C, V)
    curve = outputs["curve"][0]  # (C, V, 2)
    ub = generalization.t1_upper(y, b)
    lb = generalization.t2_lower(y, b, config.gamma)
    v1 = int(np.sum(curve[..., 0] > ub))
    v2 = int(np.sum(curve[..., 1] < lb))
    n_checks = int(np.prod(y.shape))
    # Pareto and collaboration, per chunk (pooled over seeds for the largest |V|)
    eps = 3 * math.sqrt(0.25 / config.test_envs)
    pareto = []
    for _, _, t in _chunk_rows(outputs):
        ok = np.isfinite(t[:, 0, 0])
        t = t[ok]
        pareto.append(
            bool(
                np.all(t[:, 2, _col("arrival_cost")] <= t[:, 1, _col("arrival_cost")] + eps)
                and np.all(t[:, 2, _col("dist_cost")] <= t[:, 1, _col("dist_cost")] + eps)
                and np.all(t[:, 2, _col("safe_rate")] >= t[:, 1, _col("safe_rate")] - eps)
            )
        )
    big = [t for n, _, t in _chunk_rows(outputs) if n == V]
    final8 = float(np.mean([t[:, 2, _col("arrival_cost")].mean() for t in big]))
    local8 = float(np.mean([t[:, 1, _col("arrival_cost")].mean() for t in big]))
    init = main[:, 0]
    calib = {c: float(np.mean(init[:, _col(_paper_row(c))])) for c in ROWS}
    paper_init = {c: float(np.mean(PAPER_52[c]["init"])) for c in ROWS}
    finals = main[:, 2, _col("arrival_cost")]
    adopt = _events(outputs["adopt"][0])
    return {
        "preset": config.preset,
        "bias": {
            "b_gamma": generalization.hoeffding_bias(config.gamma, config.n_env * config.n_init),
            "bias_scale": config.bias_scale,
            "bias_schedule": [list(s) for s in config.bias_schedule],
        },
        "table_5_2": t52,
        "table_5_3": t53,
        "bound_b": float(b),
        "bound_checks": n_checks,
        "bound_violations_T1": v1,
        "bound_violations_T2": v2,
        "adoptions": adopt,
        "stop_iterations": _events(outputs["stop"][0]),
        "first_stop": {k: (v[0] if v else None) for k, v in _events(outputs["stop"][0]).items()},
        "pareto_final_vs_local": bool(all(pareto)),
        "pareto_tolerance": eps,
        "collaboration": {
            "final_arrival_cost_8": final8,
            "isolated_arrival_cost": local8,
            "helps": final8 < local8,
            "seeds": len(big),
        },
        "consensus_spread": float(finals.max() - finals.min()),
        "init_calibration": {
            c: {
                "ours": calib[c],
                "paper": paper_init[c],
                "within_tol": abs(calib[c] - paper_init[c]) <= CALIBRATION_TOL,
            }
            for c in ROWS
        },
        "nonfinite_fitness_iterations": int(np.sum(outputs["nonfinite"])),
        "fig5_5_learner": int(outputs["traj_learner"][0]) + 1,
    }


def timing(outputs) -> dict:
    """Mean training wall time per team size (timing.json, kept out of the metrics)."""
    return {
        "train_seconds": {
            str(v): float(np.mean(outputs["train_s"][:, j]))
            for j, v in enumerate(outputs["sizes"][0])
        }
    }


def _fig_course(outputs):
    fig = Figure(figsize=(4.2, 4.2))
    ax = fig.add_subplot()
    _draw_course(ax, outputs["traj_courses"][0][0])
    ax.set_title("Fig. 5.3: a sample course (top-down)")
    return fig


def _draw_course(ax, geom):
    from matplotlib.patches import Circle, Rectangle

    for lo, hi in zip(obstacle_course.WALLS.lo, obstacle_course.WALLS.hi):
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
    a2.plot(ks + 1, (1 - config.gamma) * (1 - y - b), "--", label="(T2) bound")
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
                ours = m["table_5_2"][str(i + 1)][p][_paper_row(c)]
                rows.append((f"{LABELS[c]} {p}, learner {i + 1}", paper, ours))
    return rows


def _pm(mean, std):
    return f"{mean:.4f}" if std == 0 else f"{mean:.4f} +- {std:.4f}"


def _t53_rows(m):
    rows = []
    for c in ROWS:
        for v, vals in m["table_5_3"].items():
            paper = PAPER_53[c].get(int(v))
            mean, std = vals[_paper_row(c)]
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
    lines = [
        f"Environment preset **{config.preset}**; Cloud bias b = {config.bias_scale:.4g} x "
        f"b_gamma (b_gamma = {m['bias']['b_gamma']:.4f}), schedule {m['bias']['bias_schedule']}; "
        f"{config.K} iterations, {config.n_pairs} antithetic pairs, {config.test_envs} test "
        "courses. Every table and figure below comes from this preset and bias.",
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
                ("Consensus spread max - min Final E[J]", f"{m['consensus_spread']:.4f}"),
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
        "![Fig. 5.3](fig5_3.png)",
        "",
        "![Fig. 5.4](fig5_4.png)",
        "",
        "![Fig. 5.5](fig5_5.png)",
    ]
    return "\n".join(lines)


def summarize(config, outputs, extras) -> Results:
    outputs = first_seed(outputs, extras)
    m = metrics(config, outputs)
    figures = {
        "fig5_3": _fig_course(outputs),
        "fig5_4": _fig_curves(config, outputs, m),
        "fig5_5": _fig_traj(outputs),
    }
    arrays = {name: outputs[name][0] for name in ("y", "z_norm", "stop", "adopt", "curve")}
    arrays["table"] = outputs["table"][0, -1]
    arrays["table_runs"] = outputs["table"]
    arrays["sizes"] = outputs["sizes"][0]
    return Results(
        metrics=m, arrays=arrays, figures=figures, report=report(config, m), timing=timing(outputs)
    )
