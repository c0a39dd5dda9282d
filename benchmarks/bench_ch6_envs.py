"""Chapter 6 environments: steps per second of Frozen Lake and Acrobot against Gymnasium.

Environments: ``safejax.envs.frozen_lake`` on the 4x4 map ``MAP`` (slippery) and
``safejax.envs.acrobot`` with Gymnasium's constants (float32), random actions, 1 environment
and 4096 (quick: 512) environments side by side.

Ours: one ``jax.jit`` function (``make_rollout``) that runs ``T`` steps under ``lax.scan``
(T = 1000 for 1 environment, 100 for a batch), ``jax.vmap`` over environments sharing one params
(``in_axes=None``), the random actions drawn inside the scan, and every environment reset in the
step in which it ends: at ``done`` or at Gymnasium's time limit (the ``max_episode_steps`` of the
registration: 100 for FrozenLake-v1, 500 for Acrobot-v1, the work of ``TimeLimit`` + autoreset).
Compilation is excluded (one untimed call, then the median of a few).

Peers (same process): ``gymnasium.make("FrozenLake-v1", desc=MAP, is_slippery=True)`` and
``gymnasium.make("Acrobot-v1")`` (with make's default wrappers) stepped in a Python loop and
reset on ``terminated or truncated`` for 1 environment; ``gymnasium.vector.SyncVectorEnv`` of n
such environments (its default next-step autoreset) for a batch. Gymnasium 1.4 registers no
``vector_entry_point`` for Acrobot-v1 (only CartPole and the phys2d JAX environments have one),
so there is no native vectorized peer row. Peer actions are drawn beforehand with NumPy; a peer
runs whole (vector) steps until ``peer_seconds`` (0.5 s quick, 2 s full) have passed.

Rows: ``ours_s`` and ``peer_s`` are seconds per 1e6 environment steps (one environment step =
one step of one environment; a vector step of n environments is n), so ``ratio = peer_s /
ours_s`` is the throughput ratio; ``ours_steps_per_s`` and ``peer_steps_per_s`` are extra keys
and are also printed in the case text.

The work is the same per step but not the episodes: ours follow the thesis's rules (Acrobot
ends at the unsafe action, torque -1 while a joint turns forward, instead of Gymnasium's height
test; Frozen Lake pays 2 at the goal), and ours are float32 where Gymnasium's Acrobot is float64.
Under ``vmap`` both the step and the reset are computed every step, whichever is kept, so the
episode lengths do not change our cost.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks import median_time, row
from safejax.envs import acrobot, frozen_lake

MAP = ("SFFF", "FHFH", "FFFH", "HFFG")


class Env(NamedTuple):
    """One environment of the benchmark: our functions and the Gymnasium id to compare with."""

    name: str
    reset: Callable  # (key, params) -> (obs, state)
    step: Callable  # (key, state, action, params) -> (obs, state, reward, cost, done, info)
    params: Any
    n_actions: int
    time_limit: int  # Gymnasium's max_episode_steps of the registration (TimeLimit)
    gym_id: str
    gym_kwargs: dict


def frozen_lake_env(desc=MAP, is_slippery: bool = True) -> Env:
    """Frozen Lake on ``desc`` against ``FrozenLake-v1`` with the same map."""
    return Env(
        "frozen_lake",
        frozen_lake.reset,
        frozen_lake.step,
        frozen_lake.make_params(list(desc), is_slippery),
        4,
        100,
        "FrozenLake-v1",
        {"desc": list(desc), "is_slippery": is_slippery},
    )


def acrobot_env() -> Env:
    """Acrobot with Gymnasium's constants against ``Acrobot-v1``."""
    return Env(
        "acrobot", acrobot.reset, acrobot.step, acrobot.default_params(), 3, 500, "Acrobot-v1", {}
    )


def _autoreset_step(env: Env, carry, keys, action):
    """One step of one environment, reset in the same step when it ends (done or time limit).

    ``carry = (state, t)`` with ``t`` the steps taken in the current episode, ``keys`` (2, ...)
    the keys of the step and of the reset; returns the new carry and ``(state after the reset,
    reward, ended)``.
    """
    state, t = carry
    k_step, k_reset = keys[0], keys[1]
    _, new, reward, _, done, _ = env.step(k_step, state, action, env.params)
    t = t + 1
    ended = done | (t >= env.time_limit)
    _, fresh = env.reset(k_reset, env.params)
    state = jax.tree.map(lambda a, b: jnp.where(ended, a, b), fresh, new)
    t = jnp.where(ended, 0, t)
    return (state, t), (state, reward, ended)


