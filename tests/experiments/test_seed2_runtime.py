"""The Table A.1 runtime reproduction (seed 2), reduced: one scenario, a small roadmap, through
the runner; checks of the baseline's refinement levels, the planners and the report numbers."""

import json

import numpy as np
import pytest

from experiments.framework.config import build_config
from experiments.seed2_runtime import problem as rt
from safejax.planning import scenarios
from tests.experiments._run import reduced_run, saved_arrays

SMALL = {
    "scenarios": ("fig2e",),
    "n_runs": 2,
    "warmup": 0,
    "n_vertices": 20,
    "k_nn": 3,
    "options.n_samples": 300,
    "options.num_candidates": 32,
    "options.max_level": 4,
    "pool_size": 800,
}


run = reduced_run("seed2_runtime", SMALL)
arrays = saved_arrays()


def test_metric_keys_and_report(run, arrays):
    metrics = json.loads((run.out / "metrics.json").read_text())
    for key in ("creation_s", "planning_s"):
        for method in ("adaptive", "equidistant"):
            ms = metrics[key][method]["fig2e"]
            want = arrays[key][0, :, rt.METHODS.index(method)]
            assert ms["mean"] == pytest.approx(float(np.mean(want)))
            assert ms["std"] == pytest.approx(float(np.std(want, ddof=1)))
            assert np.all(want > 0)
    assert set(metrics["points_per_edge"]) == {"adaptive", "equidistant"}
    report = (run.out / "report.md").read_text()
    assert "| fig2e adaptive creation (s) | 7.7 ± 0.2 |" in report
    assert (run.out / "times.png").exists() and (run.out / "paths.png").exists()


def test_equidistant_baseline_refines_further_than_adaptive(arrays):
    ppe = arrays["points_per_edge"][0]  # (runs, methods)
    # the baseline stops only when the covariance is indefinite: at least 3 points per edge,
    # and more than Algorithm 1 needs on this mostly obstacle-free scenario
    assert np.all(ppe[:, 1] >= 3) and np.all(ppe[:, 0] < ppe[:, 1])
    assert np.all(ppe[:, 0] >= 2)


def test_planned_paths_start_and_end_near_the_scenario_ends(run, arrays):
    sc = {s.name: s for s in scenarios.fig2_scenarios()}["fig2e"]
    for m in range(2):
        path = arrays["plan_path"][0, m]
        path = path[~np.isnan(path[:, 0])]
        assert len(path) >= 2
        # the waypoint planner starts at the vertex nearest the start (within a roadmap spacing)
        assert np.linalg.norm(path[0] - sc.start) < 0.3
        assert np.linalg.norm(path[-1] - sc.goal) < 0.3
    p = arrays["plan_p"][0]
    assert np.all((p > 0.7) & (p <= 1.0))


def test_bad_config_values():
    bads = ({"scenarios": ("nope",)}, {"k_nn": 200}, {"options.eps": 1.0}, {"n_runs": 0})
    for bad in bads + ({"min_radius": -0.1}, {"options.method": "tube"}):
        with pytest.raises(ValueError, match=f"^{next(iter(bad))}"):
            build_config(rt.Config, bad)


def test_planned_in_collision_counts_and_bounds(run):
    from experiments.seed2_runtime.report import planned_in_collision

    metrics = json.loads((run.out / "metrics.json").read_text())
    for method in rt.METHODS:
        got = metrics["planned_in_collision"][method]
        assert got["plans"] <= 2 and got["count"] == metrics["plan"][method]["collisions"]
    # one collision refutes "no planned path in collision"; none in 40 bounds the rate by
    # 1 - 0.05^(1/40) = 0.072 (one-sided Clopper-Pearson, the "rule of three" 3/40 = 0.075)
    none = planned_in_collision(np.zeros((4, 10), bool))
    assert none["verdict"] == "consistent" and none["upper_95"] == pytest.approx(0.0722, abs=1e-4)
    one = planned_in_collision(np.eye(4, 10, dtype=bool)[:1])
    assert one == {"count": 1, "plans": 10, "upper_95": None, "verdict": "fails"}
    # runs without a path count neither way
    found = np.arange(10) >= 4
    assert planned_in_collision(np.eye(1, 10, 5, dtype=bool)[0], found)["plans"] == 6
    assert planned_in_collision(np.eye(1, 10, 2, dtype=bool)[0], found)["count"] == 0


