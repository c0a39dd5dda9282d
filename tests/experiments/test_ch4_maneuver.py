"""The Figs. 4.4-4.5 maneuver study, reduced (two methods, p = 4), through the runner: metric
keys, the rates recomputed from the saved outcomes, and Theorem 4.3.2's check."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.ch4_maneuver import EXPERIMENT
from experiments.ch4_maneuver import problem as exp
from experiments.framework.config import build_config
from safejax.dslap.config import Config as PlannerConfig
from safejax.envs import zermelo
from tests.experiments._run import reduced_run

SMALL = {
    "methods": ("known", "vanilla"),
    "r_w": (0.3,),
    "n_fields": 1,
    "n_configs": 2,
    "team_sizes": (1, 2),
    "planner.k_max": 5,
    "planner.p_init": 4,
    "planner.p_max": 4,
    "batch": 4,
}


run = reduced_run("ch4_maneuver", SMALL)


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
    with np.load(run.out / "arrays.npz") as f:
        it, partner = f["contact_iter"], f["contact_partner"]
    for m, method in enumerate(SMALL["methods"]):
        # every robot contact is listed once, as a pair of robots that stopped together
        robot = status[m] == zermelo.ROBOT
        assert np.array_equal(it[m] >= 0, robot)
        c = met["contacts"][method]
        assert c["pairs"] == len(c["listed"]) and 2 * c["pairs"] >= robot.sum() >= c["pairs"]
        for p in c["listed"]:
            t = SMALL["team_sizes"].index(p["n"])
            i, j = p["pair"][0] - 1, p["pair"][1] - 1
            assert partner[m, t, p["config"], p["field"], i] == j
            assert partner[m, t, p["config"], p["field"], j] == i
        # per-iteration counts add up to the robot-iterations flagged
        for key in ("empty_safe_grid", "ball_condition_failures"):
            d = met[key][method]
            assert len(d["per_iteration"]) == SMALL["planner.k_max"] + 1
            assert sum(d["per_iteration"]) == d["total"]
    assert np.all(status[:, 0, :, :, 1] == zermelo.ABSENT)  # the padding robot of n = 1
    for m, method in enumerate(SMALL["methods"]):
        for t, n in enumerate(SMALL["team_sizes"]):
            st = status[m, t, ..., :n]
            assert met["safe_arrival_rate"][method][str(n)] == pytest.approx(np.mean(st == 1))
        fr = met["collision_rate"][method]
        every = np.concatenate([status[m, t, ..., :n].ravel() for t, n in enumerate((1, 2))])
        total = met["safe_arrival_rate_pooled"][method] + sum(fr.values())
        assert total == pytest.approx(1.0) and fr["robot"] == pytest.approx(np.mean(every == 3))
        assert met["safe_arrival_ci"][method]["rate"] == pytest.approx(
            met["safe_arrival_rate_pooled"][method]
        )
    # the ordering Known > Vanilla recomputed from the saved outcomes: per scenario (size,
    # configuration, field) the safe arrivals of each method, the exact sign test by scipy
    arr = [
        np.concatenate(
            [np.sum(status[m, t, ..., :n] == 1, -1).ravel() for t, n in enumerate((1, 2))]
        )
        for m in range(2)
    ]
    p_known, p_vanilla, d = _sign_p(arr[0], arr[1])
    order = met["ordering_known_dslap_robust_vanilla"]
    assert order["order_checked"] == ["known", "vanilla"] and set(order["pairs"]) == {
        "known>vanilla"
    }
    pair = order["pairs"]["known>vanilla"]
    assert pair["discordant"] == d and d <= met["scenarios"]
    assert pair["p_value"] == pytest.approx(p_known) and pair["p_reversed"] == pytest.approx(
        p_vanilla
    )
    # 2 configurations x 1 field of 1 and of 2 robots: 6 robots
    assert pair["diff"] == pytest.approx((arr[0].sum() - arr[1].sum()) / 6)
    assert met["ordering_tests"]["known>vanilla"]["p_value"] == pytest.approx(p_known)
    want = "fails" if p_vanilla < 0.05 else "holds" if p_known < 0.05 else "not shown"
    assert order["verdict"] == want
    # 4 scenarios: the smallest one-sided p is 2^-4 = 0.0625, so no direction can be shown
    assert d <= 4 and want == "not shown"
    assert (run.out / "fig_4_5.png").exists() and (run.out / "fig_4_4.png").exists()


def _sign_p(a, b):
    """One-sided exact sign tests of paired counts (scipy): P(a beats b), P(b beats a) and the
    number of discordant pairs (ties dropped; no discordant pair: both p-values 1)."""
    from scipy.stats import binomtest

    wins, losses = int(np.sum(a > b)), int(np.sum(a < b))
    d = wins + losses
    if d == 0:
        return 1.0, 1.0, 0
    return (
        binomtest(wins, d, 0.5, alternative="greater").pvalue,
        binomtest(losses, d, 0.5, alternative="greater").pvalue,
        d,
    )


def _verdict(arrivals, order, ties=(("known", "dslap"),)):
    """The ordering's verdict from scipy's sign tests: "fails" when a pair is reversed at
    0.05 / pairs, "holds" when every strict pair is shown at 0.05, else "not shown"."""
    tests = {(a, b): _sign_p(arrivals[a], arrivals[b]) for a, b in zip(order, order[1:])}
    if any(t[1] < 0.05 / len(tests) for t in tests.values()):
        return "fails", tests
    if all(t[0] < 0.05 for pair, t in tests.items() if pair not in ties):
        return "holds", tests
    return "not shown", tests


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
    with pytest.raises(ValueError, match="^planner.baseline_m"):
        build_config(exp.Config, {"planner.baseline_m": "oracle"})
    with pytest.raises(ValueError, match="^planner.eps: expected a divisor of xi"):
        build_config(exp.Config, {"planner": {"xi": 3.0}})
    with pytest.raises(ValueError, match="^planner.method: not a config key"):
        build_config(exp.Config, {"planner.method": "known"})
    cfg = build_config(exp.Config, {"planner": {"xi": 2.0, "k_max": 800}})
    assert cfg.planner.xi == 2.0 and cfg.planner.k_max == 800 and cfg.planner.p_init == 5


def test_ordering_from_paired_sign_tests_over_shared_scenarios():
    """Hand-worked: on 10 scenarios of 2 robots, a beats b in 6 and ties in 4: the exact
    one-sided sign test gives p = 2^-6 = 0.0156; the CI is the ratio estimator's."""
    from experiments.ch4_maneuver import stats as st

    robots = np.full(10, 2)
    known = np.full(10, 2)
    dslap = np.array([2] * 6 + [1] * 4)
    robust = np.array([1] * 6 + [1] * 4)
    vanilla = np.array([0] * 6 + [1] * 4)
    arr = {"known": known, "dslap": dslap, "robust": robust, "vanilla": vanilla}
    out = st.ordering_tests(arr, robots, ["known", "dslap", "robust", "vanilla"])
    assert out["verdict"] == "holds"
    assert out["pairs"]["dslap>robust"]["p_value"] == pytest.approx(2.0**-6)
    assert out["pairs"]["dslap>robust"]["diff"] == pytest.approx((16 - 10) / 20)
    assert out["pairs"]["known>dslap"]["discordant"] == 4  # ">=" needs no significance
    flipped = {**arr, "robust": vanilla, "vanilla": robust}
    assert st.ordering_tests(flipped, robots, list(arr))["verdict"] == "fails"
    few = {m: a[:3] for m, a in arr.items()}
    assert st.ordering_tests(few, robots[:3], list(arr))["verdict"] == "not shown"
    # every pair's p-values against scipy's exact binomial test, and the verdict's rule
    for data, n, want in ((arr, 10, "holds"), (flipped, 10, "fails"), (few, 3, "not shown")):
        out = st.ordering_tests(data, robots[:n], list(arr))
        verdict, tests = _verdict(data, list(arr))
        assert out["verdict"] == verdict == want
        for (a, b), (p, p_rev, d) in tests.items():
            got = out["pairs"][f"{a}>{b}"]
            assert got["p_value"] == pytest.approx(p, rel=1e-12)
            assert got["p_reversed"] == pytest.approx(p_rev, rel=1e-12)
            assert got["discordant"] == d
            assert got["diff"] == pytest.approx((data[a].sum() - data[b].sum()) / (2 * n))
    # the flip is a reversal at 2^-6 = 0.0156 < 0.05 / 3; at 5 reversals (2^-5 = 0.031 >
    # 0.0167) it is not significant, and Robust > Vanilla is not shown either
    assert st.ordering_tests(flipped, robots, list(arr))["pairs"]["robust>vanilla"][
        "p_reversed"
    ] == pytest.approx(2.0**-6)
    five = {**arr, "vanilla": np.array([2] * 5 + [1] * 5)}
    out5 = st.ordering_tests(five, robots, list(arr))
    assert out5["pairs"]["robust>vanilla"]["p_reversed"] == pytest.approx(2.0**-5)
    assert out5["verdict"] == _verdict(five, list(arr))[0] == "not shown"
    # discordance both ways: 6 wins and 1 loss, P(Binom(7, 1/2) >= 6) = 8 / 128 > 0.05
    mixed_v = np.array([0] * 6 + [1] * 3 + [2])
    out7 = st.ordering_tests({**arr, "vanilla": mixed_v}, robots, list(arr))
    assert out7["pairs"]["robust>vanilla"]["p_value"] == pytest.approx(8 / 128)
    assert out7["pairs"]["robust>vanilla"]["discordant"] == 7
    assert out7["verdict"] == "not shown"
    ci = st.cluster_ci(dslap, robots)
    rate = 16 / 20
    se = np.sqrt(10 / 9 * np.sum((dslap - rate * 2) ** 2) / 20**2)
    assert ci["rate"] == pytest.approx(rate)
    assert ci["half_width"] == pytest.approx(1.959964 * se, rel=1e-5)
    # stratified (two fixed strata: the first 6 scenarios all arrive, the last 4 half): the
    # variance is within the strata only: 0 when every scenario of a stratum has its rate
    strata = np.array([0] * 6 + [1] * 4)
    ci_s = st.cluster_ci(dslap, robots, strata=strata)
    assert ci_s["rate"] == pytest.approx(rate) and ci_s["half_width"] == pytest.approx(0.0)
    assert ci_s["unstratified_half_width"] == pytest.approx(ci["half_width"])
    mixed = np.array([2, 1, 2, 0, 2, 2, 1, 1, 2, 0])
    ci_m = st.cluster_ci(mixed, robots, strata=strata)
    var = 0.0
    for h in (0, 1):
        a_h = mixed[strata == h]
        r_h = a_h.sum() / (2 * a_h.size)
        var += a_h.size / (a_h.size - 1) * np.sum((a_h - 2 * r_h) ** 2)
    assert ci_m["half_width"] == pytest.approx(1.959964 * np.sqrt(var) / 20, rel=1e-5)
    assert ci_m["strata"] == 2
    with pytest.raises(ValueError, match="strata"):
        st.cluster_ci(mixed, robots, strata=np.array([0] * 9 + [1]))
    with pytest.raises(ValueError, match="strata"):
        st.cluster_ci(mixed, robots, strata=strata[:5])


