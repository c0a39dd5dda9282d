"""Tables 5.2-5.3, reduced to 3 learners and 4 iterations with a stop threshold so large that
every learner stops at its first measurement: then Local = Init exactly, a learner's Final is
the initial policy of whichever learner it adopted (Algorithm 10, lines 20-23, at k_fs + 2; the
initial policies all drive straight, so their test metrics are equal), and the |V| = 1 run ends
where learner 1 started."""

import json
import math

import numpy as np
import pytest
from scipy import stats

from experiments.ch5_fedgen import metrics as ch5_fedgen_metrics
from experiments.ch5_fedgen import problem as ch5_fedgen
from experiments.framework.config import build_config
from tests.experiments._run import reduced_run

SMALL = {
    "network": "thesis",  # its initial policies drive exactly straight
    "n_learners": 3,
    "team_sizes": (1, 3),
    "train_seeds": 1,
    "fedgen.K": 4,
    "fedgen.n_env": 2,
    "n_pairs": 2,
    "q": 1e6,
    "q_schedule": (),
    "fedgen.bias_scale": 0.02,
    "fedgen.bias_schedule": (),
    "y_envs": 40,
    "test_envs": 120,
    "curve_envs": 60,
    "eval_chunk": 60,
    "eval_every": 2,
    "q_sweep": (1e6, 1e-9),  # every learner stops at its first measurement / none ever stops
    "q_sweep_K": 3,
}


run = reduced_run("ch5_fedgen", SMALL)


def test_tables_follow_the_state_machine(run):
    met = json.loads((run.out / "metrics.json").read_text())
    t52 = met["table_5_2"]
    assert set(t52) == {"1", "2", "3"}
    inits = [t52[i]["init"] for i in "123"]
    for i in "123":
        assert set(t52[i]) == {"init", "local", "final"}
        assert {"dist_cost", "arrival_cost", "safe_rate"} <= set(t52[i]["final"])
        assert t52[i]["local"] == t52[i]["init"]  # stopped at once: theta_kfs = theta_0
        assert t52[i]["final"] == inits[0]  # a theta_0: its own or the one it adopted
        assert met["adoptions"][i] in ([], [2])  # the earliest adoption is k_fs + 2, then stopped
    assert met["first_stop"] == {"1": 1, "2": 1, "3": 1}
    t53 = met["table_5_3"]
    assert set(t53) == {"1", "3"} and t53["1"]["runs"] == 1
    assert t53["1"]["arrival_cost"] == [t52["1"]["init"]["arrival_cost"], 0.0]  # isolated
    finals = [t52[i]["final"]["arrival_cost"] for i in "123"]
    assert t53["3"]["arrival_cost"][0] == pytest.approx(np.mean(finals))
    assert t53["3"]["arrival_cost"][1] == pytest.approx(np.std(finals))


def test_bounds_are_counted_against_the_y_sample(run):
    met = json.loads((run.out / "metrics.json").read_text())
    with np.load(run.out / "arrays.npz") as f:
        y, curve = f["y"], f["curve"]
    ks = ch5_fedgen.checkpoints(build_config(ch5_fedgen.Config, SMALL))
    gamma = ch5_fedgen.Config().fedgen.gamma
    b = math.sqrt(math.log(2 / gamma) / (2 * SMALL["y_envs"]))  # Thm 5.3.1, N = 40 rollouts
    assert met["bound_b"] == pytest.approx(b, rel=1e-12)
    yk = y[ks]
    assert met["bound_violations_T1"] == int(np.sum(curve[..., 0] > yk + b))
    assert met["bound_violations_T2"] == int(np.sum(curve[..., 1] < (1 - gamma) * (1 - yk - b)))
    assert met["bound_checks"] == yk.size == len(ks) * 3
    for name in ("fig5_3.png", "fig5_4.png", "fig5_5.png", "report.md"):
        assert (run.out / name).stat().st_size > 0


