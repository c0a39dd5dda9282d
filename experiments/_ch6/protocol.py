"""The Fig. 6.1 protocol shared by ``ch6_frozen_lake``, ``ch6_acrobot`` and ``ch6_zermelo``: the
settings (:class:`BaseConfig`), the methods and how each is built (:func:`make_method`); the
runs themselves are :mod:`experiments._ch6.run`.

Each chunk is one seed: its training task sequence, its test tasks and, with common random
numbers (one key per seed for every method), one jitted ``rl.online.run`` per method (masked
FTLPP, Meta SRL, masked FTML, SAILR + FTLPP, and FTLPP + revisits: masked FTLPP re-running past
tasks on the authors' schedule, ``ftlpp.Revisit``, every step counted as a meta sample). A run
is compiled once per (config, method) and reused by every seed. Outputs per method: the
left-panel curves at ``k = 0, eval_every, ..., K`` training tasks for ``0..eval_steps``
adaptation steps, the right-panel curve after ``K`` tasks for ``0..final_steps`` steps, and the
per-round training logs (returns, unsafe episodes, episodes, env samples split into adaptation /
evaluation / meta).

An experiment's ``problem`` module defines a ``Config`` subclassing :class:`BaseConfig` (its
defaults), ``family(config) -> MetaEnv`` and ``tasks(config, key) -> (train_tasks, test_tasks,
test_context_tasks)``; its ``run`` module sets
``simulate = experiments._ch6.run.simulate_for(problem)``.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from experiments.framework.config import check_at_least
from safejax.rl import adapt, ftlpp
from safejax.rl.meta_baselines import ftml, meta_srl, sailr

METHODS = ("masked_ftlpp", "meta_srl", "masked_ftml", "sailr_ftlpp", "ftlpp_revisits")
MASKED = ("masked_ftlpp", "masked_ftml", "ftlpp_revisits")
SIGMA0_RUN = "masked_ftlpp_sigma0_"  # + index into BaseConfig.sigma0_sweep

# Metrics that are nan by definition in small runs: paired p-values with fewer than 2 seeds (or
# equal samples), the reward ratio when masked FTLPP's reward is 0, and the matched-budget tests
# with one seed.
NAN_METRICS = (
    "X2.reward_ratio_meta_srl_to_*",
    "X4.*p_value",
    "X3.*p_*",
    "X4.*p_reversed",
    "reward_vs_samples.matched.*.p_value",  # one seed: no test
    "sigma0_sweep.*.improves_p_value",
)


# One source of each default: the library's own configs.
_ADAPT, _FTLPP, _FTML = adapt.AdaptConfig(), ftlpp.FTLPPConfig(), ftml.FTMLConfig()
_REVISIT = ftlpp.Revisit()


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
      sigma0_sweep: extra masked FTLPP runs with these initial exploration scales (ours; metrics
        key ``sigma0_sweep``, beside the ``ftlpp_sigma0`` of the main run).
      revisit_tasks, revisit_epochs: FTLPP + revisits' schedule (past tasks re-run per epoch,
        epochs per round; the authors': Frozen Lake 50 x 5, Acrobot 10 x 6).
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
    adapt_rule: Literal["tabular", "pg"] = _ADAPT.rule
    adapt_episodes: int = _ADAPT.episodes
    adapt_lr: float = _ADAPT.lr
    adapt_critic_lr: float = _ADAPT.critic_lr
    adapt_cost_limit: float = _ADAPT.cost_limit
    adapt_steps: int = _FTLPP.adapt_steps
    n_eval: int = _FTLPP.n_eval
    ftlpp_n_grad: int = _FTLPP.n_grad
    ftlpp_lr_zeta: float = _FTLPP.lr_zeta
    ftlpp_lr_q: float = _FTLPP.lr_q
    ftlpp_lr_v: float = _FTLPP.lr_v
    ftlpp_sigma0: float = _FTLPP.sigma0
    ftlpp_alpha0: float = _FTLPP.alpha0
    ftlpp_hidden: tuple[int, ...] = _FTLPP.hidden
    ftlpp_q_hidden: tuple[int, ...] = _FTLPP.q_hidden
    ftlpp_gamma_meta: float = _FTLPP.gamma_meta
    ftlpp_nu: float = _FTLPP.nu
    ftlpp_samples: int = _FTLPP.n_samples
    ftml_n_meta: int = _FTML.n_meta
    ftml_meta_batch: int = _FTML.meta_batch
    ftml_n_in: int = _FTML.n_in
    ftml_n_out: int = _FTML.n_out
    ftml_meta_lr: float = _FTML.meta_lr
    meta_srl_update: Literal["visitation", "average", "last"] = "visitation"
    revisit_tasks: int = _REVISIT.tasks
    revisit_epochs: int = _REVISIT.epochs
    sigma0_sweep: tuple[float, ...] = ()

    def __post_init__(self):
        check_at_least(self, ("train_seeds", "K", "n_test", "eval_every", "n_test_episodes"))
        check_at_least(self, ("horizon", "adapt_episodes", "n_eval", "ftlpp_n_grad"))
        check_at_least(self, ("ftml_n_meta", "ftml_meta_batch", "ftml_n_in", "ftml_n_out"))
        check_at_least(self, ("revisit_tasks", "revisit_epochs"))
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
        if not all(s > 0 for s in self.sigma0_sweep):
            raise ValueError(f"sigma0_sweep: expected values > 0, got {self.sigma0_sweep}")
        for name in ("adapt_lr", "ftlpp_lr_zeta", "ftlpp_alpha0", "ftlpp_sigma0", "ftml_meta_lr"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected > 0, got {getattr(self, name)}")

    def run_names(self) -> tuple[str, ...]:
        """The runs of a seed: ``methods``, then one masked FTLPP per ``sigma0_sweep`` value."""
        return self.methods + tuple(f"{SIGMA0_RUN}{i}" for i in range(len(self.sigma0_sweep)))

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

    def ftlpp_config(self, revisit: bool = False) -> ftlpp.FTLPPConfig:
        """Alg. 11's settings; with ``revisit`` the authors' re-runs of past tasks."""
        schedule = ftlpp.Revisit(self.revisit_tasks, self.revisit_epochs) if revisit else None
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
            revisit=schedule,
        ).check()


def make_method(config: BaseConfig, env, name: str, template_task, ctx_dim: int):
    """The ``online.Method`` called ``name`` with the config's settings."""
    if name in ("masked_ftlpp", "sailr_ftlpp"):
        build = ftlpp.method if name == "masked_ftlpp" else sailr.method
        return build(env, config.ftlpp_config(), ctx_dim)
    if name.startswith(SIGMA0_RUN):
        sigma0 = config.sigma0_sweep[int(name.removeprefix(SIGMA0_RUN))]
        return ftlpp.method(env, config.ftlpp_config()._replace(sigma0=sigma0), ctx_dim, name)
    if name == "ftlpp_revisits":
        cfg = config.ftlpp_config(revisit=True)
        return ftlpp.method(env, cfg, ctx_dim, name, task_template=template_task)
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


def num_chunks(config: BaseConfig) -> int:
    """One chunk per seed."""
    return config.train_seeds
