"""Ch. 5, eq. 5.1, Sec. 5.5: FedGen's obstacle course as a pure MDP, a car-like robot crossing a
random field of round obstacles, seen through 20 depth beams (spec ch5 §4.2-4.5).

The courses, the sensor and the collision test are :mod:`safejax.envs.courses`'s. The robot, a
disk of radius ``r_robot``, drives at constant speed from ``x0`` (eq. 5.1 with the Sec. 5.5.1
model):

    x_{t+1} = x_t + dt [v cos x3 + d_t, v sin x3, tan(u_t) / L],  u = clip(u_max a, +-u_max)

(``dynamics="diffdrive_code"``: heading rate ``5 clip(a, -1, 1)`` rad/s instead), with the x1
disturbance ``d_t`` the course's von Karman field at ``x_t`` ("vonkarman"), the code's i.i.d.
``U(-d_uniform, d_uniform)`` draw of step t ("iid_uniform", drawn for the whole episode by
``disturbance_sequence``) or 0 ("none"). The goal is the half-plane ``x2 > y_goal``.

The pure step (``reset(key, params)``, ``step(key, state, action, params) -> (obs, state,
reward, cost, done, info)``, the one transition of ``rollout``, of the brax ``CourseEnv`` and of
the gymnax ``gymnax_mdps.Course``) on a ``RobotState`` with a ``CourseParams``: observe, act,
Euler update, collision test, then arrival (``x2 > y_goal`` and not collided); the state
freezes after either, so a scan over a fixed horizon is one episode. Costs of an episode
(spec §4.5, A1, A8; ``outcome``): ``J = 1 - exp(-alpha dt n_steps)`` on arrival and 1 otherwise
(the Kruzkov transform of the arrival time, Sec. 5.2.1), ``rho = max(0, y_goal - x2_end)`` (0 on
arrival), ``J_hat = 0.1 rho + J`` (Sec. 5.5.1) and the code's ``cost_code = 0.1 rho_code + 0.1
collided`` with ``rho_code = max(0, min_tau (10 - x2_tau))`` (what Table 5.2 reports as
"0.1 E[rho]").
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from safejax import _checks
from safejax.envs import courses as _courses

__all__ = [
    "OBS_SIZE",
    "ACTION_SIZE",
    "observe",
    "euler_step",
    "disturbance_sequence",
    "CourseParams",
    "course_params",
    "RobotState",
    "reset",
    "step",
    "outcome",
    "Rollout",
    "rollout",
]

OBS_SIZE = 4 + _courses.N_BEAMS
ACTION_SIZE = 1

_CODE_GOAL_LINE = 10.0  # the code measures rho_code to x2 = 10 (its arrival test uses 10.1)


def _dtype():
    return jnp.result_type(float)


def observe(x, course: _courses.Course, cfg: _courses.CourseConfig):
    """The network input (24,) ``[x1, x2, sin x3, cos x3, h_1..h_20]`` at x (3,) (spec §4.3)."""
    x = jnp.asarray(x)
    h = _courses.depth(x[:2], x[2], course, cfg)
    return jnp.concatenate([x[:2], jnp.sin(x[2:]), jnp.cos(x[2:]), h])


def euler_step(x, action, d, cfg: _courses.CourseConfig):
    """One explicit Euler step of the robot (spec §4.2): x (3,), action (1,), d the x1 disturbance.

    thesis: heading rate ``tan(u) / L``, ``u = clip(u_max a, +-u_max)``; diffdrive_code:
    heading rate ``5 clip(a, -1, 1)``; both move at ``v`` along the heading plus d on x1.
    """
    a = action[0]
    if cfg.dynamics == "thesis":
        rate = jnp.tan(jnp.clip(cfg.u_max * a, -cfg.u_max, cfg.u_max)) / cfg.L
    else:
        rate = 5.0 * jnp.clip(a, -1.0, 1.0)
    dx = jnp.stack([cfg.v * jnp.cos(x[2]) + d, cfg.v * jnp.sin(x[2]), rate])
    return x + cfg.dt * dx.astype(x.dtype)


def disturbance_sequence(key, cfg: _courses.CourseConfig):
    """The per-step x1 disturbances (horizon,) of one episode drawn from ``key``:
    ``U(-d_uniform, d_uniform)`` for "iid_uniform", zeros otherwise (the von Karman disturbance
    depends on the path; ``rollout(..., record=True).disturbances`` returns the values used)."""
    cfg = _courses.as_config(cfg)
    if cfg.disturbance == "iid_uniform":
        return jax.random.uniform(key, (cfg.horizon,), _dtype(), -cfg.d_uniform, cfg.d_uniform)
    return jnp.zeros((cfg.horizon,), _dtype())


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class CourseParams:
    """One episode's task (a pytree; a batch of episodes is a batch of params).

    Build it with ``course_params``. Data fields (leaves): ``course`` (a ``Course``) and
    ``disturbances``, the (horizon,) x1 disturbance of each step (``disturbance_sequence``'s
    draw, or a recorded sequence to replay), or None: the course's von Karman field at the
    robot. Static field (part of the tree structure, so one batch shares it): ``cfg``, the
    ``CourseConfig`` (all its numbers stay Python constants of the compiled step).
    """

    course: Any
    disturbances: Any = None
    cfg: _courses.CourseConfig = dataclasses.field(
        default=_courses.CourseConfig(), metadata=dict(static=True)
    )

    def replace(self, **changes) -> CourseParams:
        """A copy with some fields changed."""
        return dataclasses.replace(self, **changes)


def course_params(
    course: _courses.Course, key, cfg: _courses.CourseConfig, disturbances=None
) -> CourseParams:
    """The params of one episode on ``course``: its disturbances drawn from ``key`` by
    ``disturbance_sequence`` ("iid_uniform", "none"; None for "vonkarman", whose field lives in
    the course), or the given ``disturbances`` (horizon,), which replace the configured ones
    (to replay an episode exactly, e.g. against a NumPy transcription; ``key`` is then unused).

    Raises:
      ValueError: naming ``cfg`` (not a ``CourseConfig``) or ``disturbances`` (wrong shape).
    """
    cfg = _courses.as_config(cfg)
    if disturbances is not None:
        ds = jnp.asarray(disturbances, _dtype())
        if ds.shape != (cfg.horizon,):
            raise ValueError(f"disturbances: expected shape ({cfg.horizon},), got {ds.shape}")
    elif cfg.disturbance == "vonkarman":
        ds = None
    else:
        ds = disturbance_sequence(key, cfg)
    return CourseParams(course, ds, cfg)


class RobotState(NamedTuple):
    """One robot's episode state (spec §4.4); leading batch axes under vmap.

    Attributes:
      x: (3,) pose ``(x1, x2, heading)``; frozen after arrival or a collision.
      done, collided, arrived: () bool (at most one of collided / arrived).
      n_live: () int32 Euler updates applied (they stop with ``done``).
      best: () ``min_tau (10 - x2_tau)`` over the applied states, from x0 (for ``rho_code``).
      t: () int32 steps taken (also after the end): the index of the next step's entry of
        ``CourseParams.disturbances``.
    """

    x: jax.Array
    done: jax.Array
    collided: jax.Array
    arrived: jax.Array
    n_live: jax.Array
    best: jax.Array
    t: jax.Array


def _checked(params) -> CourseParams:
    if not isinstance(params, CourseParams):
        raise ValueError(f"params: expected CourseParams, got {type(params).__name__}")
    cfg = _courses.as_config(params.cfg)
    if params.disturbances is None:
        if cfg.disturbance != "vonkarman":
            raise ValueError(
                f"params.disturbances: expected the ({cfg.horizon},) sequence of "
                f"disturbance_sequence for disturbance={cfg.disturbance!r}, got None"
            )
    elif jnp.shape(params.disturbances) != (cfg.horizon,):
        raise ValueError(
            f"params.disturbances: expected shape ({cfg.horizon},), "
            f"got {jnp.shape(params.disturbances)}"
        )
    return params


def reset(key, params: CourseParams):
    """``(obs (24,), RobotState)`` at the pose ``cfg.x0``, nothing ended yet (``key`` is unused:
    the start is fixed and the episode's disturbances are in ``params``)."""
    del key
    params = _checked(params)
    x0 = jnp.asarray(params.cfg.x0, _dtype())
    false, zero = jnp.zeros((), bool), jnp.zeros((), jnp.int32)
    state = RobotState(x0, false, false, false, zero, _CODE_GOAL_LINE - x0[1], zero)
    return observe(x0, params.course, params.cfg), state


def _disturbance(state: RobotState, params: CourseParams):
    """The x1 disturbance of the next step: ``params.disturbances[t]`` (clamped to the
    horizon), or the course's von Karman field at the robot when there is no sequence."""
    cfg = params.cfg
    if params.disturbances is None:
        d = _courses.field_disturbance(state.x[:2], params.course, cfg)
        return d.astype(state.x.dtype)
    d = params.disturbances[jnp.minimum(state.t, cfg.horizon - 1)]
    return jnp.asarray(d, state.x.dtype)


def step(key, state: RobotState, action, params: CourseParams):
    """One step of the robot (spec §4.4), the one transition of ``rollout``, ``CourseEnv`` and
    ``gymnax_mdps.Course`` (``key`` is unused: the step is deterministic given ``params``).

    The Euler update with ``action`` (1,) and the step's x1 disturbance, then the collision
    test, then arrival (``x2 > y_goal`` and not collided). After either the state is frozen
    (``where``), so a scan over a fixed horizon is one episode.

    Returns:
      ``(obs, state, reward, cost, done, info)``: ``obs`` (24,) at the new pose; ``reward`` ()
      ``x2' - x2 + 10 arrived - 10 collided`` on a live step and 0 after the end (its episode
      sum is ``x2_end - x2_0 + 10 arrived - 10 collided``); ``cost`` () 1 on the step that
      collides, else 0; ``done`` () bool, the episode has ended (arrival or collision);
      ``info = {"arrived", "collided"}`` () bools (events of this step) and ``"disturbance"``
      () the x1 disturbance this step used.

    Raises:
      ValueError: at trace time, for ``params`` not a ``CourseParams`` (or disturbances of the
        wrong shape) or an ``action`` not of shape (1,).
    """
    del key
    params = _checked(params)
    course, cfg = params.course, params.cfg
    x = state.x
    action = jnp.asarray(action, x.dtype)
    if action.shape != (ACTION_SIZE,):
        raise ValueError(f"action: expected shape ({ACTION_SIZE},), got {action.shape}")
    d = _disturbance(state, params)
    x_new = euler_step(x, action, d, cfg)
    hit = _courses.collides(x_new[:2], course, cfg)
    goal = ~hit & (x_new[1] > cfg.y_goal)
    live = ~state.done
    x_new = jnp.where(live, x_new, x)
    new = RobotState(
        x=x_new,
        done=state.done | hit | goal,
        collided=state.collided | (live & hit),
        arrived=state.arrived | (live & goal),
        n_live=state.n_live + live.astype(state.n_live.dtype),
        best=jnp.where(live, jnp.minimum(state.best, _CODE_GOAL_LINE - x_new[1]), state.best),
        t=state.t + 1,
    )
    reward = jnp.where(live, x_new[1] - x[1] + 10.0 * goal - 10.0 * hit, 0.0)
    cost = (live & hit).astype(reward.dtype)
    info = {"arrived": live & goal, "collided": live & hit, "disturbance": d}
    return observe(x_new, course, cfg), new, reward, cost, new.done, info


class Rollout(NamedTuple):
    """Outcome of one episode (spec §4.4-4.5); leading batch axes under vmap.

    Attributes:
      J: normalised arrival cost in [0, 1] (1 unless arrived).
      rho: ``max(0, y_goal - x2_end)``, 0 on arrival.
      J_hat: ``0.1 rho + J``.
      cost_code: ``0.1 rho_code + 0.1 collided``, ``rho_code = max(0, min_tau (10 - x2_tau))``.
      arrived, collided: bool flags (at most one is True).
      n_steps: Euler updates until arrival / collision (or the horizon) + arrival_index_offset.
      x_end: (3,) state at arrival or collision, else the final state.
      traj: (horizon + 1, 3) states (frozen after the end) when ``record``, else None.
      disturbances: (horizon,) x1 disturbances applied at each step when ``record``, else None.
    """

    J: jax.Array
    rho: jax.Array
    J_hat: jax.Array
    cost_code: jax.Array
    arrived: jax.Array
    collided: jax.Array
    n_steps: jax.Array
    x_end: jax.Array
    traj: Any = None
    disturbances: Any = None


def outcome(state: RobotState, cfg: _courses.CourseConfig, traj=None, disturbances=None) -> Rollout:
    """The costs of an episode from its final ``RobotState`` (spec §4.5, A1, A8)."""
    dt = state.x.dtype
    arr, x_end = state.arrived, state.x
    n_steps = state.n_live + cfg.arrival_index_offset
    J = jnp.where(arr, 1.0 - jnp.exp(-cfg.kruzkov_alpha * cfg.dt * n_steps), 1.0).astype(dt)
    rho = jnp.where(arr, 0.0, jnp.maximum(0.0, cfg.y_goal - x_end[1])).astype(dt)
    rho_code = jnp.maximum(0.0, state.best)
    return Rollout(
        J=J,
        rho=rho,
        J_hat=0.1 * rho + J,
        cost_code=(0.1 * rho_code + 0.1 * state.collided).astype(dt),
        arrived=arr,
        collided=state.collided,
        n_steps=n_steps,
        x_end=x_end,
        traj=traj,
        disturbances=disturbances,
    )


def rollout(
    policy,
    course: _courses.Course,
    key,
    cfg: _courses.CourseConfig,
    record: bool = False,
    disturbances=None,
) -> Rollout:
    """Run one episode of ``cfg.horizon`` steps from ``cfg.x0`` (spec §7.4): ``reset``, then a
    ``lax.scan`` of the policy and ``step`` on ``course_params(course, key, cfg,
    disturbances)`` (without ``record``, one that exits early when the episode, or under
    ``vmap`` every episode of the batch, has ended).

    Args:
      policy: obs (24,) -> action (1,); the action is mapped to the steering by ``euler_step``.
      course: one ``Course``.
      key: PRNG key of the i.i.d. disturbance (unused by the other disturbances).
      cfg: ``CourseConfig`` (static).
      record: also return the trajectory and the disturbances used.
      disturbances: optional (horizon,) x1 disturbances that replace the configured ones
        (to replay an episode exactly, e.g. against a NumPy transcription).

    Returns:
      ``Rollout``. Vmaps over courses and keys, and over policy parameters closed over.

    Raises:
      ValueError: at trace time if the policy's action is not of shape (1,).
    """
    params = course_params(course, key, cfg, disturbances)
    course, cfg = params.course, params.cfg

    def body(state, _):
        # the observation of the stored pose (the step's own ``obs`` is not used here, so the
        # compiled loop reads the pose exactly as the state carries it)
        a = policy(observe(state.x, course, cfg))
        if jnp.shape(a) != (ACTION_SIZE,):
            raise ValueError(
                f"policy: expected an action of shape ({ACTION_SIZE},), got {jnp.shape(a)}"
            )
        _, state, _, _, _, info = step(key, state, a, params)
        return state, ((state.x, info["disturbance"]) if record else None)

    init = reset(key, params)[1]
    if not record:
        return outcome(_run_until_done(body, init, cfg.horizon), cfg)
    end, (xs, used) = jax.lax.scan(body, init, None, length=cfg.horizon)
    return outcome(end, cfg, jnp.concatenate([init.x[None], xs]), used)


STEP_CHUNK = 10  # steps between the early-exit tests of ``rollout``


def _run_until_done(body, state: RobotState, horizon: int) -> RobotState:
    """``lax.scan(body, state, None, length=horizon)[0]`` that stops once the episode has ended.

    A ``while_loop`` over chunks of ``STEP_CHUNK`` steps (a scan each) that exits when
    ``state.done``; the remainder of the horizon is one more scan. A finished state is frozen
    by ``step``, so the result equals the full scan. Under ``vmap`` the loop runs until every
    episode of the batch has ended: a batch stops paying for the horizon once its last robot
    arrived or collided (the full scan always runs ``horizon`` steps).
    """
    n_full = horizon // STEP_CHUNK

    def chunk_body(carry):
        i, st = carry
        st, _ = jax.lax.scan(body, st, None, length=STEP_CHUNK)
        return i + 1, st

    def live(carry):
        i, st = carry
        return (i < n_full) & ~st.done

    init = (jnp.zeros((), jnp.int32), state)
    _, state = _checks.while_loop(live, chunk_body, init, max_iter=n_full)
    rest = horizon - n_full * STEP_CHUNK
    if rest:
        state = jax.lax.cond(
            state.done,
            lambda st: st,
            lambda st: jax.lax.scan(body, st, None, length=rest)[0],
            state,
        )
    return state
