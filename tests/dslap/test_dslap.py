"""dSLAP's planner for the boats: the spec's checks C1-C3, C5, C14, C15, C22 and bad input."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax.dslap import config, grid, knowledge, loop, plan
from safejax.envs import wind, zermelo

PARAMS = zermelo.Params()
GOAL = jnp.array([80.0, 20.0])
PRIOR = knowledge.PRIOR


def _belief(cfg, field):
    """The thesis's belief of ``cfg.method`` in the world of ``field`` (one scenario)."""
    return knowledge.belief(cfg, PARAMS, knowledge.Truth(field))


@pytest.fixture(scope="module")
def field():
    with jax.enable_x64(True):
        return wind.sample(jax.random.PRNGKey(1), 0.2)


def _plan(cfg, p, field, centres=None, mask=None, gp=None, k=1):
    lev = config.level(cfg, PARAMS, p, PRIOR)
    if centres is None:
        centres, mask = jnp.zeros((1, 2)), jnp.zeros((1,), bool)
    m_q = knowledge.rate_bound(PARAMS, field)
    belief = _belief(cfg, field)._replace(m_q=m_q)
    b1 = jnp.full((len(centres),), config.beta_1(cfg, PARAMS, lev.grid.h, m_q))
    gp = plan.sl_init(cfg, belief) if gp is None else gp
    truth = knowledge.Truth(field)
    args = (cfg, PARAMS, lev, gp, truth, belief, GOAL, k, jnp.asarray(centres), b1)
    return lev, plan.plan(*args, jnp.asarray(mask)), m_q


def _boxes(cfg, lev, field, gp=None):
    g = lev.grid
    belief = _belief(cfg, field)
    gp = plan.sl_init(cfg, belief) if gp is None else gp
    mu, _, sbar = plan.disturbance(cfg, PARAMS, g, gp, belief.wind)
    fr = plan.discrete_oca(cfg, PARAMS, lev, mu, sbar, knowledge.rate_bound(PARAMS, field))
    return np.asarray(fr.lo), np.asarray(fr.hi), np.asarray(fr.seed)


def _hits(lev, unsafe, lo, hi):
    """Independent box test: the summed-area table (grid.box_count), exit counts as unsafe."""
    pad = tuple(max(p, 1) for p in lev.pad)
    table = grid.summed_area(jnp.asarray(unsafe), pad, True)
    return (
        np.asarray(grid.box_count(table, pad, lev.grid.shape, jnp.asarray(lo), jnp.asarray(hi))) > 0
    )


def test_p_schedule_and_grid_sizes_c22():
    cfg = config.Config()
    assert [config.p_schedule(cfg, k) for k in range(5)] == [4, 4, 5, 5, 5]
    sizes = [math.prod(config.level(cfg, PARAMS, p, PRIOR).grid.shape) for p in (4, 5)]
    assert sizes == [17 * 17 * 32, 33 * 33 * 64] == [9248, 69696]


def test_invariance_clearance_and_maximality_on_the_full_grid_c1_c3(x64, field):
    cfg = config.Config(method="known")
    centres = np.array([[0.5, 0.8], [0.2, 0.2]])  # one active higher-priority robot, one retired
    lev, pl, m_q = _plan(cfg, 5, field, centres, [True, False])
    lo, hi, seed = _boxes(cfg, lev, field)
    safe, ok = np.asarray(pl.safe), np.asarray(pl.ok)
    assert 0.3 < safe.mean() < 0.95
    hit = _hits(lev, ~safe, lo, hi)
    # C1: every safe cell keeps a control and every kept control's box stays in X_safe
    assert ok.any(-1)[safe].all() and not np.any(ok & hit) and not ok[~safe].any()
    # C2: clearance from the obstacle (m eps + h) and from the active robot's broadcast box
    q = np.asarray(grid.points(lev.grid))[..., :2]
    lo_o, hi_o = (np.asarray(c) / 100 for c in PARAMS.obstacle)
    gap = np.max(np.maximum(np.abs(q - (lo_o + hi_o) / 2) - (hi_o - lo_o) / 2, 0), axis=-1)
    assert gap[safe].min() > (float(m_q) * cfg.eps / 100 + lev.grid.h)
    beta = float(config.beta_1(cfg, PARAMS, lev.grid.h, m_q))
    d = np.max(np.abs(q - centres[0]), axis=-1)
    assert d[safe].min() > beta and (d[~safe] <= beta).any()
    # the retired robot seeds nothing: cells near it stay safe where the obstacle-only plan is
    d2 = np.max(np.abs(q - centres[1]), axis=-1)
    assert safe[d2 <= beta].any()
    # C3: every unsafe cell that is not a seed has no control whose box avoids the unsafe set
    ica = d <= beta
    assert hit[~safe & ~seed & ~ica].all()


