"""Metrics, figures and report of ``ch4_safe_grid`` (Fig. 4.3; spec ch4 §4.6, C13 and C20).

Labels of a rollout from its final ``zermelo`` status: ``safe`` = neither obstacle nor domain exit
(arrival or still under way at the horizon), ``obstacle_only`` = no obstacle contact ([code]'s
label, exits count as safe), ``arrival`` = reached the goal disk (safe arrival).

The grid (``2^p + 1`` positions per axis, borders included) and the region lattice
(``n_region`` cell centres per axis) are different point sets, so the coverage compares *area
fractions*: ``region_coverage = (|safe grid| / |grid|) / (|safe region| / |lattice|)`` per heading
and pooled over the four headings. ``same_state_coverage`` compares on the grid's own states:
``|safe grid| / |grid states whose rollout is safe|``.

Imports :mod:`experiments.ch4_safe_grid.problem` only, never its simulate module (run.py).
"""

from __future__ import annotations

import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from experiments.ch4_safe_grid.problem import HEADING_NAMES
from experiments.framework.report import Results, first_seed, paper_vs_ours_table
from safejax.envs import zermelo

TEX = ("0", "\\pi/2", "-\\pi/2", "\\pi")
LABELS = ("safe", "obstacle_only", "arrival")
OUTCOMES = {"arrived": 1, "obstacle": 2, "exit": 4, "timeout": 0}
WALL_CLOCK = ("plan_s", "rollout_s")  # simulate outputs in seconds: timing.json, not arrays.npz


def label(status, name: str):
    """Boolean label of final statuses (see the module docstring)."""
    status = np.asarray(status)
    if name == "safe":
        return (status != zermelo.OBSTACLE) & (status != zermelo.EXIT)
    if name == "obstacle_only":
        return status != zermelo.OBSTACLE
    if name == "arrival":
        return status == zermelo.ARRIVED
    raise ValueError(f"name: expected one of {LABELS}, got {name!r}")


def _ratio(a, b):
    return float(a / b) if b else None


def compare(grid_safe, grid_status, region_status, name: str = "safe") -> dict:
    """Safe grid vs safe region for arrays of any leading shape (one heading or all four).

    Args:
      grid_safe: (..., N1, N2) bool X_safe at the headings.
      grid_status: (..., N1, N2) final status of the rollouts from the grid states.
      region_status: (..., n, n) final status of the rollouts from the region lattice.
      name: the label.

    Returns:
      dict of counts, fractions and coverages (None where a denominator is 0).
    """
    grid_safe = np.asarray(grid_safe, bool)
    g_lab, r_lab = label(grid_status, name), label(region_status, name)
    n_grid, n_region = int(grid_safe.sum()), int(r_lab.sum())
    inside = int((g_lab & grid_safe).sum())
    gf, rf = n_grid / grid_safe.size, n_region / r_lab.size
    return {
        "safe_grid_cells": n_grid,
        "safe_region_cells": n_region,
        "grid_states": int(grid_safe.size),
        "region_states": int(r_lab.size),
        "grid_in_region_fraction": _ratio(inside, n_grid),
        "grid_outside_region": n_grid - inside,
        "grid_fraction": gf,
        "region_fraction": rf,
        "region_coverage": _ratio(gf, rf),
        "same_state_coverage": _ratio(n_grid, int(g_lab.sum())),
    }


def _outcomes(status):
    status = np.asarray(status)
    return {k: int(np.sum(status == v)) for k, v in OUTCOMES.items()}


def _times(status, time):
    t = np.asarray(time)[np.asarray(status) == zermelo.ARRIVED]
    if not t.size:
        return {"n": 0, "mean": None, "median": None, "max": None}
    return {
        "n": int(t.size),
        "mean": float(t.mean()),
        "median": float(np.median(t)),
        "max": float(t.max()),
    }


