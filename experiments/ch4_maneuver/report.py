"""Metrics, figures and report of the ``ch4_maneuver`` reproduction (Figs. 4.4-4.5).

Imports :mod:`experiments.ch4_maneuver.problem` and :mod:`experiments.ch4_maneuver.stats`, never
its simulate module (run.py).
"""

from __future__ import annotations

import math

import jax
import numpy as np
from matplotlib.figure import Figure

from experiments.ch4_maneuver import stats
from experiments.ch4_maneuver.problem import SLOTS, configuration, fields
from experiments.framework.report import Results, first_seed, paper_vs_ours_table
from safejax.envs import wind, zermelo

LABELS = {"dslap": "dSLAP", "robust": "Robust", "vanilla": "Vanilla", "known": "Known"}
# a colour, line style and marker per method (the same in every panel): equal rates (e.g.
# every method at 1.0) stay told apart
STYLES = {
    "dslap": dict(ls="-", marker="o", color="tab:blue"),
    "robust": dict(ls="--", marker="s", color="tab:orange"),
    "vanilla": dict(ls="-.", marker="^", color="tab:green"),
    "known": dict(ls=":", marker="D", mfc="none", color="tab:red"),
}
KINDS = {"obstacle": zermelo.OBSTACLE, "robot": zermelo.ROBOT, "exit": zermelo.EXIT}


def _split(config, outputs):
    """{method: {r_w: {n: (status (C, F, n), time, violations (C, F), premise)}}}."""
    R = len(config.r_w)
    out = {}
    for m, method in enumerate(config.methods):
        out[method] = {}
        for r, rw in enumerate(config.r_w):
            c = m * R + r
            out[method][rw] = {
                n: (
                    outputs["status"][c, t, :, :, :n],
                    outputs["time"][c, t, :, :, :n],
                    outputs["violations"][c, t],
                    outputs["premise"][c, t],
                )
                for t, n in enumerate(config.team_sizes)
            }
    return out


def _rate(status, code=zermelo.ARRIVED):
    return float(np.mean(status == code)) if status.size else float("nan")


def per_scenario(config, outputs) -> tuple[dict, np.ndarray, np.ndarray]:
    """({method: (S,) safe arrivals per scenario}, (S,) robots per scenario, (S,) r_w index of
    each scenario), the scenarios in the same order (r_w, team size, configuration, field) for
    every method. The r_w index labels the design's strata (r_w is set, not drawn)."""
    data = _split(config, outputs)
    arrivals, robots, strata = {}, None, None
    for method, by_rw in data.items():
        st = [(i, by_rw[rw][n][0]) for i, rw in enumerate(by_rw) for n in by_rw[rw]]  # (C, F, n)
        arrivals[method] = np.concatenate([np.sum(a == zermelo.ARRIVED, -1).ravel() for _, a in st])
        robots = np.concatenate([np.full(a.shape[0] * a.shape[1], a.shape[-1]) for _, a in st])
        strata = np.concatenate([np.full(a.shape[0] * a.shape[1], i) for i, a in st])
    return arrivals, robots, strata


