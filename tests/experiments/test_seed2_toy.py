"""The A.4.3 toy reproduction (seed 2), reduced: a tiny config through the runner, checked against
scipy (orthant probabilities, Wilcoxon), Theorem 1 and hand-worked cases of the helpers."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

from experiments.framework.config import build_config
from experiments.seed2_toy import problem as st
from experiments.seed2_toy import report as rep
from experiments.seed2_toy.run import fresh_estimate
from safejax.planning import path_safety as ps
from tests.experiments._run import reduced_run, saved_arrays

SMALL = {
    "n_seeds": 3,
    "options.n_samples": 2000,
    "n_fresh": 8000,
    "options.num_candidates": 257,
    "options.max_points": 32,
    "bisection_points": 65,
    "reference_stride": 2,
    "n_reference": 8000,
}


run = reduced_run("seed2_toy", SMALL)
arrays = saved_arrays()


def test_files_and_metric_keys(run):
    metrics = json.loads((run.out / "metrics.json").read_text())
    for key in (
        "adaptive_points",
        "bisection_points_to_match",
        "xi_reference",
        "xi_adaptive_in_loop",
        "xi_adaptive_fresh",
        "wilcoxon_p_in_loop",
        "wilcoxon_p_fresh",
    ):
        assert key in metrics
    assert len(metrics["xi_adaptive_fresh"]) == SMALL["n_seeds"]
    for name in ("fig_a13_xi_vs_iterations", "fig_a14_final_values", "fig_a15_termination"):
        assert (run.out / f"{name}.png").stat().st_size > 10_000
    assert "| Quantity | Paper | Ours | Note |" in (run.out / "report.md").read_text()


def test_reference_in_spec_range_and_fresh_only_overestimates(run):
    m = run.results.metrics
    # spec §5 B.7: a dense-grid reference of 0.75-0.87 for the toy path
    assert 0.75 <= m["xi_reference"] <= 0.87
    # Theorem 1: a subset of the points can only over-estimate xi (up to Monte Carlo error)
    for fresh in m["xi_adaptive_fresh"]:
        se = np.sqrt(fresh * (1 - fresh) / SMALL["n_fresh"]) + m["xi_reference_stderr"]
        assert fresh >= m["xi_reference"] - 4 * se


def test_bisection_trace_matches_scipy_orthants_and_is_monotone(x64, arrays):
    trace = arrays["bisection_xi_trace"]
    assert trace.shape == (SMALL["n_seeds"], SMALL["bisection_points"])
    assert np.all(np.diff(trace, axis=1) <= 0)  # common draws: adding points only lowers xi
    # the first three bisection points are 8, 17, 12.5: exact orthant probabilities from scipy
    cfg = build_config(st.Config, SMALL)
    _, _, post, *_ = st.problem(cfg)
    edge, s = jnp.asarray([[8.0], [17.0]]), jnp.asarray([0.0, 9.0, 4.5])
    _, mean, cov = ps.path_posterior(post, edge, s)
    mean, cov = np.asarray(mean), np.asarray(cov)
    for k in (1, 2, 3):
        mvn = scipy.stats.multivariate_normal(-mean[:k], cov[:k, :k])
        p = mvn.cdf(np.zeros(k)) if k > 1 else scipy.stats.norm.cdf(mean[0] / np.sqrt(cov[0, 0]))
        se = np.sqrt(max(p * (1 - p), 1e-4) / SMALL["options.n_samples"])
        assert np.all(np.abs(trace[:, k - 1] - p) <= 4 * se + 1e-3)


def test_adaptive_outputs_consistent_with_theorem1(arrays, run):
    m = np.asarray(run.results.metrics["adaptive_points"])
    xi, r = arrays["adaptive_xi_trace"], arrays["adaptive_residual_trace"]
    for i, mi in enumerate(m):
        assert 3 <= mi <= 30  # spec §5 B.9: more than the end points, far fewer than the grid
        assert np.isfinite(arrays["adaptive_points"][i, :mi]).all()
        assert np.isnan(arrays["adaptive_points"][i, mi:]).all()
        # Theorem 1 with common draws: xi_m - xi_{m+1} = r_m(t_{m+1})
        np.testing.assert_allclose(xi[i, 1 : mi - 1] - xi[i, 2:mi], r[i, 1 : mi - 1], atol=1e-12)
        assert run.results.metrics["xi_adaptive_in_loop"][i] == xi[i, mi - 1]
        assert r[i, mi - 1] < 1e-3 <= r[i, mi - 2]  # stopped by Eq. (5) at the first chance


def test_wilcoxon_and_match_metrics_from_saved_arrays(arrays, run):
    m = run.results.metrics
    bis_final = arrays["bisection_xi_trace"][:, -1]
    for name, values in (("in_loop", "adaptive_in_loop"), ("fresh", "adaptive_fresh")):
        a = arrays[values]
        if np.any(a != bis_final):
            assert m[f"wilcoxon_p_{name}"] == pytest.approx(scipy.stats.wilcoxon(a, bis_final)[1])
        assert m[f"median_difference_{name}"] == pytest.approx(np.median(a - bis_final))
    for i, trace in enumerate(arrays["bisection_xi_trace"]):
        close = [k + 1 for k, v in enumerate(trace) if abs(v - m["xi_reference"]) <= 0.005]
        assert m["bisection_points_to_match"][i] == (close[0] if close else None)


def test_helpers_hand_worked():
    small = {"options": {"num_candidates": 9, "max_points": 9}, "bisection_points": 6}
    cfg = build_config(st.Config, {**small, "reference_stride": 1})
    np.testing.assert_allclose(
        np.asarray(st.bisection_positions(cfg)), [8.0, 17.0, 12.5, 10.25, 14.75, 9.125]
    )
    assert rep.first_within([1.0, 0.9, 0.81, 0.8], 0.8, 0.015) == 3
    assert rep.first_within([1.0, 0.9], 0.5, 0.01) is None
    # ten pairs all on one side: the exact two-sided p is 2 / 2^10
    p, med = rep.paired_wilcoxon(np.arange(10.0), np.arange(10.0) + np.arange(1, 11) / 10)
    assert p == pytest.approx(2 / 1024) and med == pytest.approx(-0.55)
    assert rep.paired_wilcoxon([1.0, 2.0], [1.0, 2.0])[0] is None


def test_fresh_estimate_ignores_padding(x64):
    # 3 used points (indices 4, 0, 2) of a 5-dimensional Gaussian, padded to 6 entries
    rng = np.random.default_rng(0)
    A = rng.normal(size=(5, 5))
    cov = A @ A.T / 5 + 0.1 * np.eye(5)
    mean = np.array([0.5, 1.0, 0.2, -0.1, 0.8])
    order = jnp.asarray([4, 0, 2, -1, -1, -1])
    p, se = fresh_estimate(jax.random.PRNGKey(0), mean, cov, order, 40000)
    idx = [4, 0, 2]
    exact = scipy.stats.multivariate_normal(-mean[idx], cov[np.ix_(idx, idx)]).cdf(np.zeros(3))
    assert abs(float(p) - exact) <= 4 * float(se)


@pytest.mark.parametrize(
    "bad",
    [
        {"options.max_points": 300, "options.num_candidates": 257},
        {"options.eps": 1.5},
        {"options.stop_rule": "never"},
        {"n_seeds": 0},
        {"match_tol": 0},
    ],
)
def test_config_range_checks(bad):
    key = next(iter(bad))
    with pytest.raises(ValueError, match=f"^{key}:"):
        build_config(st.Config, bad)
