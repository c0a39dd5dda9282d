"""The Sec. 3.5 reproduction, reduced: the spec's experiment-level checks E1-E4, E6, E7."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from tests.experiments._run import reduced_run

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


run = reduced_run("ch3_lidgpr", SMALL)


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
    """E2 with a tolerance far below the effect: the report's check allows ``+ 1e-3``, about the
    whole gain. Measured here (robot 1, MC mean over 6 runs): gain ``agent NN - LiDGPR NN`` 0 at
    t = 1, then 2.1e-5 at t = 2 rising to 1.15e-3 (0.49 %) at t = T = 25 (0.2324 vs 0.2312)."""
    m = run.results.metrics
    assert m["checks"]["E2_lidgpr_err_le_agent_nn_all_t"]
    lid = np.asarray(m["mse"]["robot1"]["lidgpr_nn"])
    agent = np.asarray(m["mse"]["robot1"]["agent_nn"])
    gain = agent - lid
    # t = 1: X(1) = R(1), so sigma_hat^2 = the agent's own variance and nothing qualifies
    assert abs(gain[0]) <= 1e-7
    assert np.all(gain >= -1e-6)  # every t, float32 sums; 1/1000 of the final gain
    assert gain[-1] > 5e-4 and gain[-1] / agent[-1] > 2.5e-3  # measured 1.15e-3, 0.49 %
    assert gain[-1] > gain[len(gain) // 2]  # the gain grows as the data accumulate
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
    """The fits of the measured times reproduce them (two sizes: each fit is the line through
    both points). Their direction is not asserted: at t = 2, 3 with one repetition the times
    are noise (NN slopes of -3.9 and -6.9 ms per datum, full +19 ms, in two runs), and the
    direction is checked on known timings in test_e7_timing_fits_recover_a_known_growth."""
    m, timing = run.results.metrics, run.results.timing
    meas = timing["timing"]
    t_nn, t_full = np.asarray(meas["t_points"]), np.asarray(meas["t_points_full"])
    assert t_nn.tolist() == list(SMALL["timing_points"])
    assert t_full.tolist() == list(SMALL["timing_full_points"])
    step_nn, step_full = np.asarray(meas["step_seconds_nn"]), np.asarray(meas["step_seconds_full"])
    assert np.all(step_nn > 0) and np.all(step_full > 0)
    fits = timing["timing_fits"]
    nn = fits["lidgpr_nn_ms"]
    np.testing.assert_allclose(nn["slope"] * t_nn + nn["intercept"], step_nn * 1e3, rtol=1e-6)
    cubic = fits["lidgpr_full_ms_cubic"]
    assert len(cubic) == 2  # two sizes: degree min(3, 2 - 1)
    np.testing.assert_allclose(np.polyval(cubic, t_full), step_full * 1e3, rtol=1e-6)
    per_point = step_nn / 4 / SMALL["grid_per_side"] ** 2
    tf = timing["timing_fit"]
    np.testing.assert_allclose(
        tf["slope_s_per_point_per_datum"] * t_nn + tf["intercept_s_per_point"], per_point, rtol=1e-6
    )
    pps = timing["predictions_per_second"]["by_t"]
    np.testing.assert_allclose([pps[str(int(t))] for t in t_nn], 1.0 / per_point, rtol=1e-9)
    b = m["bounds"]["thm333_part1"]
    lo, up, var = (np.asarray(b[k]) for k in ("lower", "upper", "measured_agent_nn_variance"))
    assert np.all(lo <= var + 1e-6) and np.all(var <= up + 1e-6)


def test_the_timed_bruteforce_nn_is_the_streaming_nn_posterior(x64):
    """The O(t) scan timed against the paper's NN fit gives the variance of the streaming NN."""
    from experiments.ch3_lidgpr import run as ch3_run
    from safejax import gp, lidgpr
    from safejax.lidgpr import agpr, scenarios

    ZS = scenarios.grid(6, dtype=jnp.float64)
    noise = jnp.array([0.05, 0.1, 0.15, 0.2])
    params = lidgpr.make_params(ZS, scenarios.subgrid_indices(6), gp.kernels.RBF(1.3, 0.9), noise)
    Z = jax.random.uniform(jax.random.PRNGKey(0), (4, 7, 2), jnp.float64, 1.0, 10.0)
    state = agpr.nn_init(4, ZS.shape[0], jnp.float64)
    for t in range(7):
        state = agpr.nn_update(state, ZS, Z[:, t], jnp.zeros(4))
    _, want = agpr.nn_predict(state, params, noise)
    np.testing.assert_allclose(ch3_run.bruteforce_nn_var(Z, params), want, rtol=1e-12)
    fits = ch3_run.linear_fit_ms([1, 2, 3], [0.001, 0.002, 0.003])  # seconds -> ms
    assert fits["slope"] == pytest.approx(1.0) and abs(fits["intercept"]) < 1e-9