def _outputs(config, arrivals):
    """Hand-made simulate outputs of a study whose robots do nothing but arrive: ``arrivals``
    {method: (R, T, C, F) safe arrivals per scenario}; the first a robots of a scenario
    arrive, the other robots of the team hit the obstacle, the padding slots are absent."""
    R, T = len(config.r_w), len(config.team_sizes)
    C, F, n_max = config.n_configs, config.n_fields, max(config.team_sizes)
    K = config.planner.k_max + 1
    status = np.full((len(config.methods) * R, T, C, F, n_max), zermelo.ABSENT)
    for m, method in enumerate(config.methods):
        for r, t, c, f in np.ndindex(R, T, C, F):
            a, n = arrivals[method][r, t, c, f], config.team_sizes[t]
            assert 0 <= a <= n
            status[m * R + r, t, c, f, :n] = [zermelo.ARRIVED] * a + [zermelo.OBSTACLE] * (n - a)
    shape = status.shape
    return {
        "status": status,
        "time": np.where(status == zermelo.ARRIVED, 100.0, 50.0),
        "violations": np.zeros(shape[:4], int),
        "premise": np.zeros(shape[:4], int),
        "left_safe": np.zeros(shape, bool),
        "contact_iter": np.full(shape, -1),
        "contact_partner": np.full(shape, -1),
        "contact_ball_fail": np.zeros(shape, bool),
        "contact_empty": np.zeros(shape, bool),
        "empty_count": np.zeros(shape[:4] + (K,), int),
        "ball_fail_count": np.zeros(shape[:4] + (K,), int),
    }