def metrics(config, outputs) -> dict:
    data = _split(config, outputs)
    sar, sar_rw, pooled, scen, coll, times, viol = {}, {}, {}, {}, {}, {}, {}
    for method, by_rw in data.items():
        allst = np.concatenate([by_rw[rw][n][0].ravel() for rw in by_rw for n in by_rw[rw]])
        pooled[method] = _rate(allst)
        sar[method] = {
            str(n): _rate(np.concatenate([by_rw[rw][n][0].ravel() for rw in by_rw]))
            for n in config.team_sizes
        }
        sar_rw[method] = {
            str(rw): _rate(np.concatenate([by_rw[rw][n][0].ravel() for n in by_rw[rw]]))
            for rw in by_rw
        }
        scen[method] = {
            str(n): float(
                np.mean(np.concatenate([np.all(by_rw[rw][n][0] == 1, -1).ravel() for rw in by_rw]))
            )
            for n in config.team_sizes
        }
        coll[method] = {k: _rate(allst, code) for k, code in KINDS.items()}
        coll[method]["timeout"] = _rate(allst, zermelo.ACTIVE)
        times[method] = {}
        for n in config.team_sizes:
            st = np.concatenate([by_rw[rw][n][0].ravel() for rw in by_rw])
            tt = np.concatenate([by_rw[rw][n][1].ravel() for rw in by_rw])
            ok = st == zermelo.ARRIVED
            times[method][str(n)] = float(np.mean(tt[ok])) if ok.any() else float("nan")
        viol[method] = int(sum(by_rw[rw][n][2].sum() for rw in by_rw for n in by_rw[rw]))
    premise = {
        method: int(sum(by_rw[rw][n][3].sum() for rw in by_rw for n in by_rw[rw]))
        for method, by_rw in data.items()
    }
    n_scen = len(config.r_w) * config.n_fields * len(config.team_sizes) * config.n_configs
    order = ["known", "dslap", "robust", "vanilla"]
    have = [m for m in order if m in pooled]
    arrivals, robots, strata = per_scenario(config, outputs)
    ordering = stats.ordering_tests(arrivals, robots, have)
    slope = {}
    if "dslap" in sar and len(config.team_sizes) > 1:
        x = np.asarray(config.team_sizes, float)
        y = np.asarray([sar["dslap"][str(n)] for n in config.team_sizes])
        a, b = np.polyfit(x, y, 1)
        r2 = 1 - np.sum((y - (a * x + b)) ** 2) / max(np.sum((y - y.mean()) ** 2), 1e-300)
        slope = {"slope_per_robot": float(a), "r2": float(r2)}
    diag = {
        method: {
            "robots_left_safe_grid": float(
                np.mean(
                    np.concatenate(
                        [
                            outputs["left_safe"][_rows(config, m), t, ..., :n].ravel()
                            for t, n in enumerate(config.team_sizes)
                        ]
                    )
                )
            )
        }
        for m, method in enumerate(config.methods)
    }
    return {
        "safe_arrival_rate": sar,
        "safe_arrival_rate_by_r_w": sar_rw,
        "safe_arrival_rate_pooled": pooled,
        "scenario_all_arrived_rate": scen,
        "collision_rate": coll,
        "mean_arrival_time": times,
        "scenarios": n_scen,
        "scenarios_per_method": n_scen,
        "theorem_4_3_2_violations": int(sum(viol.values())),
        "theorem_4_3_2_violations_by_method": viol,
        "theorem_4_3_2_premise_iterations": premise,
        "ordering_known_dslap_robust_vanilla": ordering,
        "ordering_tests": {
            k: {"diff": v["diff"], "p_value": v["p_value"]} for k, v in ordering["pairs"].items()
        },
        "safe_arrival_ci": {
            m: stats.cluster_ci(arrivals[m], robots, strata=strata) for m in arrivals
        },
        "dslap_rate_vs_n": slope,
        "ball_condition": diag,
        "contacts": contacts(config, outputs),
        "empty_safe_grid": per_iteration(config, outputs, "empty_count"),
        "ball_condition_failures": per_iteration(config, outputs, "ball_fail_count"),
    }


def _rows(config, m: int) -> slice:
    """The chunks (one per r_w) of method index m."""
    R = len(config.r_w)
    return slice(m * R, (m + 1) * R)


MAX_LISTED_CONTACTS = 200


