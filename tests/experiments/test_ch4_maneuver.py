"""The Figs. 4.4-4.5 maneuver study, reduced (two methods, p = 4), through the runner: metric
keys, the rates recomputed from the saved outcomes, and Theorem 4.3.2's check."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments import ch4_maneuver as exp
from experiments.framework import runner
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
            assert len(d["per_iteration"]) == SMALL["k_max"] + 1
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
    assert set(met["ordering_tests"]) == {"known>vanilla"}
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
    with pytest.raises(ValueError, match="^baseline_m"):
        exp.Config(baseline_m="oracle")
    with pytest.raises(ValueError, match="^eps: expected a divisor of xi"):
        exp.Config(xi=3.0)
    assert exp.Config(xi=2.0, k_max=800).planner("robust").xi == 2.0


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


def _k0_plans(method, p, r_w=0.2, c=0, n=4):
    """Every robot's k = 0 plan (safe fractions, start inside the safe grid) for the first n
    robots of configuration c in the first field of r_w, at grid level p."""
    from safejax.planning import al, dslap, dslap_loop

    config = exp.Config(r_w=(r_w,), n_fields=1)
    params = zermelo.Params()
    cfg = config.planner(method)
    lev = dslap.level(cfg, params, p)
    field = jax.tree_util.tree_map(lambda a: a[0], exp.fields(config, 0))
    rows = exp.SLOTS[exp.configuration(c)][:n]
    state = zermelo.reset(params, jnp.asarray(rows[:, :3]), jnp.asarray(rows[:, 3:]))
    gp = jax.tree_util.tree_map(
        lambda a: jnp.broadcast_to(jnp.asarray(a), (n,) + jnp.shape(a)), dslap.sl_init(cfg)
    )
    plan = jax.jit(dslap_loop.plan_team, static_argnums=(0, 1, 2))
    plans = plan(cfg, params, lev, gp, field, state, jnp.asarray(0))
    s = dslap_loop.scaled(params, state.x)
    _, dist = jax.vmap(lambda safe, si: al.nearest_safe(lev.grid, safe, si))(plans.safe, s)
    frac = np.asarray(plans.safe).reshape(n, -1).mean(1)
    return frac, np.asarray(dist) <= cfg.offset * lev.grid.h * (1 + 1e-9)


@pytest.mark.parametrize("method", ["dslap", "vanilla"])
def test_k0_safe_grids_hold_every_start_at_p5_but_flood_at_p4(x64, method):
    """The study starts at p = 5 (choices C15): at p = 4 (h = 6.25 m, the boat moves 1 m per
    step) ICA floods the grid of every lower-priority robot of the 4-robot ring."""
    assert exp.Config().p_init == 5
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
        config = exp.Config(**dict(SMALL, batch=batch))
        out[batch] = [exp.simulate(config, jax.random.PRNGKey(0), c, None) for c in range(2)]
    for a, b in zip(out[3], out[4]):
        assert a["status"].shape == b["status"].shape == (2, 2, 1, 2)
        np.testing.assert_array_equal(a["status"], b["status"])
        np.testing.assert_allclose(a["time"], b["time"], atol=1e-9)
        np.testing.assert_array_equal(a["empty_count"], b["empty_count"])
    # some robots ended (they leave X within the 48-s horizon): a real comparison
    assert any((o["status"] == zermelo.EXIT).any() for o in out[4])