def metrics(config, out) -> dict:
    """Metrics from the stacked chunk outputs (leading axis = heading)."""
    gs, gst, rst = out["grid_safe"], out["grid_status"], out["region_status"]
    met = compare(gs, gst, rst)
    met["per_heading"] = {
        h: compare(gs[c], gst[c], rst[c]) for c, h in enumerate(HEADING_NAMES[: gs.shape[0]])
    }
    met["labels"] = {
        name: {
            "pooled": compare(gs, gst, rst, name),
            "per_heading": {
                h: compare(gs[c], gst[c], rst[c], name)
                for c, h in enumerate(HEADING_NAMES[: gs.shape[0]])
            },
        }
        for name in LABELS
    }
    gsafe = np.asarray(gs, bool)
    met["outcomes"] = {
        "region": _outcomes(rst),
        "safe_grid": _outcomes(np.asarray(gst)[gsafe]),
        "unsafe_grid": _outcomes(np.asarray(gst)[~gsafe]),
    }
    met["arrival_time_s"] = {
        "region": _times(rst, out["region_time"]),
        "safe_grid": _times(np.asarray(gst)[gsafe], np.asarray(out["grid_time"])[gsafe]),
    }
    ra, rd = np.asarray(out["region_approx"]), np.asarray(out["region_decisions"])
    ga, gd = np.asarray(out["grid_approx"])[gsafe], np.asarray(out["grid_decisions"])[gsafe]
    met["nearest_approximation"] = {
        "region_decisions": _ratio(int(ra.sum()), int(rd.sum())),
        "region_rollouts": float(np.mean(ra > 0)),
        "safe_grid_decisions": _ratio(int(ga.sum()), int(gd.sum())),
        "safe_grid_rollouts": float(np.mean(ga > 0)) if ga.size else None,
    }
    total = int(out["safe_cells_all"][0])
    n_cells = (2**config.p + 1) ** 2 * 2 ** (config.p + 1)
    steps = int(np.sum(out["rollout_steps"]))
    met["plan"] = {
        "p": config.p,
        "grid_shape": [2**config.p + 1, 2**config.p + 1, 2 ** (config.p + 1)],
        "safe_cells_all_headings": total,
        "safe_fraction_all_headings": total / n_cells,
        "sigma_bar": float(out["sigma_bar"][0]),
        "state_after_iteration_0": [float(v) for v in np.asarray(out["x1"][0])],
        "sl_samples": int(out["sl_samples"][0]),
        "layers": [int(v) for v in np.asarray(out["layers"][0])],
    }
    rollouts = int(np.asarray(gst).size + np.asarray(rst).size)
    met["cost"] = {"rollouts": rollouts, "rk4_steps": steps}
    met["settings"] = {
        "method": config.planner.method,
        "r_w": config.r_w,
        "wind_seed": config.wind_seed,
        "headings": list(HEADING_NAMES),
        "t_roll_s": config.t_roll,
        "n_region": config.n_region,
    }
    return met


def timing(out) -> dict:
    """Wall-clock cost (timing.json, kept out of the reproducible metrics): the plan's seconds,
    the rollouts' seconds and microseconds per RK4 step."""
    steps, secs = int(np.sum(out["rollout_steps"])), float(np.sum(out["rollout_s"]))
    return {
        "plan_s": float(out["plan_s"][0]),
        "rollout_s": secs,
        "rollout_s_per_heading": [float(v) for v in np.asarray(out["rollout_s"])],
        "us_per_rollout_step": 1e6 * secs / steps if steps else None,
    }


def _decorate(ax, params: zermelo.Params):
    (lo1, lo2), (hi1, hi2) = params.obstacle
    ax.add_patch(Rectangle((lo1, lo2), hi1 - lo1, hi2 - lo2, fc="none", ec="tab:red", lw=1.2))
    ax.add_patch(Circle((80.0, 20.0), params.goal_radius, fc="none", ec="tab:green", lw=1.2))
    ax.set_xlim(0, params.domain)
    ax.set_ylim(0, params.domain)
    ax.set_aspect("equal")
    ax.set_xticks([0, 50, 100])
    ax.set_yticks([0, 50, 100])


