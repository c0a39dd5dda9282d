"""The problem of ``ch5_fedgen``: its ``Config`` (the FedGen and oracle settings it derives),
the run sizes, the q-sweep configs, and the helpers both ``simulate`` (``run``) and the report
(``metrics``, ``report``) need: the evaluation columns, the Fig. 5.4 checkpoints and the rule
that picks Fig. 5.5's learner."""

from __future__ import annotations

import dataclasses
from typing import Literal

import numpy as np

from experiments.framework.config import FIXED, check_at_least, check_nested
from safejax.rl import nav, policies
from safejax.rl.fedgen import Q_C_CODE, FedGenConfig, stop_threshold

N_TRAJ = 3  # unseen courses of Fig. 5.5
# columns of the per-policy evaluation (rl.nav.EvalMetrics order)
COLUMNS = ("dist_cost", "arrival_cost", "safe_rate", "cost_code", "collision_rate", "timeout_rate")


# one source of each default: the library's configs
_NAV = nav.NavConfig()


@dataclasses.dataclass(frozen=True)
class Config:
    """The study (defaults = paper scale with the code's constants, spec §2.4).

    Attributes:
      preset: environment / oracle preset of ``rl.nav.nav_config``.
      network: the policy network ("thesis" | "code", ``rl.nav.NETWORKS``); None: the preset's
        (paper_code: the code's 441-parameter network, thesis: the text's 1361).
      n_learners: |V| of the main run (Table 5.2).
      team_sizes: |V| values of Table 5.3 (each <= n_learners).
      train_seeds: training seeds (one chunk each; every |V| runs once per seed; spec A19: >= 3).
      fedgen: Alg. 10's settings (``fedgen.FedGenConfig``): K iterations, n_env courses and
        n_init initial states per course (also the oracle's), gamma the confidence of Theorem
        5.3.1, the step size r / k^step_exponent (the code: a constant 0.01 on 2 g = r 0.02,
        rho 0), r_sigma / sigma_min the NES sigma step and floor, the Cloud's b = bias_scale *
        b_gamma with bias_schedule (the code: 1/7.5, 1/100 after 100), fusion_uses_prev_stop
        (line 20 tests Stop_{k-1}, thesis, or the fresh flag, code); its q and q_schedule are
        set from the two keys below.
      n_pairs: antithetic NES pairs of the oracle.
      q: stop threshold on ||z||; None: the code's ``2 sqrt(n_theta) q_c`` for this network
        (``fedgen.stop_threshold``). q_schedule: ((k_start, q), ...) from iteration k_start on;
        None: q / 2 from iteration 101 (the code halves q_c after iteration 100).
      q_c: the per-sqrt-parameter threshold of the derived q (the code's 0.1029).
      y_envs: courses behind y (0: the gradient's batch; None: the preset's).
      test_envs, curve_envs, eval_every: evaluation sizes and the Fig. 5.4 spacing.
      eval_chunk: rollouts per vectorized evaluation call (divides test_envs, curve_envs).
      q_sweep, q_sweep_K: stop thresholds of the q sweep (chunk 0: one n_learners run of
        q_sweep_K iterations each, evaluated on the first curve_envs test courses); () for none.
      q_sweep_network: the network of the sweep runs (None: the study's). The default, the
        thesis's 1361-parameter network, spans the code's number 4.2 and its rescaled 7.6.
    """

    preset: Literal["paper_code", "thesis"] = "paper_code"
    network: Literal["thesis", "code"] | None = None
    n_learners: int = 8
    team_sizes: tuple[int, ...] = (1, 2, 4, 6, 8)
    train_seeds: int = 3
    fedgen: FedGenConfig = dataclasses.field(
        default=FedGenConfig(
            r=0.02, step_exponent=0.0, bias_scale=1 / 7.5, bias_schedule=((101, 0.01),)
        ),
        metadata={
            FIXED: {
                "q": "set from the keys q and q_c (fedgen.stop_threshold for q: null)",
                "q_schedule": "set from the key q_schedule (null: q / 2 from iteration 101)",
            }
        },
    )
    n_pairs: int = _NAV.n_pairs
    q: float | None = None
    q_schedule: tuple[tuple[int, float], ...] | None = None
    q_c: float = Q_C_CODE
    y_envs: int | None = None
    test_envs: int = 10000
    curve_envs: int = 1000
    eval_every: int = 10
    eval_chunk: int = 1000
    q_sweep: tuple[float, ...] = (4.2, 5.05, 5.9, 6.75, 7.6)
    q_sweep_K: int = 60
    q_sweep_network: Literal["thesis", "code"] | None = "thesis"
    x64: bool = False

    def __post_init__(self):
        check_at_least(
            self,
            ("n_learners", "train_seeds", "fedgen.K", "fedgen.n_env", "fedgen.n_init"),
        )
        check_at_least(self, ("n_pairs", "eval_every"))
        check_at_least(self, ("q_sweep_K",))
        if any(not (np.isfinite(q) and q > 0) for q in self.q_sweep):
            raise ValueError(f"q_sweep: expected thresholds > 0, got {self.q_sweep}")
        check_at_least(self, ("test_envs", "curve_envs", "eval_chunk"), N_TRAJ)
        if not self.team_sizes or any(not 1 <= v <= self.n_learners for v in self.team_sizes):
            raise ValueError(
                f"team_sizes: expected sizes in 1..{self.n_learners}, got {self.team_sizes}"
            )
        for name in ("test_envs", "curve_envs"):
            n = getattr(self, name)
            if n % min(self.eval_chunk, n):
                raise ValueError(f"eval_chunk: expected a divisor of {name} ({n})")
        self.nav_config()
        q, q_schedule = self.stop_q()
        derived = self.fedgen._replace(q=q, q_schedule=q_schedule)
        object.__setattr__(self, "fedgen", check_nested("fedgen", derived))
        sweep_nav_config(self)

    def nav_config(self, network: str | None = None) -> nav.NavConfig:
        """The oracle of the study (of ``network`` instead of the study's, when given)."""
        extra = {} if self.y_envs is None else {"y_envs": self.y_envs}
        return nav.nav_config(
            self.preset,
            network or self.network,
            n_env=self.fedgen.n_env,
            n_init=self.fedgen.n_init,
            n_pairs=self.n_pairs,
            **extra,
        )

    def stop_q(self) -> tuple[float, tuple[tuple[int, float], ...]]:
        """The stop threshold q and its schedule (derived where the config leaves them None)."""
        if self.q is None:
            q = stop_threshold(policies.n_params(self.nav_config().policy), self.q_c)
        else:
            q = float(self.q)
        schedule = ((101, q / 2),) if self.q_schedule is None else tuple(self.q_schedule)
        return q, schedule


