"""Algorithm 11 (rl.ftlpp), the adaptation step (rl.adapt), the baselines and the online protocol
(rl.online): spec ch6 §5 C-2 (losses decrease, theta-hat_{k+1} depends only on (xi, tau_k, key),
sample counters), C-3 (restart determinism), transcriptions of SARSA / returns-to-go / the Meta
SRL average, and FTML's first- vs second-order inner step."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from safejax.envs import frozen_lake
from safejax.rl import adapt, ftlpp, meta_tasks, metaenv, online
from safejax.rl.meta_baselines import ftml, meta_srl

FL = meta_tasks.frozen_lake_env()
CFG = ftlpp.FTLPPConfig(hidden=(32, 32), q_hidden=(32, 32), capacity=8)
TASK = frozen_lake.make_params(["SFFF", "FFFF", "FHFH", "FFFG"], False)


def test_returns_to_go_and_sarsa_match_loops(x64):
    traj = metaenv.rollout(
        FL, jax.random.PRNGKey(0), jnp.zeros(64), TASK, FL.mask(TASK), 3, "unmasked"
    )
    g = np.asarray(adapt.returns_to_go(traj.reward, traj.learn.astype(float), 0.9))
    r, w = np.asarray(traj.reward), np.asarray(traj.learn, float)
    for i in range(3):
        acc = 0.0
        for t in reversed(range(r.shape[1])):
            acc = r[i, t] * w[i, t] + 0.9 * acc
            assert g[i, t] == pytest.approx(acc)
    q_r, q_c = adapt.sarsa_critics(traj, 16, 4, 0.9, 0.3)
    Q = np.zeros((2, 16, 4))
    obs, act, learn = np.asarray(traj.obs), np.asarray(traj.action), np.asarray(traj.learn)
    c = np.asarray(traj.cost)
    for i in range(3):
        for t in range(obs.shape[1]):
            if not learn[i, t]:
                continue
            nxt = t + 1 < obs.shape[1] and learn[i, t + 1]
            for j, x in enumerate((r, c)):
                boot = Q[j, obs[i, t + 1], act[i, t + 1]] if nxt else 0.0
                target = x[i, t] + 0.9 * boot
                Q[j, obs[i, t], act[i, t]] += 0.3 * (target - Q[j, obs[i, t], act[i, t]])
    np.testing.assert_allclose(np.asarray(q_r), Q[0], atol=1e-12)
    np.testing.assert_allclose(np.asarray(q_c), Q[1], atol=1e-12)


def test_crpo_branches():
    cfg = adapt.AdaptConfig(cost_limit=0.3)
    traj = metaenv.rollout(
        FL, jax.random.PRNGKey(1), jnp.zeros(64), TASK, FL.mask(TASK), 5, "unmasked"
    )
    q_r, q_c = adapt.sarsa_critics(traj, 16, 4, 0.9, 0.3)
    new = adapt.crpo_step(FL, cfg, jnp.zeros(64), traj, "unmasked")
    viol = float(np.mean(np.asarray(traj.violated)))
    expect = (q_r if viol <= 0.3 else -q_c).reshape(-1) * 0.03 / 0.1
    np.testing.assert_allclose(np.asarray(new), np.asarray(expect), rtol=1e-5, atol=1e-7)
    assert viol > 0.3  # the uniform unmasked policy falls in: the cost branch was exercised


def test_inner_step_order():
    """Tabular CRPO: d theta' / d theta-hat = I (first-order FTML); the REINFORCE step is second
    order (its Jacobian differs from I)."""
    traj = metaenv.rollout(FL, jax.random.PRNGKey(2), jnp.zeros(64), TASK, FL.mask(TASK), 5)
    jac = jax.jacobian(lambda th: adapt.crpo_step(FL, adapt.AdaptConfig(), th, traj, "masked"))
    np.testing.assert_allclose(np.asarray(jac(jnp.zeros(64))), np.eye(64), atol=1e-6)
    pg = adapt.AdaptConfig(rule="pg", lr=1.0)
    jac = jax.jacobian(lambda th: adapt.crpo_step(FL, pg, th, traj, "masked"))
    assert float(jnp.max(jnp.abs(jac(jnp.zeros(64)) - jnp.eye(64)))) > 1e-3


def test_zeta_initialisation_and_density(x64):
    th1 = 0.5 * jax.random.normal(jax.random.PRNGKey(3), (64,))
    state = ftlpp.init(FL, CFG, jax.random.PRNGKey(4), 16, theta_hat1=th1)
    for ctx in (jnp.zeros(16), jnp.ones(16)):
        np.testing.assert_allclose(
            np.asarray(ftlpp.meta_param(FL, CFG, state, ctx)), th1, atol=1e-6
        )
    # log zeta of the squashed Gaussian against scipy, coordinate by coordinate
    x = ftlpp.sample_meta_param(FL, CFG, state, jnp.zeros(16), jax.random.PRNGKey(5))
    u = np.arctanh(np.asarray(x) / FL.theta_max)
    mu = np.arctanh(np.asarray(th1) / FL.theta_max)
    ref = np.sum(
        stats.norm.logpdf(u, mu, CFG.sigma0) - np.log(FL.theta_max * (1 - np.tanh(u) ** 2))
    )
    assert float(ftlpp.log_zeta(FL, CFG, state.zeta, jnp.zeros(16), x)) == pytest.approx(ref)


def test_meta_parameter_depends_only_on_xi_context_key():
    state = ftlpp.init(FL, CFG, jax.random.PRNGKey(6), 16)
    draw = functools.partial(ftlpp.sample_meta_param, FL, CFG, state)
    a = draw(jnp.zeros(16), jax.random.PRNGKey(7))
    np.testing.assert_array_equal(
        np.asarray(a), np.asarray(draw(jnp.zeros(16), jax.random.PRNGKey(7)))
    )
    assert float(jnp.max(jnp.abs(a - draw(jnp.zeros(16), jax.random.PRNGKey(8))))) > 0
    # a different buffer / critic changes nothing: only xi enters
    other = state._replace(q=jax.tree.map(lambda x: x + 1.0, state.q))
    b = ftlpp.sample_meta_param(FL, CFG, other, jnp.zeros(16), jax.random.PRNGKey(7))
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_critic_losses_decrease_on_stored_set():
    state = ftlpp.init(FL, CFG, jax.random.PRNGKey(9), 16)
    rng = np.random.default_rng(0)
    for _ in range(8):
        state = state._replace(
            buffer=ftlpp.buffer_push(
                state.buffer,
                jnp.asarray(rng.integers(0, 2, 16), jnp.float32),
                jnp.asarray(rng.normal(size=64), jnp.float32),
                jnp.asarray(rng.random(), jnp.float32),
                jnp.asarray(rng.integers(0, 2, 16), jnp.float32),
            )
        )
    key = jax.random.PRNGKey(10)
    v0 = state.v
    losses = lambda s, v: ftlpp.losses(FL, CFG, (s.zeta, s.q, v), s.v_target, s.buffer, 1e-3, key)  # noqa: E731
    j_q0 = float(losses(state, state.v)[1])
    step = jax.jit(lambda s, k: ftlpp.sac_step(FL, CFG, s, 1e-3, k))
    for k in jax.random.split(key, 200):
        state = step(state, k)
    assert float(losses(state, state.v)[1]) < 0.2 * j_q0  # J^Q on the stored tuples
    # J^V against the final critic's targets: the trained V fits them better than the initial V
    assert float(losses(state, state.v)[2]) < 0.5 * float(losses(state, v0)[2])


def _methods():
    template = jax.tree.map(
        lambda x: x[0], meta_tasks.frozen_lake_chain(jax.random.PRNGKey(0), 2, 1)[0]
    )
    small = dict(n_meta=2, meta_batch=2, n_in=2, n_out=2, capacity=6)
    return {
        "masked_ftlpp": ftlpp.method(FL, CFG._replace(capacity=6), 16),
        "meta_srl": meta_srl.method(FL, meta_srl.MetaSRLConfig()),
        "masked_ftml": ftml.method(FL, ftml.FTMLConfig(**small), template),
    }


@pytest.mark.parametrize("name", ["masked_ftlpp", "meta_srl", "masked_ftml"])
def test_round_sample_counters_and_safety(name):
    """C-2: per-round samples = U + n_s0 H (+ FTML's meta episodes); masked rounds at eps = 0
    have no unsafe episode, Meta SRL's unmasked ones do."""
    m = _methods()[name]
    train, _, _ = meta_tasks.frozen_lake_chain(jax.random.PRNGKey(11), 6, 1)
    ctx, nctx = online.contexts(FL, train)

    def rounds(key):
        def body(s, inp):
            k, t, c, nc = inp
            return m.round(s, k, c, nc, t)

        return jax.lax.scan(body, m.init(key), (jax.random.split(key, 6), train, ctx, nctx))[1]

    logs = jax.tree.map(np.asarray, jax.jit(rounds)(jax.random.PRNGKey(0)))
    H = FL.horizon
    meta = 2 * 2 * (2 + 2) * H if name == "masked_ftml" else 0
    np.testing.assert_array_equal(logs.samples, np.tile([5 * H, 5 * H, meta], (6, 1)))
    np.testing.assert_array_equal(logs.episodes, 10 + meta // H)
    if name == "meta_srl":
        assert logs.violations.sum() > 0
    else:
        assert logs.violations.sum() == 0


def test_revisit_schedule_counts_its_samples_exactly():
    """FTLPP + revisits (the authors' re-runs of past tasks): in round k each of the last
    min(k - 1, tasks) past tasks is played ``epochs`` times, each play adds one tuple to D and
    (U + n_s0) episodes, counted as meta samples; without ``revisit`` nothing changes."""
    template = jax.tree.map(
        lambda x: x[0], meta_tasks.frozen_lake_chain(jax.random.PRNGKey(0), 2, 1)[0]
    )
    cfg = CFG._replace(capacity=64, revisit=ftlpp.Revisit(tasks=2, epochs=3))
    m = ftlpp.method(FL, cfg, 16, task_template=template)
    plain = ftlpp.method(FL, CFG._replace(capacity=64), 16)
    train, _, _ = meta_tasks.frozen_lake_chain(jax.random.PRNGKey(11), 5, 1)
    ctx, nctx = online.contexts(FL, train)

    def rounds(method, key):
        def body(s, inp):
            k, t, c, nc = inp
            return method.round(s, k, c, nc, t)

        keys = jax.random.split(key, 5)
        return jax.lax.scan(body, method.init(key), (keys, train, ctx, nctx))

    state, logs = jax.tree.map(np.asarray, jax.jit(lambda k: rounds(m, k))(jax.random.PRNGKey(0)))
    H, per_play = FL.horizon, 5 + 5  # U's episodes + n_s0
    revisited = np.minimum(np.arange(5), 2) * 3  # plays of past tasks in rounds 1..5
    np.testing.assert_array_equal(logs.samples[:, 2], revisited * per_play * H)
    np.testing.assert_array_equal(logs.samples[:, :2], np.tile([5 * H, 5 * H], (5, 1)))
    np.testing.assert_array_equal(logs.episodes, per_play * (1 + revisited))
    assert int(state.buffer.size) == 5 + revisited.sum() and int(state.past.size) == 5
    assert logs.violations.sum() == 0  # the revisits run masked too
    # the new task's round is the one Alg. 11 plays: its first round equals FTLPP without revisits
    _, plain_logs = jax.jit(lambda k: rounds(plain, k))(jax.random.PRNGKey(0))
    assert float(plain_logs.ret[0]) == pytest.approx(float(logs.ret[0]))
    with pytest.raises(ValueError, match="task_template"):
        ftlpp.method(FL, cfg, 16)
    with pytest.raises(ValueError, match="revisit.tasks"):
        CFG._replace(revisit=ftlpp.Revisit(tasks=0)).check()


def test_meta_srl_visitation_average_by_hand():
    cfg = meta_srl.MetaSRLConfig()
    state = meta_srl.init(FL, cfg, None)
    state, _ = meta_srl.round_step(FL, cfg, state, jax.random.PRNGKey(12), None, None, TASK)
    # redo the round by hand with the same keys
    k_ad, k_ev = jax.random.split(jax.random.PRNGKey(12))
    ad = adapt.adapt(FL, cfg.adapt, k_ad, jnp.zeros(64), TASK, FL.mask(TASK), 1, "unmasked")
    ev = metaenv.rollout(FL, k_ev, ad.theta, TASK, FL.mask(TASK), 5, "unmasked")
    counts = np.zeros(16)
    for i in range(5):
        for t in range(FL.horizon):
            if ev.learn[i, t]:
                counts[int(ev.obs[i, t])] += 1
    d = counts / counts.sum()
    pi = np.asarray(jax.nn.softmax(ad.theta.reshape(16, 4)))
    expect = np.where(d[:, None] > 0, np.log(pi), 0.0)  # one task: the average is pi itself
    np.testing.assert_allclose(np.asarray(state.theta_hat).reshape(16, 4), expect, atol=1e-5)


def test_meta_srl_parameter_average_is_the_mean_of_the_adapted_policies():
    """``meta_update="average"``: after tasks 1..k the meta parameter is the plain mean of the k
    adapted parameters (each adaptation starts from the previous meta parameter)."""
    cfg = meta_srl.MetaSRLConfig(meta_update="average")
    state = meta_srl.init(FL, cfg, jax.random.PRNGKey(0))
    adapted, start = [], state.theta_hat
    for k in range(3):
        key = jax.random.PRNGKey(20 + k)
        state, _ = meta_srl.round_step(FL, cfg, state, key, None, None, TASK)
        k_ad, _ = jax.random.split(key)
        ad = adapt.adapt(FL, cfg.adapt, k_ad, start, TASK, FL.mask(TASK), 1, "unmasked")
        adapted.append(np.asarray(ad.theta))
        np.testing.assert_allclose(
            np.asarray(state.theta_hat), np.mean(adapted, axis=0), rtol=1e-5, atol=1e-6
        )
        start = state.theta_hat
    assert float(state.den[0]) == 3.0
    with pytest.raises(ValueError, match="meta_update"):
        meta_srl.MetaSRLConfig(meta_update="median").check()


def test_bad_batches():
    train, test, prev = meta_tasks.frozen_lake_chain(jax.random.PRNGKey(13), 6, 4)
    ctx, nctx = online.contexts(FL, train)
    m = meta_srl.method(FL, meta_srl.MetaSRLConfig())
    with pytest.raises(ValueError, match="train"):
        online.run(
            FL, m, jax.random.PRNGKey(0), (train, ctx[:5], nctx), (test, ctx[:4]), eval_every=3
        )
    with pytest.raises(ValueError, match="eval_every"):
        online.run(FL, m, jax.random.PRNGKey(0), (train, ctx, nctx), (test, ctx[:4]), eval_every=4)
    with pytest.raises(ValueError, match="condition_on"):
        online.contexts(FL, train, "next")
    with pytest.raises(ValueError, match="alpha0"):
        ftlpp.FTLPPConfig(alpha0=0.0).check()
    with pytest.raises(ValueError, match=r"^n_grad: expected an int >= 1, got 2.7"):
        ftlpp.FTLPPConfig(n_grad=2.7).check()  # was truncated to 2
    with pytest.raises(ValueError, match="^ctx_dim: expected an int >= 1"):
        ftlpp.method(FL, ftlpp.FTLPPConfig(), 0)
    wide = ftlpp.method(FL, ftlpp.FTLPPConfig(capacity=6), ctx.shape[1] + 1)
    with pytest.raises(ValueError, match=r"^train, train next_ctx, test: .* ctx_dim"):
        online.run(
            FL, wide, jax.random.PRNGKey(0), (train, ctx, nctx), (test, ctx[:4]), eval_every=3
        )


def test_seeds_vmapped_equal_per_seed_runs():
    """One training run is a jitted function of a key: vmapped over 3 seeds it equals 3 runs."""
    train, test, prev = meta_tasks.frozen_lake_chain(jax.random.PRNGKey(14), 6, 3)
    ctx, nctx = online.contexts(FL, train)
    m = meta_srl.method(FL, meta_srl.MetaSRLConfig())
    run = jax.jit(
        lambda k: online.run(
            FL,
            m,
            k,
            (train, ctx, nctx),
            (test, jax.vmap(FL.descriptor)(prev)),
            eval_every=3,
            final_steps=1,
            n_test_episodes=4,
        )
    )
    keys = jax.random.split(jax.random.PRNGKey(15), 3)
    batched = jax.vmap(run)(keys)
    for i in range(3):
        one = run(keys[i])
        for a, b in zip(jax.tree.leaves(batched), jax.tree.leaves(one), strict=True):
            np.testing.assert_allclose(np.asarray(a)[i], np.asarray(b), rtol=1e-5, atol=1e-6)
    assert batched.rounds.violations.sum() > 0  # unmasked Meta SRL: the runs are not trivial


def test_buffer_is_a_ring():
    state = ftlpp.init(FL, CFG._replace(capacity=3), jax.random.PRNGKey(16), 16)
    buf = state.buffer
    for r in range(5):
        buf = ftlpp.buffer_push(
            buf, jnp.zeros(16), jnp.zeros(64), jnp.asarray(float(r)), jnp.zeros(16)
        )
    np.testing.assert_array_equal(np.asarray(buf.ret), [3.0, 4.0, 2.0])  # rounds 2, 3, 4 kept
    assert bool(jnp.all(buf.valid)) and int(buf.size) == 5
