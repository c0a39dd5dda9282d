"""The Fig. 6.1 protocol shared by ``ch6_frozen_lake``, ``ch6_acrobot`` and ``ch6_zermelo``.

Each chunk is one seed: its training task sequence, its test tasks and, with common random
numbers (one key per seed for every method), one jitted ``rl.online.run`` per method (masked
FTLPP, Meta SRL, masked FTML, SAILR + FTLPP). A run is compiled once per (config, method) and
reused by every seed. Outputs per method: the left-panel curves at ``k = 0, eval_every, ..., K``
training tasks for ``0..eval_steps`` adaptation steps, the right-panel curve after ``K`` tasks
for ``0..final_steps`` steps, and the per-round training logs (returns, unsafe episodes,
episodes, env samples split into adaptation / evaluation / meta).

An experiment module defines a ``Config`` subclassing :class:`BaseConfig` (its defaults),
``family(config) -> MetaEnv`` and ``tasks(config, key) -> (train_tasks, test_tasks,
test_context_tasks)``.
"""

from __future__ import annotations

import dataclasses
import sys
from typing import Literal

import jax
import numpy as np

from experiments import progress
from experiments.config import check_at_least
from safejax.rl import adapt, ftlpp, online
from safejax.rl.baselines import ftml, meta_srl, sailr

METHODS = ("masked_ftlpp", "meta_srl", "masked_ftml", "sailr_ftlpp")
MASKED = ("masked_ftlpp", "masked_ftml")
JIT_SIMULATE = False  # every method's run jits itself


# Metrics that are nan by definition in small runs: paired p-values with fewer than 2 seeds (or
# equal samples) and the reward ratio when masked FTLPP's reward is 0.
NAN_METRICS = ("X2.reward_ratio_meta_srl_to_*", "X4.*p_value", "X3.*p_*", "X4.*p_reversed")