def test_e7_timing_fits_recover_a_known_growth(monkeypatch):
    """The timing fits of ``measure`` on hand-made step times: the paper's own growth laws
    (LiDGPR (NN) 33.2 t + 200 ms, LiDGPR (full) 0.256 t^3 - 0.1 t^2 - 0.512 t + 27.6 ms) and a
    brute-force NN line 0.05 t + 3 ms are recovered exactly, and the fitted curves increase over
    the measured range (the direction the paper claims)."""
    from experiments.ch3_lidgpr import problem
    from experiments.ch3_lidgpr import run as ch3_run

    nn_ms, full_ms = (33.2, 200.0), (0.256, -0.1, -0.512, 27.6)
    calls = []

    def fake_step_time(config, cfg, t_points, key):
        calls.append((cfg.local, tuple(t_points)))
        law = full_ms if cfg.local == "full" else nn_ms
        return np.polyval(law, np.asarray(t_points, float)) * 1e-3  # seconds

    def fake_bruteforce_time(config, t_points, key):
        calls.append(("bruteforce", tuple(t_points)))
        return np.polyval((0.05, 3.0), np.asarray(t_points, float)) * 1e-3

    monkeypatch.setattr(ch3_run, "_step_time", fake_step_time)
    monkeypatch.setattr(ch3_run, "_bruteforce_time", fake_bruteforce_time)
    config = problem.Config(
        grid_per_side=10, timing_points=(100, 250, 500, 1000), timing_full_points=(25, 50, 100, 200)
    )
    out = ch3_run.measure(config)
    assert calls == [
        ("nn", config.timing_points),
        ("full", config.timing_full_points),
        ("bruteforce", config.timing_points),
    ]
    fits = out["timing_fits"]
    np.testing.assert_allclose([fits["lidgpr_nn_ms"][k] for k in ("slope", "intercept")], nn_ms)
    np.testing.assert_allclose(
        [fits["bruteforce_nn_ms"][k] for k in ("slope", "intercept")], (0.05, 3.0)
    )
    cubic = np.asarray(fits["lidgpr_full_ms_cubic"])
    np.testing.assert_allclose(cubic, full_ms, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(out["full_cubic_fit_ms"], cubic)
    # per test point and agent (s): the NN law divided by n |Z*| = 4 * 100
    tf = out["timing_fit"]
    np.testing.assert_allclose(tf["slope_s_per_point_per_datum"], 33.2e-3 / 400, rtol=1e-9)
    np.testing.assert_allclose(tf["intercept_s_per_point"], 200e-3 / 400, rtol=1e-9)
    # the direction: growth coefficients positive, fitted curves increasing on the range
    assert cubic[0] > 0 and fits["lidgpr_nn_ms"]["slope"] > 0
    t = np.linspace(min(config.timing_full_points), max(config.timing_full_points), 200)
    assert np.all(np.polyval(np.polyder(cubic), t) > 0)
    # a decreasing timing gives a negative slope: the sign is read from the data
    monkeypatch.setattr(
        ch3_run, "_step_time", lambda c, cfg, tp, k: 1.0 - 1e-4 * np.asarray(tp, float)
    )
    assert ch3_run.measure(config)["timing_fits"]["lidgpr_nn_ms"]["slope"] == pytest.approx(-0.1)
