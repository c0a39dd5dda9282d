"""Reproduction of Fig. 6.1 (b): online safe meta-RL on Acrobot tasks of random masses.

Gymnasium's Acrobot (book dynamics, RK4, dt 0.2) with masses and centres of mass |1 + n|,
|0.5 + n|, n ~ N(0, 0.2^2) i.i.d. per task; the thesis's reward y + 2 (0 once violated); the
direction-0 velocity-torque constraint with its rule mask (eps = 0.5, H = 200); the 6-64-64-3
MLP policy; ``U`` = one REINFORCE-CRPO step on 10 episodes (spec ch6 §4.2, the cheap option of
A11 instead of TRPO). Tasks are i.i.d., so the meta policies are conditioned on the current
task's descriptor (spec A16).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax

from experiments import ch6_common, ch6_report
from safejax.rl import meta_tasks

DESCRIPTION = "Ch.6 Fig. 6.1(b): masked FTLPP vs Meta SRL, masked FTML, SAILR on Acrobot"
TRACED = ()
NAN_METRICS = ch6_common.NAN_METRICS
JIT_SIMULATE = False


@dataclasses.dataclass(frozen=True)
class Config(ch6_common.BaseConfig):
    """``BaseConfig`` with the Acrobot defaults (spec §4.6).

    Attributes:
      task_scale: standard deviation of the task noise n.
    """

    eps: float = 0.5
    horizon: int = 200
    final_steps: int = 20
    condition_on: Literal["previous", "current"] = "current"
    adapt_rule: Literal["tabular", "pg"] = "pg"
    adapt_episodes: int = 10
    adapt_lr: float = 0.1
    adapt_cost_limit: float = 0.5
    n_eval: int = 10
    ftlpp_sigma0: float = 1e-3
    ftlpp_alpha0: float = 1e-4
    ftlpp_q_hidden: tuple[int, ...] = (256, 128, 128)
    ftml_n_in: int = 10
    ftml_n_out: int = 10
    ftml_meta_lr: float = 1e-3
    meta_srl_update: Literal["visitation", "average", "last"] = "average"
    task_scale: float = 0.2

    def episode_bound(self) -> float:
        """The violation is the unsafe action itself (S-bar is empty): the mask gives it at most
        eps/(2H) per step, so an episode violates with probability <= 1 - (1 - eps/2H)^H."""
        return 1.0 - (1.0 - self.eps / (2 * self.horizon)) ** self.horizon

    def __post_init__(self):
        super().__post_init__()
        if not self.task_scale >= 0:
            raise ValueError(f"task_scale: expected >= 0, got {self.task_scale}")


def family(config: Config):
    return meta_tasks.acrobot_env(eps=config.eps, horizon=config.horizon, gamma=config.gamma)


def tasks(config: Config, key):
    """(training tasks, test tasks, test tasks): i.i.d. tasks, conditioned on themselves."""
    k_train, k_test = jax.random.split(key)
    train = meta_tasks.acrobot_tasks(k_train, config.K, config.task_scale)
    test = meta_tasks.acrobot_tasks(k_test, config.n_test, config.task_scale)
    return train, test, test


num_chunks = ch6_common.num_chunks
simulate = ch6_common.simulate_for(__name__)


def summarize(config: Config, outputs, extras):
    notes = (
        f"Acrobot, eps = {config.eps:g}, H = {config.horizon}, direction-0 rule; reward = "
        "discounted return (gamma = 0.9) of y + 2 per step. The per-episode unsafe rate of any "
        f"masked policy is at most 1 - (1 - eps/(2H))^H = "
        f"{1 - (1 - config.eps / (2 * config.horizon)) ** config.horizon:.3f}."
    )
    return ch6_report.summarize(config, outputs, extras, title="Fig. 6.1 (b) Acrobot", notes=notes)
