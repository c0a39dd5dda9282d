"""Metrics, figures and report of the ``ch3_lidgpr`` reproduction (Sec. 3.5): summarize.

Imports only the library and the framework, never its simulate module (run.py).
"""

from __future__ import annotations

import jax
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from experiments.framework.report import Results, paper_vs_ours_table  # noqa: E402
from safejax.lidgpr import scenarios  # noqa: E402

LABELS = {
    "lidgpr_nn": "LiDGPR (NN), printed weight",
    "lidgpr_nn_unit": "LiDGPR (NN), unit weight",
    "agent_nn": "agent-based GPR (NN)",
    "agent_full": "agent-based GPR (full)",
    "lidgpr_full": "LiDGPR (full)",
    "cnn": "cNN-GPR",
    "central_full": "centralized full GPR",
}


def _runs(tree, extras):
    """Merge the leading [seed?, chunk, rep] axes into one run axis."""
    lead = 3 if extras.get("seed_axis") else 2
    return jax.tree_util.tree_map(
        lambda a: np.asarray(a).reshape(-1, *np.asarray(a).shape[lead:]), tree
    )


def _curves(m):
    """{method: (R, T, n)} of per-agent err and var (pooled methods broadcast to n agents)."""
    n = m["lidgpr_nn_theory"]["err"].shape[-1]
    out = {"err": {}, "var": {}}
    for key, src, field in (
        ("lidgpr_nn", "lidgpr_nn_theory", ""),
        ("lidgpr_nn_unit", "lidgpr_nn_unit", ""),
        ("agent_nn", "lidgpr_nn_theory", "_local"),
        ("agent_full", "lidgpr_full", "_local"),
        ("lidgpr_full", "lidgpr_full", ""),
    ):
        out["err"][key] = m[src]["err" + field]
        out["var"][key] = m[src]["var" + field]
    for key in ("cnn", "central_full"):
        for q in ("err", "var"):
            out[q][key] = np.repeat(m[key][q][..., None], n, axis=-1)
    return out


def _near_other_robots(Z_traj, ZS, agent, radius=0.5):
    """(S,) bool: test points within ``radius`` of another robot's samples (spec E4)."""
    others = np.delete(Z_traj, agent, axis=1).reshape(-1, 2)
    d = np.linalg.norm(ZS[:, None, :] - others[None, :, :], axis=-1).min(axis=1)
    return d <= radius