def test_adding_seeds_never_enlarges_the_safe_set_c5(x64, field):
    cfg = config.Config(method="known")
    _, alone, _ = _plan(cfg, 4, field)
    _, first, _ = _plan(cfg, 4, field, [[0.3, 0.7]], [False])  # robot 1: no higher priority
    _, one, _ = _plan(cfg, 4, field, [[0.3, 0.7]], [True])
    _, two, _ = _plan(cfg, 4, field, [[0.3, 0.7], [0.7, 0.3]], [True, True])
    a, f, b, c = (np.asarray(p.safe) for p in (alone, first, one, two))
    np.testing.assert_array_equal(a, f)  # robot 1's ICA is a no-op
    assert np.all(b <= a) and np.all(c <= b) and c.sum() < b.sum() < a.sum()
    assert np.all(np.asarray(two.ok) <= np.asarray(one.ok))


def test_robust_equals_dslap_before_any_data_c15(x64, field):
    # Robust's r_w_hat v = 0.05 equals the prior's gamma sigma_f: the same planner output
    _, rob, _ = _plan(config.Config(method="robust"), 4, field, [[0.3, 0.7]], [True])
    _, prior, _ = _plan(config.Config(method="dslap"), 4, field, [[0.3, 0.7]], [True])
    for name in ("safe", "ok", "policy"):
        np.testing.assert_array_equal(
            np.asarray(getattr(rob, name)), np.asarray(getattr(prior, name))
        )
    assert float(prior.sigma_bar) == pytest.approx(0.05, rel=1e-9)


def test_baselines_bound_the_rate_by_their_own_model(x64, field):
    # Algorithm 5's m: the supremum of each method's model (Vanilla: no wind; Robust: the
    # assumed r_w_hat v); dSLAP and Known bound the true dynamics (choice C6)
    v = PARAMS.speed
    true = v + float(field.offset) + 5 * float(field.scale)
    m = {
        meth: float(knowledge.rate_bound(PARAMS, field, config.Config(method=meth)))
        for meth in config.METHODS
    }
    assert m == pytest.approx({"dslap": true, "known": true, "vanilla": v, "robust": 1.1 * v})
    legacy = config.Config(method="vanilla", baseline_m="true_wind")
    assert float(knowledge.rate_bound(PARAMS, field, legacy)) == pytest.approx(true)
    assert float(knowledge.rate_bound(PARAMS, field)) == pytest.approx(true)
    with pytest.raises(ValueError, match="baseline_m"):
        config.check_config(config.Config(baseline_m="oracle"), PARAMS)


def test_each_method_s_belief_and_the_truth_stay_apart(x64, field):
    """The thesis's belief (Sec. 4.5.2): the prior and the sensors' noise variance for all, m by
    each method's own model, and the true wind for Known alone."""
    truth = knowledge.Truth(field)
    for meth in config.METHODS:
        cfg = config.Config(method=meth, noise_std=0.02)
        b = knowledge.belief(cfg, PARAMS, truth)
        assert b.kernel is PRIOR and b.noise_var == pytest.approx(4e-4, rel=1e-12)
        assert float(b.m_q) == float(knowledge.rate_bound(PARAMS, field, cfg))
        assert (b.wind is field) == (meth == "known")
    # Known plans with the wind it is given: a wrong one moves its mu, the event reads the truth
    cfg = config.Config(method="known")
    lev = config.level(cfg, PARAMS, 4, PRIOR)
    wrong = field._replace(offset=field.offset + 0.05)
    mu = plan.disturbance(cfg, PARAMS, lev.grid, None, wrong)[0]
    mu_true = plan.disturbance(cfg, PARAMS, lev.grid, None, field)[0]
    np.testing.assert_allclose(np.asarray(mu - mu_true), 0.05, atol=1e-12)
    zero = jnp.zeros_like(mu)
    assert bool(plan.confidence_event(cfg, PARAMS, lev.grid, mu_true, zero, field))
    assert not bool(plan.confidence_event(cfg, PARAMS, lev.grid, mu, zero, field))


def test_learning_shrinks_sigma_and_keeps_the_safe_set_growing(x64, field):
    cfg = config.Config(method="dslap")
    gp = plan.sl_init(cfg, _belief(cfg, field))
    rng = np.random.default_rng(0)
    sig_bars = []
    for _ in range(3):
        q = rng.uniform(0.1, 0.9, (20, 2))
        y = np.asarray(wind.speed(field, q * 100)) + 0.01 * rng.normal(size=20)
        gp = plan.sl_update(cfg, gp, jnp.asarray(q), jnp.asarray(y), jnp.ones(20, bool))
        sig_bars.append(
            float(
                plan.disturbance(cfg, PARAMS, config.level(cfg, PARAMS, 4, PRIOR).grid, gp, None)[2]
            )
        )
    assert sig_bars[0] < 0.05 and sig_bars[2] <= sig_bars[1] <= sig_bars[0]  # Lemma 4.4.13
    lev = config.level(cfg, PARAMS, 4, PRIOR)
    mu, sig, _ = plan.disturbance(cfg, PARAMS, lev.grid, gp, None)
    nu = wind.speed(field, np.asarray(grid.points(lev.grid))[:, :, 0, :2] * 100)
    assert float(jnp.max(jnp.abs(mu - nu))) < 0.03  # the mean wind (0.1 m/s) is learned


