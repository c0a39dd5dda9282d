"""simulate of ``ch4_maneuver`` (Figs. 4.4-4.5): Algorithm 5 on every scenario of one
(method, r_w) chunk, and the time-resolved contact diagnostic of its runs.
"""

from __future__ import annotations

import time

import jax
import numpy as np

from experiments.ch4_maneuver.problem import SLOTS, Config, configuration, fields
from experiments.framework import progress
from safejax import dslap
from safejax.envs import zermelo

_PER_SCENARIO = [f for f in dslap.loop.Result._fields if f != "iterations"]


def simulate(config: Config, key, chunk, traced):
    """One (method, r_w) chunk, host-side: a loop over padded scenario batches, each one
    ``dslap.loop.run`` (the planner and Execute jit their own pieces)."""
    method, r_index = chunk.value["method"], chunk.at["r_w"]
    params = zermelo.Params()
    cfg = config.planner._replace(method=method)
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
        truth = dslap.knowledge.Truth(jax.tree_util.tree_map(lambda a, i=idx[sl, 2]: a[i], flds))
        report = progress.reporter(f"dSLAP iterations, scenarios {b + 1}-{b + real} of {len(idx)}")
        res = dslap.loop.run(
            cfg,
            params,
            starts[sl],
            goals[sl],
            truth,
            dslap.knowledge.belief(cfg, params, truth),
            jax.random.fold_in(key, b),
            team=team[sl] & (np.arange(config.batch) < real)[:, None],
            progress=report,
        )
        parts.append(res._replace(**{f: getattr(res, f)[:real] for f in _PER_SCENARIO}))
    wall = time.perf_counter() - t0
    K = config.planner.k_max + 1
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


def contact_diagnostic(r: dslap.loop.Result, xi: float, K: int) -> dict:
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