def make_rollout(env: Env, n_envs: int, T: int, record: bool = False):
    """The timed function: ``T`` auto-reset steps of ``n_envs`` environments, jitted.

    Returns ``rollout(key, actions=None)``: with ``actions`` None the actions are drawn inside
    the scan (uniform over ``env.n_actions``), else ``actions`` is a (T, n_envs) int array. The
    result is ``(total reward (n_envs,), episodes ended (n_envs,), final state)``, and with
    ``record`` also the states: the initial one, then the one after each step (and its reset),
    leaves (T + 1, n_envs, ...).
    """
    batch_step = jax.vmap(lambda c, k, a: _autoreset_step(env, c, k, a))

    @jax.jit
    def rollout(key, actions=None):
        k0, k_run = jax.random.split(key)
        _, state0 = jax.vmap(env.reset, (0, None))(jax.random.split(k0, n_envs), env.params)
        carry0 = (state0, jnp.zeros(n_envs, jnp.int32))

        def body(c, xs):
            carry, ret, ends = c
            k, a = xs
            k_act, k_env = jax.random.split(k)
            if a is None:  # bits % 4 is uniform, bits % 3 within 2^-32 (randint costs 2x)
                bits = jax.random.bits(k_act, (n_envs,), jnp.uint32)
                a = (bits % env.n_actions).astype(jnp.int32)
            keys = jax.random.split(k_env, (n_envs, 2))
            carry, (state, reward, ended) = batch_step(carry, keys, a)
            out = state if record else None
            return (carry, ret + reward, ends + ended), out

        init = (carry0, jnp.zeros(n_envs), jnp.zeros(n_envs, jnp.int32))
        (carry, ret, ends), states = jax.lax.scan(body, init, (jax.random.split(k_run, T), actions))
        if not record:
            return ret, ends, carry[0]
        states = jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), state0, states)
        return ret, ends, carry[0], states

    return rollout


def _gym_make(env: Env):
    import gymnasium

    return gymnasium.make(env.gym_id, **env.gym_kwargs)


def peer_steps_per_s(env: Env, n_envs: int, seconds: float, seed: int = 0) -> float:
    """Gymnasium's environment steps per second: one env in a Python loop (reset when it ends)
    for ``n_envs == 1``, else ``SyncVectorEnv`` of ``n_envs``; whole steps until ``seconds``."""
    import gymnasium

    rng = np.random.default_rng(seed)
    chunk = 1000 if n_envs == 1 else 5
    steps = 0
    if n_envs == 1:
        e = _gym_make(env)
        e.reset(seed=seed)
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            for a in rng.integers(0, env.n_actions, chunk).tolist():
                _, _, term, trunc, _ = e.step(a)
                if term or trunc:
                    e.reset()
            steps += chunk
        elapsed = time.perf_counter() - t0
    else:
        venv = gymnasium.vector.SyncVectorEnv([lambda: _gym_make(env) for _ in range(n_envs)])
        venv.reset(seed=seed)
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            for a in rng.integers(0, env.n_actions, (chunk, n_envs)):
                venv.step(a)
            steps += chunk * n_envs
        elapsed = time.perf_counter() - t0
        venv.close()
    return steps / elapsed


def run(quick: bool = False) -> list[dict]:
    reps = 3 if quick else 5
    seconds = 0.5 if quick else 2.0
    rows = []
    for env in (frozen_lake_env(), acrobot_env()):
        for n_envs in (1, 512 if quick else 4096):
            T = 1000 if n_envs == 1 else 100
            rollout = make_rollout(env, n_envs, T)
            key = jax.random.PRNGKey(0)
            t = median_time(lambda r=rollout, k=key: r(k), reps, warmup=True)
            ours = n_envs * T / t
            peer = peer_steps_per_s(env, n_envs, seconds)
            name = "python loop, 1 env" if n_envs == 1 else f"SyncVectorEnv, {n_envs} envs"
            r = row(
                "ch6_envs",
                f"{env.name} {n_envs} env{'s' * (n_envs > 1)} "
                f"(ours {ours:.3g} steps/s, peer {peer:.3g} steps/s)",
                1e6 / ours,
                f"gymnasium {name}",
                1e6 / peer,
            )
            r.update(ours_steps_per_s=ours, peer_steps_per_s=peer)
            rows.append(r)
    return rows