def figure_grid_vs_region(config, out) -> Figure:
    """Fig. 4.3: (a-d) safe grid, (e-h) safe region at the four headings (dark = unsafe)."""
    params = zermelo.Params()
    D = params.domain
    cmap = ListedColormap(["0.2", "0.92"])
    hD = D / 2**config.p
    fig = Figure(figsize=(13, 6.8))
    letters = "abcdefgh"
    n_h = np.asarray(out["grid_safe"]).shape[0]
    for c in range(n_h):
        gs = np.asarray(out["grid_safe"][c], bool)
        lab = label(out["grid_status"][c], "safe")
        ax = fig.add_subplot(2, 4, c + 1)
        ext = (-hD / 2, D + hD / 2, -hD / 2, D + hD / 2)
        ax.imshow(gs.T, origin="lower", extent=ext, cmap=cmap, vmin=0, vmax=1)
        bad = np.argwhere(gs & ~lab)
        if bad.size:
            ax.plot(bad[:, 0] * hD, bad[:, 1] * hD, "rx", ms=4, label="unsafe rollout")
            ax.legend(fontsize=6, loc="upper right")
        _decorate(ax, params)
        ax.set_title(f"({letters[c]}) Grid, $\\theta = {TEX[c]}$", fontsize=10)
        ax = fig.add_subplot(2, 4, c + 5)
        region = label(out["region_status"][c], "safe")
        ax.imshow(region.T, origin="lower", extent=(0, D, 0, D), cmap=cmap, vmin=0, vmax=1)
        _decorate(ax, params)
        ax.set_title(f"({letters[c + 4]}) Region, $\\theta = {TEX[c]}$", fontsize=10)
    fig.suptitle(
        f"X_safe,1 at p = {config.p} ({config.planner.method}) vs rollouts of Execute, "
        f"r_w = {config.r_w}; dark = unsafe, light = safe",
        fontsize=11,
    )
    fig.tight_layout()
    return fig


def figure_outcomes(config, out) -> Figure:
    """Outcome of every region rollout: arrived / timeout / exit / obstacle."""
    params = zermelo.Params()
    D = params.domain
    code = {1: 0, 0: 1, 4: 2, 2: 3}
    cmap = ListedColormap(["0.92", "tab:blue", "tab:orange", "0.2"])
    fig = Figure(figsize=(13, 3.6))
    for c in range(np.asarray(out["region_status"]).shape[0]):
        st = np.asarray(out["region_status"][c])
        img = np.vectorize(code.get)(st)
        ax = fig.add_subplot(1, 4, c + 1)
        ax.imshow(img.T, origin="lower", extent=(0, D, 0, D), cmap=cmap, vmin=-0.5, vmax=3.5)
        _decorate(ax, params)
        ax.set_title(f"$\\theta = {TEX[c]}$", fontsize=10)
    fig.suptitle("Region rollouts: light arrived, blue timeout, orange exit, dark obstacle")
    fig.tight_layout()
    return fig


def _fmt(x, digits=4):
    return "—" if x is None else f"{x:.{digits}g}"


