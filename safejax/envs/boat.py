"""One Zermelo boat steering to a goal disk in a wind field: the single-boat step.

This is the one implementation of the single-boat task: the masked boat family of Ch. 6
(``rl.meta_zermelo``, with the five steering angles of Sec. 4.5), the brax ``BoatEnv``
(``envs.brax_boat``, a continuous steering angle) and the gymnax ``gymnax_mdps.Boat`` all call
:func:`reset` and :func:`step`. The physics are ``envs.zermelo`` (RK4 in a Von Karman field,
events after every RK4 step).

* Params: ``BoatParams``, the task's wind ``field`` and ``start`` (leaves) and the static
  ``BoatSpec`` (boat constants, substeps, goal, bonus and penalty).
* Observation (6,) float32: position / D, cos and sin of the heading, (goal - position) / D
  (``D`` the domain side).
* Step: ``substeps`` RK4 steps of ``spec.params.dt`` with the steering angle ``action`` (rad);
  reward the metres of progress towards the goal ``+ bonus`` on arrival ``- penalty`` on
  entering the unsafe set (the obstacle or leaving [0, D]^2), cost 1 on entering the unsafe
  set, done on either or on arrival. After the end the boat is frozen: reward, cost and the
  events are 0.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from safejax.envs import wind as _wind
from safejax.envs import zermelo

__all__ = ["BoatSpec", "BoatParams", "observe", "reset", "step"]


class BoatSpec(NamedTuple):
    """Static description of the single-boat task (hashable).

    Attributes:
      params: boat and domain constants (``zermelo.Params``; its ``wind_spec`` is the fields').
      substeps: RK4 steps of ``params.dt`` per step.
      goal: goal centre (m).
      bonus: reward on arrival; penalty: reward subtracted on entering the unsafe set.
    """

    params: zermelo.Params = zermelo.Params()
    substeps: int = 40
    goal: tuple = (80.0, 50.0)
    bonus: float = 10.0
    penalty: float = 0.0


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class BoatParams:
    """One single-boat task (a pytree; a batch of tasks is a batch of params).

    Data fields (leaves): ``field``, the ``envs.wind.WindField`` the boat sails in (of
    ``spec.params.wind_spec``), and ``start`` (3,), the start ``(x1, x2, heading)`` of
    :func:`reset` (m, m, rad). Static field (part of the tree structure, so one batch shares
    it): ``spec``, the ``BoatSpec``.
    """

    field: Any
    start: Any
    spec: BoatSpec = dataclasses.field(default=BoatSpec(), metadata=dict(static=True))

    def replace(self, **changes) -> BoatParams:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)


def _checked(params) -> BoatParams:
    if not isinstance(params, BoatParams):
        raise ValueError(f"params: expected BoatParams, got {type(params).__name__}")
    if not isinstance(params.field, _wind.WindField):
        raise ValueError(f"params.field: expected a WindField, got {type(params.field).__name__}")
    if jnp.shape(params.start) != (3,):
        raise ValueError(f"params.start: expected shape (3,), got {jnp.shape(params.start)}")
    return params


def observe(state: zermelo.State, params: BoatParams):
    """The observation (6,) float32 of the boat's state (module doc)."""
    spec = params.spec
    x = state.x[0]
    D = spec.params.domain
    goal = jnp.asarray(spec.goal, x.dtype)
    trig = jnp.stack([jnp.cos(x[2]), jnp.sin(x[2])])
    return jnp.concatenate([x[:2] / D, trig, (goal - x[:2]) / D]).astype(jnp.float32)


def reset(key, params: BoatParams):
    """``(obs, zermelo.State)`` of one active boat at ``params.start`` (``key`` is unused: the
    start is the task's).

    Raises:
      ValueError: for params that are not ``BoatParams`` (or a start not of shape (3,)), and as
        ``zermelo.reset`` for a start inside the obstacle or outside the domain.
    """
    del key
    params = _checked(params)
    x = jnp.asarray(params.start)[None]
    state = zermelo.reset(params.spec.params, x, jnp.asarray([params.spec.goal], x.dtype))
    return observe(state, params), state


def step(key, state: zermelo.State, action, params: BoatParams):
    """One step with the steering angle ``action`` () (rad) in ``params.field`` (module doc;
    ``key`` is unused: the step is deterministic).

    Returns:
      ``(obs, state, reward, cost, done, info)``: reward and cost () float32, done () bool,
      ``info = {"arrived", "unsafe"}`` () bools (events of this step).

    Raises:
      ValueError: at trace time, for params that are not ``BoatParams`` or an ``action`` that
        is not a scalar.
    """
    del key
    params = _checked(params)
    spec = params.spec
    u = jnp.asarray(action, state.x.dtype)
    if u.shape != ():
        raise ValueError(f"action: expected a scalar steering angle, got shape {u.shape}")
    goal = jnp.asarray(spec.goal, state.x.dtype)
    before = jnp.linalg.norm(state.x[0, :2] - goal)
    state2 = zermelo.hold(spec.params, state, u[None], params.field, spec.substeps)
    was = state.status[0] == zermelo.ACTIVE
    status = state2.status[0]
    arrived = was & (status == zermelo.ARRIVED)
    unsafe = was & ((status == zermelo.OBSTACLE) | (status == zermelo.EXIT))
    progress = before - jnp.linalg.norm(state2.x[0, :2] - goal)
    reward = (progress + spec.bonus * arrived - spec.penalty * unsafe).astype(jnp.float32)
    cost = unsafe.astype(jnp.float32)
    done = status != zermelo.ACTIVE
    info = {"arrived": arrived, "unsafe": unsafe}
    return observe(state2, params), state2, reward, cost, done, info