def sizes(config: Config) -> list[int]:
    """|V| of the runs of one seed, ascending; the last is the main run (n_learners)."""
    return sorted(set(config.team_sizes) | {config.n_learners})


def sweep_config(config: Config, q: float) -> FedGenConfig:
    """The FedGen config of one q-sweep run: the study's, with ``q_sweep_K`` iterations and the
    stop threshold q (halved from iteration 101, as the code does)."""
    swept = dataclasses.replace(config, q=float(q), q_schedule=None)
    return swept.fedgen._replace(K=config.q_sweep_K)


def sweep_nav_config(config: Config) -> nav.NavConfig:
    """The oracle of the q-sweep runs: the study's with ``q_sweep_network``'s network."""
    return config.nav_config(config.q_sweep_network)


def checkpoints(config) -> np.ndarray:
    """Log indices (k - 1) of the Fig. 5.4 evaluations: 0, eval_every, ..., and K - 1."""
    K = config.fedgen.K
    return np.unique(np.r_[np.arange(0, K, config.eval_every), K - 1])


def fig5_5_learner(adopt, table) -> int:
    """The learner (0-based) of Fig. 5.5: a stalled learner rescued by adoption, chosen by rule
    as the adopter with the lowest Local safe rate; learner 0 when none adopted.

    Args:
      adopt: (K, V) bool adoption flags of the main run.
      table: (V, 3 policies, 6 metrics) of the main run.
    """
    adopters = np.flatnonzero(np.asarray(adopt, bool).any(0))
    if not adopters.size:
        return 0
    local_safe = np.asarray(table, float)[adopters, 1, COLUMNS.index("safe_rate")]
    return int(adopters[np.argmin(local_safe)])
