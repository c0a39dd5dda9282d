"""Algorithm 11 (rl.ftlpp), the adaptation step (rl.adapt), the baselines and the online protocol
(rl.online): spec ch6 §5 C-2 (losses decrease, theta-hat_{k+1} depends only on (xi, tau_k, key),
sample counters), C-3 (restart determinism), transcriptions of SARSA / returns-to-go, of the
losses J^zeta, J^Q, J^V with one optimizer step and the Polyak target (spec §2.3), of the Meta SRL
visitation-weighted average over three maps, and FTML's first- vs second-order inner step."""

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


# ----------------------------------------------------------------------------------------------
# J^zeta, J^Q, J^V and the target update on a hand-made two-tuple buffer (spec §2.3)

SMALL = meta_tasks.frozen_lake_env(size=2)  # n_theta = 16, descriptor width 4
SCFG = ftlpp.FTLPPConfig(
    hidden=(6,), q_hidden=(5, 4), n_samples=3, capacity=3, nu=0.3, lr_v=1e-2, lr_q=2e-2
)


def _mlp(xp, variables, x):
    """Dense layers ``x @ kernel + bias`` in order, ReLU between them (flax's ``Dense``)."""
    layers = variables["params"]
    names = sorted(layers, key=lambda n: int(n.split("_")[1]))
    for i, name in enumerate(names):
        x = x @ xp.asarray(layers[name]["kernel"]) + xp.asarray(layers[name]["bias"])
        if i < len(names) - 1:
            x = xp.maximum(x, 0.0)
    return x


def _ref_losses(xp, params, v_target, data, alpha, noise):
    """Spec §2.3 on the valid tuples ``data = (c, theta-hat, R-hat, c')`` (K, .), with the
    reparameterised draws ``u = mu + sigma * noise`` (K, M, n), ``theta = theta_max tanh(u)``:
    J^zeta = mean_k mean_m [alpha log zeta(theta|c) - Q(c, theta)],
    J^V = 1/2 mean_k (V(c) - mean_m [Q(c, theta) - alpha log zeta(theta|c)])^2,
    J^Q = 1/2 mean_k (Q(c, theta-hat) - R-hat - gamma_meta V_target(c'))^2;
    Q reads (c, theta / theta_max)."""
    zeta, q, v = params
    c, theta_hat, ret, c_next = data
    tmax = SMALL.theta_max
    out = _mlp(xp, zeta, c)
    n = out.shape[-1] // 2
    mu, log_std = out[:, :n], xp.clip(out[:, n:], -20.0, 2.0)
    u = mu[:, None] + xp.exp(log_std)[:, None] * noise
    th = tmax * xp.tanh(u)
    gauss = -0.5 * noise**2 - log_std[:, None] - 0.5 * np.log(2 * np.pi)
    logp = xp.sum(gauss - xp.log(tmax * (1.0 - xp.tanh(u) ** 2)), axis=-1)
    cm = xp.broadcast_to(c[:, None], th.shape[:2] + c.shape[1:])
    q_new = _mlp(xp, q, xp.concatenate([cm, th / tmax], axis=-1))[..., 0]
    j_zeta = xp.mean(xp.mean(alpha * logp - q_new, axis=1))
    v_tgt = xp.mean(q_new - alpha * logp, axis=1)
    j_v = 0.5 * xp.mean((_mlp(xp, v, c)[:, 0] - v_tgt) ** 2)
    q_old = _mlp(xp, q, xp.concatenate([c, theta_hat / tmax], axis=-1))[:, 0]
    j_q = 0.5 * xp.mean((q_old - ret - SCFG.gamma_meta * _mlp(xp, v_target, c_next)[:, 0]) ** 2)
    return j_zeta, j_q, j_v


def _two_tuple_state():
    """Random networks (every weight nonzero), a target different from V, fresh optimizer
    states, and D with two valid tuples and one invalid slot holding large garbage; built from
    ``init``'s shapes (``eval_shape``, nothing compiled)."""
    shapes = jax.eval_shape(lambda: ftlpp.init(SMALL, SCFG, jax.random.PRNGKey(30), 4))
    rng = np.random.default_rng(31)

    def rand(tree, scale):
        return jax.tree.map(
            lambda x: jnp.asarray(scale * rng.standard_normal(x.shape), x.dtype), tree
        )

    zeros = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), shapes)
    buf = zeros.buffer._replace(
        ctx=jnp.asarray([[1, 0, 1, 0], [0, 1, 1, 1], [7, 7, 7, 7]], jnp.float32),
        theta_hat=jnp.asarray(rng.uniform(-4, 4, (3, 16)), jnp.float32),
        ret=jnp.asarray([0.4, 1.7, 100.0], jnp.float32),
        next_ctx=jnp.asarray([[0, 1, 1, 1], [1, 1, 0, 0], [7, 7, 7, 7]], jnp.float32),
        valid=jnp.asarray([True, True, False]),
        size=jnp.asarray(2, jnp.int32),
    )
    return zeros._replace(
        zeta=rand(shapes.zeta, 0.3),
        q=rand(shapes.q, 0.5),
        v=rand(shapes.v, 0.5),
        v_target=rand(shapes.v, 0.5),
        buffer=buf,
    )


