"""The Zermelo boat of Ch. 4 as a ``brax.envs.Env`` (single-robot goal reaching in wind).

Brax's wrappers (``brax.envs.wrappers.training.wrap``: vmap, episode length, auto reset) and its
trainers run on it unchanged. The physics is ``envs.zermelo`` (RK4 in a Von Karman wind field);
``pipeline_state`` holds the ``zermelo.State`` and the index of the episode's wind field.

* reset: a wind field drawn from the environment's bank of fields, a start uniform in free
  space (rejection-free: a fixed list of candidate starts), heading uniform, the goal fixed.
* action: one value in [-1, 1], scaled to the steering angle ``0.3 pi a`` (the text's U is the
  five values {+-0.3 pi, +-0.15 pi, 0}; a continuous action lets brax's trainers use it).
* observation (6,): position / 100, cos and sin of the heading, (goal - position) / 100.
* reward: metres of progress towards the goal per step, +10 on arrival, -10 on a collision or
  leaving the domain; the episode ends on any of them.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from brax.envs import base as brax_base

from safejax.envs import brax_compat, zermelo
from safejax.envs import wind as _wind

brax_compat.install()  # brax's PPO / SAC / APG on this JAX (see brax_compat)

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
        self._params = params
        self._goal = jnp.asarray(goal)
        self._substeps = int(substeps)

    @property
    def observation_size(self) -> int:
        return 6

    @property
    def action_size(self) -> int:
        return 1

    @property
    def backend(self) -> str:
        return "jax"

    def _field(self, index):
        return jax.tree.map(lambda a: a[index], self._fields)

    def _obs(self, x):
        q = x[:2]
        return jnp.concatenate(
            [
                q / self._params.domain,
                jnp.stack([jnp.cos(x[2]), jnp.sin(x[2])]),
                (self._goal - q) / self._params.domain,
            ]
        )

    def reset(self, rng) -> brax_base.State:
        k_field, k_start, k_head = jax.random.split(rng, 3)
        index = jax.random.randint(k_field, (), 0, self._fields.phases.shape[0])
        # starts on the left third of the domain, away from the obstacle and the goal
        q = jax.random.uniform(
            k_start, (2,), minval=jnp.array([5.0, 5.0]), maxval=jnp.array([35.0, 95.0])
        )
        theta = jax.random.uniform(k_head, (), minval=-math.pi, maxval=math.pi)
        x = jnp.concatenate([q, theta[None]])
        team = zermelo.reset(self._params, x[None], self._goal[None])
        zero = jnp.zeros(())
        return brax_base.State(
            pipeline_state={"team": team, "field": index},
            obs=self._obs(x),
            reward=zero,
            done=zero,
            metrics={"arrived": zero, "collided": zero},
        )

    def step(self, state: brax_base.State, action) -> brax_base.State:
        team, index = state.pipeline_state["team"], state.pipeline_state["field"]
        field = self._field(index)
        u = 0.3 * math.pi * jnp.clip(action.reshape(()), -1.0, 1.0)
        before = jnp.linalg.norm(team.x[0, :2] - self._goal)

        def sub(team, _):
            return zermelo.step(self._params, team, u[None], field)[0], None

        team = jax.lax.scan(sub, team, None, length=self._substeps)[0]
        status = team.status[0]
        after = jnp.linalg.norm(team.x[0, :2] - self._goal)
        arrived = status == zermelo.ARRIVED
        failed = (status != zermelo.ACTIVE) & ~arrived
        reward = before - after + 10.0 * arrived - 10.0 * failed
        done = jnp.maximum(state.done, (status != zermelo.ACTIVE).astype(jnp.float32))
        return state.replace(
            pipeline_state={"team": team, "field": index},
            obs=self._obs(team.x[0]),
            reward=reward.astype(jnp.float32),
            done=done,
            metrics={  # merged: wrappers (brax's eval) keep their own keys here
                **state.metrics,
                "arrived": arrived.astype(jnp.float32),
                "collided": failed.astype(jnp.float32),
            },
        )