def contacts(config, outputs) -> dict:
    """Every robot contact as a pair, with what the pair's planners did just before it.

    Per method: the number of contact pairs, how many had a robot that failed the ball
    condition or executed an empty safe grid in the contact's iteration or the one before, and
    the first ``MAX_LISTED_CONTACTS`` pairs ({r_w, n, config, field, pair (1-based priority
    indices), iteration, ball_fail, empty})."""
    out = {}
    for m, method in enumerate(config.methods):
        pairs = []
        for ri, rw in enumerate(config.r_w):
            c = m * len(config.r_w) + ri
            for t, n in enumerate(config.team_sizes):
                it = outputs["contact_iter"][c, t, ..., :n]  # (C, F, n)
                for cc, f, i in zip(*np.nonzero(it >= 0)):
                    j = int(outputs["contact_partner"][c, t, cc, f, i])
                    if 0 <= j < i:
                        continue  # listed from the partner's side
                    both = [i] + ([j] if j >= 0 else [])
                    pairs.append(
                        {
                            "r_w": float(rw),
                            "n": int(n),
                            "config": int(cc),
                            "field": int(f),
                            "pair": [int(i) + 1, (j + 1) if j >= 0 else None],
                            "iteration": int(it[cc, f, i]),
                            "ball_fail": bool(
                                outputs["contact_ball_fail"][c, t, cc, f, both].any()
                            ),
                            "empty": bool(outputs["contact_empty"][c, t, cc, f, both].any()),
                        }
                    )
        out[method] = {
            "pairs": len(pairs),
            "with_ball_failure": sum(p["ball_fail"] for p in pairs),
            "with_empty_safe_grid": sum(p["empty"] for p in pairs),
            "listed": pairs[:MAX_LISTED_CONTACTS],
        }
    return out


def per_iteration(config, outputs, name: str) -> dict:
    """Per method: the robot count ``name`` (alive robots with an empty safe grid, or failing
    the ball condition) summed over every scenario, per iteration k, and in total."""
    out = {}
    for m, method in enumerate(config.methods):
        counts = sum(
            outputs[name][_rows(config, m), t].sum(axis=(0, 1, 2))
            for t in range(len(config.team_sizes))
        )
        out[method] = {"per_iteration": [int(v) for v in counts], "total": int(np.sum(counts))}
    return out


def timing(config, outputs) -> dict:
    """Wall-clock cost (timing.json, kept out of the reproducible metrics)."""
    n_scen = len(config.r_w) * config.n_fields * len(config.team_sizes) * config.n_configs
    wall = float(np.sum(outputs["wall_s"]))
    per_hour = float(n_scen * len(config.methods) / wall * 3600) if wall else 0.0
    return {"wall_s": wall, "scenarios_per_hour": per_hour}


def _figure_wind_and_paths(config, outputs) -> Figure:
    """Fig. 4.4: (a) a field of the first r_w, (b) dSLAP trajectories of the largest team in the
    last field of that r_w."""
    fig = Figure(figsize=(10, 4.6))
    ax = fig.add_subplot(1, 2, 1)
    f0 = jax.tree_util.tree_map(lambda a: a[-1], fields(config, 0))
    g = np.linspace(0, 100, 60)
    X, Y = np.meshgrid(g, g, indexing="ij")
    nu = np.asarray(wind.speed(f0, np.stack([X, Y], -1)))
    im = ax.contourf(X, Y, nu, 20, cmap="viridis")
    fig.colorbar(im, ax=ax, label="wind speed along x_1 (m/s)")
    ax.set_title(f"(a) a wind field, r_w = {config.r_w[0]}")
    ax.set_aspect("equal")
    ax = fig.add_subplot(1, 2, 2)
    m = config.methods.index("dslap") if "dslap" in config.methods else 0
    c = m * len(config.r_w)
    path = outputs["path_example"][c]
    K = int(outputs["path_iterations"][c])
    n = max(config.team_sizes)
    order = configuration(config.n_configs - 1)[:n]
    (lo1, lo2), (hi1, hi2) = zermelo.Params().obstacle
    ax.add_patch(_rect((lo1, lo2), hi1 - lo1, hi2 - lo2))
    for i in range(n):
        xy = path[:K, :, i].reshape(-1, 2)
        ax.plot(xy[:, 0], xy[:, 1], "-", lw=1.2)
        gx, gy = SLOTS[order[i], 3:]
        ax.add_patch(_disk((gx, gy), zermelo.Params().goal_radius))
        ax.plot(*SLOTS[order[i], :2], "ko", ms=3)
    ax.set_xlim(0, 100)
    ax.set_ylim(0, 100)
    ax.set_aspect("equal")
    ax.set_title(
        f"(b) {LABELS[config.methods[m]]}, {n} robots, configuration {config.n_configs - 1}"
    )
    fig.tight_layout()
    return fig


