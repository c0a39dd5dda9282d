"""Metrics, figures and report of the ``seed2_toy`` reproduction (seed 2, A.4.3)."""

from __future__ import annotations

import numpy as np
import scipy.stats
from matplotlib.figure import Figure

from experiments.framework.report import Results, paper_vs_ours_table
from safejax.planning import toy

# m at which the spec's prototype recorded the bisection estimate (spec §5 B.8)
BISECTION_MARKS = (2, 3, 5, 9, 17, 33, 65, 129, 257, 513, 1000)
# how close (in x) an added point must be to a minimum of g to count as "at a minimum" (§5 B.9)
NEAR_MINIMUM = 1.0


def _per_seed(tree, extras):
    """Merge the leading [seed?, chunk] axes into one seed axis."""
    lead = 2 if extras.get("seed_axis") else 1
    out = {}
    for k, v in tree.items():
        if isinstance(v, dict):
            out[k] = _per_seed(v, extras)
        else:
            a = np.asarray(v)
            out[k] = a.reshape(-1, *a.shape[lead:])
    return out


def first_within(trace, target, tol):
    """1-based m of the first entry of ``trace`` within ``tol`` of ``target``; None if none."""
    hit = np.flatnonzero(np.abs(np.asarray(trace) - target) <= tol)
    return int(hit[0]) + 1 if hit.size else None


def paired_wilcoxon(a, b):
    """Two-sided ``scipy.stats.wilcoxon`` of the pairs (a_i, b_i) and the median of a - b.

    Returns:
      ``(p, median_difference)``; p is None when every difference is zero.
    """
    d = np.asarray(a, float) - np.asarray(b, float)
    med = float(np.median(d))
    if np.all(d == 0):
        return None, med
    return float(scipy.stats.wilcoxon(a, b).pvalue), med


def _direction(median_difference):
    if median_difference < 0:
        return "adaptive lower (more conservative)"
    if median_difference > 0:
        return "adaptive higher"
    return "equal"


def _median_or_none(values):
    vals = [v for v in values if v is not None]
    return float(np.median(vals)) if vals else None


def _metrics(config, s):
    ad, bis = s["adaptive"], s["bisection"]["xi_trace"]
    n_seeds = bis.shape[0]
    m = ad["n_points"].astype(int)
    in_loop = ad["prob"].astype(float)
    fresh = s["fresh"]["prob"].astype(float)
    ref_each = s["reference"]["prob"].astype(float)
    xi_ref = float(ref_each.mean())
    ref_se = float(np.sqrt(xi_ref * (1 - xi_ref) / (n_seeds * config.n_reference)))
    bis_final = bis[:, -1].astype(float)
    to_match = [first_within(b, xi_ref, config.match_tol) for b in bis]
    to_own = [first_within(b, b[-1], config.match_tol) for b in bis]
    p_in, d_in = paired_wilcoxon(in_loop, bis_final)
    p_fr, d_fr = paired_wilcoxon(fresh, bis_final)

    # added points (beyond the two end points) near a minimum of the ground truth
    added = np.concatenate([ad["points"][i, 2 : m[i]] for i in range(n_seeds)])
    dist = np.min(np.abs(added[:, None] - np.asarray(toy.MINIMA)[None]), axis=1)
    near = float((dist <= NEAR_MINIMUM).mean()) if added.size else None
    # bisection >= adaptive at equal m, for m <= 17 (spec §5 B.8)
    ge = [
        bis[i, k] >= ad["xi_trace"][i, k]
        for i in range(n_seeds)
        for k in range(min(17, m[i], bis.shape[1]))
    ]
    resid = ad["residual"].astype(float)
    resid_ucb = resid + 2 * np.sqrt(
        np.clip(resid * (1 - resid), 0, None) / config.options.n_samples
    )
    marks = [k for k in BISECTION_MARKS if k <= config.bisection_points]
    if config.bisection_points not in marks:
        marks.append(config.bisection_points)
    return {
        "xi_reference": xi_ref,
        "xi_reference_stderr": ref_se,
        "xi_reference_per_seed": ref_each.tolist(),
        "reference_method": (
            f"mc_orthant on the points t[::{config.reference_stride}] of the "
            f"{config.options.num_candidates} equally spaced candidates, {config.n_reference} "
            f"samples per seed, pooled over {n_seeds} seeds"
        ),
        "adaptive_points": m.tolist(),
        "adaptive_points_median": float(np.median(m)),
        "adaptive_converged_fraction": float(ad["converged"].mean()),
        "xi_adaptive_in_loop": in_loop.tolist(),
        "xi_adaptive_fresh": fresh.tolist(),
        "in_loop_minus_fresh_median": float(np.median(in_loop - fresh)),
        "xi_bisection_final": bis_final.tolist(),
        "bisection_points_to_match": to_match,
        "bisection_points_to_match_median": _median_or_none(to_match),
        "bisection_points_to_match_matched": sum(v is not None for v in to_match),
        "bisection_points_to_own_final": to_own,
        "bisection_points_to_own_final_median": _median_or_none(to_own),
        "bisection_mean_at": {str(k): float(bis[:, k - 1].mean()) for k in marks},
        "wilcoxon_p_in_loop": p_in,
        "wilcoxon_p_smallest_possible": 2.0 / 2.0**n_seeds,
        "wilcoxon_p_fresh": p_fr,
        "median_difference_in_loop": d_in,
        "median_difference_fresh": d_fr,
        "direction_in_loop": _direction(d_in),
        "direction_fresh": _direction(d_fr),
        "adaptive_lower_fraction_in_loop": float((in_loop < bis_final).mean()),
        "adaptive_lower_fraction_fresh": float((fresh < bis_final).mean()),
        "added_points_near_minima_fraction": near,
        "bisection_ge_adaptive_equal_m_le17_fraction": float(np.mean(ge)) if ge else None,
        "residual_at_termination": resid.tolist(),
        "residual_plus_2se_below_eps_fraction": float((resid_ucb < config.options.eps).mean()),
    }