def test_scenarios_raise_small_discs_to_min_radius():
    sc = rt.scenario(rt.Config(), "fig2d")
    assert np.asarray(sc.obstacles.radii).min() >= 0.08  # the analogue's discs: 0.05, 0.07
    plain = rt.scenario(rt.Config(min_radius=0.0), "fig2d")
    np.testing.assert_allclose(np.asarray(plain.obstacles.radii), [0.05, 0.07])


def test_effort_counts_by_hand(run):
    from experiments.seed2_runtime.run import effort

    # Algorithm 1: one set of N samples, N m normals; the baseline ending at m = 2^L + 1 points
    # estimated levels 0..L: N (L + 1) samples, N sum_l (2^l + 1) = N (2^(L+1) + L) normals
    assert effort("adaptive", [2, 4], 100) == (100.0, 300.0)
    assert effort("equidistant", [2], 100) == (100.0, 200.0)  # level 0 only: 2 points
    assert effort("equidistant", [9], 100) == (400.0, 100.0 * (2 + 3 + 5 + 9))
    metrics = json.loads((run.out / "metrics.json").read_text())
    eff = metrics["effort"]
    assert eff["adaptive"]["samples_per_edge"] == 300  # SMALL's n_samples
    assert eff["equidistant"]["normals_per_edge"] > eff["adaptive"]["normals_per_edge"]


def test_compilation_inside_the_runs_is_measured_and_removed(run, arrays):
    c = arrays["compile_in_run_s"][0]  # (runs, methods, creation / planning)
    assert c.shape == (2, 2, 2) and np.all(c >= 0)
    assert np.all(c[..., 0] <= arrays["creation_s"][0]) and np.all(
        c[..., 1] <= arrays["planning_s"][0]
    )
    metrics = json.loads((run.out / "metrics.json").read_text())
    t = arrays["creation_s"][0] - c[..., 0]
    want = float(np.mean(t[:, 1]) / np.mean(t[:, 0]))
    got = metrics["equidistant_over_adaptive_warm"]["creation_s"]["fig2e"]
    assert got == pytest.approx(want)


def _outputs(creation, planning, compiled):
    """Hand-made outputs of 2 scenarios x 2 runs x 2 methods (adaptive, equidistant) with the
    given times and in-run compilation (chunks, runs, methods, creation / planning)."""
    shape = (2, 2, 2)
    return {
        "creation_s": np.asarray(creation, float),
        "planning_s": np.asarray(planning, float),
        "compile_in_run_s": np.asarray(compiled, float),
        "compile_s": np.ones((2, 2)),
        "points_per_edge": np.stack([np.full((2, 2), 2.0), np.full((2, 2), 9.0)], -1),
        "samples_per_edge": np.stack([np.full((2, 2), 100.0), np.full((2, 2), 400.0)], -1),
        "normals_per_edge": np.stack([np.full((2, 2), 200.0), np.full((2, 2), 1900.0)], -1),
        "plan_p": np.full(shape, 0.9),
        "plan_collides": np.zeros(shape, bool),
        "edges_evaluated": np.full(shape, 50.0),
        "candidates": np.full(shape, 4.0),
        "edges_kept": np.full(shape, 40.0),
        "plan_path": np.tile(np.linspace(0.1, 0.9, 64)[:, None], (2, 2, 1, 2)),
    }


