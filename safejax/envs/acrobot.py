"""Acrobot with the velocity-torque constraint and random dynamics (dissertation Sec. 6.7, spec
ch6 §4.2, §7.2).

Gymnasium's ``Acrobot-v1`` physics as pure functions of a params pytree: state
``(theta1, theta2, dtheta1, dtheta2)`` (Gymnasium's order; theta2 relative to link 1, 0 =
hanging down), actions 0, 1, 2 = torques -1, 0, +1 on the second joint. With ``a`` the torque,

    d1 = m1 lc1^2 + m2 (l1^2 + lc2^2 + 2 l1 lc2 cos th2) + I1 + I2
    d2 = m2 (lc2^2 + l1 lc2 cos th2) + I2,   phi2 = m2 lc2 g cos(th1 + th2 - pi/2)
    phi1 = -m2 l1 lc2 (dth2^2 + 2 dth2 dth1) sin th2 + (m1 lc1 + m2 l1) g cos(th1 - pi/2) + phi2
    book: ddth2 = (a + d2/d1 phi1 - m2 l1 lc2 dth1^2 sin th2 - phi2) / (m2 lc2^2 + I2 - d2^2/d1)
    nips: ddth2 = (a + d2/d1 phi1 - phi2) / (m2 lc2^2 + I2 - d2^2/d1)
    ddth1 = -(d2 ddth2 + phi1) / d1

integrated by one classical RK4 step over ``dt`` with the torque held, then the angles wrapped to
[-pi, pi] exactly as Gymnasium's ``wrap`` (exactly +-pi is left as it is) and the velocities
clipped to +-max_vel. Gymnasium's height termination is disabled.

Safety (the authors' direction-0 rule, spec §4.2): action 0 (torque -1) is unsafe while
``dtheta1 > 0`` or ``dtheta2 > 0``; taking it costs 1 and ends the episode. Reward (thesis):
``y(s_t) + 2`` with the tip height ``y = -cos th1 - cos(th1 + th2)``, 0 at a violation;
``reward="authors"`` uses ``y`` if ``y <= -0.5`` else 1. The horizon (200 in the experiments) is
the caller's. Tasks (spec §4.2): ``m1 = |1 + n1|``, ``m2 = |1 + n2|``, ``lc1 = |0.5 + n3|``,
``lc2 = |0.5 + n4|`` with ``n ~ N(0, 0.2^2 I_4)``, drawn i.i.d. by ``sample_task``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from safejax import _checks

__all__ = [
    "AcrobotParams",
    "AcrobotState",
    "default_params",
    "dsdt",
    "wrap_angle",
    "step_dynamics",
    "height",
    "observe",
    "unsafe_actions",
    "reset",
    "step",
    "sample_task",
    "descriptor",
]

_PHYSICS = ("m1", "m2", "l1", "l2", "lc1", "lc2", "I1", "I2", "g", "dt", "max_vel1", "max_vel2")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class AcrobotParams:
    """Physics of one task (a pytree; a batch of tasks is a batch of params).

    Data fields (leaves; Gymnasium's defaults): masses ``m1, m2`` (kg), lengths ``l1, l2`` (m;
    ``l2`` does not enter the dynamics), centres of mass ``lc1, lc2`` (m), moments of inertia
    ``I1, I2``, gravity ``g``, step ``dt`` (s), velocity limits ``max_vel1, max_vel2`` (rad/s)
    and ``torques`` (the three torques of actions 0, 1, 2).
    Static fields (part of the tree structure, so one batch shares them): ``book_or_nips``
    ("book" or "nips") and ``reward`` ("thesis": y + 2, or "authors": capped height).
    """

    m1: Any = 1.0
    m2: Any = 1.0
    l1: Any = 1.0
    l2: Any = 1.0
    lc1: Any = 0.5
    lc2: Any = 0.5
    I1: Any = 1.0
    I2: Any = 1.0
    g: Any = 9.8
    dt: Any = 0.2
    max_vel1: Any = 4 * math.pi
    max_vel2: Any = 9 * math.pi
    torques: Any = (-1.0, 0.0, 1.0)
    book_or_nips: str = dataclasses.field(default="book", metadata=dict(static=True))
    reward: str = dataclasses.field(default="thesis", metadata=dict(static=True))

    def __post_init__(self):
        if self.book_or_nips not in ("book", "nips"):
            raise ValueError(f"book_or_nips: expected 'book' or 'nips', got {self.book_or_nips!r}")
        if self.reward not in ("thesis", "authors"):
            raise ValueError(f"reward: expected 'thesis' or 'authors', got {self.reward!r}")

    def replace(self, **changes) -> AcrobotParams:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)


class AcrobotState(NamedTuple):
    """Joint angles (rad) and angular velocities (rad/s), Gymnasium's order."""

    theta1: jax.Array
    theta2: jax.Array
    dtheta1: jax.Array
    dtheta2: jax.Array