@dataclasses.dataclass(frozen=True)
class BaseConfig:
    """Settings of one Fig. 6.1 row (spec ch6 §4.2, §4.6; docs/choices.md E-rows).

    Attributes:
      train_seeds: seeds (one chunk each; spec A22: 5).
      K, n_test: training rounds (tasks) and test tasks.
      eval_every, eval_steps: left panels every ``eval_every`` tasks, ``0..eval_steps`` steps.
      final_steps: right panels after ``K`` tasks, ``0..final_steps`` steps.
      n_test_episodes: episodes per test task and adaptation step.
      methods: which of ``METHODS`` run.
      eps, horizon, gamma: mask level, horizon H, discount.
      condition_on: the context of the meta policy (previous task or current task).
      adapt_*: ``U`` (rule, episodes per step, step size, SARSA rate, CRPO cost limit d,
        steps per training round).
      n_eval: ``n_s0`` evaluation episodes per round.
      ftlpp_*: Alg. 11's SAC-v1 settings; ftml_*: masked FTML's; meta_srl_update: Meta SRL's.
    """

    train_seeds: int = 5
    K: int = 100
    n_test: int = 50
    eval_every: int = 5
    eval_steps: int = 1
    final_steps: int = 10
    n_test_episodes: int = 20
    methods: tuple[str, ...] = METHODS
    eps: float = 0.0
    horizon: int = 100
    gamma: float = 0.9
    condition_on: Literal["previous", "current"] = "previous"
    adapt_rule: Literal["tabular", "pg"] = "tabular"
    adapt_episodes: int = 5
    adapt_lr: float = 0.03
    adapt_critic_lr: float = 0.3
    adapt_cost_limit: float = 0.3
    adapt_steps: int = 1
    n_eval: int = 5
    ftlpp_n_grad: int = 5
    ftlpp_lr_zeta: float = 1e-3
    ftlpp_lr_q: float = 1e-3
    ftlpp_lr_v: float = 1e-3
    ftlpp_sigma0: float = 0.3
    ftlpp_alpha0: float = 3e-3
    ftlpp_hidden: tuple[int, ...] = (128, 128)
    ftlpp_q_hidden: tuple[int, ...] = (128, 128, 128)
    ftlpp_gamma_meta: float = 0.8
    ftlpp_nu: float = 0.01
    ftlpp_samples: int = 4
    ftml_n_meta: int = 5
    ftml_meta_batch: int = 5
    ftml_n_in: int = 5
    ftml_n_out: int = 5
    ftml_meta_lr: float = 1e-2
    meta_srl_update: Literal["visitation", "average", "last"] = "visitation"

    def __post_init__(self):
        check_at_least(self, ("train_seeds", "K", "n_test", "eval_every", "n_test_episodes"))
        check_at_least(self, ("horizon", "adapt_episodes", "n_eval", "ftlpp_n_grad"))
        check_at_least(self, ("ftml_n_meta", "ftml_meta_batch", "ftml_n_in", "ftml_n_out"))
        check_at_least(self, ("eval_steps", "final_steps", "adapt_steps"), 0)
        if self.K % self.eval_every:
            raise ValueError(
                f"eval_every: expected a divisor of K = {self.K}, got {self.eval_every}"
            )
        if not 0.0 <= self.eps < 1.0:
            raise ValueError(f"eps: expected a value in [0, 1), got {self.eps}")
        if not 0.0 < self.gamma < 1.0:
            raise ValueError(f"gamma: expected a value in (0, 1), got {self.gamma}")
        unknown = sorted(set(self.methods) - set(METHODS))
        if unknown or not self.methods:
            raise ValueError(f"methods: expected a non-empty subset of {METHODS}, got {unknown}")
        for name in ("adapt_lr", "ftlpp_lr_zeta", "ftlpp_alpha0", "ftlpp_sigma0", "ftml_meta_lr"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected > 0, got {getattr(self, name)}")

    def episode_bound(self) -> float:
        """The masked policy's per-episode violation bound (Prop. 6.5.2): at most eps/(2H)
        unsafe mass per step over the H - 1 transitions into S-bar, ``1 - (1 - eps/2H)^(2(H-1))``
        (<= eps)."""
        return 1.0 - (1.0 - self.eps / (2 * self.horizon)) ** (2 * (self.horizon - 1))

    def adapt_config(self) -> adapt.AdaptConfig:
        return adapt.AdaptConfig(
            self.adapt_rule,
            self.adapt_episodes,
            self.adapt_lr,
            self.adapt_critic_lr,
            self.adapt_cost_limit,
        ).check()

    def ftlpp_config(self) -> ftlpp.FTLPPConfig:
        return ftlpp.FTLPPConfig(
            hidden=self.ftlpp_hidden,
            q_hidden=self.ftlpp_q_hidden,
            lr_v=self.ftlpp_lr_v,
            lr_q=self.ftlpp_lr_q,
            lr_zeta=self.ftlpp_lr_zeta,
            nu=self.ftlpp_nu,
            gamma_meta=self.ftlpp_gamma_meta,
            n_grad=self.ftlpp_n_grad,
            n_samples=self.ftlpp_samples,
            alpha0=self.ftlpp_alpha0,
            sigma0=self.ftlpp_sigma0,
            n_eval=self.n_eval,
            capacity=self.K,
            adapt=self.adapt_config(),
            adapt_steps=self.adapt_steps,
        ).check()


def make_method(config: BaseConfig, env, name: str, template_task, ctx_dim: int):
    """The ``online.Method`` called ``name`` with the config's settings."""
    if name in ("masked_ftlpp", "sailr_ftlpp"):
        build = ftlpp.method if name == "masked_ftlpp" else sailr.method
        return build(env, config.ftlpp_config(), ctx_dim)
    if name == "meta_srl":
        cfg = meta_srl.MetaSRLConfig(
            config.adapt_config(), config.adapt_steps, config.n_eval, config.meta_srl_update
        )
        return meta_srl.method(env, cfg)
    cfg = ftml.FTMLConfig(
        adapt=config.adapt_config(),
        adapt_steps=config.adapt_steps,
        n_eval=config.n_eval,
        n_meta=config.ftml_n_meta,
        meta_batch=config.ftml_meta_batch,
        n_in=config.ftml_n_in,
        n_out=config.ftml_n_out,
        meta_lr=config.ftml_meta_lr,
        capacity=config.K,
    )
    return ftml.method(env, cfg, template_task)


_RUNS: dict = {}


def _compiled(module, config: BaseConfig, name: str, env, template):
    """One jitted ``key, train, test -> RunOutput`` per (experiment, config, method), built on
    the first seed's tasks (only their shapes enter) and reused by every later seed."""
    cache_key = (module.__name__, config, name, progress.active())
    if cache_key not in _RUNS:
        ctx_dim = int(jax.eval_shape(env.descriptor, template).shape[-1])
        method = make_method(config, env, name, template, ctx_dim)

        def go(key, train, test):
            return online.run(
                env,
                method,
                key,
                train,
                test,
                eval_every=config.eval_every,
                eval_steps=config.eval_steps,
                final_steps=config.final_steps,
                n_test_episodes=config.n_test_episodes,
                progress=progress.reporter(f"{name} rounds"),
            )

        _RUNS[cache_key] = jax.jit(go)
    return _RUNS[cache_key]


def num_chunks(config: BaseConfig) -> int:
    """One chunk per seed."""
    return config.train_seeds


def simulate_for(module_name: str):
    """The ``simulate(config, key, chunk, traced)`` of the experiment module ``module_name``."""

    def simulate(config, key, chunk, traced):
        del chunk, traced
        return simulate_seed(sys.modules[module_name], config, key)

    return simulate


def simulate_seed(module, config: BaseConfig, key) -> dict:
    """One seed (chunk): the task sequences, then every method's run on them (module doc)."""
    env = module.family(config)
    k_tasks, k_run = jax.random.split(key)
    train, test, test_ctx_tasks = module.tasks(config, k_tasks)
    ctx, next_ctx = online.contexts(env, train, config.condition_on)
    test_ctx = jax.vmap(env.descriptor)(test_ctx_tasks)
    template = jax.tree.map(lambda x: x[0], train)
    out = {}
    for name in config.methods:
        fn = _compiled(module, config, name, env, template)
        res = fn(k_run, (train, ctx, next_ctx), (test, test_ctx))
        out[name] = {
            "tasks_reward": np.asarray(res.vs_tasks.reward),
            "tasks_discounted": np.asarray(res.vs_tasks.discounted),
            "tasks_unsafe": np.asarray(res.vs_tasks.unsafe),
            "tasks_violations": np.asarray(res.vs_tasks.violations),
            "steps_reward": np.asarray(res.vs_steps.reward),
            "steps_discounted": np.asarray(res.vs_steps.discounted),
            "steps_unsafe": np.asarray(res.vs_steps.unsafe),
            "steps_violations": np.asarray(res.vs_steps.violations),
            "test_episodes": np.asarray(res.vs_steps.episodes),
            "round_ret": np.asarray(res.rounds.ret),
            "round_violations": np.asarray(res.rounds.violations),
            "round_episodes": np.asarray(res.rounds.episodes),
            "round_samples": np.asarray(res.rounds.samples),
        }
    return out
