"""The ``brax.envs.base.State`` of the goal-reaching robot Envs (``brax_boat``, ``brax_course``).

Both episodes end on arrival or collision and report them as the metrics ``arrived`` and
``collided`` (1.0 on the step of the event); these two functions build the state at reset and
after a step, so the two Envs differ only in their dynamics and their ``pipeline_state``.
"""

from __future__ import annotations

import jax.numpy as jnp
from brax.envs import base as brax_base


def reset_state(pipeline_state: dict, obs) -> brax_base.State:
    """The state at reset: ``obs`` (O,), reward and done 0, metrics ``arrived`` / ``collided``
    0."""
    zero = jnp.zeros(())
    return brax_base.State(
        pipeline_state=pipeline_state,
        obs=obs,
        reward=zero,
        done=zero,
        metrics={"arrived": zero, "collided": zero},
    )


def step_state(
    state: brax_base.State, pipeline_state: dict, obs, reward, done, arrived, collided
) -> brax_base.State:
    """``state`` after a step: the new ``pipeline_state``, ``obs`` (O,), ``reward`` () and
    ``done`` () (float32), and the events ``arrived`` / ``collided`` () (bool) as float32
    metrics, merged into the state's (wrappers, brax's eval among them, keep their own keys
    there)."""
    return state.replace(
        pipeline_state=pipeline_state,
        obs=obs,
        reward=reward,
        done=done,
        metrics={
            **state.metrics,
            "arrived": arrived.astype(jnp.float32),
            "collided": collided.astype(jnp.float32),
        },
    )
