"""Reproduction of Chapter 5's simulation: FedGen in random obstacle courses (Figs. 5.3-5.5,
Tables 5.2-5.3).

Each chunk is one training seed: a FedGen run (Algorithm 10, ``rl.fedgen.run``) for every |V|
in ``team_sizes`` and for ``n_learners`` (the main run), each followed by the evaluation of its
Init theta_0, Local theta_{k_fs} and Final theta_K policies on the seed's ``test_envs`` unseen
courses:

* Table 5.2: the main run (8 learners) of seed 0; Fig. 5.4: its learners' iterates at every
  ``eval_every``-th iteration on ``curve_envs`` courses against the (T1) / (T2) bounds of the
  y each was measured with; Fig. 5.5: learner 1's three policies in three unseen courses;
* Table 5.3: the mean +- population std over (seed, learner) of the Final policies per |V|.

Learner i's initial policy and its key stream depend only on (seed, i), never on |V| (spec
§2.5), so the first |V| learners of the 8-learner run are the learners of the smaller runs
(the |V| = 1 run is learner 1 alone) and a learner's Local policy is what it would have reached
alone. Training keys (tag 0), the initial policies (tag 1) and the test courses (tag 2) come
from disjoint ``fold_in`` paths of the chunk key.

The environment preset (``preset``: "paper_code", the generator, dynamics, noise and surrogate
that reproduce Table 5.2's Init rows, or "thesis", the text's) and the Cloud's bias
(``bias_scale`` / ``bias_schedule``: the thesis's b_gamma = 0.5147 makes adoption impossible,
spec §4.9.3 fact 3) are config keys; the report names the ones that produced each number.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np

from experiments import ch5_fedgen_metrics, ch5_fedgen_report, progress
from experiments.config import check_at_least
from safejax.rl import fedgen, nav, policies

DESCRIPTION = "Ch.5 Tables 5.2-5.3, Figs. 5.3-5.5: FedGen, federated ES with zero-shot bounds"
TRACED = ()
JIT_SIMULATE = False  # the training scan and the evaluations jit their own pieces
N_TRAJ = 3  # unseen courses of Fig. 5.5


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
      K: FedGen iterations.
      n_env, n_init, n_pairs: courses, initial states per course, antithetic NES pairs.
      gamma: confidence of Theorem 5.3.1.
      r, step_exponent: step size r / k^rho (the code: a constant 0.01 on 2 g = r 0.02, rho 0).
      r_sigma, sigma_min: NES sigma step and floor.
      q: stop threshold on ||z||; None: the code's ``2 sqrt(n_theta) q_c`` for this network
        (``fedgen.stop_threshold``). q_schedule: ((k_start, q), ...) from iteration k_start on;
        None: q / 2 from iteration 101 (the code halves q_c after iteration 100).
      q_c: the per-sqrt-parameter threshold of the derived q (the code's 0.1029).
      bias_scale, bias_schedule: the Cloud's b = scale * b_gamma (the code: 1/7.5, 1/100 after 100).
      fusion_uses_prev_stop: line 20 tests Stop_{k-1} (thesis) or the fresh flag (code).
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
    K: int = 220
    n_env: int = 10
    n_init: int = 1
    n_pairs: int = 30
    gamma: float = 0.01
    r: float = 0.02
    step_exponent: float = 0.0
    r_sigma: float = 0.001
    sigma_min: float = 1e-4
    q: float | None = None
    q_schedule: tuple[tuple[int, float], ...] | None = None
    q_c: float = fedgen.Q_C_CODE
    bias_scale: float = 1 / 7.5
    bias_schedule: tuple[tuple[int, float], ...] = ((101, 0.01),)
    fusion_uses_prev_stop: bool = True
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
            ("n_learners", "train_seeds", "K", "n_env", "n_init", "n_pairs", "eval_every"),
        )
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
        self.fedgen_config()  # gamma, r, q, schedules -> ValueError naming the field
        self.nav_config()
        sweep_nav_config(self)

    def nav_config(self, network: str | None = None) -> nav.NavConfig:
        """The oracle of the study (of ``network`` instead of the study's, when given)."""
        extra = {} if self.y_envs is None else {"y_envs": self.y_envs}
        return nav.nav_config(
            self.preset,
            network or self.network,
            n_env=self.n_env,
            n_init=self.n_init,
            n_pairs=self.n_pairs,
            **extra,
        )

    def stop_q(self) -> tuple[float, tuple[tuple[int, float], ...]]:
        """The stop threshold q and its schedule (derived where the config leaves them None)."""
        if self.q is None:
            q = fedgen.stop_threshold(policies.n_params(self.nav_config().policy), self.q_c)
        else:
            q = float(self.q)
        schedule = ((101, q / 2),) if self.q_schedule is None else tuple(self.q_schedule)
        return q, schedule

    def fedgen_config(self) -> fedgen.FedGenConfig:
        q, q_schedule = self.stop_q()
        return fedgen.check_config(
            fedgen.FedGenConfig(
                K=self.K,
                gamma=self.gamma,
                n_env=self.n_env,
                n_init=self.n_init,
                r=self.r,
                step_exponent=self.step_exponent,
                r_sigma=self.r_sigma,
                sigma_min=self.sigma_min,
                q=q,
                q_schedule=q_schedule,
                bias_scale=self.bias_scale,
                bias_schedule=self.bias_schedule,
                fusion_uses_prev_stop=self.fusion_uses_prev_stop,
            )
        )


def sizes(config: Config) -> list[int]:
    """|V| of the runs of one seed, ascending; the last is the main run (n_learners)."""
    return sorted(set(config.team_sizes) | {config.n_learners})


def num_chunks(config: Config) -> int:
    return config.train_seeds


@jax.jit
def _keys(key):
    return tuple(jax.random.fold_in(key, tag) for tag in range(3))


def _pad(a, n, fill):
    a = np.asarray(a)
    pad = [(0, n - a.shape[0])] + [(0, 0)] * (a.ndim - 1)
    return np.pad(a.astype(float) if fill is np.nan else a, pad, constant_values=fill)


_evaluate = jax.jit(nav.evaluate, static_argnames=("cfg", "chunk"))


def _eval(thetas, batch, ncfg, chunk):
    return _evaluate(thetas, *batch, cfg=ncfg, chunk=chunk)


def _train_and_test(config, n_v, keys, test, ncfg, fcfg, label=None):
    """One FedGen run with the first n_v learners; Init / Local / Final on the test courses.

    Returns:
      (table (V, 3 policies, 6 metrics) NaN-padded to n_learners rows, training seconds,
      (theta0, local, final), logs, state).
    """
    train_key, init_key, _ = keys
    theta0, sigma0 = nav.init_learners(init_key, config.n_learners, ncfg)
    theta0, sigma0 = theta0[:n_v], sigma0[:n_v]
    t0 = time.perf_counter()
    run = jax.jit(fedgen.run, static_argnames=("oracle", "cfg", "progress"))
    report = progress.reporter(label or f"FedGen iterations, |V| = {n_v}")
    state, logs = run(theta0, sigma0, train_key, oracle=nav.oracle(ncfg), cfg=fcfg, progress=report)
    jax.block_until_ready(state)
    train_s = time.perf_counter() - t0
    # Local = theta_{k_fs}; a learner that never stopped never adopted: its Local is its last
    local = jnp.where((state.k_fs >= 0)[:, None], state.theta_fs, state.theta)
    ev = _eval(jnp.concatenate([theta0, local, state.theta]), test, ncfg, config.eval_chunk)
    table = np.stack([np.asarray(f).reshape(3, n_v) for f in ev], -1)  # (3, V, 6)
    table = _pad(table.transpose(1, 0, 2), config.n_learners, np.nan)  # (V, 3 policies, 6)
    return table, train_s, (theta0, local, state.theta), logs, state


def _last_change(theta_measured) -> np.ndarray:
    """(V,) the last iteration k at which a learner's theta_k differed from theta_{k-1} (0: it
    never moved; T3 says theta is constant after it): ``theta_measured`` (K + 1, V, n) holds
    theta_0..theta_K."""
    th = np.asarray(theta_measured)
    moved = np.any(th[1:] != th[:-1], axis=-1)  # (K-1, V): theta_k != theta_{k-1}, k = 1..K-1
    ks = np.arange(1, th.shape[0])[:, None]
    return np.max(np.where(moved, ks, 0), axis=0)


def simulate(config: Config, key, chunk, traced):
    """One training seed (the chunk): a run for every |V| of ``sizes``, all evaluated on the
    same ``test_envs`` unseen courses; the main run's logs and figures' data; on chunk 0 also
    the q sweep (``_q_sweep``)."""
    ncfg, fcfg = config.nav_config(), config.fedgen_config()
    keys = _keys(key)
    test = jax.jit(nav.sample_batch, static_argnums=(1, 2, 3))(
        keys[2], config.test_envs, 1, ncfg.course
    )
    tables, seconds = [], []
    for n_v in sizes(config):
        table, train_s, thetas, logs, state = _train_and_test(config, n_v, keys, test, ncfg, fcfg)
        tables.append(table)
        seconds.append(train_s)
    final = np.asarray(state.theta)[None]  # theta_K, after the last logged theta_{K-1}
    out = {
        "table": np.stack(tables),  # (sizes, V, 3 policies, 6 metrics); the last: main run
        "sizes": np.asarray(sizes(config)),
        "train_s": np.asarray(seconds),
        "y": np.asarray(logs.y),  # (K, V) of the main run
        "z_norm": np.asarray(logs.z_norm),
        "stop": np.asarray(logs.stop),
        "adopt": np.asarray(logs.adopt),
        "b": np.asarray(logs.b),
        "cloud_score": np.asarray(logs.cloud_score),
        "nonfinite": np.asarray(logs.nonfinite),
        "k_fs": np.asarray(state.k_fs),
        "last_change": _last_change(np.concatenate([np.asarray(logs.theta_measured), final])),
    }
    out.update(_main_extras(config, int(chunk), logs, thetas, test, ncfg, tables[-1]))
    out.update(_q_sweep(config, int(chunk), keys, test))
    return out


def sweep_config(config: Config, q: float) -> fedgen.FedGenConfig:
    """The FedGen config of one q-sweep run: the study's, with ``q_sweep_K`` iterations and the
    stop threshold q (halved from iteration 101, as the code does)."""
    swept = dataclasses.replace(config, q=float(q), q_schedule=None)
    return swept.fedgen_config()._replace(K=config.q_sweep_K)


def sweep_nav_config(config: Config) -> nav.NavConfig:
    """The oracle of the q-sweep runs: the study's with ``q_sweep_network``'s network."""
    return config.nav_config(config.q_sweep_network)


def _q_sweep(config: Config, chunk, keys, test) -> dict:
    """The stop threshold swept over ``q_sweep`` (chunk 0; NaN / -1 elsewhere): per q, one
    ``n_learners`` run of ``q_sweep_K`` iterations with the seed's learners and streams (common
    random numbers across q), its first stops, adoptions and Init / Local / Final on the first
    ``curve_envs`` test courses."""
    n_q, V = len(config.q_sweep), config.n_learners
    out = {
        "sweep_k_fs": np.full((n_q, V), -1, np.int32),
        "sweep_n_adopt": np.full((n_q, V), -1, np.int32),
        "sweep_table": np.full((n_q, V, 3, len(ch5_fedgen_metrics.COLUMNS)), np.nan),
    }
    if chunk != 0 or not n_q:
        return out
    curve_batch = jax.tree.map(lambda a: a[: config.curve_envs], test)
    scfg = sweep_nav_config(config)
    for j, q in enumerate(config.q_sweep):
        table, _, _, _, state = _train_and_test(
            config, V, keys, curve_batch, scfg, sweep_config(config, q), f"q sweep, q = {q:g}"
        )
        out["sweep_k_fs"][j] = np.asarray(state.k_fs)
        out["sweep_n_adopt"][j] = np.asarray(state.n_adopt)
        out["sweep_table"][j] = table
    return out


def _main_extras(config, chunk, logs, thetas3, test, ncfg, table):
    """Fig. 5.4 curves and Fig. 5.5 trajectories (computed for chunk 0 only; NaN elsewhere).

    Fig. 5.5 shows a stalled learner rescued by adoption: the adopter with the lowest Local safe
    rate (``ch5_fedgen_metrics.fig5_5_learner``; learner 1 when none adopted): its theta_0,
    theta_{k_fs} (Local) and theta_inf (Final) in ``N_TRAJ`` unseen courses."""
    V, ks = config.n_learners, ch5_fedgen_metrics.checkpoints(config)
    steps = ncfg.course.horizon + 1
    if chunk != 0:
        return {
            "curve": np.full((len(ks), V, 2), np.nan),
            "traj": np.full((3, N_TRAJ, steps, 3), np.nan),
            "traj_courses": np.full((N_TRAJ, 30, 3), np.nan),
            "traj_learner": np.asarray(-1),
        }
    thetas = np.asarray(logs.theta_measured)[ks]  # (C, V, n): the parameter y_k was measured at
    curve_batch = jax.tree.map(lambda a: a[: config.curve_envs], test)
    ev = _eval(
        jnp.asarray(thetas.reshape(-1, thetas.shape[-1])), curve_batch, ncfg, config.eval_chunk
    )
    curve = np.stack([np.asarray(ev.arrival_cost), np.asarray(ev.safe_rate)], -1)
    courses, dkeys = jax.tree.map(lambda a: a[:N_TRAJ], test)
    who = ch5_fedgen_metrics.fig5_5_learner(np.asarray(logs.adopt), table)
    three = jnp.stack([t[who] for t in thetas3])
    traj = jax.jit(jax.vmap(lambda th: nav.rollouts(th, courses, dkeys, ncfg, record=True).traj))(
        three
    )
    geom = np.concatenate(
        [np.asarray(courses.centers), np.asarray(courses.radii * courses.mask)[..., None]], -1
    )
    return {
        "curve": curve.reshape(len(ks), V, 2),
        "traj": np.asarray(traj),
        "traj_courses": geom,
        "traj_learner": np.asarray(who),
    }


def summarize(config: Config, outputs, extras):
    return ch5_fedgen_report.summarize(config, outputs, extras)