# ----------------------------------------------------------------------------------------------
# figures


def _fig_a13(config, s, xi_ref):
    ad, bis = s["adaptive"], s["bisection"]["xi_trace"]
    fig = Figure(figsize=(11, 4.2))
    axes = fig.subplots(1, 2)
    mb = np.arange(1, bis.shape[1] + 1)
    ma = np.arange(1, ad["xi_trace"].shape[1] + 1)
    zoom_m = max(40, 2 * int(ad["n_points"].max()))
    for ax in axes:
        for i in range(bis.shape[0]):
            ax.plot(mb, bis[i], color="tab:green", lw=0.8, alpha=0.5)
            ax.plot(ma, ad["xi_trace"][i], color="tab:red", lw=0.8, alpha=0.6, marker=".", ms=3)
        ax.axhline(xi_ref, color="k", ls="--", lw=1)
        ax.set_xlabel("iterations (discretization points m)")
    axes[0].set_ylabel(r"$\hat\xi_m$")
    axes[0].plot([], [], color="tab:red", label="Algorithm 1 (adaptive)")
    axes[0].plot([], [], color="tab:green", label="bisection grid")
    axes[0].plot([], [], color="k", ls="--", label="dense-grid reference")
    axes[0].legend(loc="upper right")
    axes[0].set_title(f"xi vs iterations ({bis.shape[0]} MC seeds)")
    lo = min(np.nanmin(ad["xi_trace"]), bis[:, -1].min()) - 0.01
    axes[1].set_xlim(0, zoom_m)
    axes[1].set_ylim(lo, xi_ref + 0.08)
    axes[1].set_title("zoom")
    fig.tight_layout()
    return fig