def test_report_claims_the_ordering_the_outcomes_show():
    """report.metrics on hand-made outcomes of 24 scenarios (2 r_w x sizes 1, 2 x 3
    configurations x 2 fields, 36 robots), the methods listed out of the claimed order: the
    ordering Known >= dSLAP > Robust > Vanilla holds (dSLAP beats Robust in 8 scenarios,
    Robust beats Vanilla in 6: p = 2^-8, 2^-6), fails when Robust and Vanilla swap (a reversal
    at 2^-6 < 0.05 / 3), and is not shown with 3 Robust wins (p = 1/8); the p-values are
    scipy's exact binomial tests of the per-scenario counts read back from the statuses."""
    from experiments.ch4_maneuver import report

    config = exp.Config(
        methods=("vanilla", "dslap", "known", "robust"),
        r_w=(0.1, 0.2),
        n_fields=2,
        n_configs=3,
        team_sizes=(1, 2),
        planner=PlannerConfig(p_init=5, k_max=3),
    )
    size = np.array([1, 2])[None, :, None, None]
    known = np.broadcast_to(size, (2, 2, 3, 2)).copy()  # every robot arrives
    flat = np.arange(known.size).reshape(known.shape)  # the scenarios' positions
    dslap = known - np.isin(flat, [0, 13])  # Known >= dSLAP: 2 ties broken for Known
    robust = dslap - (np.isin(flat, [2, 3, 6, 8, 14, 16, 20, 22]) & (dslap > 0))
    vanilla = robust - (np.isin(flat, [4, 9, 10, 15, 21, 23]) & (robust > 0))
    few = robust - (np.isin(flat, [4, 9, 10]) & (robust > 0))
    cases = {
        "holds": {"known": known, "dslap": dslap, "robust": robust, "vanilla": vanilla},
        "fails": {"known": known, "dslap": dslap, "robust": vanilla, "vanilla": robust},
        "not shown": {"known": known, "dslap": dslap, "robust": robust, "vanilla": few},
    }
    order = ["known", "dslap", "robust", "vanilla"]
    robots_total = 2 * 3 * 2 * (1 + 2)
    for want, arrivals in cases.items():
        out = _outputs(config, arrivals)
        met = report.metrics(config, out)
        # per scenario, the order of report.per_scenario (r_w, team size, configuration, field)
        st = out["status"]
        per = {
            m: np.concatenate(
                [
                    np.sum(st[i * 2 + r, t, ..., :n] == zermelo.ARRIVED, -1).ravel()
                    for r in range(2)
                    for t, n in enumerate(config.team_sizes)
                ]
            )
            for i, m in enumerate(config.methods)
        }
        for m in order:
            assert per[m].sum() == arrivals[m].sum()
        verdict, tests = _verdict(per, order)
        got = met["ordering_known_dslap_robust_vanilla"]
        assert got["order_checked"] == order
        assert got["verdict"] == verdict == want
        assert list(met["ordering_tests"]) == ["known>dslap", "dslap>robust", "robust>vanilla"]
        for (a, b), (p, p_rev, d) in tests.items():
            pair = got["pairs"][f"{a}>{b}"]
            assert pair["p_value"] == pytest.approx(p, rel=1e-12)
            assert pair["p_reversed"] == pytest.approx(p_rev, rel=1e-12)
            assert pair["discordant"] == d
            diff = (arrivals[a].sum() - arrivals[b].sum()) / robots_total
            assert pair["diff"] == pytest.approx(diff)
            assert met["ordering_tests"][f"{a}>{b}"]["p_value"] == pytest.approx(p, rel=1e-12)
            rates = met["safe_arrival_rate_pooled"]
            assert rates[a] - rates[b] == pytest.approx(diff)
        if want == "holds":
            assert tests[("dslap", "robust")][0] == pytest.approx(2.0**-8)
            assert tests[("robust", "vanilla")][0] == pytest.approx(2.0**-6)
            assert tests[("known", "dslap")][2] == 2  # a ">=" pair: p = 1/4 needs no significance
        if want == "fails":
            assert tests[("robust", "vanilla")][1] == pytest.approx(2.0**-6)
        if want == "not shown":
            assert tests[("robust", "vanilla")][0] == pytest.approx(2.0**-3)


