"""The Table A.1 runtime reproduction (seed 2), reduced: one scenario, a small roadmap, through
the runner; checks of the baseline's refinement levels, the planners and the report numbers."""

import json

import numpy as np
import pytest

from experiments import seed2_runtime as rt
from experiments.framework import runner
from safejax.planning import scenarios

SMALL = {
    "scenarios": ("fig2e",),
    "n_runs": 2,
    "warmup": 0,
    "n_vertices": 20,
    "k_nn": 3,
    "n_samples": 300,
    "num_candidates": 32,
    "max_level": 4,
    "pool_size": 800,
}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("seed2_runtime")
    return runner.run_experiment(
        "seed2_runtime", quick=True, overrides=SMALL, out=out, progress=False
    )


@pytest.fixture(scope="module")
def arrays(run):
    with np.load(run.out / "arrays.npz") as f:
        return dict(f)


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
    for bad in ({"scenarios": ("nope",)}, {"k_nn": 200}, {"eps": 1.0}, {"n_runs": 0}):
        with pytest.raises(ValueError, match=f"^{next(iter(bad))}"):
            rt.Config(**bad)