def _valid_data(buf):
    fields = (buf.ctx, buf.theta_hat, buf.ret, buf.next_ctx)
    return tuple(np.asarray(x, np.float64)[:2] for x in fields)


@jax.jit
def _noise(key):
    """The reparameterisation noise ``losses`` draws: tuple i uses the i-th split of ``key``."""
    keys = jax.random.split(key, SCFG.capacity)[:2]
    return jax.vmap(lambda k: jax.random.normal(k, (SCFG.n_samples, SMALL.n_theta)))(keys)


def _np_tree(tree):
    return jax.tree.map(lambda x: np.asarray(x, np.float64), tree)


def test_losses_equal_the_spec_equations_on_two_tuples():
    state = _two_tuple_state()
    assert np.asarray(state.buffer.valid).tolist() == [True, True, False]
    alpha, key = 0.05, jax.random.PRNGKey(33)
    params = (state.zeta, state.q, state.v)

    @jax.jit
    def library(params, buf):
        def loss(p, i, b=buf):
            return ftlpp.losses(SMALL, SCFG, p, state.v_target, b, alpha, key)[i]

        everything = buf._replace(valid=jnp.ones(3, bool))
        grads = [jax.grad(functools.partial(loss, i=i))(params) for i in range(3)]
        return (
            ftlpp.losses(SMALL, SCFG, params, state.v_target, buf, alpha, key),
            loss(params, 1, everything),
            grads,
        )

    got, j_q_all, grads = library(params, state.buffer)
    ref = _ref_losses(
        np,
        _np_tree(params),
        _np_tree(state.v_target),
        _valid_data(state.buffer),
        alpha,
        np.asarray(_noise(key), np.float64),
    )
    for name, a, b in zip(("J^zeta", "J^Q", "J^V"), got, ref, strict=True):
        assert float(a) == pytest.approx(b, rel=2e-5, abs=1e-6), name
        assert abs(b) > 1e-3, name  # non-vacuous
    # the garbage slot is excluded (counted, it dominates J^Q)
    assert float(j_q_all) > 10 * float(got[1])
    # each loss moves only its own network (targets are stopped)
    for i, g_i in enumerate(grads):
        for j, g in enumerate(g_i):
            norm = sum(float(jnp.sum(jnp.abs(x))) for x in jax.tree.leaves(g))
            assert (norm > 0) == (i == j), (i, j)


def test_sac_step_is_one_optimizer_step_then_polyak_target():
    """zeta: a plain gradient step; Q, V: Adam's first step ``-lr g / (|g| + 1e-8)``; gradients
    of the transcription above (jax.grad of the jnp form, float64); then
    ``psi-bar <- nu psi + (1 - nu) psi-bar`` with the configured nu = 0.3."""
    state = _two_tuple_state()
    alpha, key = 0.05, jax.random.PRNGKey(34)
    new = jax.jit(lambda s, k: ftlpp.sac_step(SMALL, SCFG, s, alpha, k))(state, key)
    noise = np.asarray(_noise(key), np.float64)
    with jax.enable_x64(True):
        p64 = jax.tree.map(lambda x: jnp.asarray(x, jnp.float64), (state.zeta, state.q, state.v))
        tgt64 = jax.tree.map(lambda x: jnp.asarray(x, jnp.float64), state.v_target)
        data = tuple(jnp.asarray(x) for x in _valid_data(state.buffer))

        @jax.jit
        def ref_grads(p, tgt, data, noise):
            def loss(i, which, x):
                full = tuple(x if k == which else p[k] for k in range(3))
                return _ref_losses(jnp, full, tgt, data, alpha, noise)[i]

            return [jax.grad(functools.partial(loss, i, i))(p[i]) for i in range(3)]

        grads = ref_grads(p64, tgt64, data, jnp.asarray(noise))
        g_zeta, g_q, g_v = (_np_tree(g) for g in grads)
    adam1 = lambda p, g, lr: p - lr * g / (np.abs(g) + 1e-8)  # noqa: E731
    expect = {
        "zeta": jax.tree.map(lambda p, g: p - SCFG.lr_zeta * g, _np_tree(state.zeta), g_zeta),
        "q": jax.tree.map(lambda p, g: adam1(p, g, SCFG.lr_q), _np_tree(state.q), g_q),
        "v": jax.tree.map(lambda p, g: adam1(p, g, SCFG.lr_v), _np_tree(state.v), g_v),
    }
    for name, tree in expect.items():
        for a, b in zip(jax.tree.leaves(getattr(new, name)), jax.tree.leaves(tree), strict=True):
            np.testing.assert_allclose(np.asarray(a), b, rtol=1e-4, atol=2e-6, err_msg=name)
    moved = [
        np.abs(np.asarray(a) - b)
        for a, b in zip(jax.tree.leaves(new.v), jax.tree.leaves(_np_tree(state.v)), strict=True)
    ]
    assert max(float(m.max()) for m in moved) == pytest.approx(SCFG.lr_v, rel=1e-3)
    # Polyak target with nu = 0.3, from the expected new psi and the old psi-bar
    polyak = jax.tree.map(
        lambda v, t: SCFG.nu * v + (1 - SCFG.nu) * t, expect["v"], _np_tree(state.v_target)
    )
    for a, b in zip(jax.tree.leaves(new.v_target), jax.tree.leaves(polyak), strict=True):
        np.testing.assert_allclose(np.asarray(a), b, rtol=1e-4, atol=2e-6)
    old_gap = sum(
        float(np.abs(np.asarray(a) - np.asarray(b)).sum())
        for a, b in zip(jax.tree.leaves(state.v), jax.tree.leaves(state.v_target), strict=True)
    )
    assert old_gap > 1.0  # psi-bar started away from psi: the average is not trivially psi
    assert [int(o[0].count) for o in new.opt[1:]] == [1, 1]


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


