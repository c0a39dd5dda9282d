"""Reproduction of Figs. 4.4-4.5 of the dissertation: the multi-robot maneuver Monte Carlo study.

Robots are placed on the square ring [20, 80]^2 and swap positions (spec ch4 §4.7: the eight
slots R1..R8 with their headings; goal disks of radius 6 m, the obstacle [47.5, 52.5] x [45, 55]).
Configuration c = 0 keeps the slot order; c >= 1 permutes the eight slots with seed c; a team of
size n is the first n robots, priority = order. For every r_w in the config, ``n_fields`` Von
Karman fields (``key = fold_in(fold_in(base, r_w index), field index)``) and every method
(dSLAP, Robust r_w_hat = 0.1, Vanilla, Known: only the (mu, sigma) provider differs), Algorithm 5
runs until every robot has arrived, collided, left X, or ``k_max`` iterations have passed
(``planning.dslap_loop.run``). One chunk = one (method, r_w) pair, all team sizes, configurations
and fields, so a long run checkpoints and resumes per chunk.

Per robot: safe arrival = the goal reached before the horizon with no obstacle contact, no
robot contact (centres closer than 2 zeta) and no domain exit; otherwise the cause is recorded.
Theorem 4.3.2's deterministic core is checked in every iteration of every run.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from experiments import ch4_maneuver_report, progress
from experiments.config import check_at_least
from safejax.envs import wind, zermelo
from safejax.planning import dslap, dslap_loop

DESCRIPTION = "Ch.4 Figs. 4.4-4.5: dSLAP vs Robust / Vanilla / Known, multi-robot Monte Carlo"
TRACED = ()
NAN_METRICS = ("mean_arrival_time.*",)  # nan where no robot of a team size arrived
JIT_SIMULATE = False  # host loop over iterations; the planner and Execute jit their own pieces

SLOTS = np.concatenate(zermelo.swap_layout(), axis=1)  # (8, 5): start (x, y, heading), goal
_PER_SCENARIO = [f for f in dslap_loop.Result._fields if f != "iterations"]


@dataclasses.dataclass(frozen=True)
class Config:
    """The study's size (defaults = paper scale: 10 r_w x 60 fields x 5 sizes x 10 configs).

    Attributes:
      methods: subset of ``dslap.METHODS``.
      r_w: mean wind ratios.  n_fields: fields per r_w.  n_configs: configurations.
      team_sizes: numbers of robots (<= 8).
      k_max: iterations (the horizon is (k_max + 1) xi).
      eps, gamma: dSLAP's inner step and reliability factor.
      xi: the iteration length (s; the thesis's 8).
      baseline_m: the rate bound of Vanilla and Robust ("own_model", Alg. 5, or "true_wind";
        ``dslap.Config.baseline_m``).
      p_init, p_max: grid levels (the thesis: 4 and 5; we start at 5, choices C15: at p = 4
        ICA floods every lower-priority robot's grid; smaller for tests).
      batch: scenarios per device call.
      x64: run in float64.
    """

    methods: tuple[str, ...] = dslap.METHODS
    r_w: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
    n_fields: int = 60
    n_configs: int = 10
    team_sizes: tuple[int, ...] = (1, 2, 4, 6, 8)
    k_max: int = 200
    eps: float = 2.0
    gamma: float = 1.0
    xi: float = 8.0
    baseline_m: str = "own_model"
    p_init: int = 5
    p_max: int = 5
    batch: int = 8
    x64: bool = True

    def __post_init__(self):
        for m in self.methods:
            if m not in dslap.METHODS:
                raise ValueError(f"methods: expected names from {dslap.METHODS}, got {m!r}")
        if not self.methods or not self.r_w or not self.team_sizes:
            raise ValueError("methods, r_w, team_sizes: expected non-empty tuples")
        if any(not r > 0 for r in self.r_w):
            raise ValueError(f"r_w: expected ratios > 0, got {self.r_w}")
        if any(not 1 <= n <= len(SLOTS) for n in self.team_sizes):
            raise ValueError(
                f"team_sizes: expected sizes in 1..{len(SLOTS)}, got {self.team_sizes}"
            )
        check_at_least(self, ("n_fields", "n_configs", "k_max", "batch"))
        dslap.check_config(self.planner("dslap"), zermelo.Params())

    def planner(self, method: str) -> dslap.Config:
        return dslap.Config(
            method=method,
            eps=self.eps,
            xi=self.xi,
            gamma=self.gamma,
            baseline_m=self.baseline_m,
            k_max=self.k_max,
            p_init=self.p_init,
            p_max=self.p_max,
        )


def num_chunks(config: Config) -> int:
    return len(config.methods) * len(config.r_w)


def configuration(c: int) -> np.ndarray:
    """Slot order of configuration c (identity for c = 0)."""
    if c == 0:
        return np.arange(len(SLOTS))
    return np.random.default_rng(c).permutation(len(SLOTS))


def fields(config: Config, r_index: int, seed: int = 0):
    """The ``n_fields`` wind fields of one r_w (a batched ``WindField``)."""
    base = jax.random.fold_in(jax.random.PRNGKey(seed), r_index)
    keys = jnp.stack([jax.random.fold_in(base, f) for f in range(config.n_fields)])
    r_w = config.r_w[r_index]
    return jax.vmap(lambda k: wind.sample(k, r_w))(keys)


def simulate(config: Config, key, chunk, traced):
    chunk = int(chunk)
    method = config.methods[chunk // len(config.r_w)]
    r_index = chunk % len(config.r_w)
    params = zermelo.Params()
    cfg = config.planner(method)
    flds = fields(config, r_index)
    C, F, T = config.n_configs, config.n_fields, len(config.team_sizes)
    n_max = max(config.team_sizes)
    # every (team size, configuration, field) in one padded batch: one compiled program
    rows = np.stack([SLOTS[configuration(c)[:n_max]] for c in range(C)])  # (C, n_max, 5)
    idx = np.array([(t, c, f) for t in range(T) for c in range(C) for f in range(F)])
    starts, goals = rows[idx[:, 1], :, :3], rows[idx[:, 1], :, 3:]
    team = np.arange(n_max)[None, :] < np.asarray(config.team_sizes)[idx[:, 0], None]
    parts = []
    t0 = time.perf_counter()
    for b in range(0, len(idx), config.batch):
        real = min(config.batch, len(idx) - b)
        # a short last batch is padded with absent teams: every batch has one shape (one program)
        sl = np.minimum(np.arange(b, b + config.batch), len(idx) - 1)
        fb = jax.tree_util.tree_map(lambda a, i=idx[sl, 2]: a[i], flds)
        report = progress.reporter(f"dSLAP iterations, scenarios {b + 1}-{b + real} of {len(idx)}")
        res = dslap_loop.run(
            cfg,
            params,
            starts[sl],
            goals[sl],
            fb,
            jax.random.fold_in(key, b),
            team=team[sl] & (np.arange(config.batch) < real)[:, None],
            progress=report,
        )
        parts.append(res._replace(**{f: getattr(res, f)[:real] for f in _PER_SCENARIO}))
    wall = time.perf_counter() - t0
    K = config.k_max + 1
    diag = [contact_diagnostic(r, cfg.xi, K) for r in parts]
    diag = {name: np.concatenate([d[name] for d in diag]) for name in diag[0]}
    path = parts[-1].path[-1]  # the last scenario: largest team, last configuration and field
    shape = (T, C, F)
    return {
        **{name: a.reshape(shape + a.shape[1:]) for name, a in diag.items()},
        "status": np.concatenate([r.status for r in parts]).reshape(T, C, F, n_max),
        "time": np.concatenate([r.time for r in parts]).reshape(T, C, F, n_max),
        "violations": np.concatenate([r.violations for r in parts]).reshape(T, C, F),
        "premise": np.concatenate([r.premise for r in parts]).reshape(T, C, F),
        "path_example": np.concatenate([path, np.repeat(path[-1:], K - len(path), axis=0)]),
        "path_iterations": np.asarray(len(path)),
        "wall_s": np.asarray(wall),
    }


def contact_diagnostic(r: dslap_loop.Result, xi: float, K: int) -> dict:
    """Time-resolved safety diagnostic of a batch of runs (S scenarios, n robots).

    A robot is alive at iteration k when it is still active at the start of [k xi, (k+1) xi).
    Per scenario and iteration: how many alive robots failed the ball condition (started
    outside ``offset h`` of their executed safe grid) and how many executed an empty safe grid.
    Per robot with a robot contact (status ROBOT): the iteration of the contact, its partner
    (the other robot that made contact at the same time, nearest at the last recorded segment
    start; -1 if none is found), and whether the robot failed the ball condition or had an
    empty safe grid in that iteration or the one before.

    Returns:
      ``left_safe`` (S, n) bool (the robot failed the ball condition in some iteration),
      ``ball_fail_count`` and ``empty_count`` (S, K) int, ``contact_iter``, ``contact_partner``
      (S, n) int (-1: no robot contact), ``contact_ball_fail`` and ``contact_empty`` (S, n) bool.
    """
    S, k_run, n = r.ball.shape
    k = np.arange(k_run)[None, :, None]
    alive = (r.status[:, None, :] == zermelo.ACTIVE) | (k * xi < r.time[:, None, :])
    fail, empty = alive & ~r.ball, alive & r.empty
    pad = ((0, 0), (0, K - k_run))
    it = np.where(r.status == zermelo.ROBOT, np.floor(r.time / xi).astype(int), -1)
    it = np.minimum(it, k_run - 1)
    partner = np.full((S, n), -1)
    flag_ball, flag_empty = np.zeros((S, n), bool), np.zeros((S, n), bool)
    for s_, i in zip(*np.nonzero(it >= 0)):
        ki = it[s_, i]
        ks = [kk for kk in (ki - 1, ki) if kk >= 0]
        flag_ball[s_, i] = fail[s_, ks, i].any()
        flag_empty[s_, i] = empty[s_, ks, i].any()
        same = np.flatnonzero((it[s_] >= 0) & (np.abs(r.time[s_] - r.time[s_, i]) < 1e-6))
        same = same[same != i]
        if same.size:
            pos = r.path[s_, ki, -1]  # (n, 2) at the last segment start of the iteration
            partner[s_, i] = same[np.argmin(np.linalg.norm(pos[same] - pos[i], axis=-1))]
    return {
        "left_safe": fail.any(axis=1),
        "ball_fail_count": np.pad(fail.sum(axis=2), pad),
        "empty_count": np.pad(empty.sum(axis=2), pad),
        "contact_iter": it,
        "contact_partner": partner,
        "contact_ball_fail": flag_ball,
        "contact_empty": flag_empty,
    }


def summarize(config: Config, outputs, extras):
    return ch4_maneuver_report.summarize(config, outputs, extras)
