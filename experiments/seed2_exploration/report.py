"""Metrics, figures and report of the ``seed2_exploration`` reproduction (seed 2, Sec. 7.3,
A.4.2)."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from experiments.framework.report import Results, paper_vs_ours_table
from experiments.seed2_exploration.problem import fit, predict
from safejax.planning import scenarios

PAPER_RUNS, PAPER_ITERATIONS, N_PAIRS = 10, 51, 36


def _runs(outputs, extras):
    """Leaves with one leading run axis (the runner's chunk axis)."""
    if extras.get("seed_axis"):
        raise ValueError("outputs: seed2_exploration does not support --seeds")
    return {k: np.asarray(v) for k, v in outputs.items()}


def _none(x):
    return None if not np.isfinite(x) else float(x)


def _metrics(config, s):
    cf, planned = s["collision_free"].astype(int), s["planned"].astype(int)
    final = cf[:, -1]
    colliding = planned - cf
    fin_p = s["target_p"][:, -1]
    fin_c = s["target_collides"][:, -1]
    return {
        "collision_free_paths": cf.tolist(),
        "planned_paths": planned.tolist(),
        "final_collision_free": final.tolist(),
        "final_min_collision_free": int(final.min()),
        "runs_all_36_final": int(np.sum(final == N_PAIRS)),
        "runs": int(cf.shape[0]),
        "iterations": int(cf.shape[1]),
        "first_iteration_all_36": [
            int(np.flatnonzero(r == N_PAIRS)[0]) if np.any(r == N_PAIRS) else None for r in cf
        ],
        "iterations_with_colliding_paths": int(np.sum(colliding > 0)),
        "colliding_paths_total": int(colliding.sum()),
        "final_safety_probabilities": [[_none(v) for v in row] for row in fin_p],
        "final_safety_min": _none(np.nanmin(fin_p)) if np.isfinite(fin_p).any() else None,
        "final_safety_mean": _none(np.nanmean(fin_p)) if np.isfinite(fin_p).any() else None,
        "final_colliding_paths": int(fin_c.sum()),
        "data_size": s["n_data"].astype(int).tolist(),
        "final_data_size": s["n_data"][:, -1].astype(int).tolist(),
        "final_touched_points": s["n_touched"][:, -1].astype(int).tolist(),
        "roadmap_edges_explore_eval_final": s["n_edges"][:, -1].astype(int).tolist(),
    }


def _timing(s):
    """Wall-clock seconds per iteration and run (timing.json, kept out of the metrics)."""
    sec = s["seconds"]
    return {
        "seconds_per_iteration": sec.tolist(),
        "seconds_per_iteration_mean": float(sec[:, 1:].mean()) if sec.shape[1] > 1 else None,
        "seconds_per_run": sec.sum(1).tolist(),
    }


def _room(ax, obs, bounds):
    for c, r in zip(np.asarray(obs.centers), np.asarray(obs.radii)):
        ax.add_patch(Circle(c, r, color="violet", alpha=0.6, lw=0))
    for lo, hi in zip(np.asarray(obs.lo), np.asarray(obs.hi)):
        ax.add_patch(Rectangle(lo, *(hi - lo), color="violet", alpha=0.6, lw=0))
    ax.set_xlim(bounds[0, 0], bounds[1, 0])
    ax.set_ylim(bounds[0, 1], bounds[1, 1])
    ax.set_aspect("equal")


def _fig_data(config, s, run, post_fn):
    world = scenarios.exploration_world()
    X, z = s["X"][run], s["z"][run]
    ok = np.isfinite(z)
    X, z = X[ok], z[ok]
    fig = Figure(figsize=(5, 5))
    ax = fig.add_subplot()
    _room(ax, world.obstacles, world.bounds)
    post = fit(config, world.model, X, z)
    g = np.linspace(0, 1, 121)
    G = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    mu = post_fn(post, G)[0].reshape(len(g), len(g))
    ax.contour(g, g, mu, levels=[0.0], colors="orange", linewidths=1.2)
    free = z > 0
    ax.plot(*X[free].T, ".", color="green", ms=2, label="free")
    ax.plot(*X[~free].T, ".", color="red", ms=5, label="touched")
    ax.plot(*s["start"][run], "k^", ms=6, label="start")
    ax.set_title(f"(a) collected data, run {run} (orange: GP zero level)")
    ax.legend(loc="lower right", fontsize=7)
    return fig


def _fig_roadmap(s, run):
    world = scenarios.exploration_world()
    fig = Figure(figsize=(5, 5))
    ax = fig.add_subplot()
    _room(ax, world.obstacles, world.bounds)
    V, E = s["roadmap_vertices"][run], s["roadmap_edges"][run]
    E = E[E[:, 0] >= 0]
    for i, j in E:
        ax.plot(*V[[i, j]].T, color="0.75", lw=0.5)
    ax.plot(*V.T, ".", color="green", ms=2)
    bad = s["target_collides"][run, -1]
    for b, path in enumerate(s["final_paths"][run]):
        if np.isfinite(path).all():
            ax.plot(*path.T, color="red" if bad[b] else "blue", lw=1)
    ax.plot(*s["targets"][run].T, "*", color="gold", mec="k", ms=12)
    ax.set_title(f"(b) evaluation roadmap and target paths, run {run}")
    return fig


def _fig_success(s):
    fig = Figure(figsize=(5, 3.5))
    ax = fig.add_subplot()
    for r, row in enumerate(s["collision_free"]):
        ax.plot(np.arange(1, len(row) + 1), row, lw=1, label=f"run {r}")
    ax.set_xlabel("Number of iterations")
    ax.set_ylabel("# of collision free paths")
    ax.set_ylim(-1, N_PAIRS + 1)
    ax.set_title("(c) planning success")
    if len(s["collision_free"]) <= 10:
        ax.legend(fontsize=6, ncol=2)
    return fig


def _fig_safety(s):
    fig = Figure(figsize=(5, 3.5))
    ax = fig.add_subplot()
    p, c = s["target_p"], s["target_collides"]
    it = np.broadcast_to(np.arange(1, p.shape[1] + 1)[None, :, None], p.shape)
    ok = np.isfinite(p)
    ax.plot(it[ok & ~c], p[ok & ~c], ".", color="blue", ms=3, label="no collision on path")
    ax.plot(it[ok & c], p[ok & c], "x", color="red", ms=4, label="collision on path")
    ax.set_xlabel("Number of iterations")
    ax.set_ylabel("Safety prob. of paths")
    ax.set_ylim(0, 1.02)
    ax.set_title("(d) safety probabilities of the planned paths (all runs)")
    ax.legend(fontsize=7)
    return fig


def _report(config, m, quick):
    n, it = m["runs"], m["iterations"]
    rows = [
        ("runs", PAPER_RUNS, n, "one chunk per run, start drawn from the run's key"),
        ("iterations per run", PAPER_ITERATIONS, it, ""),
        ("runs with 36/36 collision-free at the end", PAPER_RUNS, m["runs_all_36_final"], ""),
        ("fewest collision-free paths at the end", 36, m["final_min_collision_free"], ""),
        (
            "iterations with colliding planned paths",
            "some (Figs. A.4-A.12)",
            m["iterations_with_colliding_paths"],
            "paper blames missing GP data",
        ),
        ("mean safety prob. of final paths", None, m["final_safety_mean"], "p_min 0.8 roadmap"),
        ("final GP data size (mean)", None, float(np.mean(m["final_data_size"])), ""),
        ("touched points at the end (mean)", None, float(np.mean(m["final_touched_points"])), ""),
        ("seconds per iteration (mean)", None, m["seconds_per_iteration_mean"], "2 CPU cores"),
    ]
    scale = "quick config (reduced)" if quick else "paper-scale config"
    return "\n".join(
        [
            "## Seed 2, Sec. 7.3 / A.4.2: exploration with a vacuum-cleaning robot",
            "",
            f"{scale}: {n} runs x {it} iterations, n_V = {config.n_vertices}, "
            f"k_NN = {config.k_nn}, N = {config.options.n_samples}, "
            f"eps = {config.options.eps}, "
            f"p_min {config.p_min_explore} (exploration) / {config.p_min_eval} (evaluation), "
            f"rho = {config.rho}.",
            "",
            "**The room, its furniture, the 9 targets, the start positions, the exploration-goal "
            "rule and the contact-sensor model are ours**: the paper does not publish its "
            "geometry and its goal rule is in the main text we could not read. Only the trend "
            "(collision-free target paths rising to 36/36) can be compared, not the curves.",
            "",
            paper_vs_ours_table(rows),
            "Our choices (see `experiments/seed2_exploration/`): X_free pool = uniform room "
            "samples with posterior mean > 0; the goal is the probe one leg "
            f"({config.leg_length}) beyond a reachable vertex of the 0.7 roadmap with the "
            "largest posterior variance; the robot follows the weighted path and the leg, "
            f"recording free points every {config.sensor_step} (stored when at least "
            f"{config.min_separation} from stored data) and a touched point at the first "
            "contact. Both roadmaps share one vertex set (robot, targets, farthest-point "
            "samples) and one edge evaluation; iteration k evaluates with the data of the first "
            "k moves. A target path counts when it exists on the 0.8 roadmap and misses the "
            "true obstacles.",
            "",
            "![(a) collected data](fig_a4a_data.png)",
            "![(b) evaluation roadmap](fig_a4b_roadmap.png)",
            "![(c) collision-free paths vs iteration](fig_a4c_success.png)",
            "![(d) safety probabilities](fig_a4d_safety.png)",
            "",
        ]
    )


def summarize(config, outputs, extras) -> Results:
    s = _runs(outputs, extras)
    metrics = _metrics(config, s)
    arrays = {
        k: s[k]
        for k in ("collision_free", "planned", "target_p", "target_collides", "n_data", "X", "z")
    }
    arrays.update(added=s["added"], robot=s["robot"], goal=s["goal"])
    arrays.update(moves=s["move"], final_paths=s["final_paths"])
    figures = {
        "fig_a4a_data": _fig_data(config, s, 0, predict),
        "fig_a4b_roadmap": _fig_roadmap(s, 0),
        "fig_a4c_success": _fig_success(s),
        "fig_a4d_safety": _fig_safety(s),
    }
    wall = _timing(s)
    report = _report(config, {**metrics, **wall}, extras.get("quick", False))
    return Results(metrics=metrics, arrays=arrays, figures=figures, report=report, timing=wall)