def _fig_a14(s, metrics):
    data = [
        s["adaptive"]["prob"],
        s["fresh"]["prob"],
        s["bisection"]["xi_trace"][:, -1],
    ]
    labels = ["adaptive (in-loop)", "adaptive (fresh)", "bisection (m_max)"]
    fig = Figure(figsize=(6.5, 4.2))
    ax = fig.subplots()
    ax.boxplot(data, showfliers=False)
    ax.set_xticks([1, 2, 3], labels)
    rng = np.random.default_rng(0)
    for k, (d, c) in enumerate(zip(data, ("tab:red", "tab:orange", "tab:green"), strict=True)):
        ax.scatter(k + 1 + rng.uniform(-0.12, 0.12, len(d)), d, color=c, s=14, zorder=3)
    ax.axhline(metrics["xi_reference"], color="k", ls="--", lw=1, label="reference")
    ax.set_ylabel("final estimate")
    ax.legend(loc="best")

    def fmt(p):
        return "n/a" if p is None else f"{p:.3g}"

    ax.set_title(
        f"Wilcoxon vs bisection: in-loop p = {fmt(metrics['wilcoxon_p_in_loop'])}, "
        f"fresh p = {fmt(metrics['wilcoxon_p_fresh'])}",
        fontsize=9,
    )
    fig.tight_layout()
    return fig


def _fig_a15(config, s):
    ad = s["adaptive"]
    fig = Figure(figsize=(6.5, 4.2))
    ax = fig.subplots()
    ma = np.arange(1, ad["residual_trace"].shape[1] + 1)
    for i in range(ad["residual_trace"].shape[0]):
        r = ad["residual_trace"][i]
        up = r + 2 * np.sqrt(np.clip(r * (1 - r), 0, None) / config.options.n_samples)
        alpha = 1.0 if i == 0 else 0.25
        ax.plot(ma, np.where(r > 0, r, np.nan), color="tab:red", marker=".", alpha=alpha, lw=1)
        ax.plot(ma, up, color="tab:blue", marker=".", alpha=alpha, lw=1)
    ax.axhline(config.options.eps, color="k", lw=1.2)
    ax.plot([], [], color="tab:red", label="largest residual risk")
    ax.plot([], [], color="tab:blue", label="+ 2 MC std")
    ax.plot([], [], color="k", label=f"eps = {config.options.eps:g}")
    ax.set_yscale("log")
    ax.set_xlabel("discretization points m")
    ax.set_ylabel("residual risk")
    ax.set_title("Termination of Algorithm 1 (seed 0 bold)")
    ax.legend(loc="upper right")
    fig.tight_layout()
    return fig


def _fig_model(s):
    model = {k: v[0] for k, v in s["model"].items()}
    ad = s["adaptive"]
    fig = Figure(figsize=(9, 4.2))
    ax = fig.subplots()
    x = np.linspace(7.0, 18.0, 1500)
    inside = (model["X"] >= 7) & (model["X"] <= 18)
    ax.scatter(model["X"][inside], model["z"][inside], s=4, color="0.6", label="data")
    ax.plot(x, np.asarray(toy.safety(x)), color="k", lw=1.2, label="ground truth g")
    t, mu, sd = model["t"], model["mean"], model["sd"]
    ax.plot(t, mu, color="tab:blue", label="GP mean")
    ax.fill_between(t, mu - 2 * sd, mu + 2 * sd, color="tab:blue", alpha=0.2, label="±2 sd")
    ax.axhline(0, color="k", lw=0.6)
    pts = ad["points"][np.isfinite(ad["points"])]
    ax.plot(pts, np.zeros_like(pts), "|", color="tab:red", ms=14, mew=1.2, label="adaptive points")
    ax.axvspan(*toy.PATH, color="0.9", zorder=-1, label="path")
    ax.set_xlim(7, 18)
    ax.set_xlabel("x (path from 8 to 17 shaded)")
    ax.set_ylabel("safety g")
    ax.legend(loc="upper right", fontsize=8, ncol=2)
    fig.tight_layout()
    return fig


# ----------------------------------------------------------------------------------------------
# report


def _range(values, digits=3):
    v = np.asarray([x for x in values if x is not None], float)
    if v.size == 0:
        return "—"
    return f"{np.median(v):.{digits}f} [{v.min():.{digits}f}, {v.max():.{digits}f}]"