def default_params(book_or_nips: str = "book", reward: str = "thesis") -> AcrobotParams:
    """Gymnasium Acrobot-v1's constants (dt = 0.2, max_vel = 4 pi, 9 pi, torques -1, 0, 1)."""
    return AcrobotParams(book_or_nips=book_or_nips, reward=reward)


# ----------------------------------------------------------------------------------------------
# dynamics


def dsdt(params: AcrobotParams, s, torque, book_or_nips: str | None = None):
    """Time derivative (4,) of ``s = (th1, th2, dth1, dth2)`` under ``torque`` (spec §7.2)."""
    mode = params.book_or_nips if book_or_nips is None else book_or_nips
    m1, m2, l1, lc1, lc2 = params.m1, params.m2, params.l1, params.lc1, params.lc2
    I1, I2, g = params.I1, params.I2, params.g
    th1, th2, dth1, dth2 = s[0], s[1], s[2], s[3]
    d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * jnp.cos(th2)) + I1 + I2
    d2 = m2 * (lc2**2 + l1 * lc2 * jnp.cos(th2)) + I2
    phi2 = m2 * lc2 * g * jnp.cos(th1 + th2 - math.pi / 2.0)
    phi1 = (
        -m2 * l1 * lc2 * dth2**2 * jnp.sin(th2)
        - 2 * m2 * l1 * lc2 * dth2 * dth1 * jnp.sin(th2)
        + (m1 * lc1 + m2 * l1) * g * jnp.cos(th1 - math.pi / 2)
        + phi2
    )
    num = torque + d2 / d1 * phi1 - phi2
    if mode == "book":
        num = num - m2 * l1 * lc2 * dth1**2 * jnp.sin(th2)
    ddth2 = num / (m2 * lc2**2 + I2 - d2**2 / d1)
    ddth1 = -(d2 * ddth2 + phi1) / d1
    return jnp.stack([dth1, dth2, ddth1, ddth2])


def wrap_angle(x):
    """Gymnasium's ``wrap(x, -pi, pi)``: subtract 2 pi while x > pi, add it while x < -pi (so
    exactly +-pi is kept; ``(x + pi) % (2 pi) - pi`` would map pi to -pi)."""
    x = jnp.asarray(x)
    two_pi = 2 * math.pi
    x = x - jnp.where(x > math.pi, jnp.ceil((x - math.pi) / two_pi), 0.0) * two_pi
    return x + jnp.where(x < -math.pi, jnp.ceil((-math.pi - x) / two_pi), 0.0) * two_pi


def step_dynamics(params: AcrobotParams, state: AcrobotState, action) -> AcrobotState:
    """One Gymnasium step: RK4 over ``dt`` with the torque of ``action`` held (Gymnasium's
    ``rk4`` on the state augmented by the torque), wrap the angles, clip the velocities.

    Args:
      params: ``AcrobotParams`` whose leaves are scalars or share ``state``'s shape.
      state: ``AcrobotState`` with fields of one shape.
      action: int 0, 1, 2 (torque -1, 0, +1), scalar or of ``state``'s shape.
    """
    shape = _check_shapes(params, state)
    action = jnp.asarray(action)
    if not jnp.issubdtype(action.dtype, jnp.integer) or action.shape not in ((), shape):
        raise ValueError(f"action: expected int actions of shape () or {shape}, got {action!r}")
    if action.size:
        ok = (action >= 0) & (action < 3)
        _checks.check("action", ok, "expected 0, 1 or 2, got {}", action)
    return _step_dynamics(params, state, action)


@jax.jit
def _step_dynamics(params, state, action):
    torque = _torque(params, action)
    s = jnp.stack(list(state))
    s = s.astype(jnp.result_type(s, torque, float))
    dt = params.dt

    def stage(k, c):  # k_{i+1} = f(s + c_i k_i), c = (0, dt/2, dt/2, dt): one dsdt to compile
        k = dsdt(params, s + c * k, torque)
        return k, k

    cs = jnp.stack([jnp.zeros_like(dt), dt / 2.0, dt / 2.0, dt]).astype(s.dtype)
    _, (k1, k2, k3, k4) = jax.lax.scan(stage, jnp.zeros_like(s), cs)
    ns = s + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return AcrobotState(
        wrap_angle(ns[0]),
        wrap_angle(ns[1]),
        jnp.clip(ns[2], -params.max_vel1, params.max_vel1),
        jnp.clip(ns[3], -params.max_vel2, params.max_vel2),
    )


def _torque(params, action):
    t = params.torques
    t0, t1, t2 = (
        (t[0], t[1], t[2]) if isinstance(t, (tuple, list)) else (t[..., 0], t[..., 1], t[..., 2])
    )
    return jnp.where(action == 0, t0, jnp.where(action == 1, t1, t2))