def _k0_plans(method, p, r_w=0.2, c=0, n=4):
    """Every robot's k = 0 plan (safe fractions, start inside the safe grid) for the first n
    robots of configuration c in the first field of r_w, at grid level p."""
    from safejax import dslap

    config = exp.Config(r_w=(r_w,), n_fields=1)
    params = zermelo.Params()
    cfg = config.planner._replace(method=method)
    truth = dslap.knowledge.Truth(jax.tree_util.tree_map(lambda a: a[0], exp.fields(config, 0)))
    belief = dslap.knowledge.belief(cfg, params, truth)
    lev = dslap.config.level(cfg, params, p, belief.kernel)
    rows = exp.SLOTS[exp.configuration(c)][:n]
    state = zermelo.reset(params, jnp.asarray(rows[:, :3]), jnp.asarray(rows[:, 3:]))
    gp0 = dslap.plan.sl_init(cfg, belief)
    gp = jax.tree_util.tree_map(
        lambda a: jnp.broadcast_to(jnp.asarray(a), (n,) + jnp.shape(a)), gp0
    )
    plan = jax.jit(dslap.loop.plan_team, static_argnums=(0, 1, 2))
    plans = plan(cfg, params, lev, gp, truth, belief, state, jnp.asarray(0))
    s = dslap.loop.scaled(params, state.x)
    near = jax.vmap(lambda safe, si: dslap.al.nearest_safe(lev.grid, safe, si))
    _, dist = near(plans.safe, s)
    frac = np.asarray(plans.safe).reshape(n, -1).mean(1)
    return frac, np.asarray(dist) <= cfg.offset * lev.grid.h * (1 + 1e-9)


