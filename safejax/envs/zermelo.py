"""Zermelo's navigation problem with constant-speed boats in a wind field (dissertation Sec. 4.5).

Each robot has state ``x = (x_q1, x_q2, x_r)`` (position in m, heading in rad) on
``X = [0, 100]^2 x [-pi, pi)`` and steering input ``u`` from ``U = {+-0.3 pi, +-0.15 pi, 0}``:

    dx_q1/dt = v cos x_r + nu(x_q1, x_q2),   dx_q2/dt = v sin x_r,   dx_r/dt = (v / L) tan u,

with ``L = 1.5`` m, ``v = 0.5`` m/s and the wind ``nu`` acting along x_q1 (``envs.wind``).
Integration is RK4 with ``dt = 0.05`` s, the heading wrapped every step (spec ch4 §4.2). Robots
are retired at their goal disk; a robot that enters the obstacle, leaves the domain or comes
within ``2 zeta`` of another active robot is stopped and flagged.

The API is functional and gymnax-like: ``reset(params, starts, goals) -> State`` and
``step(params, state, controls, field) -> (State, Events)``; everything vmaps over scenarios.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from safejax import _checks
from safejax.envs import wind as _wind

__all__ = [
    "Params",
    "State",
    "Events",
    "CONTROLS",
    "swap_layout",
    "dynamics",
    "rk4",
    "reset",
    "step",
    "hold",
    "in_obstacle",
]

CONTROLS = (-0.3 * math.pi, -0.15 * math.pi, 0.0, 0.15 * math.pi, 0.3 * math.pi)


def swap_layout():
    """The eight robots of Fig. 4.4b (spec ch4 §4.7): starts (8, 3) on the square ring
    [20, 80]^2 with their headings, and the antipodal goals (8, 2) they swap to (m, rad)."""
    h = math.pi / 2
    rows = np.array(
        [
            (20, 80, h, 80, 20),
            (80, 80, h, 20, 20),
            (80, 50, -h, 20, 50),
            (80, 20, -h, 20, 80),
            (20, 20, -h, 80, 80),
            (20, 50, h, 80, 50),
            (50, 85, -h, 50, 15),
            (50, 15, h, 50, 85),
        ],
        dtype=float,
    )
    return rows[:, :3], rows[:, 3:]


# event codes of State.status (ABSENT: a padding robot that takes no part)
ACTIVE, ARRIVED, OBSTACLE, ROBOT, EXIT, ABSENT = 0, 1, 2, 3, 4, 5


class Params(NamedTuple):
    """Boat, domain and task constants (defaults: Sec. 4.5 and spec ch4 §6 A5).

    Attributes:
      length: boat length L (m); speed: v (m/s); dt: RK4 step (s).
      domain: side of the square domain (m).
      obstacle: (2, 2) box ``[[lo_1, lo_2], [hi_1, hi_2]]`` (m).
      goal_radius: r_G (m); zeta: robot radius (m), collision when two centres are < 2 zeta.
      wind_spec: the ``envs.wind.WindSpec`` of the fields passed to ``step``.
    """

    length: float = 1.5
    speed: float = 0.5
    dt: float = 0.05
    domain: float = 100.0
    obstacle: tuple = ((47.5, 45.0), (52.5, 55.0))
    goal_radius: float = 6.0
    zeta: float = 1.5
    wind_spec: _wind.WindSpec = _wind.WindSpec()


class State(NamedTuple):
    """Team state (a pytree): ``x`` (n, 3), ``goals`` (n, 2), ``status`` (n,) int32 event codes
    (0 active, 1 arrived, 2 obstacle, 3 robot collision, 4 left the domain, 5 absent),
    ``time`` (n,) of the last change and the clock ``t``."""

    x: jax.Array
    goals: jax.Array
    status: jax.Array
    time: jax.Array
    t: jax.Array


class Events(NamedTuple):
    """What happened in one step, per robot (bools): arrived, obstacle, robot, exit."""

    arrived: jax.Array
    obstacle: jax.Array
    robot: jax.Array
    exit: jax.Array


def dynamics(params: Params, x, u, field):
    """dx/dt for one robot: x (3,), u scalar steering angle, field a ``WindField``."""
    nu = _wind.speed(field, x[:2], params.wind_spec)
    v = params.speed
    return jnp.stack([v * jnp.cos(x[2]) + nu, v * jnp.sin(x[2]), (v / params.length) * jnp.tan(u)])


def _wrap(theta):
    return (theta + math.pi) % (2 * math.pi) - math.pi


def rk4(params: Params, x, u, field):
    """Ch. 4, Sec. 4.2: one RK4 step of ``dt`` (heading wrapped to [-pi, pi))."""
    dt = params.dt
    k1 = dynamics(params, x, u, field)
    k2 = dynamics(params, x + 0.5 * dt * k1, u, field)
    k3 = dynamics(params, x + 0.5 * dt * k2, u, field)
    k4 = dynamics(params, x + dt * k3, u, field)
    out = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return out.at[2].set(_wrap(out[2]))


def in_obstacle(params: Params, q):
    """Whether positions ``q`` (..., 2) (m) lie in the closed obstacle box (``step``'s test).

    Operators only, so NumPy in gives NumPy out (host-side checks keep float64) and jax in gives
    jax out.
    """
    (lo1, lo2), (hi1, hi2) = params.obstacle
    return (q[..., 0] >= lo1) & (q[..., 0] <= hi1) & (q[..., 1] >= lo2) & (q[..., 1] <= hi2)


def _outside(params: Params, q):
    return jnp.any((q < 0) | (q > params.domain), axis=-1)


def reset(params: Params, starts, goals) -> State:
    """Ch. 4, Sec. 4.2: team at ``starts`` (n, 3) with goal centres ``goals`` (n, 2); all active.

    Raises ``ValueError`` when a start lies inside the obstacle or outside X, or a goal outside
    the domain (eagerly, and under ``jit`` in checked mode, ``safejax.checked``).
    """
    starts = _checks.as_array("starts", starts, ndim=2)
    goals = _checks.as_array("goals", goals, ndim=2)
    if starts.shape[1] != 3 or goals.shape != (starts.shape[0], 2):
        raise ValueError(
            f"starts/goals: expected (n, 3) and (n, 2), got {starts.shape} and {goals.shape}"
        )
    _checks.check(
        "starts", ~jnp.any(in_obstacle(params, starts[:, :2])), "a start lies inside the obstacle"
    )
    in_x = ~jnp.any(_outside(params, starts[:, :2]))
    _checks.check("starts", in_x, f"expected positions in [0, {params.domain}]^2")
    in_x = ~jnp.any(_outside(params, goals))
    _checks.check("goals", in_x, f"expected goal centres in [0, {params.domain}]^2")
    n = starts.shape[0]
    x = starts.at[:, 2].set(_wrap(starts[:, 2]))
    zeros = jnp.zeros((n,), x.dtype)
    return State(x, goals, jnp.zeros((n,), jnp.int32), zeros, jnp.zeros((), x.dtype))


def step(params: Params, state: State, controls, field) -> tuple[State, Events]:
    """Ch. 4, Sec. 4.2: advance the team by ``dt`` with steering angles ``controls`` (n,) in a wind
    ``field``.

    Only active robots move; events are checked after the step, in the order goal, obstacle,
    domain exit, robot collision (between active robots, centres closer than ``2 zeta``).
    """
    active = state.status == ACTIVE
    moved = jax.vmap(lambda x, u: rk4(params, x, u, field))(state.x, controls)
    x = jnp.where(active[:, None], moved, state.x)
    q = x[:, :2]
    arrived = active & (jnp.linalg.norm(q - state.goals, axis=1) <= params.goal_radius)
    obstacle = active & ~arrived & in_obstacle(params, q)
    exit_ = active & ~arrived & ~obstacle & _outside(params, q)
    still = active & ~arrived
    d = jnp.linalg.norm(q[:, None] - q[None], axis=-1)
    close = (d < 2 * params.zeta) & still[:, None] & still[None, :]
    close = close & ~jnp.eye(q.shape[0], dtype=bool)
    robot = still & ~obstacle & ~exit_ & jnp.any(close, axis=1)
    t = state.t + params.dt
    status = jnp.select(
        [arrived, obstacle, robot, exit_], [ARRIVED, OBSTACLE, ROBOT, EXIT], state.status
    ).astype(jnp.int32)
    time = jnp.where(status != state.status, t, state.time)
    return State(x, state.goals, status, time, t), Events(arrived, obstacle, robot, exit_)


def hold(params: Params, state: State, controls, field, n: int) -> State:
    """``n`` (static) ``step`` s with the steering angles ``controls`` (n_robots,) held fixed
    (a zero-order hold of one decision; events are still checked after every RK4 step)."""

    def one(s, _):
        return step(params, s, controls, field)[0], None

    return jax.lax.scan(one, state, None, length=n)[0]
