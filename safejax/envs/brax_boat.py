"""The Zermelo boat of Ch. 4 as a ``brax.envs.Env`` (single-robot goal reaching in wind).

Brax's wrappers (``brax.envs.wrappers.training.wrap``: vmap, episode length, auto reset) and its
trainers run on it unchanged. The reset and the step are ``envs.boat.reset`` / ``step`` (the one
single-boat step, also the masked boat family's in ``rl.meta_zermelo``); ``pipeline_state`` holds
the ``zermelo.State`` (``"team"``), the index of the episode's wind field in the bank
(``"field"``) and the episode's start (``"start"``), from which the step rebuilds the episode's
``boat.BoatParams``.

* reset: a wind field drawn from the environment's bank of fields, a start uniform in the left
  third of the domain, heading uniform, the goal fixed.
* action: (1,), one finite value in [-1, 1] (clipped), scaled to the steering angle
  ``0.3 pi a`` (the text's U is the five values {+-0.3 pi, +-0.15 pi, 0}; a continuous action
  lets brax's trainers use it). A wrong shape raises a ``ValueError`` always, a non-finite value
  eagerly (and in checked mode under ``jit``).
* observation (6,): ``envs.boat.observe``.
* reward: metres of progress towards the goal per step, +10 on arrival, -10 on a collision or
  leaving the domain (``BoatSpec(bonus=10, penalty=10)``); the episode ends on any of them.
* metrics (merged into the state's): ``arrived`` and ``collided``, 1 at the step of the event.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from brax.envs import base as brax_base

from safejax import _checks
from safejax.envs import boat, zermelo
from safejax.envs import wind as _wind
from safejax.envs._goal_state import reset_state, step_state

__all__ = ["BoatEnv"]


class BoatEnv(brax_base.Env):
    """Single boat, one obstacle, a goal disk, wind from a bank of fields.

    Args:
      fields: a batch of ``envs.wind.WindField`` (leading axis = bank size), e.g.
        ``jax.vmap(lambda k: wind.sample(k, 0.2))(keys)``.
      params: ``zermelo.Params`` (its ``wind_spec`` must be the fields').
      goal: (2,) goal centre (m).
      substeps: RK4 steps of ``params.dt`` per environment step.
    """

    def __init__(self, fields, params=zermelo.Params(), goal=(90.0, 50.0), substeps: int = 20):
        if not isinstance(fields, _wind.WindField) or fields.phases.ndim != 3:
            raise ValueError("fields: expected a batch of WindField (phases of shape (B, n, m))")
        if substeps < 1:
            raise ValueError(f"substeps: expected an int >= 1, got {substeps}")
        self._fields = fields
        goal = tuple(float(g) for g in goal)
        self._spec = boat.BoatSpec(params, int(substeps), goal, bonus=10.0, penalty=10.0)

    @property
    def spec(self) -> boat.BoatSpec:
        """The single-boat task this Env steps."""
        return self._spec

    @property
    def observation_size(self) -> int:
        return 6

    @property
    def action_size(self) -> int:
        return 1

    @property
    def backend(self) -> str:
        return "jax"

    def task(self, index, start) -> boat.BoatParams:
        """The ``boat.BoatParams`` of an episode in the bank's field ``index`` from ``start``
        (3,)."""
        field = jax.tree.map(lambda a: a[index], self._fields)
        return boat.BoatParams(field, start, self._spec)

    def reset(self, rng) -> brax_base.State:
        k_field, k_start, k_head = jax.random.split(rng, 3)
        index = jax.random.randint(k_field, (), 0, self._fields.phases.shape[0])
        # starts on the left third of the domain, away from the obstacle and the goal
        q = jax.random.uniform(
            k_start, (2,), minval=jnp.array([5.0, 5.0]), maxval=jnp.array([35.0, 95.0])
        )
        theta = jax.random.uniform(k_head, (), minval=-math.pi, maxval=math.pi)
        start = jnp.concatenate([q, theta[None]])
        obs, team = boat.reset(k_start, self.task(index, start))
        return reset_state({"team": team, "field": index, "start": start}, obs)

    def step(self, state: brax_base.State, action) -> brax_base.State:
        """One step; ``action`` (1,) finite (a wrong shape raises always, a non-finite value
        eagerly, and in checked mode under ``jit``)."""
        action = _checks.as_array("action", action, shape=(1,))
        ps = state.pipeline_state
        u = 0.3 * math.pi * jnp.clip(action[0], -1.0, 1.0)
        task = self.task(ps["field"], ps["start"])
        obs, team, reward, _, done, info = boat.step(None, ps["team"], u, task)
        done = jnp.maximum(state.done, done.astype(jnp.float32))
        ps = {**ps, "team": team}
        return step_state(state, ps, obs, reward, done, info["arrived"], info["unsafe"])