def test_thesis_euler_boxes_leave_no_safe_cell_for_the_boat(x64, field):
    # R >= 3h while the boat moves eps v = 1 m < h per step: no non-empty invariant set exists
    _, euler, _ = _plan(config.Config(method="known", fr_mode="euler"), 4, field)
    _, flow, _ = _plan(config.Config(method="known"), 4, field)
    assert not np.asarray(euler.safe).any() and np.asarray(flow.safe).mean() > 0.5


def _layout(n):
    P = math.pi / 2
    rows = [(20, 80, P, 80, 20), (80, 50, -P, 20, 50), (50, 15, P, 50, 85)]
    a = np.asarray(rows[:n], float)
    return a[None, :, :3], a[None, :, 3:]


def test_closed_loop_known_obeys_theorem_4_3_2_c14(x64, field):
    cfg = config.Config(method="known", p_init=4, p_max=4, k_max=10)
    starts, goals = _layout(2)
    truth = knowledge.Truth(jax.tree_util.tree_map(lambda a: a[None], field))
    belief = knowledge.belief(cfg, PARAMS, truth)
    res = loop.run(cfg, PARAMS, starts, goals, truth, belief, jax.random.PRNGKey(0))
    assert res.violations.sum() == 0
    assert res.premise.sum() >= 5  # the premise held, so the check was exercised
    assert res.event.all()  # Known: mu = nu and sigma = 0, the event (4.8) always holds
    # robots move: the first robot's segment starts change over the run
    assert np.abs(np.diff(res.path[0, :, 0, 0], axis=0)).max() > 0.5


def test_policy_delay_executes_the_previous_plan(x64, field):
    """With the thesis's delay pi_0 covers [0, 2 xi): the loop's first two iterations equal
    executing the k = 0 plan twice by hand; without the delay the second uses pi_1."""
    starts, goals = _layout(1)
    truths = knowledge.Truth(jax.tree_util.tree_map(lambda a: a[None], field))
    key = jax.random.PRNGKey(0)
    paths = {}
    for delay in (0, 1):
        cfg = config.Config(method="known", p_init=4, p_max=4, k_max=1, policy_delay=delay)
        beliefs = knowledge.belief(cfg, PARAMS, truths)
        paths[delay] = loop.run(cfg, PARAMS, starts, goals, truths, beliefs, key).path[0]
    cfg = config.Config(method="known", p_init=4, p_max=4, k_max=1)
    lev = config.level(cfg, PARAMS, 4, PRIOR)
    state = zermelo.reset(PARAMS, starts[0], goals[0])
    truth, belief = knowledge.Truth(field), _belief(cfg, field)
    gp = jax.tree_util.tree_map(lambda a: jnp.asarray(a)[None], plan.sl_init(cfg, belief))
    # one compiled planner for k = 0 and k = 1 (k traced)
    plan_team = jax.jit(loop.plan_team, static_argnums=(0, 1, 2))
    pi0 = plan_team(cfg, PARAMS, lev, gp, truth, belief, state, 0)
    s1, _, log0 = loop.execute(cfg, PARAMS, lev, pi0, state, truth, key)
    _, _, log1 = loop.execute(cfg, PARAMS, lev, pi0, s1, truth, key)
    np.testing.assert_allclose(paths[1][0], np.asarray(log0["path"]), atol=1e-12)
    np.testing.assert_allclose(paths[1][1], np.asarray(log1["path"]), atol=1e-12)
    pi1 = plan_team(cfg, PARAMS, lev, gp, truth, belief, s1, 1)
    _, _, log1b = loop.execute(cfg, PARAMS, lev, pi1, s1, truth, key)
    np.testing.assert_allclose(paths[0][1], np.asarray(log1b["path"]), atol=1e-12)