def summarize(config, outputs, extras) -> Results:
    runs = _runs({k: v for k, v in outputs.items() if k not in ("eta", "signal")}, extras)
    eta = np.asarray(outputs["eta"]).reshape(-1, np.asarray(outputs["eta"]).shape[-1])
    m = runs["metrics"]
    curves = _curves(m)
    mean = lambda a: a.mean(axis=0)  # over runs -> (T, n)
    mse = {
        "robot1": {k: mean(v)[:, 0].tolist() for k, v in curves["err"].items()},
        "all_robots": {k: mean(v).mean(-1).tolist() for k, v in curves["err"].items()},
    }
    variance = {
        "robot1": {k: mean(v)[:, 0].tolist() for k, v in curves["var"].items()},
        "all_robots": {k: mean(v).mean(-1).tolist() for k, v in curves["var"].items()},
    }
    mse_std_robot1 = {k: v.std(axis=0)[:, 0].tolist() for k, v in curves["err"].items()}

    maps = runs["maps"]
    agent_var = maps["agent_nn"][1]  # (R, n, S)
    lid_var = maps["lidgpr_nn_theory"][1]
    lid_var_unit = maps["lidgpr_nn_unit"][1]
    n = agent_var.shape[1]
    pareto = {f"robot{i + 1}": float((lid_var[:, i] <= agent_var[:, i]).mean()) for i in range(n)}
    pareto_strict = {
        f"robot{i + 1}": float((lid_var[:, i] < agent_var[:, i]).mean()) for i in range(n)
    }

    th = m["lidgpr_nn_theory"]
    r1 = lambda a: a.mean(axis=0)[:, 0].tolist()
    bounds = {
        "thm333_part1": {
            "lower": r1(th["thm333_lower"]),
            "upper": r1(th["thm333_upper"]),
            "measured_agent_nn_variance": r1(th["var_local"]),
        },
        "thm338_part1": {
            "bound_squared": r1(th["thm338_part1"]),
            "bound_squared_x0.023": (0.023 * th["thm338_part1"].mean(0)[:, 0]).tolist(),
            "measured_agent_nn_mse": r1(th["err_local"]),
        },
        "thm333_part2": {
            "bound_x10": (10 * th["thm333_part2"].mean(0)[:, 0]).tolist(),
            "measured_variance_gain": r1(th["var_gain"]),
        },
        "thm338_part2": {
            "bound_x10": (10 * th["thm338_part2"].mean(0)[:, 0]).tolist(),
            "measured_error_gain": r1(th["err_gain"]),
        },
    }
    # checks of its derivation
    ZS = np.asarray(scenarios.grid(config.grid_per_side))
    Z_traj = np.asarray(scenarios.spiral_trajectories(config.T))
    e1 = bool(
        np.all(m["lidgpr_nn_theory"]["var"][..., 0] <= m["lidgpr_nn_theory"]["var_local"][..., 0])
    )
    final = {q: {k: float(v[:, -1, 0].mean()) for k, v in curves[q].items()} for q in curves}
    near = _near_other_robots(Z_traj, ZS, 0)
    gain = (agent_var - lid_var)[:, 0]
    gain_unit = (agent_var - lid_var_unit)[:, 0]
    e4 = {
        "theory": [float(gain[:, near].mean()), float(gain[:, ~near].mean())],
        "unit": [float(gain_unit[:, near].mean()), float(gain_unit[:, ~near].mean())],
    }
    variances = np.asarray(runs["variance"]).ravel()
    variances_eq34 = np.asarray(runs["variance_eq34"]).ravel()
    checks = {
        "E1_lidgpr_var_le_agent_nn_every_run_and_t": e1,
        "E2_lidgpr_err_le_agent_nn_all_t": bool(
            np.all(
                curves["err"]["lidgpr_nn"].mean(0)[:, 0]
                <= curves["err"]["agent_nn"].mean(0)[:, 0] + 1e-3
            )
        ),
        "E3_central_le_cnn_le_agent_nn_final": bool(
            final["err"]["central_full"] <= final["err"]["cnn"] <= final["err"]["agent_nn"]
            and final["var"]["central_full"] <= final["var"]["cnn"] <= final["var"]["agent_nn"]
        ),
        "E4_gain_near_other_robots_vs_elsewhere": e4,
        "E5_lidgpr_nn_le_agent_full_final_printed_weight": bool(
            final["err"]["lidgpr_nn"] <= final["err"]["agent_full"]
        ),
        "E5_lidgpr_nn_le_agent_full_final_unit_weight": bool(
            final["err"]["lidgpr_nn_unit"] <= final["err"]["agent_full"]
        ),
    }
    measured = extras.get("measure", {})
    timing = {  # wall-clock measurements: timing.json, not metrics.json
        "predictions_per_second": {
            "by_t": dict(
                zip(
                    [str(int(t)) for t in measured.get("t_points", [])],
                    measured.get("predictions_per_second", []),
                )
            ),
            "mean": float(np.mean(measured["predictions_per_second"])) if measured else None,
        },
        "timing_fit": measured.get("timing_fit"),
        "timing_fits": measured.get("timing_fits"),
        "timing": measured,
    }
    metrics = {
        "mse": mse,
        "variance": variance,
        "mse_std_robot1": mse_std_robot1,
        "pareto": pareto,
        "pareto_strict": pareto_strict,
        "bounds": bounds,
        "final_robot1": final,
        "sigma_f2": {
            "rule": config.variance_rule,
            "used_range": [float(variances.min()), float(variances.max())],
            "eq3.4_range": [float(np.nanmin(variances_eq34)), float(np.nanmax(variances_eq34))],
            "paper_range": [1.1, 5.8],
        },
        "checks": checks,
        "simulations": int(variances.size),
    }
    figures = _figures(config, runs, curves, bounds, eta[0], ZS, Z_traj)
    report = _report(config, metrics, timing)
    arrays = {"err_" + k: v for k, v in curves["err"].items()} | {
        "var_" + k: v for k, v in curves["var"].items()
    }

    return Results(metrics=metrics, arrays=arrays, figures=figures, report=report, timing=timing)


def _map(ax, ZS, values, title, side):
    im = ax.imshow(
        values.reshape(side, side).T, origin="lower", extent=(1, 10, 1, 10), cmap="viridis"
    )
    ax.set_title(title, fontsize=8)
    plt.colorbar(im, ax=ax, fraction=0.046)