def _check_shapes(params, state):
    """State fields share one shape and are finite; params leaves are scalars or of that
    shape."""
    if not isinstance(params, AcrobotParams):
        raise ValueError(f"params: expected AcrobotParams, got {type(params).__name__}")
    if not isinstance(state, AcrobotState):
        raise ValueError(f"state: expected AcrobotState, got {type(state).__name__}")
    shapes = {jnp.shape(x) for x in state}
    if len(shapes) != 1:
        raise ValueError(
            f"state: expected fields of one shape, got {[jnp.shape(x) for x in state]}"
        )
    shape = shapes.pop()
    for field in state:
        _checks.as_array("state", field)  # finite angles and velocities
    for name in _PHYSICS:
        _checks.positive(f"params.{name}", getattr(params, name), allow_zero=name == "g")
        if jnp.shape(getattr(params, name)) not in ((), shape):
            raise ValueError(
                f"params: expected {name} of shape () or {shape} (the state's; vmap over a batch "
                f"of tasks), got {jnp.shape(getattr(params, name))}"
            )
    t = params.torques
    tshape = (len(t),) if isinstance(t, (tuple, list)) else jnp.shape(t)
    if tshape not in ((3,), shape + (3,)):
        raise ValueError(f"params: expected torques of shape (3,) or {shape + (3,)}, got {tshape}")
    return shape


# ----------------------------------------------------------------------------------------------
# gymnax-like API


def height(state: AcrobotState):
    """Tip height y = -cos th1 - cos(th1 + th2) (in [-2, 2]; Gymnasium terminates at y > 1)."""
    return -jnp.cos(state.theta1) - jnp.cos(state.theta1 + state.theta2)


def observe(state: AcrobotState):
    """Gymnasium's observation (..., 6): cos th1, sin th1, cos th2, sin th2, dth1, dth2."""
    th1, th2, dth1, dth2 = (jnp.asarray(x) for x in state)
    return jnp.stack([jnp.cos(th1), jnp.sin(th1), jnp.cos(th2), jnp.sin(th2), dth1, dth2], -1)


def unsafe_actions(state: AcrobotState):
    """A^u(s) as a bool (..., 3) mask: {0} (torque -1) if dth1 > 0 or dth2 > 0, else empty."""
    moving = (jnp.asarray(state.dtheta1) > 0) | (jnp.asarray(state.dtheta2) > 0)
    false = jnp.zeros_like(moving)
    return jnp.stack([moving, false, false], -1)


def reset(key, params: AcrobotParams):
    """(obs, state) with the state drawn from U(-0.1, 0.1)^4 (Gymnasium's reset)."""
    del params
    u = jax.random.uniform(key, (4,), minval=-0.1, maxval=0.1)
    state = AcrobotState(u[0], u[1], u[2], u[3])
    return observe(state), state


def step(key, state: AcrobotState, action, params: AcrobotParams):
    """One environment step (``key`` unused: the dynamics are deterministic).

    Returns:
      ``(obs, state, reward, cost, done, info)``: ``cost = 1`` and ``done`` iff ``action`` is in
      ``unsafe_actions(state)`` (the episode ends there, reward 0); otherwise reward
      ``y(state) + 2`` (thesis) or the capped height (``reward="authors"``) of the state the
      action is taken in; ``info = {"height": y(state)}``.
    """
    del key
    action = jnp.asarray(action)
    new = step_dynamics(params, state, action)
    return _step_rest(params, state, action, new)


@jax.jit
def _step_rest(params, state, action, new):
    mask = unsafe_actions(state)
    unsafe = jnp.take_along_axis(mask, action[..., None].astype(jnp.int32), -1)[..., 0]
    y = height(state)
    r = y + 2.0 if params.reward == "thesis" else jnp.where(y <= -0.5, y, 1.0)
    reward = jnp.where(unsafe, 0.0, r)
    cost = unsafe.astype(reward.dtype)
    return observe(new), new, reward, cost, unsafe, {"height": y}


# ----------------------------------------------------------------------------------------------
# tasks


def sample_task(key, base: AcrobotParams | None = None, scale=0.2) -> AcrobotParams:
    """A random task (spec §4.2): ``m1 = |base.m1 + n1|``, ``m2 = |base.m2 + n2|``,
    ``lc1 = |base.lc1 + n3|``, ``lc2 = |base.lc2 + n4|``, ``n ~ N(0, scale^2 I_4)``; the other
    fields are ``base``'s (default: ``default_params()``). vmap over keys for a batch."""
    base = default_params() if base is None else base
    if not isinstance(base, AcrobotParams):
        raise ValueError(f"base: expected AcrobotParams, got {type(base).__name__}")
    scale = _checks.positive("scale", scale, allow_zero=True)
    return _sample_task(key, base, scale)


@jax.jit
def _sample_task(key, base, scale):
    n = scale * jax.random.normal(key, (4,))
    return base.replace(
        m1=jnp.abs(base.m1 + n[0]),
        m2=jnp.abs(base.m2 + n[1]),
        lc1=jnp.abs(base.lc1 + n[2]),
        lc2=jnp.abs(base.lc2 + n[3]),
    )


def descriptor(params: AcrobotParams):
    """(..., 4) task descriptor (m1, m2, lc1, lc2) - (1, 1, 0.5, 0.5): the folded noise."""
    return jnp.stack(
        [params.m1 - 1.0, params.m2 - 1.0, params.lc1 - 0.5, params.lc2 - 0.5], axis=-1
    )