def test_meta_srl_visitation_average_over_three_maps():
    """``meta_update="visitation"`` after three rounds on three different maps, against a NumPy
    transcription: ``pi-hat(.|s) = sum_i d_i(s) pi_i(.|s) / sum_i d_i(s)`` with ``d_i`` the
    learner-step visitation frequencies of adapted policy i's evaluation episodes (counted here
    in loops), ``log`` back to logits, unvisited states keeping the previous logits. The rounds'
    data are re-drawn with the round's keys. A large adaptation step makes the three adapted
    policies differ, so that the weights matter."""
    cfg = meta_srl.MetaSRLConfig(adapt=adapt.AdaptConfig(lr=0.5))
    maps = [
        ["SFFF", "FFFF", "FHFH", "FFFG"],
        ["SFFF", "FHFH", "FFFH", "HFFG"],
        ["SFFH", "FFFF", "HFFF", "FFHG"],
    ]
    tasks = [frozen_lake.make_params(m, False) for m in maps]
    step = jax.jit(lambda s, k, t: meta_srl.round_step(FL, cfg, s, k, None, None, t))

    @jax.jit
    def redo(theta_hat, key, task):
        k_ad, k_ev = jax.random.split(key)
        mdata = FL.mask(task)
        ad = adapt.adapt(FL, cfg.adapt, k_ad, theta_hat, task, mdata, 1, "unmasked")
        ev = metaenv.rollout(FL, k_ev, ad.theta, task, mdata, cfg.n_eval, "unmasked")
        return ad.theta, ev.obs, ev.learn

    init = 0.5 * jax.random.normal(jax.random.PRNGKey(40), (64,))
    state = meta_srl.init(FL, cfg, None)._replace(theta_hat=init)
    num, den, ds, pis = np.zeros((16, 4)), np.zeros(16), [], []
    expect = np.asarray(init, np.float64).reshape(16, 4)
    for r, task in enumerate(tasks):
        key = jax.random.PRNGKey(41 + r)
        theta_i, obs, learn = (np.asarray(x) for x in redo(state.theta_hat, key, task))
        state, _ = step(state, key, task)
        counts = np.zeros(16)
        for i in range(obs.shape[0]):
            for t in range(obs.shape[1]):
                if learn[i, t]:
                    counts[obs[i, t]] += 1
        d = counts / counts.sum()
        z = theta_i.reshape(16, 4).astype(np.float64)
        pi = np.exp(z - z.max(1, keepdims=True))
        pi /= pi.sum(1, keepdims=True)
        num += d[:, None] * pi
        den += d
        visited = den > 0
        expect = np.where(
            visited[:, None], np.log(num / np.where(visited, den, 1.0)[:, None]), expect
        )
        np.testing.assert_allclose(np.asarray(state.theta_hat).reshape(16, 4), expect, atol=2e-5)
        ds.append(d)
        pis.append(pi)
    ds, pis = np.asarray(ds), np.asarray(pis)
    # the goal is never a learner state: it keeps the initial logits
    np.testing.assert_allclose(expect[15], np.asarray(init).reshape(16, 4)[15], atol=0)
    # non-vacuous: where several tasks visit a state, the weighted mixture differs from the
    # plain average of their policies (the weights do not cancel)
    shared = np.sum(ds > 0, axis=0) >= 2
    assert shared.sum() >= 3
    plain = np.sum((ds > 0)[:, :, None] * pis, 0) / np.maximum(np.sum(ds > 0, 0), 1)[:, None]
    assert np.max(np.abs(np.exp(expect) - plain)[shared]) > 0.02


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
