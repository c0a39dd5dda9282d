"""Metrics of ``ch5_fedgen`` (Tables 5.2-5.3, Figs. 5.3-5.5): the paper's numbers, the checks
and the statistics the report prints, computed from the stacked chunk outputs (the evaluation
columns and the Fig. 5.4 checkpoints come from :mod:`experiments.ch5_fedgen.problem`)."""

from __future__ import annotations

import math

import numpy as np
from scipy import stats

from experiments.ch5_fedgen.problem import COLUMNS, checkpoints
from safejax.rl import generalization, policies

POLICIES = ("init", "local", "final")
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
PAPER_STALLED = 0.5  # Table 5.2: learners 4, 5, 7, 8 stop near their Init policy
# Table 5.2: max - min Final E[J] over the 8 learners
PAPER_FINAL_SPREAD = max(PAPER_52["arrival_cost"]["final"]) - min(PAPER_52["arrival_cost"]["final"])
STALL_SHARE = 0.5  # stalled: Local reached less than this share of the run's best improvement
CONVERGENCE_WINDOW = 20  # Fig. 5.4: iterations over which the test E[J] is compared
CONVERGENCE_TOL = 0.01  # |change of the test E[J]| called converged (about its MC error)
TREND_LEVEL = 0.05


def stalled(table, k_fs=None) -> np.ndarray:
    """(V,) bool: learners that stopped and stalled near their Init policy.

    A learner stalled when it stopped (``k_fs >= 0``; every learner when ``k_fs`` is None) and
    its Local E[J] (``table`` (V, 3 policies, 6), Init / Local / Final) improved on its Init
    E[J] by less than ``STALL_SHARE`` of the improvement the run's best Final policy reached:
    ``J_init - J_local < STALL_SHARE (J_init - min_j J_final_j)``. In Table 5.2 this picks
    learners 4, 5, 7 and 8. NaN rows (padding) are False.
    """
    t = np.asarray(table, float)
    j = t[..., _col("arrival_cost")]  # (V, 3)
    ok = np.isfinite(j[:, 0])
    if k_fs is not None:
        ok = ok & (np.asarray(k_fs)[: ok.size] >= 0)
    if not ok.any():
        return ok
    best = np.nanmin(j[np.isfinite(j[:, 0]), 2])
    gain = j[:, 0] - j[:, 1]
    return ok & (gain < STALL_SHARE * (j[:, 0] - best))


def trend(sizes, finals, level: float = TREND_LEVEL) -> dict:
    """Table 5.3's trend as a test: OLS of the per-run mean Final E[J] on |V|.

    Args:
      sizes: (R,) |V| of each run (every seed, every team size).
      finals: (R,) the mean Final E[J] over that run's learners.
      level: significance level; the CI is two-sided at ``1 - level``.

    Returns:
      ``{slope, ci, p_value, runs, verdict}``: ``p_value`` is one-sided for the paper's
      direction (H1: slope < 0, t test with R - 2 degrees of freedom); the verdict "holds" when
      the whole CI is below 0, "fails" when it is above 0, else "not shown". Runs of one seed
      share learners, so they are not independent: the CI is optimistic.
    """
    x, y = np.asarray(sizes, float), np.asarray(finals, float)
    if x.size < 3 or np.ptp(x) == 0:
        return {
            "slope": None,
            "ci": None,
            "p_value": None,
            "runs": int(x.size),
            "verdict": "not shown",
        }
    fit = stats.linregress(x, y)
    df = x.size - 2
    half = stats.t.ppf(1 - level / 2, df) * fit.stderr
    ci = [float(fit.slope - half), float(fit.slope + half)]
    if fit.stderr > 0:
        p = float(stats.t.cdf(fit.slope / fit.stderr, df))
    else:
        p = 0.0 if fit.slope < 0 else 1.0
    verdict = "holds" if ci[1] < 0 else ("fails" if ci[0] > 0 else "not shown")
    return {
        "slope": float(fit.slope),
        "ci": ci,
        "p_value": p,
        "runs": int(x.size),
        "verdict": verdict,
    }


def paper_trend() -> float:
    """The OLS slope of Table 5.3's mean Final E[J] on |V| (the paper's numbers)."""
    v = sorted(PAPER_53["arrival_cost"])
    return float(stats.linregress(v, [PAPER_53["arrival_cost"][k][0] for k in v]).slope)


def _col(name):
    return COLUMNS.index(name)


def paper_row(name):
    """The column compared with the paper's row: the paper's "0.1 E[rho]" is the code's cost."""
    return "cost_code" if name == "dist_cost" else name