def _report(config, metrics, n_seeds, quick):
    M = metrics

    def p(x):
        return "—" if x is None else f"{x:.3g}"

    b = M["bisection_mean_at"]
    matched = M["bisection_points_to_match_matched"]
    rows = [
        (
            "points at termination (median [min, max])",
            'adaptive "much fewer" than the 1000 of the grid',
            _range(M["adaptive_points"], 0),
            f"eps = {config.options.eps:g}, N = {config.options.n_samples}",
        ),
        ("points at termination [P] (expected)", "10-14", _range(M["adaptive_points"], 0), ""),
        (
            "Wilcoxon p, in-loop adaptive vs bisection",
            0.002,
            p(M["wilcoxon_p_in_loop"]),
            f"{n_seeds} paired seeds, two-sided",
        ),
        (
            "Wilcoxon p, fresh adaptive vs bisection",
            None,
            p(M["wilcoxon_p_fresh"]),
            f"fresh: N = {config.n_fresh} new draws at the final points",
        ),
        (
            "final value, adaptive vs bisection (in-loop)",
            'adaptive "better" (lower)',
            f"{M['direction_in_loop']}; median diff {M['median_difference_in_loop']:+.4f}",
            f"adaptive lower in {M['adaptive_lower_fraction_in_loop']:.0%} of seeds",
        ),
        (
            "final value, adaptive vs bisection (fresh)",
            None,
            f"{M['direction_fresh']}; median diff {M['median_difference_fresh']:+.4f}",
            f"adaptive lower in {M['adaptive_lower_fraction_fresh']:.0%} of seeds",
        ),
        ("in-loop xi [P] (expected)", "0.783-0.791", _range(M["xi_adaptive_in_loop"]), ""),
        ("fresh xi [P] (expected)", "0.807-0.815", _range(M["xi_adaptive_fresh"]), ""),
        (
            "in-loop minus fresh (median)",
            None,
            f"{M['in_loop_minus_fresh_median']:+.4f}",
            "winner's curse, spec §5 B.12",
        ),
        (
            "xi_reference [P] (expected 0.806 ± 0.003; accept 0.75-0.87)",
            None,
            f"{M['xi_reference']:.4f} ± {M['xi_reference_stderr']:.4f}",
            f"data_seed = {config.data_seed}",
        ),
        ("bisection final xi (m_max)", None, _range(M["xi_bisection_final"]), ""),
        (
            f"bisection points to come within {config.match_tol:g} of xi_ref",
            None,
            _range(M["bisection_points_to_match"], 0),
            f"[P] expected >= 129; matched in {matched}/{n_seeds} seeds (median over those)",
        ),
        (
            f"bisection points to come within {config.match_tol:g} of its own final value",
            None,
            _range(M["bisection_points_to_own_final"], 0),
            "free of the reference's MC error",
        ),
        (
            "bisection mean xi at m = 9 / 17 / 33 [P] (expected 1.0 / 0.921 / 0.876)",
            None,
            " / ".join(f"{b[k]:.3f}" if k in b else "—" for k in ("9", "17", "33")),
            "",
        ),
        (
            "added points within 1.0 of a minimum of g [P] (expected >= 80 %)",
            None,
            "—"
            if M["added_points_near_minima_fraction"] is None
            else f"{M['added_points_near_minima_fraction']:.0%}",
            f"minima at {toy.MINIMA}",
        ),
    ]
    scale = "quick" if quick else "paper-scale"
    o = config.options
    lines = [
        "## Toy example of A.4.3: Algorithm 1 against the bisection grid",
        "",
        f"One data draw (`data_seed = {config.data_seed}`, {config.n_train} points, noise "
        f"variance {config.noise_var:g}), GP with the fixed hyper-parameters "
        f"`toy.HYPERPARAMETERS` = {toy.HYPERPARAMETERS}, path 8 -> 17, {n_seeds} Monte Carlo "
        f"seeds ({scale} config). Algorithm 1: eps = {o.eps:g}, N = {o.n_samples}, "
        f"{o.num_candidates} candidates, selection `{o.selection}`, stop rule "
        f"`{o.stop_rule}`, estimator `{o.estimator}`. Bisection grid: "
        f"{config.bisection_points} points, N = {o.n_samples}, one set of draws per seed "
        "for the whole trace.",
        "",
        f"Reference: {M['reference_method']}.",
        "",
        paper_vs_ours_table(rows),
        "Rows marked [P] are the numbers of the spec's NumPy prototype (spec §5 B), on a data draw "
        "of its own; they are expected ranges, not paper numbers.",
        "",
        "### Where we differ and why",
        "",
        "* **In-loop estimate biased low (winner's curse, spec §5 B.12).** Each added point is the "
        "argmax of a noisy residual-risk estimate and its value is appended from the same draws, "
        "so the in-loop xi is the minimum over many noisy candidates; it sits "
        f"{-M['in_loop_minus_fresh_median']:.3f} below the fresh re-estimate at the same points "
        "(median). The fresh re-estimate can only over-estimate the full path's xi (Theorem 1: "
        "subsets of points over-estimate).",
        "* **The Wilcoxon result depends on which adaptive value is compared.** In-loop adaptive "
        f"vs the bisection grid's final value: {M['direction_in_loop']}, "
        f'p = {p(M["wilcoxon_p_in_loop"])}, the paper\'s direction ("better final value", '
        "p = 0.002). Fresh re-estimate vs the same grid values: "
        f"{M['direction_fresh']}, p = {p(M['wilcoxon_p_fresh'])}. The lower in-loop value is "
        "therefore at least partly the selection bias, not extra accuracy: the grid's final value "
        "is an unbiased estimate for its own (dense) discretization. A fresh value above the "
        "grid's is expected: Eq. (5) bounds the residual risk of one more point, not the risk "
        "left over all the path's remaining points, which can add up to more than eps.",
        "* **The paper's p = 0.002 is what 10 pairs all on one side give.** The smallest two-sided "
        "exact Wilcoxon p for n pairs is 2 / 2^n: 0.00195 for n = 10; for our "
        f"{n_seeds} seeds it is {M['wilcoxon_p_smallest_possible']:.3g}. The paper's value is "
        "consistent with 10 repetitions, every one lower for the adaptive run (the appendix does "
        "not give the number of repetitions).",
        "* **Data-draw dependence.** The problem is interesting only for some draws: data seed 2 "
        "gives xi_ref ~ 0.80, data seeds 1 and 3 an almost safe path (~0.97). Where the GP's mean "
        "dips depends on where the data fall, so the adaptive points cluster at the posterior's "
        "dips, which need not be the ground truth's minima.",
        "* **Noise read as variance 0.05 (choices B4).** With standard deviation 0.05 the path is "
        "safe with probability ~1 and Algorithm 1 stops at its two end points.",
        "* The number of repetitions behind the paper's Wilcoxon test is not stated; its "
        "hyper-parameters were trained, ours are fixed (`toy.HYPERPARAMETERS`).",
        "",
        "![Fig. A.13 analogue: xi vs iterations](fig_a13_xi_vs_iterations.png)",
        "",
        "![Fig. A.14 analogue: final values](fig_a14_final_values.png)",
        "",
        "![Fig. A.15 analogue: termination criterion](fig_a15_termination.png)",
        "",
        "![Ground truth, GP and adaptive points](fig_toy_model.png)",
        "",
    ]
    return "\n".join(lines)


