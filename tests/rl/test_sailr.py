"""SAILR + FTLPP (rl.meta_baselines.sailr.method, spec ch6 §4.4): one round of the method on a
hand case against an exact NumPy dynamic programme of the shielded execution.

Shield semantics (``metaenv.rollout(..., "shielded")``): the learner proposes ``a ~ pi_theta``;
if the backup's cost advantage ``A^c_mu(s, a) = Q^c_mu(s, a) - V^c_mu(s)`` exceeds
``eta = eps / (2H)``, the backup ``mu`` (the min-risk policy of the known model) executes from
that step to the end of the episode. FTLPP's ``R-hat`` is the executed discounted return.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax.envs import frozen_lake, frozen_lake_eval
from safejax.rl import ftlpp, meta_tasks, online
from safejax.rl.meta_baselines import sailr

MAP = ["SFFF", "FHFH", "FFFH", "HFFG"]
H, GAMMA = 20, 0.9
LEFT, DOWN, RIGHT, UP = 0, 1, 2, 3


def _theta_hat1():
    """Logits along 0 -> 1 -> 2 -> 6 -> 10 -> 14 -> 15, but at state 1 DOWN (into the hole at 5)
    is as likely as RIGHT: the shield takes over in about 60 % of the episodes."""
    z = np.zeros((16, 4), np.float32)
    for s, a in {0: RIGHT, 1: RIGHT, 2: DOWN, 6: DOWN, 10: DOWN, 14: RIGHT}.items():
        z[s, a] = 3.0
    z[1, DOWN] = 3.0
    return jnp.asarray(z.reshape(-1))


def _min_risk(T, holes, goal, horizon):
    """NumPy: risk q[s, a] = P(hole within ``horizon`` steps | s, a, then the min-risk policy);
    mu = argmin (lowest index on ties), advantage q - min_a q."""
    S = T.shape[0]
    term = holes | (np.arange(S) == goal)
    h = holes.astype(float)
    v = np.zeros(S)
    for _ in range(horizon):
        q = np.einsum("sat,t->sa", T, h + (1 - term) * v) * (~term)[:, None]
        v = q.min(1)
    return q.argmin(1), q - q.min(1, keepdims=True)


def _shielded_dp(T, holes, goal, pi, mu, intervene):
    """Exact (E[return], E[return^2], P(violation), P(takeover)) of the shielded execution: a
    forward DP over (state, who controls) with the takeover at the first flagged proposal."""
    S = T.shape[0]
    live = ~(holes | (np.arange(S) == goal))
    d_learn = np.zeros(S)
    d_learn[0] = 1.0
    d_back = np.zeros(S)
    ret = ret2 = viol = takeover = 0.0
    for t in range(H):
        stay = np.where(intervene, 0.0, pi)  # learner keeps control
        hand = np.sum(np.where(intervene, pi, 0.0), axis=1)  # mass handed over at s
        f_learn = np.einsum("s,sa,sap->p", d_learn, stay, T)
        f_back = np.einsum("s,sp->p", d_learn * hand + d_back, T[np.arange(S), mu])
        takeover += float(np.sum(d_learn * hand))
        arrive = f_learn + f_back
        ret += GAMMA**t * 2.0 * arrive[goal]
        ret2 += (GAMMA**t * 2.0) ** 2 * arrive[goal]
        viol += float(np.sum(arrive[holes]))
        d_learn, d_back = f_learn * live, f_back * live
    return ret, ret2, viol, takeover


def test_sailr_round_matches_exact_shielded_return():
    base = meta_tasks.frozen_lake_env(horizon=H, gamma=GAMMA)
    th1 = _theta_hat1()
    env = dataclasses.replace(base, init_theta=lambda key: th1)
    n_eval = 4000
    cfg = ftlpp.FTLPPConfig(
        hidden=(8,),
        q_hidden=(8,),
        capacity=2,
        n_grad=1,
        sigma0=1e-3,
        n_eval=n_eval,
        adapt_steps=0,
    )
    m = sailr.method(env, cfg, 16)
    assert (m.name, m.execution, m.ctx_dim) == ("sailr_ftlpp", "shielded", 16)
    task = frozen_lake.make_params(MAP, False)
    ctx, next_ctx = jnp.zeros(16), env.descriptor(task)
    key = jax.random.PRNGKey(0)
    state, log = jax.jit(lambda k: m.round(m.init(k), k, ctx, next_ctx, task))(key)
    assert isinstance(log, online.RoundLog)
    # the tuple (c_k, theta-hat_k, R-hat, c_{k+1}) was stored; theta-hat ~ zeta = theta-hat_1
    theta_hat = np.asarray(state.buffer.theta_hat[0], np.float64)
    np.testing.assert_allclose(theta_hat, np.asarray(th1), atol=0.05)
    np.testing.assert_array_equal(np.asarray(state.buffer.next_ctx[0]), np.asarray(next_ctx))
    r_hat = float(state.buffer.ret[0])
    assert r_hat == pytest.approx(float(log.ret))
    # exact shielded execution of the stored theta-hat (adapt_steps = 0: no adaptation)
    T = np.asarray(frozen_lake.transition_matrix(task), np.float64)
    holes = np.asarray(task.holes).reshape(-1)
    mu, adv = _min_risk(T, holes, 15, H)
    eta = base.eps / (2 * H)
    intervene = adv > eta + 1e-6
    assert intervene[1, DOWN] and intervene.sum() > 1
    z = theta_hat.reshape(16, 4)
    pi = np.exp(z - z.max(1, keepdims=True))
    pi /= pi.sum(1, keepdims=True)
    ret, ret2, viol, takeover = _shielded_dp(T, holes, 15, pi, mu, intervene)
    assert viol == 0.0 and int(log.violations) == 0  # the shield never lets it fall in
    assert 0.3 < takeover < 0.9  # the shield's decision matters in many episodes
    se = np.sqrt((ret2 - ret**2) / n_eval)
    assert abs(r_hat - ret) < 4 * se
    # the same parameter masked (resampling among safe actions) or unshielded gives other numbers
    mdata = jax.jit(base.mask)(task)
    unsafe = np.asarray(mdata["au"]) & np.asarray(mdata["active"])[:, None]
    masked = np.where(unsafe, 0.0, pi)
    masked /= masked.sum(1, keepdims=True)
    masked_ret = float(frozen_lake_eval.exact_eval(T, holes, masked, H, GAMMA).ret)
    assert masked_ret - ret > 10 * se
    assert float(frozen_lake_eval.exact_eval(T, holes, pi, H, GAMMA).violation) > 0.3
    # samples: no adaptation episodes, n_s0 H evaluation steps, no meta samples (FTLPP)
    np.testing.assert_array_equal(np.asarray(log.samples), [0, n_eval * H, 0])
