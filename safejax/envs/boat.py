"""One Zermelo boat steering to a goal disk in a wind field: the single-boat step.

This is the one implementation of the single-boat task: the masked boat family of Ch. 6
(``rl.meta_zermelo``, with the five steering angles of Sec. 4.5) and the brax ``BoatEnv``
(``envs.brax_boat``, a continuous steering angle) both call :func:`reset` and :func:`step`.
The physics are ``envs.zermelo`` (RK4 in a Von Karman field, events after every RK4 step).

* Observation (6,) float32: position / D, cos and sin of the heading, (goal - position) / D
  (``D`` the domain side).
* Step: ``substeps`` RK4 steps of ``params.dt`` with the steering angle ``u``; reward the metres
  of progress towards the goal ``+ bonus`` on arrival ``- penalty`` on entering the unsafe set
  (the obstacle or leaving [0, D]^2), cost 1 on entering the unsafe set, done on either or on
  arrival. After the end the boat is frozen: reward, cost and the events are 0.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from safejax.envs import zermelo

__all__ = ["BoatSpec", "observe", "reset", "step"]


class BoatSpec(NamedTuple):
    """Static description of the single-boat task (hashable).

    Attributes:
      params: boat and domain constants (``zermelo.Params``; its ``wind_spec`` is the fields').
      substeps: RK4 steps of ``params.dt`` per step.
      start: (x1, x2, heading) default start; goal: goal centre (m).
      bonus: reward on arrival; penalty: reward subtracted on entering the unsafe set.
    """

    params: zermelo.Params = zermelo.Params()
    substeps: int = 40
    start: tuple = (20.0, 50.0, 0.0)
    goal: tuple = (80.0, 50.0)
    bonus: float = 10.0
    penalty: float = 0.0


def observe(spec: BoatSpec, x):
    """The observation (6,) float32 of one boat's state x (3,) (module doc)."""
    D = spec.params.domain
    goal = jnp.asarray(spec.goal, x.dtype)
    trig = jnp.stack([jnp.cos(x[2]), jnp.sin(x[2])])
    return jnp.concatenate([x[:2] / D, trig, (goal - x[:2]) / D]).astype(jnp.float32)


def reset(spec: BoatSpec, x0=None):
    """``(obs, zermelo.State)`` of one boat at ``x0`` (3,) (default ``spec.start``), active."""
    x = jnp.asarray([spec.start], jnp.float32) if x0 is None else jnp.asarray(x0)[None]
    state = zermelo.reset(spec.params, x, jnp.asarray([spec.goal], x.dtype))
    return observe(spec, state.x[0]), state


def step(spec: BoatSpec, state: zermelo.State, u, field):
    """One step with the steering angle ``u`` () in the wind ``field`` (module doc).

    Returns:
      ``(obs, state, reward, cost, done, info)``: reward and cost () float32, done () bool,
      ``info = {"arrived", "unsafe"}`` () bools (events of this step).
    """
    u = jnp.asarray(u, state.x.dtype)
    goal = jnp.asarray(spec.goal, state.x.dtype)
    before = jnp.linalg.norm(state.x[0, :2] - goal)
    state2 = zermelo.hold(spec.params, state, u[None], field, spec.substeps)
    was = state.status[0] == zermelo.ACTIVE
    status = state2.status[0]
    arrived = was & (status == zermelo.ARRIVED)
    unsafe = was & ((status == zermelo.OBSTACLE) | (status == zermelo.EXIT))
    progress = before - jnp.linalg.norm(state2.x[0, :2] - goal)
    reward = (progress + spec.bonus * arrived - spec.penalty * unsafe).astype(jnp.float32)
    cost = unsafe.astype(jnp.float32)
    done = status != zermelo.ACTIVE
    info = {"arrived": arrived, "unsafe": unsafe}
    return observe(spec, state2.x[0]), state2, reward, cost, done, info