@pytest.mark.parametrize("method", ["dslap", "vanilla"])
def test_k0_safe_grids_hold_every_start_at_p5_but_flood_at_p4(x64, method):
    """The study starts at p = 5 (choices C15): at p = 4 (h = 6.25 m, the boat moves 1 m per
    step) ICA floods the grid of every lower-priority robot of the 4-robot ring."""
    assert exp.Config().planner.p_init == 5
    frac, inside = _k0_plans(method, 5)
    assert np.all(frac > 0.3) and np.all(inside)
    if method == "dslap":
        frac4, inside4 = _k0_plans(method, 4)
        assert frac4[0] > 0.5 and np.all(frac4[1:] == 0) and not inside4[1:].any()


def test_a_short_last_batch_is_padded_and_dropped(x64):
    """4 scenarios in batches of 3 (the last one padded with absent teams) give the outcomes of
    one batch of 4 (Known does not learn, so the label noise cannot matter)."""
    out = {}
    for batch in (3, 4):
        config = build_config(exp.Config, dict(SMALL, batch=batch))
        out[batch] = [
            EXPERIMENT.simulate(config, jax.random.PRNGKey(0), EXPERIMENT.chunk(config, c), None)
            for c in range(2)
        ]
    for a, b in zip(out[3], out[4]):
        assert a["status"].shape == b["status"].shape == (2, 2, 1, 2)
        np.testing.assert_array_equal(a["status"], b["status"])
        np.testing.assert_allclose(a["time"], b["time"], atol=1e-9)
        np.testing.assert_array_equal(a["empty_count"], b["empty_count"])
    # some robots ended (they leave X within the 48-s horizon): a real comparison
    assert any((o["status"] == zermelo.EXIT).any() for o in out[4])
