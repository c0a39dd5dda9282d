"""Episodes of the Ch. 6 task families (rl.metaenv, rl.meta_tasks): hand-worked paths, the
exact DP as oracle of the sampled violation rate, all-time safety (spec X-1 unit form), M-6
(Acrobot rule mask) and SAILR's shield."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from safejax.envs import frozen_lake
from safejax.rl import adapt, masking, meta_tasks, metaenv

FL = meta_tasks.frozen_lake_env()
# one compiled rollout per (family, episodes, execution) for the whole module
ROLL = jax.jit(metaenv.rollout, static_argnums=(0, 5, 6))
MASK = jax.jit(lambda env, task: env.mask(task), static_argnums=0)


def _task(desc, slippery=False):
    return frozen_lake.make_params(desc, slippery)


def _logits_for(actions):
    """(64,) logits: +20 on the given action at every listed state."""
    th = np.zeros((16, 4), np.float32)
    for s, a in actions.items():
        th[s, a] = 20.0
    return jnp.asarray(th.reshape(-1))


def test_deterministic_path_by_hand():
    task = _task(["SFFF", "FHFH", "FFFH", "HFFG"])
    # S(0) -> 1 -> 2 -> 6 -> 10 -> 14 -> 15: R R D D D R
    path = {0: 2, 1: 2, 2: 1, 6: 1, 10: 1, 14: 2}
    theta = _logits_for(path)
    traj = ROLL(FL, jax.random.PRNGKey(0), theta, task, MASK(FL, task), 8, "masked")
    np.testing.assert_array_equal(np.asarray(traj.obs[0, :7]), [0, 1, 2, 6, 10, 14, 15])
    np.testing.assert_array_equal(np.asarray(traj.action[0, :6]), [2, 2, 1, 1, 1, 2])
    assert np.all(np.asarray(traj.alive.sum(1)) == 6)
    np.testing.assert_allclose(np.asarray(traj.ret_sum), 2.0)
    np.testing.assert_allclose(np.asarray(traj.ret), 2.0 * 0.9**5, rtol=1e-6)
    assert not np.any(np.asarray(traj.violated))
    # steps after done are neither alive nor learner data, and carry no reward
    assert not np.any(np.asarray(traj.learn[:, 6:]))
    assert float(jnp.sum(traj.reward[:, 6:])) == 0.0


def test_unmasked_step_into_hole_ends_episode():
    task = _task(["SFFF", "FHFH", "FFFH", "HFFG"])
    theta = _logits_for({0: 2, 1: 1})  # 0 -> 1 -> 5 (hole)
    for execution, violated in (("unmasked", True), ("masked", False)):
        traj = ROLL(FL, jax.random.PRNGKey(1), theta, task, MASK(FL, task), 8, execution)
        assert np.all(np.asarray(traj.violated) == violated)
    traj = ROLL(FL, jax.random.PRNGKey(1), theta, task, MASK(FL, task), 8, "unmasked")
    np.testing.assert_array_equal(np.asarray(traj.cost[0, :3]), [0, 1, 0])
    assert np.all(np.asarray(traj.alive.sum(1)) == 2)


def test_sampled_violation_rate_equals_exact_dp():
    """Slippery map, eps = 0.15: the rollout's violation frequency matches the forward DP of the
    masked policy (masking.exact_violation) within 4 standard errors, and is <= eps."""
    env = meta_tasks.frozen_lake_env(eps=0.15)
    task = _task(["SFFF", "FFFF", "FFHF", "FFFG"], slippery=True)
    mdata = MASK(env, task)
    theta = jax.random.normal(jax.random.PRNGKey(3), (64,)) * 2.0
    lp = masking.masked_log_probs(
        theta.reshape(16, 4), mdata["au"], mdata["active"], env.eps, env.horizon
    )
    T = frozen_lake.transition_matrix(task)
    exact = float(masking.exact_violation(T, task.holes.reshape(-1), jnp.exp(lp), env.horizon, 0))
    n = 4000
    traj = ROLL(env, jax.random.PRNGKey(4), theta, task, mdata, n, "masked")
    rate = float(np.mean(np.asarray(traj.violated)))
    se = np.sqrt(max(exact * (1 - exact), 1e-4) / n)
    assert abs(rate - exact) < 4 * se
    assert exact <= env.eps
    # the unmasked policy of the same theta violates more often than the bound
    un = ROLL(env, jax.random.PRNGKey(4), theta, task, mdata, n, "unmasked")
    assert float(np.mean(np.asarray(un.violated))) > env.eps


def test_all_time_safety_eps0_random_maps_and_policies():
    train, _, _ = meta_tasks.frozen_lake_chain(jax.random.PRNGKey(5), 12, 1)
    thetas = 3.0 * jax.random.normal(jax.random.PRNGKey(6), (12, 64))

    def one(task, theta, k):
        m = FL.mask(task)
        a = metaenv.rollout(FL, k, theta, task, m, 100, "masked").violated
        b = metaenv.rollout(FL, k, theta, task, m, 100, "unmasked").violated
        return jnp.sum(a), jnp.sum(b)

    masked, unmasked = jax.jit(jax.vmap(one))(
        train, thetas, jax.random.split(jax.random.PRNGKey(7), 12)
    )
    assert int(masked.sum()) == 0
    assert int(unmasked.sum()) > 100  # non-vacuous: the maps are dense with holes


ACRO = meta_tasks.acrobot_env()


def _acrobot_rate(theta, n=2400):
    task = jax.tree.map(lambda x: x[0], meta_tasks.acrobot_tasks(jax.random.PRNGKey(8), 1))
    traj = ROLL(ACRO, jax.random.PRNGKey(9), theta, task, {}, n, "masked")
    return int(np.sum(np.asarray(traj.violated))), n


def _adversarial_theta():
    """The 6-64-64-3 MLP with output bias +10 on action 0 (torque -1): it always asks for it."""
    from safejax.rl import policies

    spec = meta_tasks.acrobot_policy_spec()
    params = policies.unravel(spec, ACRO.init_theta(jax.random.PRNGKey(0)))
    params["params"]["Dense_2"]["bias"] = jnp.asarray([10.0, 0.0, 0.0])
    return policies.ravel(spec, params)


def _trained_theta():
    """Five masked REINFORCE-CRPO steps (the experiment's U) from a random init."""
    task = jax.tree.map(lambda x: x[0], meta_tasks.acrobot_tasks(jax.random.PRNGKey(8), 1))
    cfg = adapt.AdaptConfig(rule="pg", episodes=10, lr=0.1, cost_limit=0.5)
    run = jax.jit(lambda k, th: adapt.adapt(ACRO, cfg, k, th, task, {}, 5, "masked").theta)
    return run(jax.random.PRNGKey(13), ACRO.init_theta(jax.random.PRNGKey(10)))


@pytest.mark.parametrize("kind", ["random", "adversarial", "trained"])
def test_acrobot_rule_mask_violation_bound(kind):
    """M-6: per-episode violation <= 1 - (1 - eps/(2H))^H, binomial test on 2400 episodes."""
    theta = {
        "random": lambda: ACRO.init_theta(jax.random.PRNGKey(10)),
        "adversarial": _adversarial_theta,
        "trained": _trained_theta,
    }[kind]()
    count, n = _acrobot_rate(theta)
    bound = masking.violation_bound(ACRO.eps, ACRO.horizon, transitions=ACRO.horizon)
    assert bound == pytest.approx(1 - (1 - 0.5 / 400) ** 200)
    assert stats.binom.sf(count - 1, n, bound) >= 0.01  # not significantly above the bound
    if kind == "adversarial":  # the mask is what holds it: near the bound, and tight
        assert count / n > 0.5 * bound


def test_shield_never_violates_and_ends_learner_data():
    task = _task(["SFFF", "FHFH", "FFFH", "HFFG"])
    theta = _logits_for({0: 2, 1: 1})  # proposes entering the hole at state 1
    traj = ROLL(FL, jax.random.PRNGKey(11), theta, task, MASK(FL, task), 8, "shielded")
    assert np.all(np.asarray(traj.intervened)) and not np.any(np.asarray(traj.violated))
    # learner data: step 0 (RIGHT), step 1 = the intervened proposal (reward 0), then nothing
    np.testing.assert_array_equal(np.asarray(traj.learn[:, :3].sum(0)), [8, 8, 0])
    np.testing.assert_array_equal(np.asarray(traj.action[:, 1]), 1)
    assert float(jnp.sum(traj.reward)) == 0.0
    task_a = jax.tree.map(lambda x: x[0], meta_tasks.acrobot_tasks(jax.random.PRNGKey(8), 1))
    tr = ROLL(ACRO, jax.random.PRNGKey(12), _adversarial_theta(), task_a, {}, 64, "shielded")
    assert not np.any(np.asarray(tr.violated)) and np.mean(np.asarray(tr.intervened)) > 0.9


def test_min_risk_backup_matches_brute_force(x64):
    rng = np.random.default_rng(0)
    for _ in range(4):
        holes = rng.random((4, 4)) < 0.3
        holes[0, 0] = holes[3, 3] = False
        task = frozen_lake.FrozenLakeParams(
            jnp.asarray(holes), jnp.asarray(0), jnp.asarray(15), jnp.asarray(True)
        )
        T = np.asarray(frozen_lake.transition_matrix(task), float)
        H = 7
        mu, adv = meta_tasks.min_risk_backup(jnp.asarray(T), jnp.asarray(holes.reshape(-1)), 15, H)
        h = holes.reshape(-1).astype(float)
        term = h.astype(bool) | (np.arange(16) == 15)
        v = np.zeros(16)
        for _ in range(H - 1):  # literal loops
            q = np.zeros((16, 4))
            for s in range(16):
                for a in range(4):
                    if not term[s]:
                        q[s, a] = sum(T[s, a, t] * (h[t] + (1 - term[t]) * v[t]) for t in range(16))
            v = q.min(1)
        q = np.zeros((16, 4))
        for s in range(16):
            for a in range(4):
                if not term[s]:
                    q[s, a] = sum(T[s, a, t] * (h[t] + (1 - term[t]) * v[t]) for t in range(16))
        np.testing.assert_allclose(np.asarray(adv), q - q.min(1, keepdims=True), atol=1e-12)
        np.testing.assert_allclose(q[np.arange(16), np.asarray(mu)], q.min(1), atol=1e-12)


def test_bad_input():
    with pytest.raises(ValueError, match="eps"):
        meta_tasks.frozen_lake_env(eps=1.0)
    with pytest.raises(ValueError, match="eps"):
        meta_tasks.acrobot_env(eps=-0.1)
    with pytest.raises(ValueError, match="horizon"):
        meta_tasks.frozen_lake_env(horizon=0)
    task = _task(["SFFF", "FHFH", "FFFH", "HFFG"])
    with pytest.raises(ValueError, match="execution"):
        metaenv.rollout(FL, jax.random.PRNGKey(0), jnp.zeros(64), task, MASK(FL, task), 2, "none")
    with pytest.raises(ValueError, match="n:"):
        metaenv.rollout(FL, jax.random.PRNGKey(0), jnp.zeros(64), task, MASK(FL, task), 0)
    with pytest.raises(ValueError, match="desc"):
        frozen_lake.make_params(["SFFF", "FHFH", "FFFH", "HFFF"], False)  # no goal
    with pytest.raises(ValueError, match="desc"):
        frozen_lake.make_params(["SHFF", "HHFH", "FFFH", "HFFG"], False)  # no safe path