def summarize(config, outputs, extras) -> Results:
    s = _per_seed(outputs, extras)
    n_seeds = s["bisection"]["xi_trace"].shape[0]
    metrics = _metrics(config, s)
    ad = s["adaptive"]
    arrays = {
        "adaptive_points": ad["points"],
        "adaptive_order": ad["order"],
        "adaptive_xi_trace": ad["xi_trace"],
        "adaptive_residual_trace": ad["residual_trace"],
        "adaptive_in_loop": ad["prob"],
        "adaptive_fresh": s["fresh"]["prob"],
        "bisection_xi_trace": s["bisection"]["xi_trace"],
        "reference_per_seed": s["reference"]["prob"],
        "t": s["model"]["t"][0],
        "gp_mean": s["model"]["mean"][0],
        "gp_sd": s["model"]["sd"][0],
    }
    figures = {
        "fig_a13_xi_vs_iterations": _fig_a13(config, s, metrics["xi_reference"]),
        "fig_a14_final_values": _fig_a14(s, metrics),
        "fig_a15_termination": _fig_a15(config, s),
        "fig_toy_model": _fig_model(s),
    }
    report = _report(config, metrics, n_seeds, extras.get("quick", False))
    return Results(metrics=metrics, arrays=arrays, figures=figures, report=report)
