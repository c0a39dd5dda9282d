"""The online meta-RL protocol of Fig. 6.1: rounds, test evaluations, one jitted run per method.

A method (masked FTLPP, Meta SRL, masked FTML, SAILR + FTLPP) is a :class:`Method`: pure
functions ``init(key) -> state``, ``round(state, key, ctx, next_ctx, task) -> (state, log)``
and ``meta_param(state, ctx) -> theta-hat`` plus the execution its policies run under and its
adaptation ``U``. :func:`run` is one training run as a function of a key (``lax.scan`` over
rounds, a test evaluation every ``eval_every`` rounds and the adaptation curve after the last
round; vmap it over seed keys):

* left panels of Fig. 6.1 (spec §4.5): at ``k = 0, eval_every, ..., K`` training tasks, the
  mean return and unsafe-accident rate on every test task of the policies adapted
  ``0..eval_steps`` steps from ``meta_param(ctx_j)``;
* right panels: the same after ``K`` tasks for ``0..final_steps`` adaptation steps.

Step ``n``'s statistics are those of the episodes collected with the step-``n`` policy, and
the next step adapts on those episodes (spec §4.5); test rollouts never feed training.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from safejax import _progress
from safejax.rl import adapt as _adapt
from safejax.rl import metaenv
from safejax.rl.metaenv import MetaEnv

__all__ = ["Method", "RoundLog", "Curve", "RunOutput", "check_batch", "contexts", "evaluate", "run"]

CONDITIONS = ("previous", "current")


class Method(NamedTuple):
    """One online meta-RL method (static under jit)."""

    name: str
    execution: str  # "masked" | "unmasked" | "shielded"
    adapt: _adapt.AdaptConfig
    init: Callable  # key -> state
    round: Callable  # (state, key, ctx, next_ctx, task) -> (state, RoundLog)
    meta_param: Callable  # (state, ctx) -> (n_theta,)
    ctx_dim: int | None = None  # width d of the contexts it was built for (None: any)


class RoundLog(NamedTuple):
    """Per-round record of every method (one per round under ``lax.scan``)."""

    ret: jax.Array  # () mean evaluation return of the adapted policy (FTLPP's R-hat)
    violations: jax.Array  # () int32 unsafe episodes among all training rollouts of the round
    episodes: jax.Array  # () int32 training episodes of the round
    samples: jax.Array  # (3,) int32 env steps: adaptation, evaluation, meta


class Curve(NamedTuple):
    """Test statistics per adaptation step ``n = 0..steps`` (averaged over test tasks)."""

    reward: jax.Array  # (steps + 1,) mean episode return (env.discounted_metric)
    discounted: jax.Array  # (steps + 1,) mean discounted return
    unsafe: jax.Array  # (steps + 1,) unsafe-accident rate
    violations: jax.Array  # (steps + 1,) int32 unsafe episodes over all test tasks
    episodes: jax.Array  # () int32 episodes per step over all test tasks


class RunOutput(NamedTuple):
    """One training run."""

    vs_tasks: Curve  # leaves (n_evals, eval_steps + 1)
    vs_steps: Curve  # leaves (final_steps + 1,)
    rounds: Any  # the method's per-round logs, leading axis K


def check_batch(name: str, tree, n: int):
    """``ValueError`` naming ``name`` unless every leaf of ``tree`` has leading axis ``n >= 1``
    (a batch of tasks is a batch of params with one leading axis)."""
    leaves = jax.tree.leaves(tree)
    shapes = [tuple(jnp.shape(x)) for x in leaves]
    if n < 1 or not leaves or any(len(s) == 0 or s[0] != n for s in shapes):
        raise ValueError(
            f"{name}: expected a batch of tasks and (K, d) contexts with one common leading "
            f"axis, got leaf shapes {shapes}"
        )


def _check_ctx_width(method: Method, ctxs: dict):
    """``ValueError`` unless every ``(K, d)`` context batch has one width ``d``, the method's
    ``ctx_dim`` when it has one (a mismatch would fail deep inside flax after compiling)."""
    widths = {name: tuple(jnp.shape(c)[1:]) for name, c in ctxs.items()}
    want = widths[next(iter(ctxs))] if method.ctx_dim is None else (int(method.ctx_dim),)
    if len(want) != 1 or any(w != want for w in widths.values()):
        owner = "" if method.ctx_dim is None else f" = {want[0]} (the {method.name} ctx_dim)"
        raise ValueError(
            f"{', '.join(ctxs)}: expected (K, d) contexts of one width d{owner}, got widths "
            f"{widths}"
        )


def contexts(env: MetaEnv, tasks, condition_on: str = "previous"):
    """``(ctx, next_ctx)`` (K, d) for a task sequence (leading axis K).

    ``"previous"``: ``ctx_k = desc(tau_{k-1})`` (zero at k = 1), ``next_ctx_k = desc(tau_k)``;
    ``"current"``: ``ctx_k = desc(tau_k)``, ``next_ctx_k = desc(tau_{k+1})`` (zero at k = K).
    """
    if condition_on not in CONDITIONS:
        raise ValueError(f"condition_on: expected one of {CONDITIONS}, got {condition_on!r}")
    d = jax.vmap(env.descriptor)(tasks).astype(jnp.float32)
    z = jnp.zeros_like(d[:1])
    if condition_on == "previous":
        return jnp.concatenate([z, d[:-1]]), d
    return d, jnp.concatenate([d[1:], z])


def _task_curve(env, method, theta, task, mdata, key, steps, n_episodes):
    def body(th, k):
        traj = metaenv.rollout(env, k, th, task, mdata, n_episodes, method.execution)
        ret = traj.ret if env.discounted_metric else traj.ret_sum
        th = _adapt.crpo_step(env, method.adapt, th, traj, method.execution)
        viol = jnp.sum(traj.violated.astype(jnp.int32))
        return th, (jnp.mean(ret), jnp.mean(traj.ret), viol)

    _, out = jax.lax.scan(body, theta, jax.random.split(key, steps + 1))
    return out


def evaluate(
    env: MetaEnv, method: Method, state, tasks, ctxs, key, steps: int, n_episodes: int, mdata=None
):
    """Test curve of ``state``'s meta parameter on a batch of tasks (leading axis = tasks).

    ``mdata``: the tasks' masks ``vmap(env.mask)(tasks)`` when already computed (``run``
    computes them once for all its evaluations); computed here otherwise.

    Returns:
      ``Curve`` with leaves ``(steps + 1,)``.
    """
    n_tasks = ctxs.shape[0]
    keys = jax.random.split(key, n_tasks)
    mdata = jax.vmap(env.mask)(tasks) if mdata is None else mdata

    def one(task, md, ctx, k):
        theta = method.meta_param(state, ctx)
        return _task_curve(env, method, theta, task, md, k, steps, n_episodes)

    ret, disc, viol = jax.vmap(one)(tasks, mdata, ctxs, keys)
    total = jnp.sum(viol, axis=0)
    episodes = jnp.asarray(n_tasks * n_episodes, jnp.int32)
    return Curve(jnp.mean(ret, 0), jnp.mean(disc, 0), total / episodes, total, episodes)


def run(
    env: MetaEnv,
    method: Method,
    key,
    train,
    test,
    *,
    eval_every: int,
    eval_steps: int = 1,
    final_steps: int = 10,
    n_test_episodes: int = 20,
    progress=None,
) -> RunOutput:
    """One training run of ``method`` (module doc); jit it with everything but ``key`` static.

    Args:
      env: the task family; method: the method.
      key: PRNG key of the run (the method's initialisation, rollouts, evaluations).
      train: ``(tasks, ctx, next_ctx)`` with leading axis ``K`` (see :func:`contexts`).
      test: ``(tasks, ctx)`` with leading axis ``n_test``.
      eval_every: rounds between test evaluations; must divide ``K``.
      eval_steps, final_steps: adaptation steps of the left / right panels.
      n_test_episodes: episodes per test task and step.
      progress: optional ``(round, K) -> None`` called on the host after each round
        (``safejax._progress``; nothing is compiled in when None; static under jit).
    """
    progress = _progress.check(progress)
    tasks, ctx, next_ctx = train
    test_tasks, test_ctx = test
    K = jnp.shape(ctx)[0] if jnp.ndim(ctx) == 2 else -1
    check_batch("train", (tasks, ctx, next_ctx), K)
    check_batch(
        "test", (test_tasks, test_ctx), jnp.shape(test_ctx)[0] if jnp.ndim(test_ctx) else -1
    )
    _check_ctx_width(method, {"train": ctx, "train next_ctx": next_ctx, "test": test_ctx})
    if eval_every < 1 or K % eval_every:
        raise ValueError(f"eval_every: expected a divisor of K = {K}, got {eval_every!r}")
    k_init, k_train, k_eval, k_final = jax.random.split(key, 4)
    state = method.init(k_init)
    n_chunks = K // eval_every

    test_mdata = jax.vmap(env.mask)(test_tasks)  # the test masks, once for all evaluations

    def ev(s, k, steps=eval_steps):
        return evaluate(env, method, s, test_tasks, test_ctx, k, steps, n_test_episodes, test_mdata)

    def rnd(s, inp):
        k, task, c, nc, i = inp
        out = method.round(s, k, c, nc, task)
        _progress.tick(progress, i + 1, K)
        return out

    def chunk(s, inp):
        keys, ev_key, chunk_tasks, c, nc, rounds = inp
        s, logs = jax.lax.scan(rnd, s, (keys, chunk_tasks, c, nc, rounds))
        return s, (logs, ev(s, ev_key))

    shape = lambda x: x.reshape((n_chunks, eval_every) + x.shape[1:])  # noqa: E731
    round_keys = shape(jax.random.split(k_train, K))
    ev_keys = jax.random.split(k_eval, n_chunks + 1)
    rounds = shape(jnp.arange(K, dtype=jnp.int32))
    xs = (round_keys, ev_keys[1:], jax.tree.map(shape, tasks), shape(ctx), shape(next_ctx), rounds)
    first = ev(state, ev_keys[0])
    state, (logs, curves) = jax.lax.scan(chunk, state, xs)
    vs_tasks = jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), first, curves)
    logs = jax.tree.map(lambda x: x.reshape((K,) + x.shape[2:]), logs)
    final = ev(state, k_final, final_steps)
    return RunOutput(vs_tasks, final, logs)
