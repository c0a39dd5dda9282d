"""Ch. 6, Sec. 6.6: Meta SRL [172] (Khattar et al., ICLR 2023) as the Fig. 6.1 baseline
(spec ch6 §4.4, A18).

Within a task: CRPO adaptation **without** the mask (``execution="unmasked"``). Meta update
after task ``k``:

* ``meta_update="visitation"`` (tabular policies): ``pi-hat_{k+1}(. | s) = sum_{i<=k} d_i(s)
  pi_i(. | s) / sum_{i<=k} d_i(s)`` with ``d_i`` the empirical state-visitation frequency of
  adapted policy ``i`` from its evaluation episodes (no extra samples); states never visited keep
  the previous meta logits; back to logits by ``log``.
* ``meta_update="average"`` (neural policies, the thesis's weighted average read in parameter
  space with equal weights): ``theta-hat_{k+1} = (1 / k) sum_{i<=k} theta_i``, the running mean
  of the adapted parameters (a mixture of networks would need every past policy at run time).
* ``meta_update="last"`` (neural policies, the authors' Acrobot code): the last adapted policy.

Meta SRL does not condition on the task (``meta_param`` ignores the context).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from safejax.rl import adapt as _adapt
from safejax.rl import metaenv, online
from safejax.rl.metaenv import MetaEnv

__all__ = ["MetaSRLConfig", "MetaSRLState", "init", "round_step", "meta_param", "method"]

UPDATES = ("visitation", "average", "last")


class MetaSRLConfig(NamedTuple):
    """Settings (hashable)."""

    adapt: _adapt.AdaptConfig = _adapt.AdaptConfig()
    adapt_steps: int = 1
    n_eval: int = 5
    meta_update: str = "visitation"

    def check(self) -> MetaSRLConfig:
        if self.meta_update not in UPDATES:
            raise ValueError(f"meta_update: expected one of {UPDATES}, got {self.meta_update!r}")
        if int(self.n_eval) < 1 or int(self.adapt_steps) < 0:
            raise ValueError("n_eval, adapt_steps: expected n_eval >= 1 and adapt_steps >= 0")
        self.adapt.check()
        return self


class MetaSRLState(NamedTuple):
    theta_hat: jax.Array  # (n_theta,)
    num: jax.Array  # (S, A) sum_i d_i(s) pi_i(a | s)   (visitation update)
    den: jax.Array  # (S,) sum_i d_i(s); (1,) the number of adapted policies averaged (average)


def _n_states(env: MetaEnv) -> int:
    return env.n_theta // env.n_actions


def init(env: MetaEnv, cfg: MetaSRLConfig, key) -> MetaSRLState:
    """Initial meta parameter ``env.init_theta(key)`` and empty visitation sums."""
    S = _n_states(env) if cfg.meta_update == "visitation" else 1
    return MetaSRLState(
        env.init_theta(key),
        jnp.zeros((S, env.n_actions), jnp.float32),
        jnp.zeros((S,), jnp.float32),
    )


def _visitation(env: MetaEnv, traj: metaenv.Trajectory):
    S = _n_states(env)
    counts = jnp.sum(jax.nn.one_hot(traj.obs, S) * traj.learn[..., None], axis=(0, 1))
    return counts / jnp.maximum(jnp.sum(counts), 1.0)


def round_step(env: MetaEnv, cfg: MetaSRLConfig, state: MetaSRLState, key, ctx, next_ctx, task):
    """Adapt (unmasked CRPO), evaluate, meta update. Returns ``(state, online.RoundLog)``."""
    del ctx, next_ctx
    k_ad, k_ev = jax.random.split(key)
    mdata = env.mask(task)
    ad = _adapt.adapt(
        env, cfg.adapt, k_ad, state.theta_hat, task, mdata, cfg.adapt_steps, "unmasked"
    )
    ev = metaenv.rollout(env, k_ev, ad.theta, task, mdata, cfg.n_eval, "unmasked")
    if cfg.meta_update == "visitation":
        S = _n_states(env)
        d = _visitation(env, ev)
        pi = jax.nn.softmax(ad.theta.reshape(S, env.n_actions), axis=-1)
        num = state.num + d[:, None] * pi
        den = state.den + d
        mix = jnp.log(jnp.maximum(num / jnp.maximum(den, 1e-30)[:, None], 1e-12))
        old = state.theta_hat.reshape(S, env.n_actions)
        theta_hat = jnp.where((den > 0)[:, None], mix, old).reshape(-1)
        state = MetaSRLState(theta_hat, num, den)
    elif cfg.meta_update == "average":
        count = state.den[0]
        mean = state.theta_hat + (ad.theta - state.theta_hat) / (count + 1.0)
        state = state._replace(theta_hat=jnp.where(count > 0, mean, ad.theta), den=state.den + 1.0)
    else:
        state = state._replace(theta_hat=ad.theta)
    H = env.horizon
    samples = jnp.asarray([ad.episodes * H, cfg.n_eval * H, 0], jnp.int32)
    viol = ad.violations + jnp.sum(ev.violated.astype(jnp.int32))
    ret = jnp.mean(ev.ret)
    return state, online.RoundLog(ret, viol, ad.episodes + cfg.n_eval, samples)


def meta_param(state: MetaSRLState, ctx):
    """The meta parameter (the context is not used)."""
    del ctx
    return state.theta_hat


def method(env: MetaEnv, cfg: MetaSRLConfig, name: str = "meta_srl") -> online.Method:
    """Meta SRL as an ``online.Method``."""
    cfg = cfg.check()
    return online.Method(
        name=name,
        execution="unmasked",
        adapt=cfg.adapt,
        init=functools.partial(init, env, cfg),
        round=functools.partial(round_step, env, cfg),
        meta_param=meta_param,
    )
