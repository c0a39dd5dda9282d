"""``simulate`` of ``ch5_fedgen``: per training seed (chunk), the FedGen runs of every |V|, their
evaluations, the main run's logs, the Fig. 5.4 curves and Fig. 5.5 trajectories (chunk 0) and
the q sweep (chunk 0); see the package docstring."""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from experiments.ch5_fedgen.problem import (
    COLUMNS,
    N_TRAJ,
    Config,
    checkpoints,
    fig5_5_learner,
    sizes,
    sweep_config,
    sweep_nav_config,
)
from experiments.framework import progress
from safejax.rl import fedgen, nav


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
    ncfg, fcfg = config.nav_config(), config.fedgen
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
    out.update(_main_extras(config, chunk.index, logs, thetas, test, ncfg, tables[-1]))
    out.update(_q_sweep(config, chunk.index, keys, test))
    return out


def _q_sweep(config: Config, chunk, keys, test) -> dict:
    """The stop threshold swept over ``q_sweep`` (chunk 0; NaN / -1 elsewhere): per q, one
    ``n_learners`` run of ``q_sweep_K`` iterations with the seed's learners and streams (common
    random numbers across q), its first stops, adoptions and Init / Local / Final on the first
    ``curve_envs`` test courses."""
    n_q, V = len(config.q_sweep), config.n_learners
    out = {
        "sweep_k_fs": np.full((n_q, V), -1, np.int32),
        "sweep_n_adopt": np.full((n_q, V), -1, np.int32),
        "sweep_table": np.full((n_q, V, 3, len(COLUMNS)), np.nan),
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
    rate (``problem.fig5_5_learner``; learner 1 when none adopted): its theta_0,
    theta_{k_fs} (Local) and theta_inf (Final) in ``N_TRAJ`` unseen courses."""
    V, ks = config.n_learners, checkpoints(config)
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
    who = fig5_5_learner(np.asarray(logs.adopt), table)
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
