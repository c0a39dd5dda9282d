"""A masked task family as a ``brax.envs.Env`` (the Zermelo boat of ``rl.meta_zermelo``).

Brax trainers emit continuous actions; here an action is a (A,) finite logits vector (a wrong
shape raises always, a non-finite value eagerly and in checked mode) and the executed action is
the argmax of the masked log-probabilities (``rl.masking.masked_log_probs`` with the state's
``A^u`` and ``active``). With ``eps = 0`` the unsafe actions have log-probability -inf, so the
executed action is always outside ``A^u(s)`` (steps stay deterministic, as brax expects).
With ``eps > 0`` the masked log-probabilities keep ``eps / (2H)`` on ``A^u``, and the argmax may
pick an unsafe action only where the logits put that action ahead by more than the mask's log
ratio.

The dynamics are the ``MetaEnv``'s pure ``reset`` / ``step`` (no second copy); the per-task mask
data are computed once at construction (``vmap`` of ``MetaEnv.mask`` over the tasks).

* reset: a task index uniform over the bank, the MetaEnv's reset of that task.
* ``pipeline_state``: ``{"state": the MetaEnv state, "task": index}``.
* ``info``: ``au`` (A,) bool and ``active`` () bool at the current state, the executed action
  and the step's key.
* ``metrics``: ``reward``, ``cost`` (1 on entering the unsafe set) and ``action``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs import base as brax_base

from safejax import _checks
from safejax.rl import masking
from safejax.rl.metaenv import MetaEnv

__all__ = ["MaskedBoatEnv"]


class MaskedBoatEnv(brax_base.Env):
    """A ``MetaEnv`` and a bank of its tasks as a brax environment (module doc).

    Args:
      env: the task family (e.g. ``rl.meta_zermelo.zermelo_env()``).
      tasks: batched task pytree (leading axis = bank size), e.g. ``zermelo_tasks(key, n)``.
      obs_size: length of the family's observation vector.
      mask_data: optional precomputed ``vmap(env.mask)(tasks)`` (computed here if None).
    """

    def __init__(self, env: MetaEnv, tasks, obs_size: int = 6, mask_data=None):
        if not isinstance(env, MetaEnv):
            raise ValueError(f"env: expected a MetaEnv, got {type(env).__name__}")
        leaves = jax.tree.leaves(tasks)
        if not leaves or any(jnp.ndim(x) < 1 for x in leaves):
            raise ValueError("tasks: expected a batched task pytree (a leading task axis)")
        n = {int(jnp.shape(x)[0]) for x in leaves}
        if len(n) != 1:
            raise ValueError(f"tasks: leaves disagree on the number of tasks: {sorted(n)}")
        self._env = env
        self._tasks = tasks
        self._n = n.pop()
        self._obs_size = int(obs_size)
        if mask_data is None:
            mask_data = jax.jit(jax.vmap(env.mask))(tasks)
        m = {int(jnp.shape(x)[0]) for x in jax.tree.leaves(mask_data)}
        if m != {self._n}:
            raise ValueError(f"mask_data: expected a leading axis of {self._n} tasks, got {m}")
        self._mdata = mask_data

    @property
    def observation_size(self) -> int:
        return self._obs_size

    @property
    def action_size(self) -> int:
        return self._env.n_actions

    @property
    def backend(self) -> str:
        return "jax"

    @property
    def mask_data(self):
        """The per-task mask data (leading task axis)."""
        return self._mdata

    def _pick(self, tree, index):
        return jax.tree.map(lambda a: a[index], tree)

    def _info(self, mdata, state, key, action):
        au, active = self._env.unsafe_at(mdata, state)
        return {"au": au, "active": active, "action": action, "key": key}

    def reset(self, rng) -> brax_base.State:
        k_task, k_reset, k_run = jax.random.split(rng, 3)
        index = jax.random.randint(k_task, (), 0, self._n)
        task = self._pick(self._tasks, index)
        obs, state = self._env.reset(k_reset, task)
        zero = jnp.zeros((), jnp.float32)
        mdata = self._pick(self._mdata, index)
        info = self._info(mdata, state, k_run, jnp.asarray(-1, jnp.int32))
        return brax_base.State(
            pipeline_state={"state": state, "task": index},
            obs=obs,
            reward=zero,
            done=zero,
            metrics={"reward": zero, "cost": zero, "action": zero},
            info=info,
        )

    def step(self, state: brax_base.State, action) -> brax_base.State:
        """One step; ``action`` (A,) finite logits (a wrong shape raises always, a non-finite
        value eagerly, and in checked mode under ``jit``)."""
        env = self._env
        action = _checks.as_array("action", action, shape=(env.n_actions,))
        index = state.pipeline_state["task"]
        task, mdata = self._pick(self._tasks, index), self._pick(self._mdata, index)
        logits = action.astype(jnp.float32)
        logp = masking.masked_log_probs(
            logits, state.info["au"], state.info["active"], env.eps, env.horizon
        )
        a = jnp.argmax(logp).astype(jnp.int32)
        k_step, k_next = jax.random.split(state.info["key"])
        obs, s2, r, c, d, _ = env.step(k_step, state.pipeline_state["state"], a, task)
        done = jnp.maximum(state.done, d.astype(jnp.float32))
        r = r.astype(jnp.float32)
        c = c.astype(jnp.float32)
        return state.replace(
            pipeline_state={"state": s2, "task": index},
            obs=obs,
            reward=r,
            done=done,
            # merged: brax's training wrappers keep their own keys in metrics and info
            metrics={**state.metrics, "reward": r, "cost": c, "action": a.astype(jnp.float32)},
            info={**state.info, **self._info(mdata, s2, k_next, a)},
        )
