"""Metrics, figures and report of the ``seed2_thin_obstacle`` reproduction (seed 2, Sec. 7.1)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from experiments.framework.report import Results, paper_vs_ours_table
from experiments.seed2_thin_obstacle.problem import METHODS, problem, synthetic
from safejax.planning import path_safety as ps
from safejax.planning import scenarios, surface

COLORS = {"coarse": "tab:orange", "adaptive": "tab:red", "fine": "tab:green"}
NOT_AVAILABLE = "n/a (Table 1 not retrievable)"


def _per_method(outputs, extras):
    """{method: pytree of that chunk} from leaves of shape [seed?, chunk, ...] (seed 0 taken)."""
    lead = (0,) if extras.get("seed_axis") else ()

    def pick(tree, c):
        if isinstance(tree, dict):
            return {k: pick(v, c) for k, v in tree.items()}
        return np.asarray(tree)[(*lead, c)]

    return {m: pick(outputs, c) for c, m in enumerate(METHODS)}


def wall_crossing_counts(rm, p_min):
    """Kept edges that cross the true obstacles, split by whether the GP mean goes negative.

    Args:
      rm: the chunk's ``roadmap`` dict (``p``, ``collides``, ``mean_min`` per evaluated pair).
      p_min: edge threshold.

    Returns:
      ``(all, gp_visible, gp_invisible)`` counts; "visible": the posterior mean along the edge has
      a negative point (an evaluator should reject it), "invisible": it never goes negative.
    """
    kept = rm["p"] > p_min
    hit = kept & rm["collides"].astype(bool)
    visible = hit & (rm["mean_min"] < 0)
    return int(hit.sum()), int(visible.sum()), int((hit & ~visible).sum())


def _plan_uses_visible_crossing(rm, plan):
    idx = plan["pairs"][plan["pairs"] >= 0].astype(int)
    return bool(np.any(rm["collides"][idx].astype(bool) & (rm["mean_min"][idx] < 0)))


def _metrics(config, s):
    out = {}
    for m in METHODS:
        c, o, y, rm, pl = (s[m][k] for k in ("crossing", "offsets", "synthetic", "roadmap", "plan"))
        out[f"{m}_xi"] = float(c["prob"])
        out[f"{m}_points"] = int(c["n_points"])
        out[f"{m}_crossing_converged"] = bool(c["converged"])
        out[f"offset_safe_fraction_{m}"] = float(np.mean(o["prob"] > config.p_min))
        out[f"offset_points_mean_{m}"] = float(np.mean(o["n_points"]))
        out[f"synthetic_xi_{m}"] = float(y["prob"])
        out[f"synthetic_points_{m}"] = int(y["n_points"])
        n_all, n_vis, n_inv = wall_crossing_counts(rm, config.p_min)
        out[f"wall_crossing_edges_{m}"] = n_all
        out[f"wall_crossing_edges_gp_visible_{m}"] = n_vis
        out[f"wall_crossing_edges_gp_invisible_{m}"] = n_inv
        kept = rm["p"] > config.p_min
        hit = kept & rm["collides"].astype(bool)
        out[f"wall_crossing_heights_{m}"] = np.round(rm["entry_height"][hit], 4).tolist()
        out[f"kept_edges_{m}"] = int(kept.sum())
        out[f"points_per_edge_{m}"] = float(np.mean(rm["n_points"]))
        out[f"planned_path_found_{m}"] = bool(pl["length"] >= 2)
        out[f"planned_path_p_{m}"] = float(pl["p"])
        out[f"planned_path_collides_{m}"] = bool(pl["collides"])
        out[f"planned_path_gp_visible_collision_{m}"] = _plan_uses_visible_crossing(rm, pl)
        out[f"planned_path_fits_capacity_{m}"] = bool(pl["fits_capacity"])
        out[f"planned_path_candidates_{m}"] = int(pl["candidates"])
        out[f"candidate_paths_safe_{m}"] = int(pl["safe_candidates"])
        out[f"candidate_paths_safe_colliding_{m}"] = int(pl["safe_candidates_colliding"])
        out[f"runtime_crossing_s_{m}"] = float(c["seconds"])
        out[f"runtime_build_s_{m}"] = float(rm["seconds"])
        out[f"runtime_plan_s_{m}"] = float(pl["seconds"])
    rm = s["adaptive"]["roadmap"]
    hit = rm["collides"].astype(bool)
    out["evaluated_pairs"] = int(len(rm["p"]))
    out["obstacle_crossing_pairs"] = int(hit.sum())
    out["obstacle_crossing_pairs_gp_invisible"] = int((hit & (rm["mean_min"] >= 0)).sum())
    out["gp_invisible_crossing_heights"] = np.round(
        rm["entry_height"][hit & (rm["mean_min"] >= 0)], 4
    ).tolist()
    out["offset_gp_visible_fraction"] = float(np.mean(s["adaptive"]["offsets"]["mean_min"] < 0))
    return out


# ----------------------------------------------------------------------------------------------
# figures


def _wall(ax, obstacles):
    for lo, hi in zip(np.asarray(obstacles.lo), np.asarray(obstacles.hi)):
        ax.add_patch(Rectangle(lo, *(hi - lo), color="k", zorder=4))


def _fig_field(model, s):
    sc, X, z, post = model["scenario"], model["X"], model["z"], model["post"]
    g = np.linspace(0.0, 1.0, 241)
    G = np.stack(np.meshgrid(g, g, indexing="xy"), axis=-1).reshape(-1, 2)
    mu = np.asarray(surface.posterior_mean(post, G)).reshape(len(g), len(g))
    fig = Figure(figsize=(11, 5))
    axes = fig.subplots(1, 2)
    for ax, (lo, hi) in zip(axes, (((0, 0), (1, 1)), ((0.42, 0.1), (0.58, 0.8))), strict=True):
        cs = ax.contourf(g, g, mu, levels=np.linspace(-1, 1.2, 23), cmap="RdBu", extend="both")
        ax.contour(g, g, mu, levels=[0.0], colors="m", linewidths=1.2)
        colors = np.where(z > 0.5, "tab:green", np.where(z < 0.0, "violet", "tab:red"))
        ax.scatter(X[:, 0], X[:, 1], c=colors, s=3, zorder=3)
        _wall(ax, sc.obstacles)
        ax.plot(*np.asarray(sc.crossing).T, color="tab:blue", lw=1.5, zorder=5)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
    fig.colorbar(cs, ax=axes, shrink=0.8, label="posterior mean")
    axes[0].set_title("GP mean (magenta: 0 level); data: surface / free / inside")
    axes[1].set_title("zoom on the wall; blue: the crossing")
    return fig


def _fig_roadmaps(config, model, s):
    sc = model["scenario"]
    fig = Figure(figsize=(15, 5.2))
    axes = fig.subplots(1, 3)
    for ax, m in zip(axes, METHODS, strict=True):
        rm, pl = s[m]["roadmap"], s[m]["plan"]
        V, pairs = rm["vertices"], rm["pairs"].astype(int)
        kept = rm["p"] > config.p_min
        hit = kept & rm["collides"].astype(bool)
        for (i, j), k, h, vis in zip(pairs, kept, hit, rm["mean_min"] < 0, strict=True):
            if not k:
                continue
            style = dict(color="0.75", lw=0.6)
            if h:
                style = dict(color="red" if vis else "gold", lw=2.0, zorder=5)
            ax.plot(*V[[i, j]].T, **style)
        ax.scatter(V[:, 0], V[:, 1], s=6, color="0.3", zorder=3)
        path = pl["path"][: int(pl["length"])]
        if len(path) >= 2:
            ax.plot(*path.T, color="tab:blue", lw=2.2, zorder=6)
        ax.plot(*sc.start, "g^", ms=9, zorder=7)
        ax.plot(*sc.goal, "bs", ms=8, zorder=7)
        _wall(ax, sc.obstacles)
        n_all, n_vis, n_inv = wall_crossing_counts(rm, config.p_min)
        ax.set_title(
            f"{m}: {int(kept.sum())} edges, wall-crossing {n_all} "
            f"(GP-visible {n_vis}, invisible {n_inv})\nplan p = {float(pl['p']):.3f}, "
            f"collides = {bool(pl['collides'])}",
            fontsize=9,
        )
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_aspect("equal")
    axes[0].plot([], [], color="red", lw=2, label="crossing, GP mean < 0 somewhere")
    axes[0].plot([], [], color="gold", lw=2, label="crossing, GP mean never < 0")
    axes[0].plot([], [], color="tab:blue", lw=2, label="planned path (Alg. 3)")
    axes[0].legend(loc="lower left", fontsize=7)
    fig.tight_layout()
    return fig


def _band(ax, x, mean, sd, label):
    """The mean (labelled ``label``), its +- 2 sd band and the safety threshold g = 0."""
    ax.plot(x, mean, color="k", lw=1.2, label=label)
    ax.fill_between(x, mean - 2 * sd, mean + 2 * sd, color="0.6", alpha=0.4, label="± 2 sd")
    ax.axhline(0.0, color="k", lw=0.6)


def _method_points(ax, s, kind, y0, dy, x0=0.0):
    """One row of ticks per method at the points it used on ``kind`` ("crossing" or
    "synthetic"), shifted by ``x0``; row k at height ``y0 - dy k``, labelled with the estimate
    and the number of points."""
    for k, m in enumerate(METHODS):
        pts = s[m][kind]["s"]
        pts = pts[np.isfinite(pts)]
        ax.plot(
            x0 + pts,
            np.full(pts.shape, y0 - dy * k),
            "|",
            ms=9,
            mew=1.4,
            color=COLORS[m],
            label=f"{m}: xi = {float(s[m][kind]['prob']):.3f}, {len(pts)} points",
        )


def _fig_crossing(config, model, s):
    sc, post = model["scenario"], model["post"]
    path = jnp.asarray(sc.crossing)
    L = float(np.linalg.norm(sc.crossing[1] - sc.crossing[0]))
    grid = jnp.linspace(0.0, L, 1601)
    _, mean, cov = ps.path_posterior(post, path, grid)
    mean, sd = np.asarray(mean), np.sqrt(np.maximum(np.diagonal(np.asarray(cov)), 0))
    fig = Figure(figsize=(12, 4.4))
    axes = fig.subplots(1, 2)
    ax = axes[0]
    x0 = float(sc.crossing[0, 0])
    _band(ax, x0 + np.asarray(grid), mean, sd, "posterior mean")
    lo, hi = float(sc.obstacles.lo[0, 0]), float(sc.obstacles.hi[0, 0])
    ax.axvspan(lo, hi, color="violet", alpha=0.3, label="true wall")
    _method_points(ax, s, "crossing", -0.25, 0.1, x0)
    ax.set_xlim(0.47, 0.53)
    ax.set_ylim(-0.6, 0.6)
    ax.set_xlabel("x along the crossing (zoom on the wall)")
    ax.set_ylabel("safety g")
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title(f"GP crossing at y = {float(sc.crossing[0, 1]):.2f}")
    ax = axes[1]
    t, mu, c = synthetic(config)
    t, mu, sd = np.asarray(t), np.asarray(mu), np.sqrt(np.diagonal(np.asarray(c)))
    _band(ax, t, mu, sd, "mean")
    _method_points(ax, s, "synthetic", -0.15, 0.05)
    ax.set_xlim(0.27, 0.34)
    ax.set_xlabel("t (zoom on the dip)")
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title("GP-free synthetic dip (spec §5 C.14)")
    fig.tight_layout()
    return fig


# ----------------------------------------------------------------------------------------------
# report


def _holds(ok):
    return "holds" if ok else "does NOT hold"


def _report(config, M, quick):
    f = lambda m, k: M[f"{k}_{m}"]  # noqa: E731
    three = lambda k, fmt="{}": " / ".join(fmt.format(f(m, k)) for m in METHODS)  # noqa: E731
    claim_xi = M["coarse_xi"] > config.p_min >= max(M["adaptive_xi"], M["fine_xi"])
    claim_pts = M["adaptive_points"] < M["fine_points"]
    vis = {m: f(m, "wall_crossing_edges_gp_visible") for m in METHODS}
    claim_edges = vis["coarse"] >= 1 and vis["adaptive"] == 0
    claim_fine = vis["fine"] == 0 and f("adaptive", "points_per_edge") < f(
        "fine", "points_per_edge"
    )
    rows = [
        (
            "xi on the crossing, coarse / adaptive / fine",
            NOT_AVAILABLE,
            f"{M['coarse_xi']:.3f} / {M['adaptive_xi']:.3f} / {M['fine_xi']:.3f}",
            f"coarse above p_min, the others below: {_holds(claim_xi)}",
        ),
        (
            "points on the crossing, coarse / adaptive / fine",
            NOT_AVAILABLE,
            f"{M['coarse_points']} / {M['adaptive_points']} / {M['fine_points']}",
            f"adaptive fewer than fine: {_holds(claim_pts)}",
        ),
        (
            f"offset family ({config.n_offsets} crossings): fraction called safe",
            None,
            three("offset_safe_fraction", "{:.2f}"),
            f"GP mean dips below 0 on {M['offset_gp_visible_fraction']:.0%} of them",
        ),
        (
            "synthetic dip (§5 C.14): xi, coarse / adaptive / fine",
            "spec: 1.0 / 0.0 / 0.0",
            three("synthetic_xi", "{:.3f}"),
            "GP-free",
        ),
        (
            "synthetic dip: points, coarse / adaptive / fine",
            "spec: 51 / 3 / 101",
            three("synthetic_points"),
            "",
        ),
        (
            "kept wall-crossing edges (all)",
            "coarse >= 1, adaptive 0",
            three("wall_crossing_edges"),
            "coarse / adaptive / fine",
        ),
        (
            "kept wall-crossing edges where the GP mean dips < 0",
            "coarse >= 1, adaptive 0",
            three("wall_crossing_edges_gp_visible"),
            _holds(claim_edges),
        ),
        (
            "largest GP mean on the wall's medial axis (base to free end)",
            "< 0 (the GP represents the whole wall)",
            f"{M['wall_mean_max']:+.4f}",
            "negative everywhere" if M["wall_mean_max"] < 0 else "positive somewhere: a gap",
        ),
        (
            "kept wall-crossing edges where the GP mean never < 0",
            None,
            three("wall_crossing_edges_gp_invisible"),
            "model limit, the same for every method",
        ),
        (
            "fine rejects the wall edges, more points per edge than adaptive",
            "claimed",
            three("points_per_edge", "{:.2f}"),
            f"points per edge; {_holds(claim_fine)}",
        ),
        ("planned path (Alg. 3) collides", "adaptive: no", three("planned_path_collides"), ""),
        (
            "planned path uses a GP-visible wall crossing",
            "adaptive: no",
            three("planned_path_gp_visible_collision"),
            "",
        ),
        ("planned path joint safety p", None, three("planned_path_p", "{:.3f}"), ""),
        (
            "Alg. 3 candidate paths called safe (p > p_min) (of them through the wall)",
            "adaptive: none through the wall",
            " / ".join(
                f"{f(m, 'candidate_paths_safe')} ({f(m, 'candidate_paths_safe_colliding')})"
                for m in METHODS
            ),
            "coarse, adaptive, fine; every candidate the waypoint planner scored",
        ),
        (
            "roadmap build time (s)",
            NOT_AVAILABLE,
            three("runtime_build_s", "{:.1f}"),
            "wall clock, compilation included, shared 2-core host",
        ),
        ("waypoint planning time (s)", NOT_AVAILABLE, three("runtime_plan_s", "{:.1f}"), ""),
    ]
    heights = M["gp_invisible_crossing_heights"]
    scale = "quick" if quick else "paper-scale"
    lines = [
        "## Thin obstacle of Sec. 7.1: adaptive vs equidistant coarse / fine",
        "",
        f"Scenario `scenarios.thin_wall()` (wall 0.008 thick up to y = 0.75), data seed "
        f"{config.data_seed}, GP `surface.THIN_OBSTACLE`. Evaluators: equidistant "
        f"{config.coarse_spacing:g} (coarse), equidistant {config.fine_spacing:g} (fine), "
        f"Algorithm 1 with eps = {config.options.eps:g}, N = {config.options.n_samples} on "
        f"{config.crossing_candidates} / {config.edge_candidates} / {config.path_candidates} "
        f"candidates per crossing / edge / path. GP-PRM: n_V = {config.n_vertices}, k_NN = "
        f"{config.k_nn}, p_min = {config.p_min:g}, vertices by farthest-point sampling from the "
        f"{config.pool_size} uniform points with positive posterior mean (the planner knows the "
        f"GP, not the signed distance), waypoint planning (Algorithm 3) with the whole path scored "
        f"by the same method ({scale} config).",
        "",
        "The paper's Table 1 numbers are not available to us (main text not retrievable); the "
        "rows are the qualitative claims of Sec. 7.1 as read from the appendix and the spec.",
        "",
        paper_vs_ours_table(rows),
        "### What holds and what does not",
        "",
        f"* **Mechanism along one path**: the coarse grid steps over the ~0.008-wide negative "
        f"interval of the GP mean on the crossing (xi = {M['coarse_xi']:.3f}); Algorithm 1 finds "
        f"it with {M['adaptive_points']} points and the fine grid with {M['fine_points']}. "
        f"Whether a coarse grid misses it depends on where its points fall: over the offset "
        f"family it calls {M['offset_safe_fraction_coarse']:.0%} of the crossings safe, "
        f"adaptive {M['offset_safe_fraction_adaptive']:.0%}, fine "
        f"{M['offset_safe_fraction_fine']:.0%}.",
        f"* **Roadmap**: of the {M['evaluated_pairs']} evaluated k-NN pairs, "
        f"{M['obstacle_crossing_pairs']} cross the true obstacles; along "
        f"{M['obstacle_crossing_pairs_gp_invisible']} of them the posterior mean never goes "
        f"negative (entry heights {heights}). Such crossings would be a model limit, not an "
        "evaluator failure (every evaluator of this posterior keeps them); the medial-axis "
        "observations of `scenarios.thin_wall()` hold the mean negative across the wall at "
        f"every height (largest mean on the medial axis {M['wall_mean_max']:+.4f}). Counting "
        "only crossings where the GP mean dips below 0: coarse keeps "
        f"{vis['coarse']}, adaptive {vis['adaptive']}, fine {vis['fine']}.",
        "* **Planned path**: collides coarse / adaptive / fine = "
        f"{three('planned_path_collides')}; through a GP-visible crossing = "
        f"{three('planned_path_gp_visible_collision')}. The plan is one outcome (the first "
        "best in shuffled order; several candidates often tie at p = 1), so the candidates "
        "say more: of the candidate paths each method calls safe, "
        + ", ".join(
            f"{m} {f(m, 'candidate_paths_safe_colliding')} of {f(m, 'candidate_paths_safe')}"
            for m in METHODS
        )
        + " go through the wall. The spec's claim 'the adaptive path does not intersect the "
        "wall' holds only if the adaptive plan collides nowhere.",
        "* **Effort**: mean points per evaluated edge coarse / adaptive / fine = "
        f"{three('points_per_edge', '{:.2f}')}. Most edges are far from the wall, where "
        "Algorithm 1 stops at its two end points.",
        "* Timings are single wall-clock runs with compilation on a shared host; use them only "
        "as ratios within this run.",
        "",
        "![GP mean field with wall and data (Fig. A.3 analogue)](fig_a3_gp_field.png)",
        "",
        "![Roadmaps per method, wall-crossing edges and planned paths](fig_roadmaps.png)",
        "",
        "![Mean ± 2 sd along the crossing and the synthetic dip, with each method's points]"
        "(fig_crossing.png)",
        "",
    ]
    return "\n".join(lines)


def summarize(config, outputs, extras) -> Results:
    s = _per_method(outputs, extras)
    metrics = _metrics(config, s)
    sc, X, z, post, _ = problem(config)
    # the largest posterior mean on the wall's medial axis (negative: the GP wall has no gap)
    metrics["wall_mean_max"] = float(
        np.max(np.asarray(surface.posterior_mean(post, scenarios.wall_axis(sc))))
    )
    model = {"scenario": sc, "X": X, "z": z, "post": post}
    arrays = {}
    for m in METHODS:
        arrays[f"{m}_crossing_s"] = s[m]["crossing"]["s"]
        arrays[f"{m}_offset_prob"] = s[m]["offsets"]["prob"]
        arrays[f"{m}_edge_p"] = s[m]["roadmap"]["p"]
        arrays[f"{m}_edge_n_points"] = s[m]["roadmap"]["n_points"]
        arrays[f"{m}_plan_path"] = s[m]["plan"]["path"]
    rm = s["adaptive"]["roadmap"]
    for k in ("vertices", "pairs", "collides", "mean_min", "entry_height"):
        arrays[f"roadmap_{k}"] = rm[k]
    arrays["offset_segments"] = s["adaptive"]["offsets"]["segments"]
    arrays["offset_mean_min"] = s["adaptive"]["offsets"]["mean_min"]
    figures = {
        "fig_a3_gp_field": _fig_field(model, s),
        "fig_roadmaps": _fig_roadmaps(config, model, s),
        "fig_crossing": _fig_crossing(config, model, s),
    }
    report = _report(config, metrics, extras.get("quick", False))
    # wall-clock seconds go to timing.json; the metrics are what the same config reproduces
    timing = {k: metrics.pop(k) for k in list(metrics) if k.startswith("runtime_")}
    return Results(metrics=metrics, arrays=arrays, figures=figures, report=report, timing=timing)
