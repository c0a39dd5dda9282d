"""Metrics, figures and report of the ``seed2_runtime`` reproduction (Table A.1 of seed 2)."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from experiments.framework.report import Results, first_seed, paper_vs_ours_table
from experiments.seed2_runtime.problem import METHODS, scenario

# Table A.1 (seconds, mean +- std; Intel i7-6500U laptop, Python 3.5 + NumPy)
PAPER = {
    "fig2b": {"adaptive": ((7.8, 0.1), (51, 4)), "equidistant": ((14, 2.7), (66, 6))},
    "fig2c": {"adaptive": ((8.2, 0.2), (53, 3)), "equidistant": ((16, 2.0), (74, 2))},
    "fig2d": {"adaptive": ((7.3, 0.7), (48, 1)), "equidistant": ((16, 2.1), (85, 7))},
    "fig2e": {"adaptive": ((7.7, 0.2), (48, 3)), "equidistant": ((13, 2.0), (70, 3))},
}


def _stats(x):
    std = float(np.std(x, ddof=1)) if len(x) > 1 else 0.0
    return {"mean": float(np.mean(x)), "std": std, "median": float(np.median(x))}


def _fmt(ms):
    return f"{ms['mean']:.3g} ± {ms['std']:.2g}"


TIMES = ("creation_s", "planning_s")


def _ratios(names, t) -> dict:
    """Equidistant / adaptive mean time per scenario of times ``t`` (chunks, runs, methods)."""
    return {n: float(np.mean(t[c, :, 1]) / np.mean(t[c, :, 0])) for c, n in enumerate(names)}


def metrics(config, outputs) -> dict:
    """Per scenario mean +- std of creation / planning time, points per edge, ratios."""
    names = config.scenarios
    out = {"creation_s": {}, "planning_s": {}, "points_per_edge": {}, "compile_s": {}}
    for m, method in enumerate(METHODS):
        for key in TIMES:
            out[key][method] = {n: _stats(outputs[key][c, :, m]) for c, n in enumerate(names)}
        out["points_per_edge"][method] = float(np.mean(outputs["points_per_edge"][:, :, m]))
        out["compile_s"][method] = {
            n: float(outputs["compile_s"][c, m]) for c, n in enumerate(names)
        }
    compiled = outputs["compile_in_run_s"]  # (chunks, runs, methods, creation / planning)
    out["equidistant_over_adaptive"] = {k: _ratios(names, outputs[k]) for k in TIMES}
    out["equidistant_over_adaptive_warm"] = {  # the timed runs less what they spent compiling
        k: _ratios(names, outputs[k] - compiled[..., i]) for i, k in enumerate(TIMES)
    }
    out["compile_share_of_timed_runs"] = {
        k: float(np.sum(compiled[..., i]) / np.sum(outputs[k])) for i, k in enumerate(TIMES)
    }
    out["points_per_edge_by_scenario"] = {
        method: {
            n: float(np.mean(outputs["points_per_edge"][c, :, m])) for c, n in enumerate(names)
        }
        for m, method in enumerate(METHODS)
    }
    out["plan"] = {
        method: {
            "p_mean": float(np.mean(outputs["plan_p"][:, :, m])),
            "collisions": int(np.sum(outputs["plan_collides"][:, :, m])),
            "plans": int(outputs["plan_p"][:, :, m].size),
        }
        for m, method in enumerate(METHODS)
    }
    out["effort"] = {
        method: {
            key: float(np.mean(outputs[key][:, :, m]))
            for key in ("points_per_edge", "samples_per_edge", "normals_per_edge")
        }
        for m, method in enumerate(METHODS)
    }
    out["planned_in_collision"] = {
        method: planned_in_collision(
            outputs["plan_collides"][:, :, m], outputs["plan_p"][:, :, m] > 0
        )
        for m, method in enumerate(METHODS)
    }
    out["edges_evaluated_mean"] = float(np.mean(outputs["edges_evaluated"]))
    out["total_s_adaptive"] = {
        n: _stats(outputs["creation_s"][c, :, 0] + outputs["planning_s"][c, :, 0])
        for c, n in enumerate(names)
    }
    out["paper"] = {n: PAPER[n] for n in names}
    return out


def _ratio_rows(config, met):
    """Report rows of the equidistant / adaptive ratios, with and without in-run compilation."""
    names = config.scenarios
    share = met["compile_share_of_timed_runs"]
    rows = []
    for i, key in enumerate(TIMES):
        name = key.removesuffix("_s")
        paper = [PAPER[n]["equidistant"][i][0] / PAPER[n]["adaptive"][i][0] for n in names]
        for label, ratios, note in (
            ("", met["equidistant_over_adaptive"][key], ""),
            (
                ", compilation in the runs removed",
                met["equidistant_over_adaptive_warm"][key],
                f"compilation was {100 * share[key]:.0f} % of the timed {name} runs",
            ),
        ):
            rows.append(
                (
                    f"equidistant / adaptive, {name}{label}",
                    f"{min(paper):.2f}-{max(paper):.2f}",
                    f"{min(ratios.values()):.2f}-{max(ratios.values()):.2f}",
                    note,
                )
            )
    return rows


def planned_in_collision(collides, found=None, level: float = 0.05) -> dict:
    """The appendix's "no planned path in collision" (Sec. A.4.1) over the planned paths of
    one method (``collides`` bool, any shape; ``found``: the runs that found a path, default
    all; the others plan nothing and count neither way).

    One colliding path refutes the claim ("fails"); with none, the claim is not refuted and
    the one-sided ``1 - level`` Clopper-Pearson upper bound ``1 - level^(1/n)`` on the
    collision rate says how strongly ("consistent").
    """
    c = np.asarray(collides, bool)
    if found is not None:
        c = c[np.asarray(found, bool)]
    n, k = int(c.size), int(c.sum())
    upper = float(1.0 - level ** (1.0 / n)) if k == 0 and n else None
    return {"count": k, "plans": n, "upper_95": upper, "verdict": "fails" if k else "consistent"}


def _figure_times(config, met) -> Figure:
    fig = Figure(figsize=(10, 4))
    names = config.scenarios
    x = np.arange(len(names))
    for i, key in enumerate(("creation_s", "planning_s")):
        ax = fig.add_subplot(1, 2, i + 1)
        for m, method in enumerate(METHODS):
            ours = [met[key][method][n]["mean"] for n in names]
            err = [met[key][method][n]["std"] for n in names]
            paper = [PAPER[n][method][i][0] for n in names]
            ax.bar(x + (m - 0.5) * 0.38, ours, 0.36, yerr=err, label=f"ours {method}")
            ax.plot(x + (m - 0.5) * 0.38, paper, "k^" if m else "kv", label=f"paper {method}")
        ax.set_yscale("log")
        ax.set_xticks(x, names)
        ax.set_ylabel("seconds")
        ax.set_title(key.replace("_s", "").capitalize() + " time")
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _figure_paths(config, outputs) -> Figure:
    n = len(config.scenarios)
    fig = Figure(figsize=(3.2 * n, 3.4))
    for c, name in enumerate(config.scenarios):
        sc = scenario(config, name)
        ax = fig.add_subplot(1, n, c + 1)
        obs = sc.obstacles
        for (cx, cy), r in zip(np.asarray(obs.centers), np.asarray(obs.radii)):
            ax.add_patch(_circle(cx, cy, r))
        for lo, hi in zip(np.asarray(obs.lo), np.asarray(obs.hi)):
            ax.add_patch(_box(lo, hi))
        for m, (method, style) in enumerate(zip(METHODS, ("r-", "b--"))):
            path = outputs["plan_path"][c, m]
            ax.plot(path[:, 0], path[:, 1], style, lw=1.5, label=method)
        ax.plot(*sc.start, "go")
        ax.plot(*sc.goal, "g*", ms=10)
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_aspect("equal")
        ax.set_title(name)
        if c == 0:
            ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    return fig


def _circle(cx, cy, r):
    from matplotlib.patches import Circle

    return Circle((cx, cy), r, color="0.6")


def _box(lo, hi):
    from matplotlib.patches import Rectangle

    return Rectangle(tuple(lo), *(np.asarray(hi) - np.asarray(lo)), color="0.6")


def summarize(config, outputs, extras) -> Results:
    outputs = first_seed(outputs, extras)
    met = metrics(config, outputs)
    rows = []
    for name in config.scenarios:
        for method in METHODS:
            for i, key in enumerate(("creation_s", "planning_s")):
                pm, ps_ = PAPER[name][method][i]
                rows.append(
                    (
                        f"{name} {method} {key.removesuffix('_s')} (s)",
                        f"{pm} ± {ps_}",
                        _fmt(met[key][method][name]),
                        "laptop i7-6500U vs 2-core CPU" if i == 0 and method == "adaptive" else "",
                    )
                )
    rows += [
        *_ratio_rows(config, met),
        (
            "points per edge (adaptive / equidistant)",
            None,
            "{adaptive:.2f} / {equidistant:.2f}".format(**met["points_per_edge"]),
        ),
        (
            "normals drawn per edge (adaptive / equidistant; `effort`)",
            None,
            "{:.3g} / {:.3g}".format(
                *(met["effort"][m]["normals_per_edge"] for m in ("adaptive", "equidistant"))
            ),
            "N x points (adaptive) vs N x every doubling level (equidistant)",
        ),
    ]
    for method in METHODS:
        pic = met["planned_in_collision"][method]
        bound = "" if pic["upper_95"] is None else f"; 95 % upper bound {pic['upper_95']:.3f}"
        rows.append(
            (
                f"planned paths in collision, {method}",
                "0 (no violations, Sec. A.4.1)",
                f"{pic['count']} of {pic['plans']}{bound}",
                pic["verdict"] + (" (one collision refutes it)" if pic["count"] else ""),
            )
        )
    total = met["total_s_adaptive"]
    body = "\n".join(
        [
            "Roadmap creation (Algorithm 2) and waypoint planning (Algorithm 3) on four "
            f"Sec. 7.2-like scenarios, {config.n_runs} runs each; n_V = {config.n_vertices}, "
            f"k_NN = {config.k_nn}, p_min = {config.p_min}, N = {config.options.n_samples}, "
            f"eps = {config.options.eps}. Times exclude the first (compiling) calls of each "
            "method, reported as `compile_s` in metrics.json.",
            "",
            paper_vs_ours_table(rows),
            "",
            "Adaptive creation + planning per scenario, mean / median (s): "
            + ", ".join(f"{n} {v['mean']:.2f} / {v['median']:.2f}" for n, v in total.items())
            + " (paper 55-61 s on its laptop). Every run builds a new roadmap, and a run whose "
            "roadmap has a new number of edges or candidate paths compiles again, which spreads "
            "the times; the warm cost of one roadmap (same shapes, `python -m benchmarks`) is "
            "lower, 1.2 s for fig2b.",
            "",
            "![Creation and planning times, ours (bars) and the paper (triangles)](times.png)",
            "",
            "![Planned paths of the last run](paths.png)",
            "",
            "### Where we differ and why",
            "",
            "* **Geometry.** The paper's Fig. 2b-e scenarios are not published; ours are analogues "
            "(4-5 circles and boxes in the unit square), so only the relative numbers compare.",
            "* **Absolute times.** Ours are one to two orders of magnitude below the paper's: "
            "every "
            "edge's posterior comes from one batched triangular solve, the adaptive loop is "
            "compiled, and edges whose marginals already prove Eq. (5) skip the loop (choices B7).",
            "* **No path.** A scenario whose corridors the raised discs close (fig2d: its centre "
            "disc at radius 0.08 leaves gaps of 0.04, half the length scale, to both boxes) has "
            "no path above p_min; its runs plan nothing and count neither way.",
            f"* **Collisions.** The discs are raised to radius >= {config.min_radius} (ours, "
            "`min_radius`): with the analogues' discs of radius 0.05-0.07 the implicit-surface "
            "model (l = 0.08, noise std 0.1) cannot resolve them and 6 / 4 of 40 planned paths "
            "clipped one (both evaluators agreed on their high probabilities), a limit of the "
            "model and our geometry, not of the evaluation. Box corners stay unresolvable at "
            "any size: the GP's zero level set rounds them, and a path that cuts a corner by a "
            "few thousandths keeps a high probability.",
            "* **Ratios.** The equidistant baseline refines by doubling until the Cholesky factor "
            "fails (choices B3); how the paper's baseline stepped is not stated, so its cost "
            "ratio to the adaptive method need not match the paper's.",
        ]
    )
    return Results(
        metrics=met,
        arrays=outputs,
        figures={"times": _figure_times(config, met), "paths": _figure_paths(config, outputs)},
        report=body,
    )