def test_bad_input_names_the_argument(x64, field):
    cfg = config.Config()
    truth = knowledge.Truth(jax.tree_util.tree_map(lambda a: a[None], field))
    belief = knowledge.belief(cfg, PARAMS, truth)
    key = jax.random.PRNGKey(0)
    goals = np.array([[[80.0, 20.0]]])
    inside = np.array([[[50.0, 50.0, 0.0]]])  # inside the obstacle
    with pytest.raises(ValueError, match="^starts"):
        loop.run(cfg, PARAMS, inside, goals, truth, belief, key)
    with pytest.raises(ValueError, match="^goals"):
        loop.run(cfg, PARAMS, np.array([[[20.0, 20.0, 0.0]]]), goals + 50, truth, belief, key)
    three = knowledge.Truth(jax.tree_util.tree_map(lambda a: jnp.stack([a] * 3), field))
    starts2 = np.array([[[20.0, 20.0, 0.0]], [[25.0, 20.0, 0.0]]])
    goals2 = np.concatenate([goals] * 2)
    with pytest.raises(ValueError, match="^truth.field: expected a batch of S = 2"):
        loop.run(cfg, PARAMS, starts2, goals2, three, knowledge.belief(cfg, PARAMS, three), key)
    # the belief: its shapes, a stationary prior, a bound within Config.m_q, Known's wind only
    start = np.array([[[20.0, 20.0, 0.0]]])
    known = config.Config(method="known")
    for bad, name in (
        (belief._replace(m_q=belief.m_q[0]), "belief.m_q"),
        (belief._replace(m_q=belief.m_q + 1.0), "belief.m_q"),
        (belief._replace(kernel=PRIOR + PRIOR), "belief.kernel"),
        (belief._replace(noise_var=0.0), "belief.noise_var"),
        (belief._replace(wind=truth.field), "belief.wind"),
        (truth, "belief"),
    ):
        with pytest.raises(ValueError, match=f"^{name}"):
            loop.run(cfg, PARAMS, start, goals, truth, bad, key)
    with pytest.raises(ValueError, match="^belief.wind"):  # Known without the wind it is given
        loop.run(known, PARAMS, start, goals, truth, belief, key)
    with pytest.raises(ValueError, match="^truth"):
        loop.run(cfg, PARAMS, start, goals, truth.field, belief, key)
    for bad, name in (
        (dict(controls=(0.0, 0.5 * math.pi)), "controls"),
        (dict(controls=(0.1, 0.1)), "controls"),
        (dict(p_max=9), "p_init, p_max"),
        (dict(p_init=5, p_max=4), "p_init, p_max"),
        (dict(eps=3.0), "eps"),
        (dict(method="magic"), "method"),
    ):
        with pytest.raises(ValueError, match=f"^{name}"):
            config.check_config(config.Config(**bad), PARAMS)
    with pytest.raises(ValueError, match="^r_w"):
        wind.sample(key, 0.0)
    with pytest.raises(ValueError, match="^noise_std"):
        config.check_config(config.Config(noise_std=0.0), PARAMS)
    with pytest.raises(ValueError, match="^kernel"):  # dSLAP's boxes need a stationary prior
        config.level(cfg, PARAMS, 4, PRIOR * 2.0)


_SHARD_SCRIPT = """
import json, jax, numpy as np
from safejax import distributed
from safejax.envs import wind, zermelo
from safejax.dslap import config, knowledge, loop
with jax.enable_x64(True):
    cfg = config.Config(method="dslap", p_init=4, p_max=4, k_max=2)
    starts, goals = zermelo.swap_layout()
    S = 2
    st, gl = np.stack([starts[:2], starts[2:4]]), np.stack([goals[:2], goals[2:4]])
    keys = jax.random.split(jax.random.PRNGKey(2), S)
    truth = knowledge.Truth(jax.vmap(lambda k: wind.sample(k, 0.4))(keys))
    belief = knowledge.belief(cfg, zermelo.Params(), truth)
    args = (cfg, zermelo.Params(), st, gl, truth, belief, jax.random.PRNGKey(0))
    a = loop.run(*args)
    b = loop.run(*args, mesh=distributed.mesh(("scenarios",)))
    print(json.dumps({"devices": jax.device_count(),
                      "path": float(np.abs(a.path - b.path).max()),
                      "moved": float(np.abs(np.diff(a.path, axis=1)).max()),
                      "status": bool((a.status == b.status).all())}))
"""