def test_ratios_on_hand_made_times():
    """Table A.1's claim is equidistant / adaptive > 1 (paper: creation 13/7.7 ... 16/7.3,
    planning 66/51 ... 85/48): the report's ratio is mean(equidistant) / mean(adaptive) per
    scenario over the runs, raw and with the in-run compilation removed. Worked by hand:

    fig2b creation: adaptive (3, 1), equidistant (2.5, 2.5), compiling (2.5, 0.5) / (0.5, 0.5):
      raw 2.5 / 2 = 1.25; warm (0.5, 0.5) vs (2, 2): 4.
    fig2e creation: adaptive (1, 1), equidistant (2, 4), no compilation: 3 / 1 = 3 both.
    fig2b planning: adaptive (2, 2), equidistant (1, 1): 0.5 (the baseline faster: < 1).
    fig2e planning: adaptive (1, 3), equidistant (4, 4), compiling (0, 2) / (1, 1): raw 4 / 2 = 2;
      warm (1, 1) vs (3, 3): 3.
    Compilation shares: creation 4 / 17, planning 4 / 18."""
    from experiments.seed2_runtime.report import metrics, summarize

    creation = [[[3.0, 2.5], [1.0, 2.5]], [[1.0, 2.0], [1.0, 4.0]]]
    planning = [[[2.0, 1.0], [2.0, 1.0]], [[1.0, 4.0], [3.0, 4.0]]]
    compiled = np.zeros((2, 2, 2, 2))
    compiled[0, :, :, 0] = [[2.5, 0.5], [0.5, 0.5]]
    compiled[1, :, :, 1] = [[0.0, 1.0], [2.0, 1.0]]
    cfg = rt.Config(scenarios=("fig2b", "fig2e"), n_runs=2)
    outputs = _outputs(creation, planning, compiled)
    m = metrics(cfg, outputs)
    raw, warm = m["equidistant_over_adaptive"], m["equidistant_over_adaptive_warm"]
    assert raw["creation_s"] == pytest.approx({"fig2b": 1.25, "fig2e": 3.0}, rel=1e-12)
    assert warm["creation_s"] == pytest.approx({"fig2b": 4.0, "fig2e": 3.0}, rel=1e-12)
    assert raw["planning_s"] == pytest.approx({"fig2b": 0.5, "fig2e": 2.0}, rel=1e-12)
    assert warm["planning_s"] == pytest.approx({"fig2b": 0.5, "fig2e": 3.0}, rel=1e-12)
    share = m["compile_share_of_timed_runs"]
    assert share == pytest.approx({"creation_s": 4 / 17, "planning_s": 4 / 18}, rel=1e-12)
    # the direction: the baseline slower (> 1) wherever its times are larger, < 1 where smaller
    assert all(r > 1 for r in warm["creation_s"].values()) and raw["planning_s"]["fig2b"] < 1
    # the report prints the ranges over scenarios next to the paper's
    text = summarize(cfg, outputs, {}).report
    assert "| equidistant / adaptive, creation | 1.69-1.79 | 1.25-3.00 |  |" in text
    assert (
        "| equidistant / adaptive, creation, compilation in the runs removed | 1.69-1.79 | "
        "3.00-4.00 | compilation was 24 % of the timed creation runs |"
    ) in text
    assert "| equidistant / adaptive, planning | 1.29-1.46 | 0.50-2.00 |  |" in text


def test_measured_ratios_and_the_robust_direction(run, arrays):
    """The quick run's times are mostly compilation (``compile_share_of_timed_runs`` ~ 0.95 of
    the timed runs: every run builds a roadmap of new shapes) and its warm remainders are tenths
    of a second on a shared CPU, so no time direction is decidable from 2 runs. What is robust
    is the work behind the paper's ratio: per run and edge, the baseline draws more samples and
    more normals than Algorithm 1 (``effort``). The ratios reported are those of the arrays."""
    metrics = json.loads((run.out / "metrics.json").read_text())
    compiled = arrays["compile_in_run_s"][0]
    for i, key in enumerate(("creation_s", "planning_s")):
        t = arrays[key][0]
        want = float(np.mean(t[:, 1]) / np.mean(t[:, 0]))
        assert metrics["equidistant_over_adaptive"][key]["fig2e"] == pytest.approx(want)
        w = t - compiled[..., i]
        want = float(np.mean(w[:, 1]) / np.mean(w[:, 0]))
        assert metrics["equidistant_over_adaptive_warm"][key]["fig2e"] == pytest.approx(want)
        share = float(np.sum(compiled[..., i]) / np.sum(t))
        assert metrics["compile_share_of_timed_runs"][key] == pytest.approx(share)
    for key in ("samples_per_edge", "normals_per_edge"):
        per_run = arrays[key][0]  # (runs, methods)
        assert np.all(per_run[:, 1] > per_run[:, 0]), key