def test_bound_violations_are_as_rare_as_the_confidence_allows(run):
    """(T1) ``eta <= y + b_gamma`` fails with probability <= gamma per learner and iteration
    (Hoeffding on the N = 40 rollouts behind y). The report counts it against the test curve,
    itself a mean of M = ``curve_envs`` = 60 rollouts on other courses; Hoeffding on the
    difference of the two independent means (N + M terms in [0, 1]) bounds each check's
    violation probability by ``exp(-2 b^2 / (1/N + 1/M))`` (0.042 here). Under that rate the
    count is at most Binomial(checks, rate): a one-sided binomial test at level 0.01 must not
    reject (with 9 checks it does from 3 violations on; here a b below 0.093 = b / 2.8 would
    give 3, learner 1 at each checkpoint). The checks share the test courses and, after a stop,
    the y sample, so they are not independent; the run is seeded, and the test pins that its
    count is no larger than the per-check rate allows for independent checks.

    (T2) follows from (T1) by Markov's inequality on J >= 1 <=> not safe, which holds per
    course: 1{safe} >= 1 - J for J in [0, 1]. So on the same test courses the safe rate is at
    least 1 - E[J], and every (T2) violation is a (T1) violation."""
    met = json.loads((run.out / "metrics.json").read_text())
    with np.load(run.out / "arrays.npz") as f:
        y, curve = f["y"], f["curve"]
    cfg = build_config(ch5_fedgen.Config, SMALL)
    yk = y[ch5_fedgen.checkpoints(cfg)]
    b, gamma = met["bound_b"], cfg.fedgen.gamma
    n, m = SMALL["y_envs"], SMALL["curve_envs"]
    rate = math.exp(-2 * b**2 / (1 / n + 1 / m))
    assert gamma < rate < 0.05
    n_checks, v1 = met["bound_checks"], met["bound_violations_T1"]
    assert stats.binomtest(v1, n_checks, rate, alternative="greater").pvalue >= 0.01
    # the two-sided form (5.7) holds at every check too: max |test E[J] - y| / b = 0.36
    assert np.max(np.abs(curve[..., 0] - yk)) < b
    j, safe = curve[..., 0], curve[..., 1]
    assert np.all(safe >= 1 - j - 1e-6)  # the mean of 1{safe} >= 1 - J over the courses
    t1 = j > yk + b
    t2 = safe < (1 - gamma) * (1 - yk - b)
    assert not np.any(t2 & ~t1) and met["bound_violations_T2"] <= v1


def test_config_refuses_bad_values():
    with pytest.raises(ValueError, match="^fedgen.gamma: expected a value in"):
        build_config(ch5_fedgen.Config, {"fedgen": {"gamma": 1.0}})
    with pytest.raises(ValueError, match="team_sizes"):
        ch5_fedgen.Config(team_sizes=(9,))
    with pytest.raises(ValueError, match="eval_chunk"):
        ch5_fedgen.Config(test_envs=1000, eval_chunk=300)


def test_q_sweep_convergence_and_trend_keys(run):
    met = json.loads((run.out / "metrics.json").read_text())
    always, never = met["q_sweep"]
    assert always["q"] == 1e6 and always["first_stop"] == [0, 0, 0] and always["stopped"] == 3
    assert never["stopped"] == 0 and never["first_stop"] == [None] * 3
    assert never["adoptions"] == 0  # a learner that never stops never adopts (line 20)
    # stopped at its first measurement, a learner's theta changes only by an adoption (k = 2)
    lasts = [v["theta_last_change"] for v in met["convergence"]["learners"].values()]
    assert all(k in (0, 2) for k in lasts)
    assert sum(k == 2 for k in lasts) == sum(bool(v) for v in met["adoptions"].values())
    assert met["table_5_3_trend"]["verdict"] == "not shown"  # 2 runs: no slope with a CI
    assert met["final_spread"]["ours"] == pytest.approx(met["consensus_spread"])
    assert met["n_theta"] == 1361


def test_stalled_rule_picks_the_papers_stuck_learners():
    P = ch5_fedgen_metrics.PAPER_52
    table = np.full((8, 3, 6), np.nan)
    for p, pol in enumerate(ch5_fedgen_metrics.POLICIES):
        table[:, p, 1] = P["arrival_cost"][pol]
        table[:, p, 2] = P["safe_rate"][pol]
    assert np.flatnonzero(ch5_fedgen_metrics.stalled(table)).tolist() == [3, 4, 6, 7]
    # a learner that never stopped has not stalled, however little it learned
    k_fs = np.asarray([3, 5, 2, -1, 8, 4, 1, 6])
    assert np.flatnonzero(ch5_fedgen_metrics.stalled(table, k_fs)).tolist() == [4, 6, 7]
    adopt = np.zeros((5, 8), bool)
    adopt[2, [3, 7]] = True  # learners 4 and 8 adopt; 8 has the lower Local safe rate
    assert ch5_fedgen.fig5_5_learner(adopt, table) == 7
    assert ch5_fedgen.fig5_5_learner(np.zeros((5, 8), bool), table) == 0


def test_trend_is_a_one_sided_t_test_on_the_slope():
    rng = np.random.default_rng(0)
    v = np.repeat([1, 2, 4, 6, 8], 3)
    down = 0.8 - 0.05 * v + 0.01 * rng.standard_normal(v.size)
    tr = ch5_fedgen_metrics.trend(v, down)
    fit = stats.linregress(v, down)
    assert tr["slope"] == pytest.approx(fit.slope)
    assert tr["p_value"] == pytest.approx(fit.pvalue / 2)  # one-sided, slope < 0
    assert tr["verdict"] == "holds" and tr["ci"][1] < 0
    flat = 0.4 + 0.01 * rng.standard_normal(v.size)
    assert ch5_fedgen_metrics.trend(v, flat)["verdict"] == "not shown"
    assert ch5_fedgen_metrics.trend(v, 0.4 + 0.05 * v)["verdict"] == "fails"
    assert ch5_fedgen_metrics.paper_trend() < -0.04  # Table 5.3: 0.857 -> 0.372 over 1..8
