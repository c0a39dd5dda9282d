"""The Fig. 6.1 runs shared by ``ch6_frozen_lake``, ``ch6_acrobot`` and ``ch6_zermelo``: one seed
(chunk) draws its task sequences and runs every method on them (the protocol is
:mod:`experiments._ch6.protocol`).
"""

from __future__ import annotations

import jax
import numpy as np

from experiments._ch6.protocol import BaseConfig, MethodSpec, runs
from experiments.framework import progress
from safejax.rl import online

_RUNS: dict = {}


def _compiled(module, config: BaseConfig, name: str, spec: MethodSpec, env, template):
    """One jitted ``key, train, test -> RunOutput`` per (problem module, config, run), built on
    the first seed's tasks (only their shapes enter) and reused by every later seed."""
    cache_key = (module.__name__, config, name, progress.active())
    if cache_key not in _RUNS:
        ctx_dim = int(jax.eval_shape(env.descriptor, template).shape[-1])
        method = spec.build(config, env, name, template, ctx_dim)

        def go(key, train, test):
            return online.run(
                env,
                method,
                key,
                train,
                test,
                eval_every=config.eval_every,
                eval_steps=config.eval_steps,
                final_steps=config.final_steps,
                n_test_episodes=config.n_test_episodes,
                progress=progress.reporter(f"{name} rounds"),
            )

        _RUNS[cache_key] = jax.jit(go)
    return _RUNS[cache_key]


def simulate_for(problem):
    """The ``simulate(config, key, chunk, traced)`` of the experiment whose ``problem`` module
    (with ``family`` and ``tasks``) is given."""

    def simulate(config, key, chunk, traced):
        del chunk, traced
        return simulate_seed(problem, config, key)

    return simulate


def simulate_seed(module, config: BaseConfig, key) -> dict:
    """One seed (chunk): the task sequences of ``module`` (an experiment's ``problem``), then
    every method's run on them (module doc of :mod:`experiments._ch6.protocol`)."""
    env = module.family(config)
    k_tasks, k_run = jax.random.split(key)
    train, test, test_ctx_tasks = module.tasks(config, k_tasks)
    ctx, next_ctx = online.contexts(env, train, config.condition_on)
    test_ctx = jax.vmap(env.descriptor)(test_ctx_tasks)
    template = jax.tree.map(lambda x: x[0], train)
    out = {}
    for name, spec in runs(config).items():
        fn = _compiled(module, config, name, spec, env, template)
        res = fn(k_run, (train, ctx, next_ctx), (test, test_ctx))
        out[name] = {
            "tasks_reward": np.asarray(res.vs_tasks.reward),
            "tasks_discounted": np.asarray(res.vs_tasks.discounted),
            "tasks_unsafe": np.asarray(res.vs_tasks.unsafe),
            "tasks_violations": np.asarray(res.vs_tasks.violations),
            "steps_reward": np.asarray(res.vs_steps.reward),
            "steps_discounted": np.asarray(res.vs_steps.discounted),
            "steps_unsafe": np.asarray(res.vs_steps.unsafe),
            "steps_violations": np.asarray(res.vs_steps.violations),
            "test_episodes": np.asarray(res.vs_steps.episodes),
            "round_ret": np.asarray(res.rounds.ret),
            "round_violations": np.asarray(res.rounds.violations),
            "round_episodes": np.asarray(res.rounds.episodes),
            "round_samples": np.asarray(res.rounds.samples),
        }
    return out
