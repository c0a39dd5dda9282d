"""PPO on our gymnax Acrobot, written as one jitted program (the PureJaxRL pattern).

The environment is ``safejax.envs.gymnax_mdps.Acrobot`` (the Ch. 6 Acrobot: the thesis reward
``y + 2`` per step and the episode ending on the unsafe action) under gymnax's ``LogWrapper``,
vmapped over ``num_envs`` copies; the whole training run (rollouts, GAE, clipped PPO epochs
over minibatches) is one ``jax.lax.scan`` inside ``jax.jit``, so it also vmaps over seeds.

Truncation by the time limit is not termination: the value target bootstraps from
``V(info["final_observation"])`` (the next observation before gymnax's auto-reset) and from 0
only when the episode was terminated.

    python examples/ppo_acrobot.py
"""

from __future__ import annotations

from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax
from gymnax.wrappers import LogWrapper

from safejax.envs import gymnax_mdps


class Config(NamedTuple):
    """PPO settings (the usual ones; ``num_updates`` rollouts of ``num_envs x num_steps``)."""

    num_envs: int = 16
    num_steps: int = 64
    num_updates: int = 40
    epochs: int = 4
    minibatches: int = 4
    lr: float = 2.5e-3
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2
    vf_coef: float = 0.5
    ent_coef: float = 0.01
    max_grad_norm: float = 0.5
    max_steps_in_episode: int = 100


class ActorCritic(nn.Module):
    """Two tanh layers of 64 for the policy logits and for the value."""

    n_actions: int

    @nn.compact
    def __call__(self, obs):
        def trunk(x):
            x = nn.tanh(nn.Dense(64)(x))
            return nn.tanh(nn.Dense(64)(x))

        logits = nn.Dense(self.n_actions)(trunk(obs))
        value = nn.Dense(1)(trunk(obs))[..., 0]
        return logits, value


class Transition(NamedTuple):
    obs: jax.Array
    action: jax.Array
    logp: jax.Array
    value: jax.Array
    reward: jax.Array
    terminated: jax.Array
    done: jax.Array
    boot: jax.Array  # V(s') of the step's next observation (before an auto-reset)
    ep_return: jax.Array
    ep_ended: jax.Array


def gae(batch: Transition, gamma: float, lam: float):
    """Advantages and value targets (T, N) by the backward GAE recursion; the trace is cut at
    every episode end and the bootstrap is 0 after a termination."""

    def back(carry, t):
        delta = t.reward + gamma * t.boot * (1.0 - t.terminated) - t.value
        adv = delta + gamma * lam * (1.0 - t.done) * carry
        return adv, adv

    _, adv = jax.lax.scan(back, jnp.zeros_like(batch.value[0]), batch, reverse=True)
    return adv, adv + batch.value


def make_train(cfg: Config):
    """``train(key) -> (params, mean completed-episode return per update (num_updates,))``."""
    env = LogWrapper(gymnax_mdps.Acrobot())
    env_params = env.default_params.replace(max_steps_in_episode=cfg.max_steps_in_episode)
    net = ActorCritic(env.num_actions)
    tx = optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.adam(cfg.lr, eps=1e-5))
    batch_size = cfg.num_envs * cfg.num_steps
    mb = batch_size // cfg.minibatches
    reset = jax.vmap(env.reset, in_axes=(0, None))
    step = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    def loss_fn(params, t: Transition, adv, target):
        logits, value = net.apply(params, t.obs)
        logp_all = jax.nn.log_softmax(logits)
        logp = jnp.take_along_axis(logp_all, t.action[:, None], -1)[:, 0]
        ratio = jnp.exp(logp - t.logp)
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        pg = -jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - cfg.clip, 1 + cfg.clip) * adv).mean()
        v_clip = t.value + jnp.clip(value - t.value, -cfg.clip, cfg.clip)
        vf = 0.5 * jnp.maximum((value - target) ** 2, (v_clip - target) ** 2).mean()
        entropy = -(jnp.exp(logp_all) * logp_all).sum(-1).mean()
        return pg + cfg.vf_coef * vf - cfg.ent_coef * entropy

    def rollout_step(carry, _):
        params, obs, state, key = carry
        key, k_act, k_env = jax.random.split(key, 3)
        logits, value = net.apply(params, obs)
        action = jax.random.categorical(k_act, logits)
        logp = jnp.take_along_axis(jax.nn.log_softmax(logits), action[:, None], -1)[:, 0]
        nobs, state, reward, term, trunc, info = step(
            jax.random.split(k_env, cfg.num_envs), state, action, env_params
        )
        # gymnax's final_observation is the step's own next observation (before any auto-reset)
        _, boot = net.apply(params, info["final_observation"])
        done = term | trunc
        f = jnp.float32
        t = Transition(
            obs, action, logp, value, reward.astype(f), term.astype(f), done.astype(f), boot,
            info["returned_episode_returns"], info["returned_episode"],
        )  # fmt: skip
        return (params, nobs, state, key), t

    def update(carry, _):
        params, opt_state, obs, state, key = carry
        (_, obs, state, key), batch = jax.lax.scan(
            rollout_step, (params, obs, state, key), None, length=cfg.num_steps
        )
        adv, target = gae(batch, cfg.gamma, cfg.gae_lambda)
        flat = jax.tree.map(lambda x: x.reshape((batch_size,) + x.shape[2:]), batch)
        adv, target = adv.reshape(-1), target.reshape(-1)

        def epoch(carry, key):
            params, opt_state = carry
            perm = jax.random.permutation(key, batch_size).reshape(cfg.minibatches, mb)

            def minibatch(carry, idx):
                params, opt_state = carry
                t = jax.tree.map(lambda x: x[idx], flat)
                grads = jax.grad(loss_fn)(params, t, adv[idx], target[idx])
                upd, opt_state = tx.update(grads, opt_state, params)
                return (optax.apply_updates(params, upd), opt_state), None

            return jax.lax.scan(minibatch, (params, opt_state), perm)[0], None

        key, k_epochs = jax.random.split(key)
        (params, opt_state), _ = jax.lax.scan(
            epoch, (params, opt_state), jax.random.split(k_epochs, cfg.epochs)
        )
        ended = batch.ep_ended.astype(jnp.float32)
        mean_return = (batch.ep_return * ended).sum() / jnp.maximum(ended.sum(), 1.0)
        return (params, opt_state, obs, state, key), mean_return

    def train(key):
        k_init, k_reset, key = jax.random.split(key, 3)
        obs, state = reset(jax.random.split(k_reset, cfg.num_envs), env_params)
        params = net.init(k_init, obs)
        carry = (params, tx.init(params), obs, state, key)
        (params, *_), returns = jax.lax.scan(update, carry, None, length=cfg.num_updates)
        return params, returns

    return train


def main(cfg: Config = Config(), seed: int = 0) -> dict:
    """Train once; the mean return of the episodes completed in the first and last 5 updates."""
    _, returns = jax.jit(make_train(cfg))(jax.random.PRNGKey(seed))
    returns = np.asarray(returns)
    out = {
        "returns": returns,
        "first": float(returns[:5].mean()),
        "last": float(returns[-5:].mean()),
    }
    print(f"mean episode return: first 5 updates {out['first']:.2f}, last 5 {out['last']:.2f}")
    return out


if __name__ == "__main__":
    main()