def test_scenarios_sharded_over_devices_equal_one_device():
    import json
    import os
    import subprocess
    import sys

    flags = os.environ.get("XLA_FLAGS", "")  # keeps the suite's flags (conftest)
    env = dict(os.environ, XLA_FLAGS=f"{flags} --xla_force_host_platform_device_count=2")
    env["JAX_PLATFORMS"] = "cpu"
    proc = subprocess.run(
        [sys.executable, "-c", _SHARD_SCRIPT], env=env, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    assert res["devices"] == 2 and res["status"]
    assert res["path"] <= 1e-12 and res["moved"] > 0.5


def test_recursive_and_exact_sl_agree_on_basis_data_c10(x64, field):
    # data on the basis points: Huber's recursion is the exact posterior (B_X = 0), batch by batch
    rng = np.random.default_rng(3)
    rec_cfg = config.Config()
    ex_cfg = config.Config(sl="exact", sl_capacity=40)
    rec, ex = (
        plan.sl_init(rec_cfg, _belief(rec_cfg, field)),
        plan.sl_init(ex_cfg, _belief(ex_cfg, field)),
    )
    basis = np.asarray(rec.basis)
    g = config.level(rec_cfg, PARAMS, 4, PRIOR).grid
    sig_prev = None
    for _ in range(2):
        Z = basis[rng.choice(len(basis), 20, replace=False)]
        y = np.asarray(wind.speed(field, Z * 100)) + 0.01 * rng.normal(size=20)
        m = jnp.asarray(rng.random(20) < 0.9)
        rec = plan.sl_update(rec_cfg, rec, jnp.asarray(Z), jnp.asarray(y), m)
        ex = plan.sl_update(ex_cfg, ex, jnp.asarray(Z), jnp.asarray(y), m)
        a = plan.disturbance(rec_cfg, PARAMS, g, rec, None)
        b = plan.disturbance(ex_cfg, PARAMS, g, ex, None)
        np.testing.assert_allclose(np.asarray(a[0]), np.asarray(b[0]), atol=1e-8)
        np.testing.assert_allclose(np.asarray(a[1]), np.asarray(b[1]), atol=1e-8)
        assert np.all(np.asarray(a[1]) <= 0.05 + 1e-12)  # sigma <= sigma_f (C10)
        if sig_prev is not None:  # Lemma 4.4.13: sigma never grows with more data
            assert np.all(np.asarray(a[1]) <= sig_prev + 1e-12)
        sig_prev = np.asarray(a[1])
    # a capacity of one batch keeps only the last one
    small = config.Config(sl="exact", sl_capacity=20)
    st = plan.sl_init(small, _belief(small, field))
    st = plan.sl_update(small, st, jnp.zeros((20, 2)), jnp.full(20, 5.0), jnp.ones(20, bool))
    st = plan.sl_update(small, st, jnp.asarray(Z), jnp.asarray(y), m)
    np.testing.assert_array_equal(np.asarray(st.y), y)


def test_theorem_bounds_reproduce_the_spec_numbers_c12():
    from safejax.dslap import bounds

    common = dict(cells=69696, controls=5, k_tilde=200, h=1 / 32, eps=2.0, xi=8.0)
    b = bounds.theorem_bounds(n_robots=8, gamma=1.0, m_q=1.05 / 100, sigma_f=0.05 / 100, **common)
    assert b.one_iteration == pytest.approx(1 - 8 * 69696 * 5 * math.exp(-0.5))  # ~ -1.69e6
    assert b.one_iteration < -1.6e6 and b.all_time < b.one_iteration  # vacuous at gamma = 1
    assert b.gamma_needed == pytest.approx(6.80, abs=0.01)
    one = bounds.theorem_bounds(n_robots=1, gamma=6.5, m_q=1.05 / 100, sigma_f=0.05 / 100, **common)
    assert one.gamma_needed == pytest.approx(6.49, abs=0.01) and one.all_time >= 0.95
    # 4 gamma sigma_bar eps <= h holds; xi <= h / m fails (2.98 s < 8 s): Thm 4.3.3 does not apply
    assert b.sigma_condition and not b.xi_condition


def test_multigrid_nesting_c9():
    for p in (2, 3, 4):
        a = np.asarray(grid.points(grid.make_grid(p)))
        b = np.asarray(grid.points(grid.make_grid(p + 1)))
        np.testing.assert_array_equal(a, b[::2, ::2, ::2])  # idx_{p+1} = 2 idx_p


def _flow_end(x0, u, field, eps, dt=0.005):
    """RK4 flows of constant controls: x0 (b, 3), u (b,) -> (b, 3)."""
    params = PARAMS._replace(dt=dt)
    steps = int(round(eps / dt))

    @jax.jit
    def flow(x, uu):
        return jax.lax.fori_loop(0, steps, lambda _, y: zermelo.rk4(params, y, uu, field), x)

    return np.asarray(jax.vmap(flow)(jnp.asarray(x0), jnp.asarray(u)))


def test_true_flow_lands_in_the_fr_box_c7_c8(x64, field):
    """Lemmas 4.4.2 and 4.4.4 for the flow boxes: from any start within r0 = h/2 of a cell, the
    RK4 flow over eps under a constant control ends inside the continuous box (R - h/2 around
    the centre), and its nearest grid point is one of FR's grid points; Known model (mu = nu)
    and a model off by 0.004 m/s covered by sigma."""
    rng = np.random.default_rng(7)
    lev = config.level(config.Config(method="known"), PARAMS, 4, PRIOR)
    g = lev.grid
    pts = np.asarray(grid.points(g))
    m_q = float(knowledge.rate_bound(PARAMS, field))
    nu = np.asarray(wind.speed(field, pts[:, :, 0, :2] * 100))
    cfg = config.Config(method="known")
    cases = []  # per model: 12 cells, controls and starts within h / 2 of the cells
    for _ in range(2):
        idx = np.column_stack(
            [rng.integers(2, 15, 12), rng.integers(2, 15, 12), rng.integers(0, 32, 12)]
        )
        uis = rng.integers(0, 5, 12)
        starts = pts[idx[:, 0], idx[:, 1], idx[:, 2]] + rng.uniform(-0.5, 0.5, (12, 3)) * g.h
        cases.append((idx, uis, starts))
    x0 = np.concatenate([c[2] for c in cases]) * np.array([100, 100, math.pi])
    u = np.asarray(cfg.controls)[np.concatenate([c[1] for c in cases])]
    all_ends = _flow_end(x0, u, field, cfg.eps).reshape(2, 12, 3)  # one compiled flow
    for (offset_mu, sigma), (idx, uis, _), ends in zip(
        ((0.0, 0.0), (0.004, 0.004)), cases, all_ends
    ):
        mu = jnp.asarray(nu + offset_mu)
        centres = np.asarray(plan.fr_centres(cfg, PARAMS, g, mu))
        R = np.asarray(config.fr_half_widths(cfg, PARAMS, g.h, jnp.asarray(sigma), m_q))
        lo, hi = (np.asarray(a) for a in grid.box_bounds(g, jnp.asarray(centres), jnp.asarray(R)))
        worst, worst_q = 0.0, 0.0
        for (i, j, k), ui, end in zip(idx, uis, ends):
            s_end = np.array([end[0] / 100, end[1] / 100, end[2] / math.pi])
            d = s_end - centres[i, j, k, ui]
            d[2] = (d[2] + 1) % 2 - 1  # heading wrap
            ratio = np.abs(d) / (R - g.h / 2)
            worst, worst_q = max(worst, float(np.max(ratio))), max(worst_q, float(max(ratio[:2])))
            near = np.rint((s_end - np.asarray(g.origin)) / g.h).astype(int)
            shift = np.rint((centres[i, j, k, ui, 2] - s_end[2]) / 2) * 2 / g.h
            near[2] += int(shift)  # the same turn as the (unwrapped) box
            assert np.all(lo[i, j, k, ui] <= near) and np.all(near <= hi[i, j, k, ui])
        # inside, and tight: measured 0.976 / 0.939 for the two models (the heading's share is
        # the start offset), 0.942 / 0.903 along the positions, whose half-widths carry the
        # wind's drift and sigma (the same to 1e-3 when run in float32)
        assert 0.9 < worst <= 1.0 and 0.85 < worst_q <= 1.0


def test_local_sigma_boxes_lie_in_the_sup_sigma_box_c6(x64, field):
    """Lemma 4.4.3's role: a box built with a local sigma <= sigma_bar is inside FR's box."""
    cfg = config.Config()
    g = config.level(cfg, PARAMS, 4, PRIOR).grid
    m_q = knowledge.rate_bound(PARAMS, field)
    centres = plan.fr_centres(cfg, PARAMS, g, jnp.zeros(g.shape[:2]))
    lo, hi = grid.box_bounds(
        g, centres, config.fr_half_widths(cfg, PARAMS, g.h, jnp.asarray(0.05), m_q)
    )
    rng = np.random.default_rng(8)
    for s in rng.uniform(0, 0.05, 4):
        lo_s, hi_s = grid.box_bounds(
            g, centres, config.fr_half_widths(cfg, PARAMS, g.h, jnp.asarray(s), m_q)
        )
        assert np.all(np.asarray(lo) <= np.asarray(lo_s)) and np.all(
            np.asarray(hi_s) <= np.asarray(hi)
        )


def test_confidence_event_per_point_coverage_c11(x64):
    """Lemma 4.4.1: with g a GP-prior draw, |mu - g| <= gamma sigma holds at each point with
    probability 2 Phi(gamma) - 1 (0.683 at gamma = 1) >= 1 - e^{-gamma^2 / 2} (0.393)."""
    from scipy.stats import norm

    from safejax import gp

    rng = np.random.default_rng(9)
    kern = gp.kernels.RBF(variance=0.0025, lengthscale=1.0)
    Zs = np.asarray(grid.points(grid.make_grid(3)))[:, :, 0, :2].reshape(-1, 2)
    Zd = rng.uniform(0, 1, (20, 2))
    allz = np.concatenate([Zd, Zs])
    K = np.asarray(kern.matrix(jnp.asarray(allz), jnp.asarray(allz))) + 1e-12 * np.eye(len(allz))
    L = np.linalg.cholesky(K)
    hits = []
    for _ in range(300):
        f = L @ rng.normal(size=len(allz))
        y = f[:20] + 0.01 * rng.normal(size=20)
        post = gp.condition(kern, jnp.asarray(Zd), jnp.asarray(y), 1e-4)
        mu, var = gp.predict(post, jnp.asarray(Zs))
        hits.append(np.abs(np.asarray(mu) - f[20:]) <= np.sqrt(np.asarray(var)))
    cover = np.mean(hits)
    assert abs(cover - (2 * norm.cdf(1) - 1)) < 0.03 and cover >= 1 - math.exp(-0.5)


def test_confidence_event_on_hand_made_tubes(dtype):
    """Eq. (4.8) on the 9 x 9 positions of p = 3: ``|mu - nu| <= gamma sigma`` at every one.
    Dyadic values, exact in float32: a tube of half-width 0.5 gamma sigma holds; one point at
    1.5 sigma breaks it at gamma = 1, not at gamma = 2; equality is inside (<=)."""
    g = config.level(config.Config(), PARAMS, 3, PRIOR).grid
    i, j = np.meshgrid(np.arange(9), np.arange(9), indexing="ij")
    nu = 0.125 + 2.0**-7 * i - 2.0**-8 * j  # m/s, any field; exact
    sigma = np.full((9, 9), 2.0**-6)
    sign = np.where((i + j) % 2 == 0, 1.0, -1.0)
    truth = plan.GridWind(jnp.asarray(nu, dtype))

    def event(mu, sig, gamma=1.0):
        cfg = config.Config(gamma=gamma)
        out = plan.confidence_event(
            cfg, PARAMS, g, jnp.asarray(mu, dtype), jnp.asarray(sig, dtype), truth
        )
        assert out.shape == () and out.dtype == jnp.bool_
        return bool(out)

    assert event(nu + 0.5 * sign * sigma, sigma)  # inside the tube everywhere
    off = nu + 0.5 * sign * sigma
    off[3, 5] = nu[3, 5] - 1.5 * sigma[3, 5]  # one point outside at gamma = 1
    assert not event(off, sigma)
    assert event(off, sigma, gamma=2.0)  # ... inside the wider tube
    assert not event(off, sigma, gamma=1.25)
    edge = nu + sign * sigma  # |mu - nu| = gamma sigma exactly, at every point
    assert event(edge, sigma)
    edge[8, 0] = nu[8, 0] + sigma[8, 0] + 2.0**-12  # the corner just outside
    assert not event(edge, sigma)
    # Known (sigma = 0, mu = nu) holds; Vanilla (mu = 0, sigma = 0) fails under any wind
    zero = np.zeros((9, 9))
    assert event(nu, zero) and not event(zero, zero)
    small = zero.copy()
    small[0, 0] = nu[0, 0]  # only one position exact: still fails
    assert not event(small, zero)


def test_confidence_event_reads_the_field_at_the_grid_positions(x64, field):
    """The WindField path: the true wind on the 9 x 9 positions (x_q = 12.5 m (i, j)) by the
    NumPy wind, a tube of 1e-4 m/s around it: held with deviations 0.5 sigma, failed with one
    point at (100 m, 0 m) 1.5 sigma off (the field varies by ~0.01 m/s between positions, so a
    misplaced evaluation would fail the first)."""
    from benchmarks import numpy_dslap_loop as ref

    g = config.level(config.Config(), PARAMS, 3, PRIOR).grid
    q = np.stack(np.meshgrid(12.5 * np.arange(9), 12.5 * np.arange(9), indexing="ij"), -1)
    nu = ref.wind_speed(ref.NumpyWind(field), q)
    assert np.ptp(nu) > 0.01
    sigma = jnp.full((9, 9), 1e-4)
    event = jax.jit(lambda mu: plan.confidence_event(config.Config(), PARAMS, g, mu, sigma, field))
    mu = nu + np.random.default_rng(3).uniform(-0.5, 0.5, (9, 9)) * 1e-4
    assert bool(event(jnp.asarray(mu)))
    mu[8, 0] = nu[8, 0] + 1.5e-4
    assert not bool(event(jnp.asarray(mu)))
    assert not bool(event(jnp.asarray(nu.T)))  # the positions' axes exchanged: outside somewhere


def test_plan_vmaps_over_robots(x64, field):
    cfg = config.Config(method="known")
    lev = config.level(cfg, PARAMS, 4, PRIOR)
    m_q = knowledge.rate_bound(PARAMS, field)
    centres = jnp.asarray([[0.2, 0.8], [0.8, 0.5]])
    b1 = jnp.full((2,), config.beta_1(cfg, PARAMS, lev.grid.h, m_q))
    masks = jnp.asarray([[False, False], [True, False]])
    goals = jnp.asarray([[80.0, 20.0], [20.0, 50.0]])
    belief = _belief(cfg, field)
    st = plan.sl_init(cfg, belief)

    def one(goal, mask):
        truth = knowledge.Truth(field)
        return plan.plan(cfg, PARAMS, lev, st, truth, belief, goal, 2, centres, b1, mask)

    both = jax.vmap(one)(goals, masks)
    for i in range(2):
        single = one(goals[i], masks[i])
        np.testing.assert_array_equal(np.asarray(both.safe[i]), np.asarray(single.safe))
        np.testing.assert_array_equal(np.asarray(both.policy[i]), np.asarray(single.policy))
    assert np.asarray(both.safe[1]).sum() < np.asarray(both.safe[0]).sum()  # robot 2 avoids 1


@pytest.mark.parametrize("method", ["dslap", "robust"])
def test_team_planner_equals_the_single_robot_plan(x64, field, method):
    """plan_team (the shared provider's Discrete + OCA from the scenario's TeamCache, dSLAP's
    boxes in their own branch) equals ``plan.plan`` run robot by robot."""
    cfg = config.Config(method=method, p_init=4, p_max=4)
    lev = config.level(cfg, PARAMS, 4, PRIOR)
    starts, goals = _layout(3)
    state = zermelo.reset(PARAMS, starts[0], goals[0])
    truth, belief = knowledge.Truth(field), _belief(cfg, field)
    rng = np.random.default_rng(0)
    gps = []
    for _ in range(3):  # a different SL batch per robot
        Z = jnp.asarray(rng.uniform(0, 1, (20, 2)))
        y = wind.speed(field, Z * PARAMS.domain) + 0.01 * jnp.asarray(rng.standard_normal(20))
        gps.append(plan.sl_update(cfg, plan.sl_init(cfg, belief), Z, y, jnp.ones(20, bool)))
    gp = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *gps)
    cache = loop.team_cache(cfg, PARAMS, lev, truth, belief)
    team = loop.plan_team(cfg, PARAMS, lev, gp, truth, belief, state, 2, cache)
    m_q = belief.m_q
    centres = state.x[:, :2] / PARAMS.domain
    b1 = jnp.full((3,), config.beta_1(cfg, PARAMS, lev.grid.h, m_q))
    for i in range(3):
        mask = jnp.arange(3) < i
        args = (cfg, PARAMS, lev, gps[i], truth, belief, goals[0, i], 2, centres, b1, mask)
        one = plan.plan(*args)
        for name in ("safe", "ok", "policy", "event"):
            np.testing.assert_array_equal(getattr(team, name)[i], getattr(one, name))
        np.testing.assert_allclose(team.sigma_bar[i], one.sigma_bar, rtol=1e-12)
    assert 0 < int(team.safe[1].sum()) < int(team.safe[0].sum())  # robot 2 avoids robot 1


