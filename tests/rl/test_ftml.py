"""Masked FTML (rl.meta_baselines.ftml: ``meta_loss``, ``round_step``) and the REINFORCE surrogate
it is built on (rl.adapt.pg_surrogate), against exact expectations (spec ch6 §4.4, A20).

Oracle: on a deterministic (non-slippery) 3x3 lake an episode of ``H`` steps is fixed by its
action sequence, so every expectation over episodes is a finite sum over the enumerated learner
paths (``_paths``). The enumeration is checked against ``frozen_lake_eval.exact_eval`` (expected
return and its ``jax.grad``) and against the library's rollouts; a NumPy forward/backward DP
(``_dp_gradients``) gives the policy-gradient expectations and is checked against ``jax.grad``
of ``exact_eval`` too.

What ``pg_surrogate`` estimates: ``mean_t log pi(a_t | s_t) A_t`` with ``A_t`` the batch-normalised
return-to-go ``G_t`` has the gradient ``N / (n_learn (sd + 1e-8)) sum_i sum_t grad log pi G_t``
(the batch mean drops out in expectation), i.e. ``sum_t E[grad log pi(a_t | s_t) G_t]``, the
return-to-go REINFORCE direction **without** the ``gamma^t`` weight of ``grad eta`` (on the lake
below the two directions have cosine 0.994). FTML's meta-gradient is the MAML-RL estimator
through that surrogate: its large-sample limit is ``grad`` of ``-Lambda(theta'; theta')`` with
``theta' = theta-hat + beta grad Lambda(theta-hat; theta-hat)`` and ``Lambda(theta; theta0)`` the
surrogate's expectation under episodes of ``theta0`` (``_surrogate_expectation``).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax.envs import frozen_lake, frozen_lake_eval
from safejax.rl import adapt, meta_tasks, metaenv
from safejax.rl.meta_baselines import ftml

DESC = ["SFF", "FHF", "FFG"]  # one hole in the middle: every route to G passes next to it
H, GAMMA, S, A = 4, 0.9, 9, 4
ENV = meta_tasks.frozen_lake_env(size=3, horizon=H, gamma=GAMMA)  # eps = 0: hard masking
TASK = frozen_lake.make_params(DESC, False)
L = 12  # lcm of the numbers of allowed actions (3 or 4): uniform path probabilities * L^H are ints


def _model():
    T = np.asarray(frozen_lake.transition_matrix(TASK), np.float64)
    holes = np.asarray(TASK.holes).reshape(-1)
    start, goal = int(TASK.start), int(TASK.goal)
    term = holes | (np.arange(S) == goal)
    # eps = 0 on a deterministic lake: A^u(s) = the actions into a hole (no live state has all
    # four unsafe, so S-bar = the holes)
    au = holes[T.argmax(-1)] & ~term[:, None]
    assert not np.any(np.all(au, axis=1))
    return T, holes, start, goal, au


T_NP, HOLES, START, GOAL, AU = _model()
ROLL = jax.jit(metaenv.rollout, static_argnums=(0, 5, 6))


def _allowed(execution):
    return ~AU if execution == "masked" else np.ones_like(AU)


def _paths(allowed):
    """Every learner path from S with actions in ``allowed``: (obs, act, learn, rew, G) (P, H)
    padded after termination (obs frozen at the terminal state, as in ``metaenv.rollout``)."""
    nxt = T_NP.argmax(-1)
    found = []

    def rec(s, states, actions):
        if len(actions) == H or HOLES[s] or s == GOAL:
            found.append((states, actions, s))
            return
        for a in np.flatnonzero(allowed[s]):
            rec(int(nxt[s, a]), states + [s], actions + [int(a)])

    rec(START, [], [])
    n = len(found)
    obs, act = np.zeros((n, H), np.int32), np.zeros((n, H), np.int32)
    learn, rew = np.zeros((n, H), bool), np.zeros((n, H))
    for i, (states, actions, last) in enumerate(found):
        k = len(actions)
        obs[i, :k], act[i, :k], learn[i, :k], obs[i, k:] = states, actions, True, last
        if last == GOAL:
            rew[i, k - 1] = frozen_lake_eval.GOAL_REWARD
    G = np.zeros((n, H))
    acc = np.zeros(n)
    for t in reversed(range(H)):
        acc = rew[:, t] + GAMMA * acc
        G[:, t] = acc * learn[:, t]
    return obs, act, learn, rew, G


def _uniform_counts(obs, learn, allowed):
    """Integer multiplicities proportional to the path probabilities of the policy uniform on
    ``allowed`` (theta = 0 under that execution); they sum to L^H."""
    k = allowed.sum(1)[obs]
    return np.prod(np.where(learn, L // k, L), axis=1)


def _trajectory(obs, act, learn, rew):
    n = obs.shape[0]
    zeros = np.zeros(n)
    return metaenv.Trajectory(
        obs=jnp.asarray(obs),
        action=jnp.asarray(act),
        reward=jnp.asarray(rew),
        cost=jnp.zeros(obs.shape),
        au=jnp.asarray(AU[obs]),
        active=jnp.asarray(AU.any(1)[obs] & learn),
        learn=jnp.asarray(learn),
        alive=jnp.asarray(learn),
        ret=jnp.asarray(zeros),
        ret_sum=jnp.asarray(zeros),
        violated=jnp.asarray(zeros, bool),
        intervened=jnp.asarray(zeros, bool),
    )


def _probs(theta, allowed):
    """pi (S, A): softmax of the logits restricted to ``allowed`` (the eps = 0 masked policy)."""
    z = np.where(allowed, np.asarray(theta, np.float64).reshape(S, A), -np.inf)
    e = np.exp(z - z.max(1, keepdims=True))
    return e / e.sum(1, keepdims=True)


def _dp_gradients(pi):
    """NumPy DP: (g_T, g_J) = sum_t (1 | gamma^t) sum_s d_t(s) sum_a grad_{z_s} pi(a|s) Q_t(s, a)
    with d_t the live-state distribution and Q_t the expected return-to-go of H - t steps;
    ``grad_z sum_a pi_a Q_a = pi * (Q - pi . Q)`` (restricted softmax)."""
    live = ~(HOLES | (np.arange(S) == GOAL))
    r = frozen_lake_eval.GOAL_REWARD * (np.arange(S) == GOAL)
    Q, V = np.zeros((H, S, A)), np.zeros(S)
    for t in reversed(range(H)):
        Q[t] = T_NP @ (r + GAMMA * live * V)
        V = np.sum(pi * Q[t], axis=1)
    d = np.zeros((H, S))
    d[0, START] = 1.0
    for t in range(H - 1):
        d[t + 1] = np.einsum("s,sa,sap->p", d[t], pi, T_NP) * live
    g_T, g_J = np.zeros((S, A)), np.zeros((S, A))
    for t in range(H):
        for s in range(S):
            v = d[t, s] * pi[s] * (Q[t, s] - pi[s] @ Q[t, s])
            g_T[s] += v
            g_J[s] += GAMMA**t * v
    return g_T, g_J


def _exact_return(execution):
    allowed = jnp.asarray(_allowed(execution))

    def ret(theta):
        probs = jax.nn.softmax(jnp.where(allowed, theta.reshape(S, A), -jnp.inf), axis=-1)
        return frozen_lake_eval.exact_eval(jnp.asarray(T_NP), HOLES, probs, H, GAMMA).ret

    return ret


def _surrogate_expectation(execution):
    """``(Lambda, ret)`` as jnp functions over the enumerated paths,
    ``Lambda(theta; theta0) = E_theta0[sum_t learn_t log pi_theta(a_t|s_t) (G_t - m) / sd]
    / E_theta0[n_learn]`` with ``m``, ``sd`` the learner-step mean and std of ``G_t`` under
    ``theta0`` (stopped): the large-batch limit of ``pg_surrogate``; ``ret(theta) =
    E_theta[G_0]``."""
    allowed = _allowed(execution)
    obs, act, learn, _, G = (jnp.asarray(x) for x in _paths(allowed))
    allowed = jnp.asarray(allowed)

    def logp(theta):
        z = jnp.where(allowed, theta.reshape(S, A), -jnp.inf)
        return jnp.where(learn, jax.nn.log_softmax(z, axis=-1)[obs, act], 0.0)

    def weights(theta0):
        return jnp.exp(jnp.sum(logp(theta0), axis=1))

    def lam(theta, theta0):
        p = weights(jax.lax.stop_gradient(theta0))
        n_learn = jnp.sum(p * jnp.sum(learn, axis=1))
        m = jnp.sum(p * jnp.sum(learn * G, axis=1)) / n_learn
        sd = jnp.sqrt(jnp.sum(p * jnp.sum(learn * (G - m) ** 2, axis=1)) / n_learn)
        return jnp.sum(p * jnp.sum(logp(theta) * (G - m) / sd, axis=1)) / n_learn

    def ret(theta):
        return jnp.sum(weights(theta) * G[:, 0])

    return lam, ret


# ----------------------------------------------------------------------------------------------
# the oracle itself


@pytest.mark.parametrize("execution", ["masked", "unmasked"])
def test_path_oracle_matches_exact_eval_and_rollouts(x64, execution):
    allowed = _allowed(execution)
    theta = jnp.asarray(np.random.default_rng(0).normal(size=S * A))
    _, ret = _surrogate_expectation(execution)
    exact = _exact_return(execution)
    (r_paths, g_paths), (r_exact, g_exact) = jax.jit(
        lambda th: (jax.value_and_grad(ret)(th), jax.value_and_grad(exact)(th))
    )(theta)
    assert float(r_paths) == pytest.approx(float(r_exact), rel=1e-12)
    assert float(r_exact) > 0.01  # the goal is reached with some probability
    np.testing.assert_allclose(g_paths, g_exact, rtol=0, atol=1e-14)
    # the DP's gamma^t-weighted direction is grad eta (exact_eval's gradient)
    _, g_J = _dp_gradients(_probs(theta, allowed))
    np.testing.assert_allclose(g_J.reshape(-1), g_exact, rtol=0, atol=1e-14)
    # the mask data the oracle assumes is the library's on live states
    mdata = jax.jit(ENV.mask)(TASK)
    live = ~(HOLES | (np.arange(S) == GOAL))
    np.testing.assert_array_equal(np.asarray(mdata["au"])[live], AU[live])
    if execution == "unmasked":
        return  # the rollout format is the same under both executions
    # every rollout episode is one of the enumerated paths, step for step
    obs, act, learn, rew, _ = _paths(allowed)
    index = {tuple(a[m]): i for i, (a, m) in enumerate(zip(act, learn, strict=True))}
    traj = ROLL(ENV, jax.random.PRNGKey(1), theta, TASK, mdata, 64, execution)
    t_obs, t_act, t_learn = (np.asarray(x) for x in (traj.obs, traj.action, traj.learn))
    for e in range(64):
        i = index[tuple(t_act[e][t_learn[e]])]
        np.testing.assert_array_equal(t_learn[e], learn[i])
        np.testing.assert_array_equal(t_obs[e][learn[i]], obs[i][learn[i]])
        np.testing.assert_allclose(np.asarray(traj.reward[e]), rew[i], atol=0)
    assert not np.any(np.asarray(traj.violated))


# ----------------------------------------------------------------------------------------------
# adapt.pg_surrogate


@pytest.mark.parametrize("execution", ["masked", "unmasked"])
def test_pg_surrogate_gradient_is_the_exact_reinforce_direction(x64, execution):
    """At theta = 0 the policy is uniform on the allowed actions, so repeating each path in
    proportion to its probability gives a batch that *is* the episode distribution: the
    surrogate's value and gradient are then exact expectations (DP oracle), up to the batch
    normalisation ``N / (n_learn (sd + 1e-8))`` computed here from the batch."""
    allowed = _allowed(execution)
    obs, act, learn, rew, G = _paths(allowed)
    counts = _uniform_counts(obs, learn, allowed)
    assert counts.sum() == L**H
    rep = lambda x: np.repeat(x, counts, axis=0)  # noqa: E731
    traj = _trajectory(rep(obs), rep(act), rep(learn), rep(rew))
    theta = jnp.zeros(S * A)
    surrogate = jax.value_and_grad(adapt.pg_surrogate, argnums=1)
    value, grad = jax.jit(surrogate, static_argnums=(0, 3))(
        ENV, theta, traj, execution, traj.reward
    )
    # batch statistics of the normalised advantage (learner steps only)
    w, g = rep(learn), rep(G)
    n_learn = w.sum()
    m = np.sum(g * w) / n_learn
    sd = np.sqrt(np.sum(((g - m) * w) ** 2) / n_learn)
    N = counts.sum()
    scale = N / (n_learn * (sd + 1e-8))
    pi = _probs(theta, allowed)
    g_T, g_J = _dp_gradients(pi)
    np.testing.assert_allclose(np.asarray(grad).reshape(S, A), scale * g_T, rtol=1e-10, atol=1e-14)
    assert np.abs(g_T).max() > 1e-3  # non-vacuous
    # the value: E[sum_t log pi(a_t|s_t) (G_t - m)] / (n_learn / N) / sd, over the paths
    p = counts / N
    logp = np.where(learn, np.log(np.where(learn, pi[obs, act], 1.0)), 0.0)
    expect = np.sum(p[:, None] * logp * (G - m) * learn) * N / (n_learn * (sd + 1e-8))
    assert float(value) == pytest.approx(expect, rel=1e-10)
    # it is the return-to-go REINFORCE direction (no gamma^t weight), close to grad eta
    cos = np.sum(g_T * g_J) / np.linalg.norm(g_T) / np.linalg.norm(g_J)
    assert cos > 0.98


# ----------------------------------------------------------------------------------------------
# ftml.meta_loss


def _mc_gradients(cfg, theta_hat, n_keys, seed=0):
    def one(k):
        (loss, viol), g = jax.value_and_grad(
            lambda t: ftml.meta_loss(ENV, cfg, t, TASK, k), has_aux=True
        )(theta_hat)
        return loss, viol, g

    keys = jax.random.split(jax.random.PRNGKey(seed), n_keys)
    return jax.tree.map(np.asarray, jax.jit(jax.vmap(one))(keys))


def test_meta_loss_gradient_matches_the_exact_maml_objective(x64):
    """REINFORCE inner step (``rule="pg"``, step beta = 10): the mean of 16 meta-gradients from
    1024 + 1024 masked episodes each matches jax.grad of the exact transcription
    ``-Lambda(theta'; theta')``, ``theta' = theta-hat + beta grad Lambda(theta-hat; theta-hat)``,
    within 5 %, and the first-order transcription (no d theta' / d theta-hat) is 10 % away."""
    beta, n, n_keys = 10.0, 1024, 16
    cfg = ftml.FTMLConfig(adapt=adapt.AdaptConfig(rule="pg", lr=beta), n_in=n, n_out=n)
    theta_hat = jnp.asarray(np.random.default_rng(1).normal(size=S * A))
    lam, _ = _surrogate_expectation("masked")

    def inner(th):
        return th + beta * jax.grad(lam)(th, th)

    def objective(th):
        th1 = inner(th)
        return -lam(th1, th1)

    def first_order(th):
        th1 = jax.lax.stop_gradient(inner(th))
        return -lam(th + jax.lax.stop_gradient(th1 - th), th1)

    @jax.jit
    def oracle(th):
        th1 = inner(th)
        return jax.grad(objective)(th), jax.grad(first_order)(th), -lam(th1, th1)

    exact, fo, loss_exact = (np.asarray(x) for x in oracle(theta_hat))
    loss, viol, grads = _mc_gradients(cfg, theta_hat, n_keys)
    mean = grads.mean(0)
    err = np.linalg.norm(mean - exact) / np.linalg.norm(exact)
    assert err < 0.05
    assert np.linalg.norm(fo - exact) / np.linalg.norm(exact) > 0.1  # second order is seen
    se = grads.std(0) / np.sqrt(n_keys)
    assert np.all(np.abs(mean - exact) <= 5 * se + 0.01 * np.abs(exact).max())
    assert float(np.mean(loss)) == pytest.approx(float(loss_exact), abs=0.02)
    assert int(viol.sum()) == 0  # the meta samples are masked: eps = 0 means no accident


def test_meta_loss_tabular_rule_is_the_outer_gradient_at_the_adapted_point(x64):
    """Tabular CRPO inner step (the default rule, step 0.1; d theta' / d theta-hat = I, i.e.
    first-order MAML): given the adapted theta_i (its inner episodes re-drawn here with the same
    key), the meta-gradient's expectation is ``-grad Lambda(theta; theta_i)`` at theta_i; paired
    over 16 keys of 1024 + 1024 masked episodes."""
    n, n_keys = 1024, 16
    cfg = ftml.FTMLConfig(adapt=adapt.AdaptConfig(lr=0.1), n_in=n, n_out=n)
    theta_hat = jnp.asarray(0.5 * np.random.default_rng(2).normal(size=S * A))
    lam, _ = _surrogate_expectation("masked")

    def adapted(key):
        k_in, _ = jax.random.split(key)
        traj = metaenv.rollout(ENV, k_in, theta_hat, TASK, ENV.mask(TASK), n, "masked")
        return adapt.crpo_step(ENV, cfg.adapt, theta_hat, traj, "masked")

    keys = jax.random.split(jax.random.PRNGKey(3), n_keys)
    theta_i = jax.jit(jax.vmap(adapted))(keys)
    assert float(jnp.max(jnp.abs(theta_i - theta_hat))) > 0.1  # the inner step moved
    exact = np.asarray(jax.jit(jax.vmap(lambda th: -jax.grad(lam)(th, th)))(theta_i))
    _, _, grads = _mc_gradients(cfg, theta_hat, n_keys, seed=3)
    # paired per key: given theta_i only the outer episodes are random
    diff = grads - exact
    se = diff.std(0) / np.sqrt(n_keys)
    assert np.all(np.abs(diff.mean(0)) <= 5 * se + 1e-3 * np.abs(exact).max())
    target = exact.mean(0)
    assert np.linalg.norm(grads.mean(0) - target) / np.linalg.norm(target) < 0.1
    # not the outer gradient at theta-hat: the adapted point matters
    at_hat = -np.asarray(jax.jit(jax.grad(lam))(theta_hat, theta_hat))
    assert np.linalg.norm(at_hat - target) / np.linalg.norm(target) > 0.2


# ----------------------------------------------------------------------------------------------
# ftml.round_step


def _adam(theta, grads, lr, b1=0.9, b2=0.999, eps=1e-8):
    """NumPy Adam (Kingma and Ba, bias-corrected), one step per gradient in order."""
    m = np.zeros_like(theta)
    v = np.zeros_like(theta)
    for t, g in enumerate(grads, start=1):
        m = b1 * m + (1 - b1) * g
        v = b2 * v + (1 - b2) * g**2
        theta = theta - lr * (m / (1 - b1**t)) / (np.sqrt(v / (1 - b2**t)) + eps)
    return theta


def test_round_step_is_adam_on_the_meta_gradient():
    """Two meta steps on a one-task buffer: theta-hat moves by NumPy Adam on the two
    meta-gradients of ``meta_loss`` (keys as ``round_step`` derives them), starting from the
    round's *meta* parameter (not the adapted one)."""
    cfg = ftml.FTMLConfig(n_meta=2, meta_batch=1, n_in=64, n_out=64, capacity=1, meta_lr=0.05)
    state = ftml.init(ENV, cfg, TASK, jax.random.PRNGKey(0))
    start = 0.3 * np.random.default_rng(1).standard_normal(S * A)
    state = state._replace(theta_hat=jnp.asarray(start, jnp.float32))
    key = jax.random.PRNGKey(2)
    new, log = jax.jit(lambda s, k: ftml.round_step(ENV, cfg, s, k, None, None, TASK))(state, key)
    grad = jax.jit(jax.grad(lambda th, k: ftml.meta_loss(ENV, cfg, th, TASK, k)[0]))
    _, _, k_meta = jax.random.split(key, 3)
    theta = np.asarray(state.theta_hat)
    grads = []
    for k in jax.random.split(k_meta, cfg.n_meta):
        _, k_loss = jax.random.split(k)
        g = np.asarray(grad(jnp.asarray(theta, jnp.float32), jax.random.split(k_loss, 1)[0]))
        grads.append(g)
        theta = _adam(np.asarray(state.theta_hat), grads, cfg.meta_lr)
    np.testing.assert_allclose(np.asarray(new.theta_hat), theta, rtol=0, atol=1e-6)
    assert np.abs(np.asarray(new.theta_hat) - start).max() > 0.5 * cfg.meta_lr  # it moved
    # logits of states no meta episode visits have zero meta-gradient and stay exactly put
    unvisited = (grads[0] == 0) & (grads[1] == 0)
    assert unvisited.sum() >= 2 * A  # at least the hole's and the goal's
    np.testing.assert_array_equal(np.asarray(new.theta_hat)[unvisited], theta[unvisited])
    # the optax state is Adam's after two steps, the task is buffered, samples are counted
    assert int(new.opt[0].count) == 2 and int(new.size) == 1
    np.testing.assert_array_equal(np.asarray(new.tasks.holes[0]), np.asarray(TASK.holes))
    meta = cfg.n_meta * cfg.meta_batch * (cfg.n_in + cfg.n_out)
    np.testing.assert_array_equal(np.asarray(log.samples), [5 * H, 5 * H, meta * H])
    assert int(log.violations) == 0
