"""The Figs. 4.4-4.5 maneuver study, reduced (two methods, p = 4), through the runner: metric
keys, the rates recomputed from the saved outcomes, and Theorem 4.3.2's check."""

import json

import numpy as np
import pytest

from experiments import ch4_maneuver as exp
from experiments import runner
from safejax.envs import zermelo

SMALL = {
    "methods": ("known", "vanilla"),
    "r_w": (0.3,),
    "n_fields": 1,
    "n_configs": 2,
    "team_sizes": (1, 2),
    "k_max": 5,
    "p_init": 4,
    "p_max": 4,
    "batch": 4,
}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ch4_maneuver")
    return runner.run_experiment(
        "ch4_maneuver", quick=True, overrides=SMALL, out=out, progress=False
    )


def test_metrics_match_the_saved_outcomes(run):
    met = json.loads((run.out / "metrics.json").read_text())
    for key in ("safe_arrival_rate", "collision_rate", "mean_arrival_time", "scenarios"):
        assert key in met
    assert met["scenarios"] == 1 * 1 * 2 * 2
    assert met["theorem_4_3_2_violations"] == 0
    assert met["theorem_4_3_2_premise_iterations"]["known"] > 0
    with np.load(run.out / "arrays.npz") as f:
        status = f["status"]  # (method, size, config, field, n_max)
    assert status.shape == (2, 2, 2, 1, 2)
    assert met["ball_condition"]["known"]["collisions_never_left"] == 0
    assert np.all(status[:, 0, :, :, 1] == zermelo.ABSENT)  # the padding robot of n = 1
    for m, method in enumerate(SMALL["methods"]):
        for t, n in enumerate(SMALL["team_sizes"]):
            st = status[m, t, ..., :n]
            assert met["safe_arrival_rate"][method][str(n)] == pytest.approx(np.mean(st == 1))
        fr = met["collision_rate"][method]
        every = np.concatenate([status[m, t, ..., :n].ravel() for t, n in enumerate((1, 2))])
        total = met["safe_arrival_rate_pooled"][method] + sum(fr.values())
        assert total == pytest.approx(1.0) and fr["robot"] == pytest.approx(np.mean(every == 3))
    assert (run.out / "fig_4_5.png").exists() and (run.out / "fig_4_4.png").exists()


def test_configurations_and_fields_are_reproducible():
    assert list(exp.configuration(0)) == list(range(8))
    p3 = exp.configuration(3)
    assert sorted(p3) == list(range(8)) and list(p3) != list(range(8))
    cfg = exp.Config(r_w=(0.2, 0.4), n_fields=3)
    a, b = exp.fields(cfg, 1), exp.fields(cfg, 1)
    np.testing.assert_array_equal(np.asarray(a.phases), np.asarray(b.phases))
    assert float(a.offset[0]) == pytest.approx(0.2)  # r_w v = 0.4 * 0.5
    assert not np.array_equal(np.asarray(a.phases[0]), np.asarray(exp.fields(cfg, 0).phases[0]))


def test_bad_config():
    with pytest.raises(ValueError, match="^methods"):
        exp.Config(methods=("magic",))
    with pytest.raises(ValueError, match="^r_w"):
        exp.Config(r_w=(0.0,))
    with pytest.raises(ValueError, match="^team_sizes"):
        exp.Config(team_sizes=(9,))


def test_ordering_verdict_from_fisher_tests():
    """Hand-worked: 10/10 vs 5/10 and 5/10 vs 0/10 have one-sided Fisher p = C(10,5) / C(20,5)
    = 252 / 15504 = 0.0163 < 0.05; two robots per method decide nothing."""
    from experiments.ch4_maneuver_report import _ordering

    order = ["known", "dslap", "robust", "vanilla"]
    clear = {"known": (10, 10), "dslap": (10, 10), "robust": (5, 10), "vanilla": (0, 10)}
    out = _ordering(clear, order)
    assert out["verdict"] == "holds" and out["holds"]
    assert out["p_claimed"]["robust>vanilla"] == pytest.approx(252 / 15504, rel=1e-9)
    assert out["p_claimed"]["dslap>robust"] == pytest.approx(252 / 15504, rel=1e-9)
    flipped = {**clear, "robust": (0, 10), "vanilla": (10, 10)}
    assert _ordering(flipped, order)["verdict"] == "fails"
    few = {"known": (2, 2), "dslap": (2, 2), "robust": (1, 2), "vanilla": (0, 2)}
    assert _ordering(few, order)["verdict"] == "not shown"