def test_position_exit_rule_keeps_no_control_whose_box_leaves_the_domain(x64, field):
    # exit_rule="position" (choices C16): a subset of the grid rule's safe set in which no kept
    # control's continuous FR box leaves [0, 100]^2; the grid rule keeps some that do
    out = {}
    for rule in ("grid", "position"):
        cfg = config.Config(method="known", exit_rule=rule)
        lev = config.level(cfg, PARAMS, 5, PRIOR)
        belief = _belief(cfg, field)
        mu, _, sbar = plan.disturbance(cfg, PARAMS, lev.grid, None, belief.wind)
        m_q = knowledge.rate_bound(PARAMS, field)
        d = plan.discrete_oca(cfg, PARAMS, lev, mu, sbar, m_q)
        R = config.fr_half_widths(cfg, PARAMS, lev.grid.h, sbar, m_q)
        exits = np.asarray(grid.box_exits(lev.grid, d.centres, R))
        out[rule] = (~np.asarray(d.W.unsafe), np.asarray(d.W.ok), exits)
    (safe_g, ok_g, exits), (safe_p, ok_p, _) = out["grid"], out["position"]
    assert not np.any(ok_p & exits) and np.any(ok_g & exits)
    assert np.all(safe_p <= safe_g) and 0.5 < safe_p.mean() < safe_g.mean()