def _rect(xy, w, h):
    from matplotlib.patches import Rectangle

    return Rectangle(xy, w, h, color="tab:red", alpha=0.7)


def _disk(xy, r):
    from matplotlib.patches import Circle

    return Circle(xy, r, fill=False, ls="--", color="0.4")


def _figure_rates(config, met) -> Figure:
    """Fig. 4.5: (a) safe arrival rate vs n, (b) mean safe arrival time vs n, (c) rate vs r_w."""
    fig = Figure(figsize=(13, 4))
    ns = list(config.team_sizes)
    rate, arrival = met["safe_arrival_rate"], met["mean_arrival_time"]
    by_r_w = met["safe_arrival_rate_by_r_w"]
    robots = "number of robots"
    panels = [  # (x, {method: y}, x label, y label, title)
        (
            ns,
            {m: [rate[m][str(n)] for n in ns] for m in config.methods},
            robots,
            "safe arrivals (fraction of robots)",
            "(a) percentage of safe arrivals",
        ),
        (
            ns,
            {m: [arrival[m][str(n)] for n in ns] for m in config.methods if m != "vanilla"},
            robots,
            "mean time of safe arrivals (s)",
            "(b) average time of safe arrivals",
        ),
        (
            config.r_w,
            {m: [by_r_w[m][str(r)] for r in config.r_w] for m in config.methods},
            "r_w (mean wind / boat speed)",
            "safe arrivals",
            "safe arrivals against the wind ratio",
        ),
    ]
    for i, (x, ys, xlabel, ylabel, title) in enumerate(panels):
        ax = fig.add_subplot(1, 3, i + 1)
        for m, y in ys.items():
            ax.plot(x, y, label=LABELS[m], **STYLES[m])
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.legend()
    fig.tight_layout()
    return fig


