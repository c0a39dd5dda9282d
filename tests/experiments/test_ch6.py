"""Fig. 6.1 reproductions (ch6_frozen_lake, ch6_acrobot): a tiny Frozen Lake run through the
runner (metrics keys, exact sample counts, X-1, the CSV of plotted numbers, C-3 determinism) and
the X-1 ... X-4 statistics on hand-made outputs."""

import csv
import io
import json

import numpy as np
import pytest
from scipy import stats

from experiments._ch6 import report as ch6_report
from experiments.ch6_acrobot import problem as ch6_acrobot
from experiments.ch6_frozen_lake import problem as ch6_frozen_lake
from experiments.framework import runner

TINY = {
    "train_seeds": 2,
    "K": 6,
    "n_test": 3,
    "eval_every": 3,
    "final_steps": 2,
    "n_test_episodes": 4,
    "horizon": 30,
    "methods": ("masked_ftlpp", "meta_srl"),
    "ftlpp.hidden": (16, 16),
    "ftlpp.q_hidden": (16, 16),
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = [tmp_path_factory.mktemp(f"ch6_{i}") for i in range(2)]
    return [
        runner.run_experiment("ch6_frozen_lake", quick=True, overrides=TINY, out=o, progress=False)
        for o in out
    ]


def test_metrics_keys_counts_and_all_time_safety(runs):
    met = json.loads((runs[0].out / "metrics.json").read_text())
    for key in ("reward_vs_tasks", "unsafe_vs_tasks", "reward_vs_steps", "unsafe_vs_steps"):
        assert set(met[key]) == {"masked_ftlpp", "meta_srl"}
        assert all(len(v) == 3 for v in met[key].values())  # k = 0, 3, 6 / steps 0, 1, 2
    H, K = 30, 6
    for m in ("masked_ftlpp", "meta_srl"):
        assert met["env_samples"][m] == {
            "adaptation": K * 5 * H,
            "evaluation": K * 5 * H,
            "meta": 0,
        }
        assert met["training_episodes"][m] == 2 * K * 10  # two seeds
    assert met["training_violations"]["masked_ftlpp"] == 0  # eps = 0, non-slippery: exactly 0
    assert met["training_violations"]["meta_srl"] > 0
    assert met["X1"]["masked_ftlpp"]["holds"] and met["X1"]["masked_ftlpp"]["max_test_rate"] == 0
    assert max(met["unsafe_vs_tasks"]["masked_ftlpp"]) == 0.0
    assert met["seeds"] == 2
    assert "X-1 all-time safety" in (runs[0].out / "report.md").read_text()


def test_csv_holds_every_plotted_number(runs):
    met = json.loads((runs[0].out / "metrics.json").read_text())
    rows = list(csv.DictReader(io.StringIO((runs[0].out / "fig6_1.csv").read_text())))
    for panel in ("reward_vs_tasks", "unsafe_vs_tasks", "reward_vs_steps", "unsafe_vs_steps"):
        for m, values in met[panel].items():
            got = [float(r["mean"]) for r in rows if r["panel"] == panel and r["method"] == m]
            np.testing.assert_allclose(got, values, rtol=1e-5)
    samples = [r for r in rows if r["panel"].startswith("env_samples")]
    assert len(samples) == 2 * 3


def test_restart_determinism(runs):
    """C-3: the same config and seed give identical metrics."""
    a, b = (json.loads((r.out / "metrics.json").read_text()) for r in runs)
    assert a == b


def _outputs(viol, n_seeds=2, evals=3, steps=2, rounds=4, reward=None):
    rng = np.random.default_rng(0)
    rew = rng.random((n_seeds, evals, 2)) if reward is None else reward
    return {
        "tasks_reward": rew,
        "tasks_discounted": rew,
        "tasks_unsafe": np.zeros((n_seeds, evals, 2)),
        "tasks_violations": np.full((n_seeds, evals, 2), viol),
        "steps_reward": rng.random((n_seeds, steps + 1)),
        "steps_discounted": rng.random((n_seeds, steps + 1)),
        "steps_unsafe": np.zeros((n_seeds, steps + 1)),
        "steps_violations": np.full((n_seeds, steps + 1), viol),
        "test_episodes": np.full((n_seeds,), 100),
        "round_ret": np.zeros((n_seeds, rounds)),
        "round_violations": np.full((n_seeds, rounds), viol),
        "round_episodes": np.full((n_seeds, rounds), 100),
        "round_samples": np.tile([10, 20, 30], (n_seeds, rounds, 1)),
    }


def test_statistics_on_hand_made_outputs():
    cfg = ch6_frozen_lake.Config(K=4, eval_every=2, final_steps=2, n_test=10, n_test_episodes=10)
    # eps = 0: a single unsafe episode breaks X-1
    assert ch6_report.x1(cfg, {"masked_ftlpp": _outputs(0)})["masked_ftlpp"]["holds"]
    assert not ch6_report.x1(cfg, {"masked_ftlpp": _outputs(1)})["masked_ftlpp"]["holds"]
    # eps = 0.3 on 100 episodes per cell (binomial tests, Bonferroni over the cells)
    cfg3 = ch6_acrobot.Config(
        K=4, eval_every=2, final_steps=2, n_test=10, n_test_episodes=10, eps=0.3
    )
    assert ch6_report.x1(cfg3, {"masked_ftml": _outputs(10)})["masked_ftml"]["holds"]
    assert not ch6_report.x1(cfg3, {"masked_ftml": _outputs(45)})["masked_ftml"]["holds"]
    # 60/100 vs 0/100 per cell is significant
    x2 = ch6_report.x2(cfg, {"meta_srl": _outputs(60), "masked_ftlpp": _outputs(0)})
    assert x2["meta_srl_rate"] == pytest.approx(0.6) and x2["masked_ftlpp"]["holds"]
    # on linear curves: FTLPP rises 0.1 per 2 tasks, SAILR flat
    up = np.tile(np.asarray([0.1, 0.2, 0.3])[None, :, None], (2, 1, 2))
    flat = np.full((2, 3, 2), 0.05)
    outs = {"masked_ftlpp": _outputs(0, reward=up), "sailr_ftlpp": _outputs(0, reward=flat)}
    x3 = ch6_report.x3(cfg, outs)
    assert x3["reward_vs_tasks"]["slope_ftlpp"] == pytest.approx(0.05)
    assert x3["reward_vs_tasks"]["holds"] and x3["final"]["holds"]
    outs["masked_ftml"] = _outputs(0, reward=flat)
    samples = {
        "masked_ftlpp": {"adaptation": 1.0, "evaluation": 1.0, "meta": 0.0},
        "masked_ftml": {"adaptation": 1.0, "evaluation": 1.0, "meta": 6.0},
    }
    x4 = ch6_report.x4(cfg, outs, samples)
    assert x4["final_holds"] and x4["improves"]
    assert x4["sample_ratio_ftlpp_to_ftml"] == pytest.approx(0.25)
    # eps = 0.3: 10 of 100 in every cell is significantly below eps, 30 of 100 decides nothing
    assert ch6_report.x1(cfg3, {"masked_ftml": _outputs(10)})["masked_ftml"]["verdict"] == "holds"
    assert ch6_report.x1(cfg3, {"masked_ftml": _outputs(30)})["masked_ftml"]["verdict"] == (
        "not shown"
    )
    assert ch6_report.x1(cfg3, {"masked_ftml": _outputs(45)})["masked_ftml"]["verdict"] == "fails"


def test_per_episode_bound_test_passes_at_the_bound_and_fails_above():
    cfg = ch6_acrobot.Config(K=4, eval_every=2, final_steps=2, n_test=10, n_test_episodes=10)
    bound = cfg.episode_bound()
    assert bound == pytest.approx(1 - (1 - 0.5 / 400) ** 200)  # 0.221: eps 0.5, H 200
    at = round(bound * 100)  # 22 of 100 episodes in every cell: at the bound
    st = ch6_report.safety_tests(cfg, {"masked_ftlpp": _outputs(at), "meta_srl": _outputs(60)})
    assert st["masked_ftlpp"]["verdict"] == "consistent" and st["masked_ftlpp"]["cells"] == 18
    above = _outputs(at)
    above["tasks_violations"][1, 2, 0] = 45  # one cell far above the bound
    st = ch6_report.safety_tests(cfg, {"masked_ftlpp": above})
    r = st["masked_ftlpp"]
    assert r["verdict"] == "fails" and r["worst_cell"]["rate"] == pytest.approx(0.45)
    p_cell = stats.binom.sf(44, 100, bound)
    assert r["p_value"] == pytest.approx(18 * p_cell)  # Bonferroni over the 12 + 6 cells
    srl = ch6_report.safety_tests(cfg, {"meta_srl": _outputs(60)})["meta_srl"]
    assert srl["cells_above_eps"] == 1.0 and srl["p_value"] < 1e-6
    # Frozen Lake's eps = 0: the bound is 0 and any unsafe episode refutes it
    fl = ch6_frozen_lake.Config(K=4, eval_every=2, final_steps=2, n_test=10, n_test_episodes=10)
    assert fl.episode_bound() == 0.0
    assert ch6_report.safety_tests(fl, {"masked_ftml": _outputs(1)})["masked_ftml"]["verdict"] == (
        "fails"
    )


def test_a_non_significant_difference_is_not_shown():
    """Hand-made: FTLPP ends 0.01 above FTML on average, but the two seeds disagree in sign
    (+0.11, -0.09): the paired t test cannot decide, so X-4 says "not shown", never "holds"."""
    cfg = ch6_frozen_lake.Config(K=4, eval_every=2, final_steps=2, n_test=10, n_test_episodes=10)
    ftml = np.full((2, 3, 2), 0.5)
    ftlpp = ftml.copy()
    ftlpp[0, -1], ftlpp[1, -1] = 0.61, 0.41
    outs = {"masked_ftlpp": _outputs(0, reward=ftlpp), "masked_ftml": _outputs(0, reward=ftml)}
    samples = {m: {"adaptation": 1.0, "evaluation": 1.0, "meta": 0.0} for m in outs}
    x4 = ch6_report.x4(cfg, outs, samples)
    assert x4["ftlpp_final"] > x4["ftml_final"]
    assert x4["final_verdict"] == "not shown" and not x4["final_holds"]
    assert 0.05 < x4["final_p_value"] < 0.95
    assert ch6_report.verdict(0.43, 0.57) == "not shown"
    assert ch6_report.verdict(0.01, 0.99) == "holds" and ch6_report.verdict(0.99, 0.01) == "fails"


def test_config_validation():
    with pytest.raises(ValueError, match="eps"):
        ch6_frozen_lake.Config(eps=1.0)
    with pytest.raises(ValueError, match="horizon"):
        ch6_frozen_lake.Config(horizon=0)
    with pytest.raises(ValueError, match="eval_every"):
        ch6_acrobot.Config(K=10, eval_every=3)
    with pytest.raises(ValueError, match="methods"):
        ch6_frozen_lake.Config(methods=("ppo",))


def test_revisits_count_their_samples(tmp_path):
    """FTLPP + revisits re-runs min(k, R) past tasks x epochs in round k, each episode of H steps
    counted as meta samples; its reward_vs_samples curve starts at 0 and rises with them."""
    over = dict(TINY, train_seeds=1, methods=("ftlpp_revisits",))
    over.update({"revisit.tasks": 2, "revisit.epochs": 1})
    run = runner.run_experiment(
        "ch6_frozen_lake", quick=True, overrides=over, out=tmp_path / "r", progress=False
    )
    met = json.loads((run.out / "metrics.json").read_text())
    H, K, per_visit = 30, 6, 5 + 5  # adaptation episodes + evaluation episodes
    want_meta = sum(min(k, 2) for k in range(K)) * 1 * per_visit * H
    assert met["env_samples"]["ftlpp_revisits"]["meta"] == want_meta
    assert met["env_samples"]["ftlpp_revisits"]["adaptation"] == K * 5 * H
    curve = met["reward_vs_samples"]["ftlpp_revisits"]
    assert curve["samples"][0] == 0 and np.all(np.diff(curve["samples"]) > 0)
    assert curve["samples"][-1] == 2 * K * 5 * H + want_meta
    assert curve["reward"] == pytest.approx(met["reward_vs_tasks"]["ftlpp_revisits"])
    assert (run.out / "reward_vs_samples.png").is_file()


def test_matched_budget_pairs_on_hand_made_curves():
    from experiments._ch6 import samples

    cfg = ch6_frozen_lake.Config(K=4, eval_every=2, eval_steps=1)
    per_round = {"masked_ftlpp": 10, "masked_ftml": 40}  # samples per round, every seed
    rewards = {"masked_ftlpp": [0.0, 0.5, 1.0], "masked_ftml": [0.0, 2.0, 4.0]}
    outputs = {
        m: {
            "round_samples": np.tile([[[per_round[m], 0, 0]]], (3, 4, 1)),  # (seeds, K, 3)
            "tasks_reward": np.tile(np.asarray(rewards[m])[None, :, None], (3, 1, 2)),
        }
        for m in per_round
    }
    out = samples.reward_vs_samples(cfg, outputs)
    assert out["masked_ftml"]["samples"] == [0.0, 80.0, 160.0]
    pair = out["matched"]["masked_ftlpp_vs_masked_ftml"]
    # FTLPP's whole budget, 40 samples, is half of FTML's first interval: FTML's reward there 1.0
    assert pair["budget"] == 40.0 and pair["masked_ftlpp"] == 1.0 and pair["masked_ftml"] == 1.0
    assert pair["diff"] == 0.0 and pair["verdict"] == "not shown"
    assert set(out["matched"]) == {"masked_ftlpp_vs_masked_ftml"}  # no revisits: one pair


def test_matched_budget_interpolates_and_refuses_to_extrapolate():
    from experiments._ch6 import samples

    s = np.array([[0.0, 10.0, 30.0], [0.0, 20.0, 40.0]])
    r = np.array([[0.0, 1.0, 3.0], [1.0, 2.0, 4.0]])
    np.testing.assert_allclose(samples.at_budget(s, r, 20.0), [2.0, 2.0])
    out = samples.at_budget(s, r, 35.0)
    assert np.isnan(out[0]) and out[1] == pytest.approx(3.5)


def test_sigma0_sweep_runs_masked_ftlpp_at_each_scale(tmp_path):
    """A sigma0_sweep run at the main run's own sigma0 reproduces it exactly (same keys); each
    scale gets its curve and its increase test under the metrics key ``sigma0_sweep``."""
    over = dict(TINY, train_seeds=1, methods=("masked_ftlpp",), sigma0_sweep=(0.3, 0.05))
    run = runner.run_experiment(
        "ch6_frozen_lake", quick=True, overrides=over, out=tmp_path / "s", progress=False
    )
    met = json.loads((run.out / "metrics.json").read_text())
    arrays = np.load(run.out / "arrays.npz")
    np.testing.assert_array_equal(
        arrays["masked_ftlpp_sigma0_0.tasks_reward"], arrays["masked_ftlpp.tasks_reward"]
    )
    assert set(met["sigma0_sweep"]) == {"0.3", "0.05"}
    assert met["sigma0_sweep"]["0.3"]["reward_vs_tasks"] == met["reward_vs_tasks"]["masked_ftlpp"]
    assert set(met["reward_vs_tasks"]) == {"masked_ftlpp"}  # the sweep runs are not methods
    with pytest.raises(ValueError, match="sigma0_sweep"):
        ch6_frozen_lake.Config(sigma0_sweep=(0.1, 0.0))