def test_bad_exit_rule():
    with pytest.raises(ValueError, match="exit_rule"):
        config.Config(exit_rule="soft").check(PARAMS)


def test_the_belief_kernel_reaches_sl_and_the_boxes(x64, field):
    """Another stationary prior reaches SL (the exact backend equals ``gp.condition`` with that
    kernel; the recursive one differs from the RBF's) and the static boxes (its variance bounds
    sigma_bar: a wider prior pads the position axes more)."""
    from safejax import gp

    matern = gp.kernels.Matern52(variance=0.0025, lengthscale=1.0)
    truth = knowledge.Truth(field)
    rng = np.random.default_rng(0)
    Z = jnp.asarray(rng.uniform(0.1, 0.9, (20, 2)))
    y = wind.speed(field, Z * 100) + 0.01 * jnp.asarray(rng.standard_normal(20))
    mask = jnp.ones(20, bool)
    g = config.level(config.Config(), PARAMS, 3, PRIOR).grid
    q = np.asarray(grid.points(g))[:, :, 0, :2].reshape(-1, 2)
    exact = config.Config(sl="exact", sl_capacity=20)
    belief = knowledge.belief(exact, PARAMS, truth, kernel=matern)
    st = plan.sl_update(exact, plan.sl_init(exact, belief), Z, y, mask)
    mu, sigma, sbar = plan.disturbance(exact, PARAMS, g, st, None)
    post = gp.condition(matern, Z, y, 0.01**2)
    mu_ref, var_ref = gp.predict(post, jnp.asarray(q))
    np.testing.assert_allclose(np.asarray(mu).ravel(), np.asarray(mu_ref), atol=1e-10)
    np.testing.assert_allclose(np.asarray(sigma).ravel() ** 2, np.asarray(var_ref), atol=1e-12)
    assert 0 < float(sbar) <= 0.05
    rec = config.Config()
    sig = {}
    for name, kern in (("rbf", PRIOR), ("matern", matern)):
        b = knowledge.belief(rec, PARAMS, truth, kernel=kern)
        st = plan.sl_update(rec, plan.sl_init(rec, b), Z, y, mask)
        assert type(st.kernel) is type(kern)
        sig[name] = np.asarray(plan.disturbance(rec, PARAMS, g, st, None)[1])
    assert np.max(np.abs(sig["rbf"] - sig["matern"])) > 1e-4
    wide = gp.kernels.RBF(variance=4.0, lengthscale=1.0)  # sigma_f = 2 m/s
    assert config.sigma_max(rec, PARAMS, wide) == pytest.approx(2.0)
    levels = [config.level(rec, PARAMS, 4, k) for k in (PRIOR, wide)]
    # R_1 grows by eps gamma (2 - 0.05) / D = 0.039 (0.62 h): one more cell of x_1 padding and
    # box width; the other axes do not see sigma
    assert levels[0].pad == (3, 3, 7) and levels[1].pad == (4, 3, 7)
    assert levels[0].widths[0] == (2, 3) and levels[1].widths[0] == (2, 4)
    assert levels[1].widths[1:] == levels[0].widths[1:]