def summarize(config, outputs, extras) -> Results:
    outputs = first_seed(outputs, extras)
    met = metrics(config, outputs)
    wall = timing(config, outputs)
    pooled = met["safe_arrival_rate_pooled"]
    fmt = ", ".join(f"{LABELS[m]} {pooled[m]:.3f}" for m in config.methods)
    gap = pooled.get("known", math.nan) - pooled.get("dslap", math.nan)
    tm = met["mean_arrival_time"]
    rows = [
        ("scenarios (r_w x fields x sizes x configs)", "30,000", f"{met['scenarios']:,}"),
        (
            "safe arrival ordering Known >= dSLAP > Robust > Vanilla (pooled)",
            "holds (Fig. 4.5a)",
            f"{met['ordering_known_dslap_robust_vanilla']['verdict']}: {fmt} (one-sided paired "
            "sign tests of adjacent methods over the shared scenarios: each at 0.05, a reversal at "
            "0.05 / pairs; "
            + ", ".join(
                f"{k} diff {v['diff']:+.3f} p {v['p_value']:.3g}"
                for k, v in met["ordering_tests"].items()
            )
            + ")",
        ),
        (
            "safe arrival rate, 95 % CI (scenario-clustered, stratified by r_w)",
            "Fig. 4.5a (curves, no numbers)",
            "; ".join(
                f"{LABELS[m]} {c['rate']:.3f}"
                + (f" [{c['ci'][0]:.3f}, {c['ci'][1]:.3f}]" if c["ci"] else "")
                for m, c in met["safe_arrival_ci"].items()
            ),
        ),
        ("Known - dSLAP", "small", f"{gap:.3f}"),
        (
            "dSLAP rate against n",
            "decreases linearly",
            "slope {slope_per_robot:.3f} per robot, R^2 {r2:.2f}".format(**met["dslap_rate_vs_n"])
            if met["dslap_rate_vs_n"]
            else "one team size",
        ),
        (
            "mean safe-arrival time (s), largest team",
            "comparable (Fig. 4.5b)",
            ", ".join(
                f"{LABELS[m]} {tm[m][str(max(config.team_sizes))]:.0f}"
                for m in config.methods
                if m != "vanilla"
            ),
        ),
        (
            "Theorem 4.3.2 violations (ball condition and event held, collision)",
            "0",
            str(met["theorem_4_3_2_violations"]),
        ),
    ]
    coll = met["collision_rate"]
    body = "\n".join(
        [
            "Robots on the ring [20, 80]^2 swapping positions; team sizes "
            f"{list(config.team_sizes)}, {config.n_configs} configurations, "
            f"{config.n_fields} fields for each r_w in "
            f"{list(config.r_w)}, horizon "
            f"{(config.planner.k_max + 1) * config.planner.xi:.0f} s; methods "
            f"{', '.join(LABELS[m] for m in config.methods)} share the planner (only the (mu, "
            "sigma) provider differs). Safe arrival = goal reached with no obstacle or robot "
            "contact and no domain exit, per robot. The thesis gives Fig. 4.5 as curves without "
            "numbers, so only its claims can be compared.",
            "",
            paper_vs_ours_table(rows),
            "",
            "Robot contacts against what the pair's planners did in the contact's iteration or "
            "the one before (time-resolved, `contacts` in metrics.json): "
            + "; ".join(
                f"{LABELS[m]}: {d['pairs']} contact(s), {d['with_ball_failure']} with a robot "
                f"outside its safe grid (ball condition failed), {d['with_empty_safe_grid']} "
                "with an empty safe grid"
                for m, d in met["contacts"].items()
            )
            + ". Robot-iterations with an empty safe grid: "
            + ", ".join(f"{LABELS[m]} {d['total']}" for m, d in met["empty_safe_grid"].items())
            + "; failing the ball condition: "
            + ", ".join(
                f"{LABELS[m]} {d['total']}" for m, d in met["ball_condition_failures"].items()
            )
            + ". Lemma 4.4.16 keeps a robot inside its safe grid only if the higher-priority "
            "robots move less than h per iteration (xi <= h / m = 4.8 s at h = 3.125 m, "
            f"m = 0.65 m/s; here xi = {config.planner.xi:g} s, the thesis's 8 s, spec §6 A19); "
            "once outside, Execute follows "
            "the nearest safe cell's control, which carries no guarantee.",
            "",
            "Outcome of every robot (fractions): "
            + "; ".join(
                f"{LABELS[m]}: arrived {pooled[m]:.3f}, obstacle {coll[m]['obstacle']:.3f}, "
                f"robot {coll[m]['robot']:.3f}, exit {coll[m]['exit']:.3f}, "
                f"timeout {coll[m]['timeout']:.3f}"
                for m in config.methods
            )
            + ".",
            "",
            f"Wall time {wall['wall_s']:.0f} s on this machine "
            f"({wall['scenarios_per_hour']:.0f} scenario-runs per hour, all methods).",
            "",
            "![Fig. 4.4: a wind field and one team's trajectories](fig_4_4.png)",
            "",
            "![Fig. 4.5: safe arrivals and arrival times](fig_4_5.png)",
        ]
    )
    names = (
        "status",
        "time",
        "violations",
        "premise",
        "left_safe",
        "contact_iter",
        "contact_partner",
    )
    arrays = {k: outputs[k] for k in names}
    figs = {
        "fig_4_4": _figure_wind_and_paths(config, outputs),
        "fig_4_5": _figure_rates(config, met),
    }
    return Results(metrics=met, arrays=arrays, figures=figs, report=body, timing=wall)
