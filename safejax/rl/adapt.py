"""Within-task adaptation ``U`` of Ch. 6: one CRPO step from fresh episodes (spec §4.2, A11).

CRPO [199] alternates between improving the reward and reducing the cost: with ``J_c-hat`` the
fraction of the step's episodes with an unsafe accident (the Monte Carlo estimate of the chance
constraint (6.1b)), a step ascends the reward if ``J_c-hat <= d`` and descends the cost
otherwise. Two step rules:

* ``rule="tabular"`` (Frozen Lake, the authors' tabular CRPO): SARSA critics ``Q_r``, ``Q_c``
  (S, A) from zero, learning rate ``critic_lr``, over the episodes' transitions in order; then
  ``theta <- theta + lr Q_r / (1 - gamma)`` (reward step) or ``theta - lr Q_c / (1 - gamma)``
  (cost step) on the logits — the natural policy gradient of a tabular softmax policy.
* ``rule="pg"`` (Acrobot, and any neural policy): a REINFORCE step ``theta + lr g`` with
  ``g = grad_theta mean_t[ log pi(a_t | s_t) A_t ]``, ``A_t`` the return-to-go of the reward
  (or minus the cost) normalised over the batch. The step is differentiable in ``theta``
  (masked FTML differentiates through it).

Log-probabilities are the *executed* policy's: the masked ``pi_check`` under ``"masked"``
execution, ``pi_theta`` otherwise; only the learner's steps (``Trajectory.learn``) enter.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from safejax.rl import metaenv
from safejax.rl.metaenv import MetaEnv, Trajectory

__all__ = ["AdaptConfig", "crpo_step", "adapt", "returns_to_go", "pg_surrogate", "sarsa_critics"]

RULES = ("tabular", "pg")


class AdaptConfig(NamedTuple):
    """Settings of ``U`` (hashable, static under jit)."""

    rule: str = "tabular"  # "tabular" | "pg"
    episodes: int = 5  # episodes per step
    lr: float = 0.03  # alpha of the tabular step / step size of the PG step
    critic_lr: float = 0.3  # SARSA learning rate (tabular)
    cost_limit: float = 0.3  # d of CRPO

    def check(self) -> AdaptConfig:
        if self.rule not in RULES:
            raise ValueError(f"rule: expected one of {RULES}, got {self.rule!r}")
        if int(self.episodes) < 1:
            raise ValueError(f"episodes: expected an int >= 1, got {self.episodes!r}")
        if not float(self.lr) >= 0 or not 0 < float(self.critic_lr) <= 1:
            raise ValueError("lr, critic_lr: expected lr >= 0 and critic_lr in (0, 1]")
        if not float(self.cost_limit) >= 0:
            raise ValueError(f"cost_limit: expected >= 0, got {self.cost_limit!r}")
        return self


def returns_to_go(x, mask, gamma):
    """(n, H) discounted sums ``sum_{u >= t} gamma^(u-t) x_u mask_u`` along the last axis."""

    def body(acc, inp):
        xt, mt = inp
        acc = xt * mt + gamma * acc
        return acc, acc

    xm = x * mask
    xs = (jnp.swapaxes(xm, 0, 1)[::-1], jnp.swapaxes(mask, 0, 1)[::-1].astype(xm.dtype))
    _, out = jax.lax.scan(body, jnp.zeros(x.shape[:1], xm.dtype), xs)
    return jnp.swapaxes(out[::-1], 0, 1)


def pg_surrogate(env: MetaEnv, theta, traj: Trajectory, execution: str, signal):
    """``mean over learner steps of log pi_theta(a_t | s_t) * A_t`` with ``A_t`` the normalised
    return-to-go of ``signal`` (n, H); ``grad`` of it is the REINFORCE direction."""
    w = traj.learn.astype(jnp.float32)
    g = returns_to_go(signal, w, env.gamma)
    cnt = jnp.maximum(jnp.sum(w), 1.0)
    mean = jnp.sum(g * w) / cnt
    std = jnp.sqrt(jnp.sum(((g - mean) * w) ** 2) / cnt)
    adv = jax.lax.stop_gradient((g - mean) / (std + 1e-8))
    lp = metaenv.log_probs(env, theta, traj, execution)
    return jnp.sum(jnp.where(traj.learn, lp * adv, 0.0)) / cnt


def sarsa_critics(traj: Trajectory, n_states: int, n_actions: int, gamma, lr):
    """SARSA critics (Q_r, Q_c) (S, A) over the transitions of ``traj`` in order."""
    obs, act = traj.obs, traj.action
    learn = traj.learn
    nxt_obs = jnp.concatenate([obs[:, 1:], obs[:, -1:]], axis=1)
    nxt_act = jnp.concatenate([act[:, 1:], act[:, -1:]], axis=1)
    nxt_ok = jnp.concatenate([learn[:, 1:], jnp.zeros_like(learn[:, :1])], axis=1)
    flat = lambda x: x.reshape((-1,) + x.shape[2:])  # noqa: E731
    xs = tuple(flat(x) for x in (obs, act, traj.reward, traj.cost, nxt_obs, nxt_act, nxt_ok, learn))

    def body(q, inp):
        s, a, r, c, s2, a2, ok, on = inp
        target = jnp.stack([r, c]) + gamma * ok * q[:, s2, a2]
        new = q[:, s, a] + lr * (target - q[:, s, a])
        return q.at[:, s, a].set(jnp.where(on, new, q[:, s, a])), None

    q0 = jnp.zeros((2, n_states, n_actions), jnp.float32)
    q, _ = jax.lax.scan(body, q0, xs)
    return q[0], q[1]


def crpo_step(env: MetaEnv, cfg: AdaptConfig, theta, traj: Trajectory, execution: str):
    """One CRPO step of ``U`` from the episodes ``traj`` (module doc). Returns ``theta'``."""
    j_c = jnp.mean(traj.violated.astype(jnp.float32))
    reward_step = j_c <= cfg.cost_limit
    if cfg.rule == "tabular":
        n_states = env.n_theta // env.n_actions
        q_r, q_c = sarsa_critics(traj, n_states, env.n_actions, env.gamma, cfg.critic_lr)
        direction = jnp.where(reward_step, q_r, -q_c).reshape(-1) / (1.0 - env.gamma)
        return theta + cfg.lr * jax.lax.stop_gradient(direction)
    signal = jnp.where(reward_step, traj.reward, -traj.cost)
    g = jax.grad(pg_surrogate, argnums=1)(env, theta, traj, execution, signal)
    return theta + cfg.lr * g


class Adapted(NamedTuple):
    """Result of ``n`` adaptation steps."""

    theta: jax.Array  # (n_theta,) the adapted parameter
    violations: jax.Array  # () int32 unsafe episodes among the adaptation rollouts
    episodes: jax.Array  # () int32 adaptation episodes


def adapt(env: MetaEnv, cfg: AdaptConfig, key, theta, task, mdata, steps: int, execution: str):
    """Ch. 6, Alg. 11: ``steps`` CRPO steps from ``theta`` on ``task``, each on ``cfg.episodes``
    fresh episodes (``U(theta-hat; tau)`` of line 4). Returns ``Adapted``."""

    def body(carry, k):
        th, viol = carry
        traj = metaenv.rollout(env, k, th, task, mdata, cfg.episodes, execution)
        th = crpo_step(env, cfg, th, traj, execution)
        return (th, viol + jnp.sum(traj.violated.astype(jnp.int32))), None

    init = (theta, jnp.asarray(0, jnp.int32))
    if steps == 0:
        return Adapted(theta, init[1], init[1])
    (theta, viol), _ = jax.lax.scan(body, init, jax.random.split(key, steps))
    return Adapted(theta, viol, jnp.asarray(steps * cfg.episodes, jnp.int32))
