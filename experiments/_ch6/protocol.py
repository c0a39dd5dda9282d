"""The Fig. 6.1 protocol shared by ``ch6_frozen_lake``, ``ch6_acrobot`` and ``ch6_zermelo``: the
settings (:class:`BaseConfig`) and the methods, one table ``METHODS`` of :class:`MethodSpec`
(how each is built, its label and line style, whether it is masked); the runs themselves are
:mod:`experiments._ch6.run`.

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
import functools
from collections.abc import Callable, Mapping
from typing import Any, Literal

from experiments.framework.config import FIXED, check_at_least, check_nested, get_path
from safejax.rl import ftlpp
from safejax.rl.adapt import AdaptConfig
from safejax.rl.ftlpp import FTLPPConfig, Revisit
from safejax.rl.meta_baselines import ftml, meta_srl, sailr
from safejax.rl.meta_baselines.ftml import FTMLConfig
from safejax.rl.meta_baselines.meta_srl import MetaSRLConfig


@dataclasses.dataclass(frozen=True)
class MethodSpec:
    """One method of the Fig. 6.1 comparison.

    Attributes:
      build: ``build(config, env, name, template_task, ctx_dim) -> online.Method`` with the
        config's settings (``name`` names the run, ``template_task`` is one task pytree,
        ``ctx_dim`` the context size).
      label: its name in the figures and the report.
      style: matplotlib line style and marker, so curves that coincide (e.g. every method at
        zero unsafe rate) stay told apart.
      masked: whether it runs the masked policy: the all-time safety claims (X-1, X-2) and the
        per-episode bound apply to it.
    """

    build: Callable[..., Any]
    label: str
    style: Mapping[str, Any]
    masked: bool


def _masked_ftlpp(config, env, name, template, ctx_dim, sigma0=None):
    cfg = config.ftlpp if sigma0 is None else config.ftlpp._replace(sigma0=sigma0)
    return ftlpp.method(env, cfg, ctx_dim, name)


def _sailr_ftlpp(config, env, name, template, ctx_dim):
    return sailr.method(env, config.ftlpp, ctx_dim, name)


def _ftlpp_revisits(config, env, name, template, ctx_dim):
    cfg = config.ftlpp._replace(revisit=config.revisit)
    return ftlpp.method(env, cfg, ctx_dim, name, task_template=template)


def _meta_srl(config, env, name, template, ctx_dim):
    return meta_srl.method(env, config.meta_srl)


def _masked_ftml(config, env, name, template, ctx_dim):
    return ftml.method(env, config.ftml, template)


METHODS = {
    "masked_ftlpp": MethodSpec(_masked_ftlpp, "masked FTLPP", {"ls": "-", "marker": "o"}, True),
    "meta_srl": MethodSpec(_meta_srl, "Meta SRL", {"ls": "--", "marker": "s"}, False),
    "masked_ftml": MethodSpec(_masked_ftml, "masked FTML", {"ls": "-.", "marker": "^"}, True),
    "sailr_ftlpp": MethodSpec(_sailr_ftlpp, "SAILR + FTLPP", {"ls": ":", "marker": "D"}, False),
    "ftlpp_revisits": MethodSpec(
        _ftlpp_revisits, "FTLPP + revisits", {"ls": (0, (5, 1, 1, 1)), "marker": "v"}, True
    ),
}
_SIGMA0_RUN = "masked_ftlpp_sigma0_"  # + index into BaseConfig.sigma0_sweep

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

# The keys of the methods' library configs that the protocol sets (config.FIXED): every
# method adapts with the same U, steps and evaluation episodes; the buffers hold K tasks.
_SHARED = {k: f"set from {k}, shared by every method" for k in ("adapt", "adapt_steps", "n_eval")}
_FIXED = {
    "ftlpp": {
        **_SHARED,
        "capacity": "set from K",
        "execution": "set by the method: sailr_ftlpp is shielded",
        "revisit": "set from revisit for the ftlpp_revisits method",
    },
    "ftml": {**_SHARED, "capacity": "set from K"},
    "meta_srl": _SHARED,
}


def settings(name: Literal["ftlpp", "ftml", "meta_srl"], default):
    """The config field of a method's library settings (``ftlpp``, ``ftml``, ``meta_srl``) with
    ``default``: the keys the protocol sets itself are marked ``config.FIXED``."""
    return dataclasses.field(default=default, metadata={FIXED: _FIXED[name]})


_FTLPP = FTLPPConfig()  # one source of each default: the library's own configs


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
      adapt: ``U`` of every method (``adapt.AdaptConfig``: rule, episodes per step, step size,
        SARSA rate, CRPO cost limit d).
      adapt_steps: ``U`` steps per training round (every method).
      n_eval: ``n_s0`` evaluation episodes per round (every method).
      ftlpp: Alg. 11's settings (``ftlpp.FTLPPConfig``; masked FTLPP, SAILR + FTLPP, FTLPP +
        revisits); its adapt, adapt_steps, n_eval come from the keys above, its buffer holds K.
      ftml: masked FTML's settings (``ftml.FTMLConfig``; the shared keys as for ftlpp).
      meta_srl: Meta SRL's (``meta_srl.MetaSRLConfig``: its ``meta_update``).
      revisit: FTLPP + revisits' schedule (``ftlpp.Revisit``: past tasks re-run per epoch,
        epochs per round; the authors': Frozen Lake 50 x 5, Acrobot 10 x 6).
      sigma0_sweep: extra masked FTLPP runs with these initial exploration scales (ours; metrics
        key ``sigma0_sweep``, beside the ``ftlpp.sigma0`` of the main run).
    """

    train_seeds: int = 5
    K: int = 100
    n_test: int = 50
    eval_every: int = 5
    eval_steps: int = 1
    final_steps: int = 10
    n_test_episodes: int = 20
    methods: tuple[str, ...] = tuple(METHODS)
    eps: float = 0.0
    horizon: int = 100
    gamma: float = 0.9
    condition_on: Literal["previous", "current"] = "previous"
    adapt: AdaptConfig = AdaptConfig()
    adapt_steps: int = _FTLPP.adapt_steps
    n_eval: int = _FTLPP.n_eval
    ftlpp: FTLPPConfig = settings("ftlpp", _FTLPP)
    ftml: FTMLConfig = settings("ftml", FTMLConfig())
    meta_srl: MetaSRLConfig = settings("meta_srl", MetaSRLConfig())
    revisit: Revisit = Revisit()
    sigma0_sweep: tuple[float, ...] = ()

    def __post_init__(self):
        check_at_least(self, ("train_seeds", "K", "n_test", "eval_every", "n_test_episodes"))
        check_at_least(self, ("horizon", "adapt.episodes", "n_eval", "ftlpp.n_grad"))
        check_at_least(self, ("ftml.n_meta", "ftml.meta_batch", "ftml.n_in", "ftml.n_out"))
        check_at_least(self, ("revisit.tasks", "revisit.epochs"))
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
            listed = tuple(METHODS)
            raise ValueError(f"methods: expected a non-empty subset of {listed}, got {unknown}")
        if not all(s > 0 for s in self.sigma0_sweep):
            raise ValueError(f"sigma0_sweep: expected values > 0, got {self.sigma0_sweep}")
        for name in ("adapt.lr", "ftlpp.lr_zeta", "ftlpp.alpha0", "ftlpp.sigma0", "ftml.meta_lr"):
            if not get_path(self, name) > 0:
                raise ValueError(f"{name}: expected > 0, got {get_path(self, name)}")
        shared = dict(
            adapt=check_nested("adapt", self.adapt),
            adapt_steps=self.adapt_steps,
            n_eval=self.n_eval,
        )
        main = self.ftlpp._replace(**shared, capacity=self.K, execution="masked", revisit=None)
        object.__setattr__(self, "ftlpp", check_nested("ftlpp", main))
        object.__setattr__(
            self, "ftml", check_nested("ftml", self.ftml._replace(**shared, capacity=self.K))
        )
        object.__setattr__(
            self, "meta_srl", check_nested("meta_srl", self.meta_srl._replace(**shared))
        )

    def episode_bound(self) -> float:
        """The masked policy's per-episode violation bound (Prop. 6.5.2): at most eps/(2H)
        unsafe mass per step over the H - 1 transitions into S-bar, ``1 - (1 - eps/2H)^(2(H-1))``
        (<= eps)."""
        return 1.0 - (1.0 - self.eps / (2 * self.horizon)) ** (2 * (self.horizon - 1))


def sigma0_runs(config: BaseConfig) -> dict[str, float]:
    """The extra masked FTLPP runs of ``sigma0_sweep``: run name -> its ``ftlpp.sigma0``."""
    return {f"{_SIGMA0_RUN}{i}": s for i, s in enumerate(config.sigma0_sweep)}


def runs(config: BaseConfig) -> dict[str, MethodSpec]:
    """The runs of a seed, name -> spec: ``methods``, then masked FTLPP at each
    ``sigma0_sweep`` value."""
    out = {m: METHODS[m] for m in config.methods}
    for name, sigma0 in sigma0_runs(config).items():
        out[name] = dataclasses.replace(
            METHODS["masked_ftlpp"],
            build=functools.partial(_masked_ftlpp, sigma0=sigma0),
            label=f"masked FTLPP, sigma0 = {sigma0:g}",
        )
    return out


def num_chunks(config: BaseConfig) -> int:
    """One chunk per seed."""
    return config.train_seeds
