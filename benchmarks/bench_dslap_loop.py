"""dSLAP closed loop: scenario-runs per hour of the Ch. 4 Monte Carlo study (Figs. 4.4-4.5).

Ours: ``experiments.ch4_maneuver.EXPERIMENT.simulate`` on every chunk of the quick mix
(``configs/ch4_maneuver_quick.yaml``: dSLAP, Robust, Vanilla, Known; r_w 0.2 and 0.6; teams
of 1, 2 and 4; 96 scenario-runs), compilation included (end to end, as a user runs it). With
``--quick`` the mix is one field and one configuration per r_w (24 scenario-runs).

Peer: ``numpy_dslap_loop.run`` (Algorithm 5 in NumPy / Python, the planner literally on
Python sets) on one scenario of the mix (dSLAP, the first two robots of configuration 0, the
first field of r_w 0.2) for a few iterations. Its time per robot-iteration (planning) and
per iteration (Execute and the boats) is scaled to the mix's own robot- and
scenario-iterations, so both sides cover the same iterations. The NumPy planner implements
dSLAP only; the baselines differ from it in the provider (no SL, a constant (mu, sigma)), so
its per-robot cost stands for theirs.
"""

from __future__ import annotations

import time

import jax
import numpy as np

from benchmarks import numpy_dslap_loop as ref
from benchmarks import row
from experiments.ch4_maneuver import EXPERIMENT
from experiments.ch4_maneuver import problem as study
from experiments.framework import config as exp_config
from safejax.envs import zermelo


def quick_mix(**overrides) -> study.Config:
    """The study's config of ``configs/ch4_maneuver_quick.yaml`` (with ``overrides``)."""
    path, _, _ = exp_config.resolve_config_path("ch4_maneuver", quick=True)
    values = {k: v for k, v in exp_config.load_yaml(path).items() if k != "experiment"}
    return exp_config.build_config(study.Config, {**values, **overrides}, "ch4_maneuver")


def _iterations(config, outputs):
    """Robot-iterations and scenario-iterations of the mix's runs."""
    robot_its = scen_its = 0
    for out in outputs:
        t, status = np.asarray(out["time"]), np.asarray(out["status"])
        k_max, xi = config.planner.k_max, config.planner.xi
        its = np.where(status == zermelo.ACTIVE, k_max + 1, np.ceil(t / xi))
        team = np.arange(t.shape[-1]) < np.asarray(config.team_sizes)[:, None, None, None]
        its = np.where(team, its, 0)
        robot_its += its.sum()
        scen_its += its.max(axis=-1).sum()
    return int(robot_its), int(scen_its)


def run(quick: bool = False) -> list[dict]:
    with jax.enable_x64(True):
        return _run(quick)


def _run(quick: bool) -> list[dict]:
    config = quick_mix(**(dict(n_fields=1, n_configs=1, batch=3) if quick else {}))
    key = jax.random.PRNGKey(0)
    t0 = time.perf_counter()
    n_chunks = EXPERIMENT.num_chunks(config)
    outputs = [
        EXPERIMENT.simulate(config, jax.random.fold_in(key, c), EXPERIMENT.chunk(config, c), None)
        for c in range(n_chunks)
    ]
    wall = time.perf_counter() - t0
    runs = n_chunks * len(config.team_sizes) * config.n_configs * config.n_fields
    robot_its, scen_its = _iterations(config, outputs)

    params = zermelo.Params()
    cfg = config.planner._replace(method="dslap")
    slots = study.SLOTS[study.configuration(0)[:2]]
    field = jax.tree_util.tree_map(lambda a: a[0], study.fields(config, 0))
    peer = ref.run(cfg, params, slots[:, :3], slots[:, 3:], field, 2 if quick else 4)
    plan_per_robot_it = peer["plan_seconds"] / peer["robot_iterations"]
    exec_per_it = (peer["seconds"] - peer["plan_seconds"]) / peer["iterations"]
    peer_s = (plan_per_robot_it * robot_its + exec_per_it * scen_its) / runs

    ours_s = wall / runs
    case = (
        f"closed-loop scenario-runs per hour, quick mix ({runs} runs: 4 methods, teams "
        f"{'/'.join(map(str, config.team_sizes))}, p = {config.planner.p_max}, compilation "
        "included)"
    )
    out = row("dslap_closed_loop", case, ours_s, "numpy/python Algorithm 5 loop", peer_s)
    out["ours_per_hour"] = 3600.0 / ours_s
    out["peer_per_hour"] = 3600.0 / peer_s
    out["robot_iterations_per_run"] = robot_its / runs
    out["scenario_iterations_per_run"] = scen_its / runs
    out["peer_iterations"] = peer["iterations"]
    return [out]