def _figures(config, runs, curves, bounds, eta, ZS, Z_traj):
    side = config.grid_per_side
    maps = runs["maps"]
    figs = {}
    fig, ax = plt.subplots(1, 2, figsize=(9, 4))
    for i in range(Z_traj.shape[1]):
        ax[0].plot(Z_traj[:, i, 0], Z_traj[:, i, 1], ".-", ms=2, label=f"robot {i + 1}")
    ax[0].add_patch(plt.Rectangle((1, 1), 9, 9, fill=False, ls="--"))
    ax[0].legend(fontsize=7)
    ax[0].set_title("(a) trajectories", fontsize=8)
    _map(ax[1], ZS, eta, "(b) ground truth of eta (run 0)", side)
    fig.tight_layout()
    figs["fig3_2_trajectories_signal"] = fig

    fig, ax = plt.subplots(1, 2, figsize=(9, 4))
    mu, var = maps["cnn"][0][0], maps["cnn"][1][0]
    _map(ax[0], ZS, var, "(a) cNN-GPR predictive variance", side)
    _map(ax[1], ZS, (mu - eta) ** 2, "(b) cNN-GPR squared error", side)
    fig.tight_layout()
    figs["fig3_3_cnn_maps"] = fig

    fig, ax = plt.subplots(3, 2, figsize=(9, 12))
    rows = (
        ("agent_nn", None),
        ("lidgpr_nn_theory", "qualified_theory"),
        ("lidgpr_nn_unit", "qualified_unit"),
    )
    agg = np.asarray(scenarios.subgrid_indices(side, config.agg_stride))
    for r, (name, qual) in enumerate(rows):
        mu, var = maps[name][0][0, 0], maps[name][1][0, 0]
        _map(ax[r, 0], ZS, var, f"variance, robot 1: {name}", side)
        _map(ax[r, 1], ZS, (mu - eta) ** 2, f"squared error, robot 1: {name}", side)
        if qual is not None:
            q = np.asarray(maps[qual][0, 0]).astype(bool)
            for c in range(2):
                ax[r, c].plot(ZS[agg[q], 0], ZS[agg[q], 1], "r.", ms=2)
        for c in range(2):
            for i in range(1, Z_traj.shape[1]):
                ax[r, c].plot(Z_traj[:, i, 0], Z_traj[:, i, 1], "w-", lw=0.6)
            ax[r, c].set_xlim(1, 10)
            ax[r, c].set_ylim(1, 10)
    fig.tight_layout()
    figs["fig3_4_robot1_maps"] = fig

    t = np.arange(1, config.T + 1)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    # a line style and marker per method: curves that coincide stay told apart
    for j, k in enumerate(curves["err"]):
        style = dict(ls=("-", "--", "-.", (0, (1, 1)))[j % 4], marker="os^vD<>"[j % 7], ms=3)
        style["markevery"] = max(1, config.T // 8)
        ax[0].plot(t, curves["err"][k].mean(0)[:, 0], label=LABELS[k], **style)
        ax[1].plot(t, curves["var"][k].mean(0)[:, 0], label=LABELS[k], **style)
    ax[0].plot(t, bounds["thm338_part1"]["bound_squared_x0.023"], "k:", label="Thm 3.3.8 I x0.023")
    ax[1].plot(t, bounds["thm333_part1"]["upper"], "k:", label="Thm 3.3.3 I upper")
    ax[1].plot(t, bounds["thm333_part1"]["lower"], "k-.", label="Thm 3.3.3 I lower")
    ax[0].set_ylabel("mean squared error over Z* (robot 1)")
    ax[1].set_ylabel("mean predictive variance over Z* (robot 1)")
    for a in ax:
        a.set_xlabel("iteration t")
        a.set_yscale("log")
        a.legend(fontsize=6)
    fig.tight_layout()
    figs["fig3_5a_errors_variances"] = fig

    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    ax[0].plot(t, bounds["thm333_part2"]["measured_variance_gain"], label="actual variance gain")
    ax[0].plot(t, bounds["thm333_part2"]["bound_x10"], "k:", label="Thm 3.3.3 II x10")
    ax[1].plot(t, bounds["thm338_part2"]["measured_error_gain"], label="actual error gain")
    ax[1].plot(t, bounds["thm338_part2"]["bound_x10"], "k:", label="Thm 3.3.8 II proxy x10")
    for a, title in zip(ax, ("(b) variance gain, robot 1", "(c) error gain, robot 1")):
        a.set_title(title, fontsize=8)
        a.set_xlabel("iteration t")
        a.legend(fontsize=7)
    fig.tight_layout()
    figs["fig3_5bc_gains_vs_bounds"] = fig
    return figs


def _fmt(x):
    return "n/a" if x is None else f"{x:.4g}"


def _fit_rows(fits) -> list:
    """Rows of the paper's growth fits of the step time (ms) against t beside ours."""
    if not fits:
        return []
    nn, brute, full = fits["lidgpr_nn_ms"], fits["bruteforce_nn_ms"], fits["lidgpr_full_ms_cubic"]
    cubic = " ".join(f"{c:+.3g} t^{3 - i}" for i, c in enumerate(full[:-1])) + f" {full[-1]:+.3g}"
    return [
        (
            "LiDGPR (NN) step time vs t (ms, linear fit)",
            "33.2 t + 200 (O(t): a scan over the local data)",
            f"{nn['slope']:.3g} t + {nn['intercept']:.3g}",
            "streaming NN (one comparison per new point): flat in t",
        ),
        (
            "brute-force NN prediction vs t (ms, linear fit)",
            "(the paper's O(t) NN)",
            f"{brute['slope']:.3g} t + {brute['intercept']:.3g}",
            "ours, the same 1-NN posterior by a scan: grows with t",
        ),
        (
            "LiDGPR (full) step time vs t (ms, cubic fit)",
            "0.256 t^3 - 0.1 t^2 - 0.512 t + 27.6",
            cubic.replace("t^1", "t").replace("+-", "-"),
            "O(t^3); this machine",
        ),
    ]


def _report(config, metrics, timing) -> str:
    f = metrics["final_robot1"]
    c = metrics["checks"]
    tf = timing.get("timing_fit") or {}
    pps = timing["predictions_per_second"]["mean"]
    rows = [
        (
            "sigma_f^2 per run",
            "1.1 - 5.8 (by (3.4))",
            f"{metrics['sigma_f2']['used_range']} (rule {config.variance_rule}); (3.4) as printed "
            f"would give {[round(v, 1) for v in metrics['sigma_f2']['eq3.4_range']]}",
            "choices A4: neither reading of (3.4) gives the printed range",
        ),
        (
            "LiDGPR (NN) variance <= agent-based (NN), every t",
            "yes (Fig. 3.4, 3.5a)",
            "yes" if c["E1_lidgpr_var_le_agent_nn_every_run_and_t"] else "NO",
            "deterministic (E1)",
        ),
        (
            "centralized full <= cNN <= agent NN (t = T)",
            "yes (Fig. 3.5a)",
            "yes" if c["E3_central_le_cnn_le_agent_nn_final"] else "NO",
            f"MSE {_fmt(f['err']['central_full'])} / {_fmt(f['err']['cnn'])} / "
            f"{_fmt(f['err']['agent_nn'])}",
        ),
        (
            "LiDGPR (NN) MSE <= agent-based (full), printed weight",
            "yes (Fig. 3.5a)",
            "yes" if c["E5_lidgpr_nn_le_agent_full_final_printed_weight"] else "NO",
            f"{_fmt(f['err']['lidgpr_nn'])} vs {_fmt(f['err']['agent_full'])}",
        ),
        (
            "LiDGPR (NN) MSE <= agent-based (full), unit weight",
            "(authors' later code)",
            "yes" if c["E5_lidgpr_nn_le_agent_full_final_unit_weight"] else "NO",
            f"{_fmt(f['err']['lidgpr_nn_unit'])} vs {_fmt(f['err']['agent_full'])}",
        ),
        (
            "LiDGPR (NN) MSE robot 1, t = T",
            "figure only",
            _fmt(f["err"]["lidgpr_nn"]),
            f"agent NN {_fmt(f['err']['agent_nn'])}",
        ),
        (
            "prediction rate per agent",
            "1000 / s (sd 153), Xeon 2.6 GHz",
            f"{_fmt(pps)} / s",
            "this machine, streaming NN",
        ),
        (
            "time fit slope (s / test point / data point)",
            "2.13e-6",
            _fmt(tf.get("slope_s_per_point_per_datum")),
            "streaming NN: flat in t",
        ),
        (
            "time fit intercept (s / test point)",
            "1.19e-3",
            _fmt(tf.get("intercept_s_per_point")),
            "",
        ),
        *_fit_rows(timing.get("timing_fits")),
    ]
    e4 = c["E4_gain_near_other_robots_vs_elsewhere"]
    body = [
        f"Sec. 3.5, {metrics['simulations']} simulations, T = {config.T}, |Z*| = "
        f"{config.grid_per_side**2}.",
        "",
        paper_vs_ours_table(rows),
        "",
        "With the fusion weight as printed, max{0, c - psi_i}, the weight is of order "
        "sigma^2 / sigma_f^2, so LiDGPR (NN) moves only slightly away from agent-based GPR (NN); "
        "the paper's claim that LiDGPR (NN) beats agent-based GPR (full) is then not reproduced. "
        "With the unit weight of the authors' later code the gain is large. Both are reported; "
        "the default is the printed weight.",
        "",
        f"Variance gain of robot 1 near other robots' samples vs elsewhere (E4): printed weight "
        f"{e4['theory'][0]:.3g} vs {e4['theory'][1]:.3g}; unit weight {e4['unit'][0]:.3g} vs "
        f"{e4['unit'][1]:.3g}.",
        "",
        "![Fig 3.2](fig3_2_trajectories_signal.png)",
        "![Fig 3.3](fig3_3_cnn_maps.png)",
        "![Fig 3.4](fig3_4_robot1_maps.png)",
        "![Fig 3.5a](fig3_5a_errors_variances.png)",
        "![Fig 3.5b/c](fig3_5bc_gains_vs_bounds.png)",
    ]
    return "\n".join(body)
