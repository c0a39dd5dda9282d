"""Masked FTLPP benchmark (Ch. 6): one full training run on Frozen Lake against the issue's
2-minute budget.

One run = Algorithm 11 on 100 training maps of the flip chain (each round: 5 adaptation and 5
evaluation episodes of H = 100 steps, 5 SAC gradient steps), the Fig. 6.1 test evaluations on 50
test maps every 5 tasks (one adaptation step, 20 episodes per map and step) and the 0..10-step
curve after the last task — ``rl.online.run`` as one jitted function of a key. Reported: the
first call (compilation included, what a user waits for) and a second call with a fresh key.
The "peer" column is the budget (120 s), so the ratio is budget / ours.
"""

from __future__ import annotations

import time

import jax

from benchmarks import row
from safejax.rl import ftlpp, meta_tasks, online

BUDGET_S = 120.0


def _run_fn(K: int, n_test: int):
    env = meta_tasks.frozen_lake_env()
    train, test, prev = meta_tasks.frozen_lake_chain(jax.random.PRNGKey(0), K, n_test)
    ctx, nctx = online.contexts(env, train)
    method = ftlpp.method(env, ftlpp.FTLPPConfig(capacity=K), ctx.shape[1])
    test_ctx = jax.vmap(env.descriptor)(prev)
    return jax.jit(
        lambda k: online.run(
            env, method, k, (train, ctx, nctx), (test, test_ctx), eval_every=5, final_steps=10
        )
    )


def run(quick: bool = False) -> list[dict]:
    K, n_test = (20, 10) if quick else (100, 50)
    fn = _run_fn(K, n_test)
    t0 = time.perf_counter()
    jax.block_until_ready(fn(jax.random.PRNGKey(1)))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(fn(jax.random.PRNGKey(2)))
    second = time.perf_counter() - t0
    case = f"masked FTLPP, {K} Frozen Lake tasks, {n_test} test maps"
    return [
        row("ftlpp", f"{case} (with compilation)", first, "budget", BUDGET_S),
        row("ftlpp", f"{case} (compiled)", second, "budget", BUDGET_S),
    ]
