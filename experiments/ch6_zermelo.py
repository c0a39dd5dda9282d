"""Masked FTLPP on the Zermelo boat (beyond the thesis: spec ch6 §7.5, the issue's item 6).

Tasks are Von Karman wind fields with ``r_w ~ U(r_w_lo, r_w_hi)`` drawn per task (i.i.d.); the
boat of Ch. 4 steers with the five angles of Sec. 4.5 from (20, 50) round the obstacle to the
goal disk at (80, 50); the policy is a 6-32-32-5 MLP on the boat's state; the mask of every task
is the dSLAP safe grid under that task's (known) wind — the UnsafeUpdate fixed point of
``planning.reach``, which is Algorithm 12's inevitably-unsafe set under the FR-box transition
model (``rl.meta_zermelo``). Same protocol and four panels as Fig. 6.1 for masked FTLPP and
Meta SRL (``methods`` may add the other two); meta policies are conditioned on the current
task's descriptor (i.i.d. tasks).
"""

from __future__ import annotations

import dataclasses
from typing import Literal

import jax

from experiments import ch6_common, ch6_report
from safejax.rl import meta_zermelo

DESCRIPTION = "Ch.6 extension: masked FTLPP vs Meta SRL on the Zermelo boat (masks from dSLAP)"
TRACED = ()
NAN_METRICS = ch6_common.NAN_METRICS
JIT_SIMULATE = False


@dataclasses.dataclass(frozen=True)
class Config(ch6_common.BaseConfig):
    """``BaseConfig`` with the boat defaults.

    Attributes:
      r_w_lo, r_w_hi: range of the tasks' mean wind ratio.
      grid_p, n_headings: the mask grid (2^p + 1 points per axis, heading cells).
      substeps: RK4 steps of 0.05 s per environment step.
    """

    methods: tuple[str, ...] = ("masked_ftlpp", "meta_srl")
    horizon: int = 60
    gamma: float = 0.95
    final_steps: int = 10
    condition_on: Literal["previous", "current"] = "current"
    adapt_rule: Literal["tabular", "pg"] = "pg"
    adapt_episodes: int = 10
    adapt_lr: float = 0.05
    adapt_cost_limit: float = 0.05
    n_eval: int = 10
    ftlpp_sigma0: float = 1e-3
    ftlpp_alpha0: float = 1e-4
    meta_srl_update: Literal["visitation", "last"] = "last"
    r_w_lo: float = 0.2
    r_w_hi: float = 0.6
    grid_p: int = 5
    n_headings: int = 32
    substeps: int = 40

    def __post_init__(self):
        super().__post_init__()
        if not 0 < self.r_w_lo <= self.r_w_hi:
            raise ValueError(f"r_w_lo: expected 0 < r_w_lo <= r_w_hi, got {self.r_w_lo}")

    def boat(self) -> meta_zermelo.BoatConfig:
        return meta_zermelo.boat_config(
            p=self.grid_p, n_headings=self.n_headings, substeps=self.substeps
        )


def family(config: Config):
    return meta_zermelo.zermelo_env(
        eps=config.eps, horizon=config.horizon, gamma=config.gamma, cfg=config.boat()
    )


def tasks(config: Config, key):
    """(training tasks, test tasks, test tasks): i.i.d. wind fields."""
    k_train, k_test = jax.random.split(key)
    rng = (config.r_w_lo, config.r_w_hi)
    train = meta_zermelo.zermelo_tasks(k_train, config.K, r_w_range=rng, cfg=config.boat())
    test = meta_zermelo.zermelo_tasks(k_test, config.n_test, r_w_range=rng, cfg=config.boat())
    return train, test, test


num_chunks = ch6_common.num_chunks
simulate = ch6_common.simulate_for(__name__)


def summarize(config: Config, outputs, extras):
    notes = (
        f"Zermelo boat (not in the thesis): r_w ~ U({config.r_w_lo:g}, {config.r_w_hi:g}) per "
        f"task, eps = {config.eps:g}, H = {config.horizon} steps of {0.05 * config.substeps:g} s, "
        f"mask grid {2**config.grid_p + 1}^2 x {config.n_headings} headings; reward = metres of "
        "progress to the goal (+10 on arrival), undiscounted; unsafe = obstacle or leaving the "
        "domain. The thesis has no such experiment: there is no paper number to compare."
    )
    return ch6_report.summarize(
        config, outputs, extras, title="Masked FTLPP on the Zermelo boat", notes=notes
    )