def y_samples(config) -> int:
    ncfg = config.nav_config()
    return ncfg.y_envs or config.fedgen.n_env * config.fedgen.n_init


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
    b = generalization.hoeffding_bias(config.fedgen.gamma, y_samples(config))
    y = outputs["y"][0][ks]  # (C, V)
    curve = outputs["curve"][0]  # (C, V, 2)
    ub = generalization.t1_upper(y, b)
    lb = generalization.t2_lower(y, b, config.fedgen.gamma)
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
    calib = {c: float(np.mean(init[:, _col(paper_row(c))])) for c in ROWS}
    paper_init = {c: float(np.mean(PAPER_52[c]["init"])) for c in ROWS}
    finals = main[:, 2, _col("arrival_cost")]
    adopt = _events(outputs["adopt"][0])
    mains = outputs["table"][:, -1]  # (seeds, V, 3, 6)
    runs = _chunk_rows(outputs)
    run_finals = [float(np.nanmean(t[:n, 2, _col("arrival_cost")])) for n, _, t in runs]
    return {
        "preset": config.preset,
        "bias": {
            "b_gamma": generalization.hoeffding_bias(
                config.fedgen.gamma, config.fedgen.n_env * config.fedgen.n_init
            ),
            "bias_scale": config.fedgen.bias_scale,
            "bias_schedule": [list(s) for s in config.fedgen.bias_schedule],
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
        "final_spread": _final_spread(mains, eps),
        "stalled_fraction": _stalled_fraction(mains, outputs["k_fs"]),
        "convergence": _convergence(config, outputs),
        "q_sweep": _sweep(config, outputs),
        "table_5_3_trend": {
            **trend([n for n, _, _ in runs], run_finals),
            "paper_slope": paper_trend(),
            "test": "OLS of each run's mean Final E[J] on |V|, t test, H1: slope < 0",
        },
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
        "n_theta": int(policies.n_params(config.nav_config().policy)),
        "stop_threshold": {
            "q": config.stop_q()[0],
            "q_schedule": [list(e) for e in config.stop_q()[1]],
        },
        "q_sweep_K": config.q_sweep_K,
        "q_sweep_network": config.q_sweep_network or config.network or "of the preset",
        "q_sweep_envs": config.curve_envs,
    }


def _final_spread(mains, eps) -> dict:
    """max - min Final E[J] over the learners of the main run, per seed, against the paper's."""
    per = [float(np.ptp(m[:, 2, _col("arrival_cost")])) for m in mains]
    return {
        "ours": per[0],
        "per_seed": per,
        "paper": PAPER_FINAL_SPREAD,
        "tolerance": eps,
        "misses": bool(per[0] > PAPER_FINAL_SPREAD + eps),
    }


def _stalled_fraction(mains, k_fs) -> dict:
    """Learners of the main run that stopped and stalled (``stalled``), pooled over seeds."""
    flags = [stalled(m, k) for m, k in zip(mains, k_fs)]
    return {
        "ours": float(np.mean(np.concatenate(flags))),
        "per_seed": [int(f.sum()) for f in flags],
        "learners_seed_0": [int(i) + 1 for i in np.flatnonzero(flags[0])],
        "paper": PAPER_STALLED,
        "rule": f"stopped and J_init - J_local < {STALL_SHARE} (J_init - min_j J_final_j)",
    }


def _convergence(config, outputs) -> dict:
    """Fig. 5.4 as numbers: per learner of seed 0, the change of the test E[J] over the last
    ``CONVERGENCE_WINDOW`` iterations (between the checkpoints that span it) and the last
    iteration at which theta moved (T3: constant after it)."""
    ks = checkpoints(config)
    k_end = ks[-1]
    k_start = ks[ks >= k_end - CONVERGENCE_WINDOW].min() if k_end >= CONVERGENCE_WINDOW else ks[0]
    curve = outputs["curve"][0][..., 0]  # (C, V)
    i0, i1 = int(np.flatnonzero(ks == k_start)[0]), len(ks) - 1
    delta = curve[i1] - curve[i0]
    last = np.asarray(outputs["last_change"][0])
    per = {
        str(v + 1): {"test_EJ_change": float(delta[v]), "theta_last_change": int(last[v])}
        for v in range(delta.shape[0])
    }
    return {
        "window": [int(k_start) + 1, int(k_end) + 1],
        "tolerance": CONVERGENCE_TOL,
        "converged_learners": int(np.sum(np.abs(delta) <= CONVERGENCE_TOL)),
        "theta_constant_learners": int(np.sum(last <= config.fedgen.K - CONVERGENCE_WINDOW)),
        "learners": per,
    }


def _sweep(config, outputs) -> list:
    """Per q of the sweep (seed 0): stops, adoptions, stalled learners and the Final policies."""
    rows = []
    for j, q in enumerate(config.q_sweep):
        k_fs = outputs["sweep_k_fs"][0][j]
        table = outputs["sweep_table"][0][j]
        rows.append(
            {
                "q": float(q),
                "stopped": int(np.sum(k_fs >= 0)),
                "first_stop": [int(k) if k >= 0 else None for k in k_fs],
                "adoptions": int(np.sum(outputs["sweep_n_adopt"][0][j])),
                "adopters": int(np.sum(outputs["sweep_n_adopt"][0][j] > 0)),
                "stalled_fraction": float(np.mean(stalled(table, k_fs))),
                "final_arrival_cost": float(np.mean(table[:, 2, _col("arrival_cost")])),
                "final_safe_rate": float(np.mean(table[:, 2, _col("safe_rate")])),
                "local_arrival_cost": float(np.mean(table[:, 1, _col("arrival_cost")])),
            }
        )
    return rows


def timing(outputs) -> dict:
    """Mean training wall time per team size (timing.json, kept out of the metrics)."""
    return {
        "train_seconds": {
            str(v): float(np.mean(outputs["train_s"][:, j]))
            for j, v in enumerate(outputs["sizes"][0])
        }
    }
