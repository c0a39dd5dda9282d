"""Task families and episodes for online safe meta-RL (dissertation Ch. 6, spec ch6 §4, §7.3).

A :class:`MetaEnv` is the static description of a task family: its horizon, discount, mask
level ``eps`` and the pure functions that reset and step one task's MDP, give a policy's logits,
build the per-task mask data of Algorithm 12 and read ``(A^u(s), active(s))`` at a state. Tasks
are pytrees (``FrozenLakeParams``, ``AcrobotParams``, wind fields) so a batch of tasks is a
batch of pytrees, and every function here vmaps over tasks, episodes and seeds.

:func:`rollout` runs ``n`` fixed-length episodes of one task as one ``lax.scan`` over the horizon
(``vmap`` over episodes) under one of three executions:

* ``"masked"``: actions from the masked policy ``pi_check = pi_theta * m`` (Alg. 12 lines
  25-33, :func:`safejax.rl.masking.masked_log_probs`);
* ``"unmasked"``: actions from ``pi_theta`` (Meta SRL);
* ``"shielded"``: SAILR's advantage-based intervention (spec §4.4): the learner proposes
  ``a ~ pi_theta``; if the backup's cost advantage ``A^c_mu(s, a)`` exceeds the threshold
  (``MetaEnv.shield``), the backup policy ``mu`` controls the rest of the episode and the
  learner's surrogate trajectory ends there with reward 0.

Episodes always have ``H`` steps: after ``done`` the state is frozen and the step is marked not
``alive``. The learner's data (``learn``) is what a policy-gradient step may use. Per-episode
metrics: the discounted and undiscounted executed return and the unsafe-accident indicator
(at least one entry into the unsafe set, the event of the chance constraint (6.1b)).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from safejax.rl import masking

__all__ = ["EXECUTIONS", "MetaEnv", "Trajectory", "rollout", "log_probs"]

EXECUTIONS = ("masked", "unmasked", "shielded")


@dataclasses.dataclass(frozen=True)
class MetaEnv:
    """A task family (hashable: a static argument of jitted functions).

    Attributes:
      name: label.
      horizon: ``H``, the episode length (also the ``H`` of the mask threshold ``eps/(2H)``).
      n_actions: ``|A|``.
      n_theta: size of the flat policy parameter ``theta``.
      gamma: discount of the episode return ``eta`` (and of FTLPP's ``R-hat``).
      eps: mask level in [0, 1).
      theta_max: box ``Theta = [-theta_max, theta_max]^n_theta`` of the meta policy (spec A9).
      reset: ``(key, task) -> (obs, state)``.
      step: ``(key, state, action, task) -> (obs, state, reward, cost, done, info)``.
      logits: ``(theta (n_theta,), obs) -> (n_actions,)`` policy logits.
      mask: ``task -> mask data`` (a pytree; Alg. 12 once per task).
      unsafe_at: ``(mask data, state) -> (au (n_actions,) bool, active () bool)``.
      shield: ``(mask data, state) -> (intervene (n_actions,) bool, backup action ())``.
      descriptor: ``task -> (d,)`` float task descriptor (the input of FTLPP's networks).
      init_theta: ``key -> (n_theta,)`` the initial meta parameter ``theta-hat_1``.
      discounted_metric: report the discounted (True) or undiscounted return (spec A21).
    """

    name: str
    horizon: int
    n_actions: int
    n_theta: int
    gamma: float
    eps: float
    theta_max: float
    reset: Callable
    step: Callable
    logits: Callable
    mask: Callable
    unsafe_at: Callable
    shield: Callable
    descriptor: Callable
    init_theta: Callable
    discounted_metric: bool = False

    def __post_init__(self):
        if int(self.horizon) < 1:
            raise ValueError(f"horizon: expected an int >= 1, got {self.horizon!r}")
        if not 0.0 <= float(self.eps) < 1.0:
            raise ValueError(f"eps: expected a value in [0, 1), got {self.eps!r}")
        if not 0.0 < float(self.gamma) < 1.0:
            raise ValueError(f"gamma: expected a value in (0, 1), got {self.gamma!r}")
        if int(self.n_actions) < 1 or int(self.n_theta) < 1:
            raise ValueError("n_actions, n_theta: expected ints >= 1")
        if not float(self.theta_max) > 0:
            raise ValueError(f"theta_max: expected > 0, got {self.theta_max!r}")


class Trajectory(NamedTuple):
    """``n`` episodes of ``H`` steps (leading axes ``(n, H)``)."""

    obs: Any  # (n, H, *obs) observation the action was chosen at
    action: jax.Array  # (n, H) int32 the learner's action (its proposal when shielded)
    reward: jax.Array  # (n, H) the learner's reward (0 from a shield intervention on)
    cost: jax.Array  # (n, H) executed cost (1 on entering the unsafe set)
    au: jax.Array  # (n, H, A) bool A^u at the state
    active: jax.Array  # (n, H) bool mask active at the state
    learn: jax.Array  # (n, H) bool step belongs to the learner's data
    alive: jax.Array  # (n, H) bool the environment executed this step (before done)
    ret: jax.Array  # (n,) discounted executed return
    ret_sum: jax.Array  # (n,) undiscounted executed return
    violated: jax.Array  # (n,) bool at least one unsafe entry
    intervened: jax.Array  # (n,) bool a shield took over (always False unless shielded)


def _policy_logp(env: MetaEnv, theta, obs, au, active, execution: str):
    z = env.logits(theta, obs)
    if execution == "masked":
        return masking.masked_log_probs(z, au, active, env.eps, env.horizon)
    return jax.nn.log_softmax(z, axis=-1)


def log_probs(env: MetaEnv, theta, traj: Trajectory, execution: str):
    """(n, H) log-probability of ``traj.action`` under ``theta`` (masked when ``execution`` is
    ``"masked"``, else ``pi_theta``); differentiable in ``theta``."""
    _check_execution(execution)

    def one(obs, au, active, a):
        lp = _policy_logp(env, theta, obs, au, active, execution)
        return lp[a]

    return jax.vmap(jax.vmap(one))(traj.obs, traj.au, traj.active, traj.action)


def _check_execution(execution):
    if execution not in EXECUTIONS:
        raise ValueError(f"execution: expected one of {EXECUTIONS}, got {execution!r}")


def _episode(env: MetaEnv, execution: str, key, theta, task, mdata):
    k_reset, k_run = jax.random.split(key)
    obs0, state0 = env.reset(k_reset, task)
    gamma = jnp.asarray(env.gamma, jnp.float32)

    def body(carry, inp):
        obs, state, done, shielded, violated, disc = carry
        k_act, k_env = jax.random.split(inp)
        au, active = env.unsafe_at(mdata, state)
        logp = _policy_logp(env, theta, obs, au, active, execution)
        proposal = jax.random.categorical(k_act, logp).astype(jnp.int32)
        if execution == "shielded":
            intervene, backup = env.shield(mdata, state)
            takeover = ~shielded & intervene[proposal]
            now_shielded = shielded | takeover
            action = jnp.where(now_shielded, jnp.asarray(backup, jnp.int32), proposal)
        else:
            takeover = jnp.asarray(False)
            now_shielded = shielded
            action = proposal
        obs2, state2, r, c, d, _ = env.step(k_env, state, action, task)
        alive = ~done
        learn = alive & ~shielded
        r = jnp.where(alive, r, 0.0).astype(jnp.float32)
        c = jnp.where(alive, c, 0.0).astype(jnp.float32)
        r_learn = jnp.where(learn & ~takeover, r, 0.0)
        keep = lambda new, old: jax.tree.map(lambda a, b: jnp.where(done, b, a), new, old)  # noqa: E731
        out = (obs, proposal, r_learn, c, au, active, learn, alive, disc * r, r)
        carry = (
            keep(obs2, obs),
            keep(state2, state),
            done | d,
            now_shielded,
            violated | (c > 0),
            disc * gamma,
        )
        return carry, out

    false = jnp.asarray(False)
    init = (obs0, state0, false, false, false, jnp.asarray(1.0, jnp.float32))
    keys = jax.random.split(k_run, env.horizon)
    carry, out = jax.lax.scan(body, init, keys)
    obs, action, r_learn, cost, au, active, learn, alive, disc_r, r = out
    return Trajectory(
        obs,
        action,
        r_learn,
        cost,
        au,
        active,
        learn,
        alive,
        jnp.sum(disc_r),
        jnp.sum(r),
        carry[4],
        carry[3],
    )


def rollout(env: MetaEnv, key, theta, task, mdata, n: int, execution: str = "masked"):
    """``n`` episodes of ``task`` under ``theta`` (module doc).

    Args:
      env: the task family.
      key: PRNG key.
      theta: (n_theta,) policy parameters.
      task: one task pytree.
      mdata: ``env.mask(task)``.
      n: number of episodes (static).
      execution: ``"masked"``, ``"unmasked"`` or ``"shielded"`` (static).

    Returns:
      ``Trajectory`` with leading axes ``(n, H)`` (per-episode fields ``(n,)``).
    """
    _check_execution(execution)
    if int(n) < 1:
        raise ValueError(f"n: expected an int >= 1, got {n!r}")
    keys = jax.random.split(key, int(n))
    return jax.vmap(lambda k: _episode(env, execution, k, theta, task, mdata))(keys)