def summarize(config, outputs, extras) -> Results:
    out = first_seed(outputs, extras)
    met = metrics(config, out)
    ph, lab, approx = met["per_heading"], met["labels"], met["nearest_approximation"]
    n_in = met["safe_grid_cells"] - met["grid_outside_region"]
    cov = met["region_coverage"]
    strict = "—" if cov is None else ("yes" if cov < 1 else "no")
    rows = [
        (
            "safe grid strictly inside the safe region",
            "yes (Fig. 4.3)",
            f"{_fmt(met['grid_in_region_fraction'])} ({n_in} / {met['safe_grid_cells']} safe grid "
            f"states have safe rollouts); strict: {strict}",
            "C13: must be 1; strict = coverage < 1",
        ),
        (
            "coverage (safe grid area / safe region area), pooled",
            'no number ("conservative")',
            _fmt(met["region_coverage"]),
            "C20: < 1",
        ),
    ]
    for h in ph:
        rows.append(
            (
                f"coverage at theta = {h}",
                None,
                f"{_fmt(ph[h]['region_coverage'])} (grid {_fmt(ph[h]['grid_fraction'], 3)}, "
                f"region {_fmt(ph[h]['region_fraction'], 3)})",
            )
        )
    rows += [
        (
            "same-state coverage |safe grid| / |grid states with safe rollout|",
            None,
            _fmt(met["same_state_coverage"]),
        ),
        (
            "safe arrival from the safe grid states",
            None,
            _fmt(lab["arrival"]["pooled"]["grid_in_region_fraction"]),
            "Fig. 4.3's region label is 'safe arrival'",
        ),
        (
            "coverage with the safe-arrival / obstacle-only labels",
            None,
            f"{_fmt(lab['arrival']['pooled']['region_coverage'])} / "
            f"{_fmt(lab['obstacle_only']['pooled']['region_coverage'])}",
        ),
    ]
    wall = timing(out)
    o, pl, cost = met["outcomes"], met["plan"], {**met["cost"], **wall}
    n_lat = config.n_region
    body = "\n".join(
        [
            f"Method **{config.planner.method}**, one robot, the single obstacle of "
            "`zermelo.Params()`, "
            f"wind `wind.sample(PRNGKey({config.wind_seed}), {config.r_w})`. The frozen plan "
            f"X_safe,1 is the k = 1 plan at level p = {config.p} "
            f"({'x'.join(map(str, pl['grid_shape']))} cells) after pi_0 (p_init, prior GP) ran "
            f"for one iteration from (20, 80, pi/2) towards (80, 20) and SL used its "
            f"{pl['sl_samples']} samples; sigma_bar = {pl['sigma_bar']:.4g} m/s, "
            f"{pl['safe_cells_all_headings']} safe cells ({pl['safe_fraction_all_headings']:.3f}"
            " of the grid).",
            "",
            "Rollouts run Execute with that plan on the true dynamics (RK4, dt = 0.05 s, the "
            f"control of the nearest safe cell held for eps = 2 s) for at most {config.t_roll:g} s "
            "or until goal / obstacle / exit, from every grid position and from a "
            f"{n_lat} x {n_lat} lattice of cell centres, at headings theta = 0, pi/2, -pi/2, pi "
            "(pi is the grid cell of -pi). A rollout is **safe** when it neither enters the "
            "obstacle nor leaves the domain; starts inside the obstacle are unsafe.",
            "",
            paper_vs_ours_table(rows),
            "",
            "![Fig. 4.3: safe grid (a-d) vs safe region (e-h)](safe_grid_vs_region.png)",
            "",
            "![Outcome of the region rollouts](region_outcomes.png)",
            "",
            f"Region outcomes: {o['region']}; safe-grid rollouts: {o['safe_grid']}; rollouts "
            f"from unsafe grid cells: {o['unsafe_grid']}.",
            "",
            "### Notes",
            "",
            "* **Coverage is a ratio of area fractions.** The grid (2^p + 1 positions per axis, "
            f"borders included) and the region lattice ({n_lat} cell centres per axis) are "
            "different point sets, so |grid| / |region| is computed as (safe fraction of the grid "
            "positions) / (safe fraction of the lattice positions), per heading and pooled. The "
            "same-state coverage compares on the grid's own states.",
            "* **Nearest-cell table (approximation).** Execute's Nearest(x, X_safe) is looked up "
            "as nearest[round(x)]: a table of the nearest safe cell of every grid cell's own "
            "state (exact brute force, infinity norm, heading wrapped, lowest index on ties, "
            "as `al.nearest_safe`). It is exact when the rounded cell is safe; otherwise it is "
            "the answer for a point at most h/2 away per axis. Share of decisions that took "
            f"that branch: region {_fmt(approx['region_decisions'], 3)} "
            f"(rollouts touched: {_fmt(approx['region_rollouts'], 3)}), safe-grid "
            f"{_fmt(approx['safe_grid_decisions'], 3)}.",
            f"* **Horizon.** T_roll = {config.t_roll:g} s (spec choice 800 s); a rollout still "
            "under way then counts as safe (not as an arrival).",
            "* **Safe region label.** The thesis calls the region the initial states that render "
            "'safe arrival'; the table reports the no-collision label (default), the safe-arrival "
            "label and [code]'s obstacle-only label.",
            f"* **Cost.** Plan {cost['plan_s']:.1f} s; {cost['rollouts']} rollouts, "
            f"{cost['rk4_steps']:.3g} RK4 steps in {cost['rollout_s']:.1f} s "
            f"({_fmt(cost['us_per_rollout_step'], 3)} us per rollout step, wall time with "
            "compilation).",
        ]
    )
    figures = {
        "safe_grid_vs_region": figure_grid_vs_region(config, out),
        "region_outcomes": figure_outcomes(config, out),
    }
    arrays = {k: v for k, v in out.items() if k not in WALL_CLOCK}
    return Results(metrics=met, arrays=arrays, figures=figures, report=body, timing=wall)
