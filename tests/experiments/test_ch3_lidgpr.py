"""The Sec. 3.5 reproduction, reduced: the spec's experiment-level checks E1-E4, E6, E7."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.framework import runner

SMALL = {
    "n_signals": 2,
    "n_reps": 3,
    "T": 25,
    "grid_per_side": 20,
    # the smallest legal timing study: E7 checks the fit's form, not the machine's speed
    "timing_points": (2, 3),
    "timing_full_points": (2, 3),
    "timing_reps": 1,
}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ch3")
    return runner.run_experiment("ch3_lidgpr", quick=True, overrides=SMALL, out=out, progress=False)


def test_metrics_keys_and_files(run):
    metrics = json.loads((run.out / "metrics.json").read_text())
    for key in ("mse", "variance", "pareto", "bounds"):
        assert key in metrics
    timing = json.loads((run.out / "timing.json").read_text())  # wall clock: not in metrics
    assert {"predictions_per_second", "timing_fit", "timing_fits"} <= set(timing)
    assert set(timing["timing_fits"]) == {
        "lidgpr_nn_ms",
        "bruteforce_nn_ms",
        "lidgpr_full_ms_cubic",
        "paper",
    }
    assert not {"predictions_per_second", "timing_fit", "timing"} & set(metrics)
    methods = {"lidgpr_nn", "lidgpr_nn_unit", "agent_nn", "agent_full", "lidgpr_full", "cnn"}
    assert methods | {"central_full"} == set(metrics["mse"]["robot1"])
    assert len(metrics["mse"]["robot1"]["lidgpr_nn"]) == SMALL["T"]
    assert (run.out / "fig3_5a_errors_variances.png").stat().st_size > 10_000
    assert "| Quantity | Paper | Ours |" in (run.out / "report.md").read_text()


def test_e1_variance_never_above_agent_nn(run):
    m = run.results.metrics
    assert m["checks"]["E1_lidgpr_var_le_agent_nn_every_run_and_t"]
    assert all(v == 1.0 for v in m["pareto"].values())
    # and the fusion does something: strictly smaller somewhere for the noisier robots
    assert max(m["pareto_strict"].values()) > 0.0


def test_e2_e3_orderings(run):
    m = run.results.metrics
    assert m["checks"]["E2_lidgpr_err_le_agent_nn_all_t"]
    assert m["checks"]["E3_central_le_cnn_le_agent_nn_final"]
    f = m["final_robot1"]["err"]
    assert f["central_full"] <= f["cnn"] <= f["agent_nn"]


def test_e4_gain_concentrated_near_other_robots(run):
    e4 = run.results.metrics["checks"]["E4_gain_near_other_robots_vs_elsewhere"]
    for weight in ("theory", "unit"):
        near, elsewhere = e4[weight]
        assert near > elsewhere


def test_e6_sigma_f2_recorded_and_eq34_above_paper_range(run):
    s = run.results.metrics["sigma_f2"]
    assert s["used_range"] == [3.0, 3.0]
    # (3.4) as printed forces sigma_f^2 >= 17 for n = 4 (spec 3.1): above the paper's 1.1-5.8
    assert s["eq3.4_range"][0] >= 17.0


def test_e7_timing_fit_and_thm333_part1(run):
    m, timing = run.results.metrics, run.results.timing
    assert np.isfinite(timing["timing_fit"]["slope_s_per_point_per_datum"])
    assert all(p > 0 for p in timing["predictions_per_second"]["by_t"].values())
    b = m["bounds"]["thm333_part1"]
    lo, up, var = (np.asarray(b[k]) for k in ("lower", "upper", "measured_agent_nn_variance"))
    assert np.all(lo <= var + 1e-6) and np.all(var <= up + 1e-6)


def test_the_timed_bruteforce_nn_is_the_streaming_nn_posterior(x64):
    """The O(t) scan timed against the paper's NN fit gives the variance of the streaming NN."""
    from experiments.ch3_lidgpr import run as ch3_run
    from safejax import lidgpr
    from safejax.lidgpr import agpr, scenarios

    ZS = scenarios.grid(6, dtype=jnp.float64)
    noise = jnp.array([0.05, 0.1, 0.15, 0.2])
    params = lidgpr.make_params(ZS, scenarios.subgrid_indices(6), 1.3, 0.9, noise)
    Z = jax.random.uniform(jax.random.PRNGKey(0), (4, 7, 2), jnp.float64, 1.0, 10.0)
    state = agpr.nn_init(4, ZS.shape[0], jnp.float64)
    for t in range(7):
        state = agpr.nn_update(state, ZS, Z[:, t], jnp.zeros(4))
    _, want = agpr.nn_predict(state, params, noise)
    np.testing.assert_allclose(ch3_run.bruteforce_nn_var(Z, params), want, rtol=1e-12)
    fits = ch3_run.linear_fit_ms([1, 2, 3], [0.001, 0.002, 0.003])  # seconds -> ms
    assert fits["slope"] == pytest.approx(1.0) and abs(fits["intercept"]) < 1e-9
