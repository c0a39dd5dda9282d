"""Ch. 6, Sec. 6.6: masked FTML [168] (Finn et al., ICML 2019) with the Alg. 12 mask
(spec ch6 §4.4, A20).

Follow the Meta Leader: after adapting and evaluating on task ``tau_k`` (masked, as FTLPP), the
task joins a buffer of all past tasks, and ``n_meta`` meta steps follow. Each samples
``meta_batch`` buffered tasks (uniformly, with replacement) and re-queries their simulators:
``n_in`` masked episodes at ``theta-hat`` give the adapted ``theta'_i = U(theta-hat)`` (the same
CRPO step as at test time, differentiated through with ``jax.grad`` — MAML-RL; for the tabular
step ``d theta' / d theta-hat = I``, i.e. first-order MAML), ``n_out`` masked episodes at
``theta'_i`` give the outer REINFORCE surrogate ``L_i``; ``theta-hat`` takes an Adam step on
``-mean_i L_i``. Those episodes are the method's *meta* samples (claim C3), counted per round as
``n_meta * meta_batch * (n_in + n_out) * H``. FTML does not condition on the task.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

from safejax import buffers
from safejax.rl import adapt as _adapt
from safejax.rl import metaenv, online
from safejax.rl.metaenv import MetaEnv

__all__ = ["FTMLConfig", "FTMLState", "init", "meta_loss", "round_step", "method"]


class FTMLConfig(NamedTuple):
    """Settings (hashable)."""

    adapt: _adapt.AdaptConfig = _adapt.AdaptConfig()
    adapt_steps: int = 1
    n_eval: int = 5
    n_meta: int = 5  # meta steps per round
    meta_batch: int = 5  # past tasks per meta step
    n_in: int = 5  # episodes of the inner step
    n_out: int = 5  # episodes of the outer surrogate
    meta_lr: float = 1e-2
    capacity: int = 100  # buffer of past tasks (a ring: the oldest task goes when full)

    def check(self) -> FTMLConfig:
        for name in ("n_eval", "n_meta", "meta_batch", "n_in", "n_out", "capacity"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}: expected an int >= 1, got {getattr(self, name)!r}")
        if not float(self.meta_lr) > 0:
            raise ValueError(f"meta_lr: expected > 0, got {self.meta_lr!r}")
        self.adapt.check()
        return self


class FTMLState(NamedTuple):
    theta_hat: jax.Array  # (n_theta,)
    opt: Any  # Adam state
    tasks: Any  # buffered tasks, leading axis capacity
    size: jax.Array  # () int32 tasks in the buffer


def init(env: MetaEnv, cfg: FTMLConfig, task_template, key) -> FTMLState:
    """Initial meta parameter and an empty task buffer shaped like ``task_template`` (only its
    shapes and dtypes are used)."""
    theta = env.init_theta(key)
    tasks = jax.tree.map(
        lambda x: jnp.zeros((cfg.capacity,) + jnp.shape(x), jnp.asarray(x).dtype), task_template
    )
    opt = optax.adam(cfg.meta_lr).init(theta)
    return FTMLState(theta, opt, tasks, jnp.asarray(0, jnp.int32))


def meta_loss(env: MetaEnv, cfg: FTMLConfig, theta_hat, task, key):
    """``-L_i``: minus the outer REINFORCE surrogate after the differentiable inner step."""
    k_in, k_out = jax.random.split(key)
    mdata = env.mask(task)
    frozen = jax.lax.stop_gradient(theta_hat)
    traj_in = metaenv.rollout(env, k_in, frozen, task, mdata, cfg.n_in, "masked")
    theta_i = _adapt.crpo_step(env, cfg.adapt, theta_hat, traj_in, "masked")
    traj_out = metaenv.rollout(
        env, k_out, jax.lax.stop_gradient(theta_i), task, mdata, cfg.n_out, "masked"
    )
    sur = _adapt.pg_surrogate(env, theta_i, traj_out, "masked", traj_out.reward)
    viol = jnp.sum(traj_in.violated.astype(jnp.int32)) + jnp.sum(
        traj_out.violated.astype(jnp.int32)
    )
    return -sur, viol


def round_step(env: MetaEnv, cfg: FTMLConfig, state: FTMLState, key, ctx, next_ctx, task):
    """Adapt and evaluate (masked), buffer the task, ``n_meta`` meta steps."""
    del ctx, next_ctx
    k_ad, k_ev, k_meta = jax.random.split(key, 3)
    mdata = env.mask(task)
    ad = _adapt.adapt(env, cfg.adapt, k_ad, state.theta_hat, task, mdata, cfg.adapt_steps, "masked")
    ev = metaenv.rollout(env, k_ev, ad.theta, task, mdata, cfg.n_eval, "masked")
    tasks = buffers.push(state.tasks, state.size, task)
    size = state.size + 1
    valid = buffers.valid(size, cfg.capacity)
    opt = optax.adam(cfg.meta_lr)

    def meta_step(carry, k):
        theta, s = carry
        k_idx, k_loss = jax.random.split(k)
        idx = jax.random.choice(k_idx, cfg.capacity, (cfg.meta_batch,), p=valid / jnp.sum(valid))
        batch = jax.tree.map(lambda b: b[idx], tasks)
        keys = jax.random.split(k_loss, cfg.meta_batch)

        def total(th):
            loss, viol = jax.vmap(lambda t, kk: meta_loss(env, cfg, th, t, kk))(batch, keys)
            return jnp.mean(loss), jnp.sum(viol)

        g, viol = jax.grad(total, has_aux=True)(theta)
        upd, s = opt.update(g, s, theta)
        return (optax.apply_updates(theta, upd), s), viol

    (theta, opt_state), viol_meta = jax.lax.scan(
        meta_step, (state.theta_hat, state.opt), jax.random.split(k_meta, cfg.n_meta)
    )
    H = env.horizon
    meta_eps = cfg.n_meta * cfg.meta_batch * (cfg.n_in + cfg.n_out)
    samples = jnp.asarray([ad.episodes * H, cfg.n_eval * H, meta_eps * H], jnp.int32)
    viol = ad.violations + jnp.sum(ev.violated.astype(jnp.int32)) + jnp.sum(viol_meta)
    log = online.RoundLog(jnp.mean(ev.ret), viol, ad.episodes + cfg.n_eval + meta_eps, samples)
    return FTMLState(theta, opt_state, tasks, size), log


def _meta_param(state: FTMLState, ctx):
    del ctx
    return state.theta_hat


def method(env: MetaEnv, cfg: FTMLConfig, task_template, name: str = "masked_ftml"):
    """Masked FTML as an ``online.Method`` (``task_template``: one task, for the buffer)."""
    cfg = cfg.check()
    return online.Method(
        name=name,
        execution="masked",
        adapt=cfg.adapt,
        init=functools.partial(init, env, cfg, task_template),
        round=functools.partial(round_step, env, cfg),
        meta_param=_meta_param,
    )
