"""Frozen Lake, Acrobot, the boat and the obstacle course as gymnax environments
(dissertation Sec. 6.7, problem (6.1); Sec. 4.5; Sec. 5.5).

``FrozenLake``, ``Acrobot``, ``Boat`` and ``Course`` are
``gymnax.environments.environment.Environment`` subclasses whose ``step_env`` / ``reset_env``
call the pure functions of :mod:`safejax.envs.frozen_lake`, :mod:`safejax.envs.acrobot`,
:mod:`safejax.envs.boat` and :mod:`safejax.envs.obstacle_course` (one implementation of the
dynamics). gymnax adds the episode clock, the time limit and the auto-reset, so gymnax's
wrappers (``LogWrapper``, ``FlattenObservationWrapper``, ...) run on them.

- Params: ``FrozenLakeEnvParams`` / ``AcrobotEnvParams`` / ``BoatEnvParams`` /
  ``CourseEnvParams`` hold the task params pytree in ``task`` (``FrozenLakeParams`` /
  ``AcrobotParams`` / ``boat.BoatParams`` / ``obstacle_course.CourseParams``) and gymnax's
  ``max_steps_in_episode`` (Frozen Lake 100, the horizon of the thesis's Ch. 6 configs; Acrobot
  500, Gymnasium's ``Acrobot-v1`` limit; the boat 100, the Ch. 6 boat family's horizon; the
  course 150, the thesis's). A task family is a batch of ``task``: vmap ``env.step`` with
  ``in_axes=(0, 0, 0, task_axes(params))``.
- State: ``MDPState`` with gymnax's ``time`` () int32 (steps in the episode) and the module's
  state in ``inner``.
- Step: ``env.step(key, state, action, params)`` returns gymnax's ``(obs, state, reward,
  terminated, truncated, info)``. ``terminated`` is the module's ``done`` (Frozen Lake: a hole or
  the goal entered; Acrobot: the unsafe action taken); ``truncated`` is ``time >=
  max_steps_in_episode`` (gymnax's ``is_truncated``, never folded into ``terminated``). After
  either, ``obs`` and ``state`` are those of a fresh episode and ``info["final_observation"]``
  is the last observation. ``info["cost"]`` () float is the module's cost, the indicator of
  entering the unsafe set of problem (6.1b) (Frozen Lake: a hole; Acrobot: the unsafe
  action); ``info["discount"]`` is 0 on ``terminated``, else 1 (gymnax's convention); the
  module's own info (``slipped`` / ``height`` / ``arrived``, ``unsafe`` / ``arrived``,
  ``collided``, ``disturbance``) is kept. gymnax splits ``key`` into the step's and the reset's
  key (``jax.random.split(key)``, in that order).
- Observations: Frozen Lake the row-major state index () int32 in ``Discrete(n^2)`` (gymnax's
  own ``FrozenLake-misc`` convention; ``jax.nn.one_hot(obs, n * n)`` gives a one-hot); Acrobot
  Gymnasium's (6,) vector ``cos th1, sin th1, cos th2, sin th2, dth1, dth2`` in a ``Box``.
  Actions: ``Discrete(4)`` (LEFT, DOWN, RIGHT, UP) and ``Discrete(3)`` (torques -1, 0, +1); an
  eager out-of-range action raises a ``ValueError``, a traced one in checked mode (``step``).
  The boat observes the (6,) vector of ``boat.observe`` and takes its steering angle () in rad
  (``Box``, the range of Sec. 4.5's U, not clipped); the course observes the (24,) vector of
  ``obstacle_course.observe`` and takes the (1,) action of ``obstacle_course.step`` (``Box``
  [-1, 1], clipped by the dynamics). Both tasks are deterministic, so an episode of the same
  params always restarts from the same state (the course's i.i.d. disturbances are the
  params' sequence, one per episode step).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from gymnax.environments import environment, spaces

from safejax import _checks
from safejax.envs import acrobot, boat, courses, frozen_lake, obstacle_course, wind, zermelo

__all__ = [
    "MDPState",
    "FrozenLakeEnvParams",
    "AcrobotEnvParams",
    "BoatEnvParams",
    "CourseEnvParams",
    "FrozenLake",
    "Acrobot",
    "Boat",
    "Course",
    "task_axes",
]

DEFAULT_MAP = ("SFFF", "FHFH", "FFFH", "HFFG")  # Gymnasium's 4x4 map


@struct.dataclass
class MDPState(environment.EnvState):
    """gymnax state of a safejax MDP.

    Attributes:
      time: () int32, steps taken in the current episode (gymnax's).
      inner: the module's state (``FrozenLakeState`` or ``AcrobotState``).
    """

    inner: Any


@struct.dataclass
class FrozenLakeEnvParams(environment.EnvParams):
    """Params of ``FrozenLake``: the map ``task`` (``FrozenLakeParams``, one map or a batch to
    vmap over) and the time limit ``max_steps_in_episode`` (H = 100, as in the thesis)."""

    max_steps_in_episode: int = 100
    task: frozen_lake.FrozenLakeParams | None = None


@struct.dataclass
class AcrobotEnvParams(environment.EnvParams):
    """Params of ``Acrobot``: the physics ``task`` (``AcrobotParams``, one task or a batch to
    vmap over) and the time limit ``max_steps_in_episode`` (500, as Gymnasium's Acrobot-v1)."""

    max_steps_in_episode: int = 500
    task: acrobot.AcrobotParams | None = None


@struct.dataclass
class BoatEnvParams(environment.EnvParams):
    """Params of ``Boat``: the task (``boat.BoatParams``: wind field, start, ``BoatSpec``; one task
    or a batch to vmap over) and the time limit ``max_steps_in_episode`` (100 steps, the horizon
    of the Ch. 6 boat family)."""

    max_steps_in_episode: int = 100
    task: boat.BoatParams | None = None


@struct.dataclass
class CourseEnvParams(environment.EnvParams):
    """Params of ``Course``: the task (``obstacle_course.CourseParams``: course, disturbances,
    ``CourseConfig``; one task or a batch to vmap over) and the time limit
    ``max_steps_in_episode`` (150 steps, the thesis's horizon)."""

    max_steps_in_episode: int = 150
    task: obstacle_course.CourseParams | None = None


def task_axes(params, axis: int = 0):
    """``in_axes`` for ``params`` whose ``task`` leaves carry a batch of tasks on ``axis`` and
    whose ``max_steps_in_episode`` is shared: ``jax.vmap(env.step, in_axes=(0, 0, 0,
    task_axes(params)))``."""
    return params.replace(task=axis, max_steps_in_episode=None)


class _TaskMDP(environment.Environment):
    """A gymnax environment around a module with ``reset(key, task) -> (obs, state)`` and
    ``step(key, state, action, task) -> (obs, state, reward, cost, done, info)``."""

    _mdp: Any  # the module (frozen_lake, acrobot, boat or obstacle_course)
    _params_cls: type
    _task_cls: type
    _discrete: bool = True  # integer actions in [0, num_actions), range-checked eagerly

    def _checked_params(self, params):
        """``params`` (or the default), after checking its type and its task's."""
        if params is None:
            return self.default_params
        if not isinstance(params, self._params_cls):
            raise ValueError(
                f"params: expected {self._params_cls.__name__}, got {type(params).__name__}"
            )
        if not isinstance(params.task, self._task_cls):
            raise ValueError(
                f"params.task: expected {self._task_cls.__name__}, got {type(params.task).__name__}"
            )
        return params

    def step(self, key, state, action, params=None):
        """gymnax's step (auto-reset included) after checking ``action`` and ``params``; see the
        module doc.

        gymnax jits ``Environment.step``, so the module's own action check sees a tracer there;
        a concrete ``action`` (a Python, NumPy or jax int) is therefore checked here, before
        that jit: one outside ``[0, num_actions)`` raises ``ValueError("action: expected an int
        in [0, n), got ...")``. A traced ``action`` (inside ``jit`` / ``vmap`` / ``scan``, e.g.
        under gymnax's wrappers) is checked in checked mode (``safejax.checked``: the module's
        check, ``ValueError`` after the call); unchecked it is neither clipped nor flagged, and
        an out-of-range action gives an unspecified transition. A wrong dtype or shape is
        refused always (at trace time).
        """
        self._check_concrete_action(action)
        return super().step(key, state, action, self._checked_params(params))

    def _check_concrete_action(self, action) -> None:
        """Eager range check of a concrete int ``action`` (any shape the module accepts); other
        dtypes and shapes are left to the module's static check (continuous actions: all)."""
        if not self._discrete or not _checks.is_concrete(action):
            return
        try:
            a = np.asarray(action)
        except (TypeError, ValueError):
            return  # not an array: the module's static check names it
        if a.size and np.issubdtype(a.dtype, np.integer):
            n = self.num_actions
            ok = (a >= 0) & (a < n)
            shown = a if a.ndim == 0 else a[~ok]  # the offending entries of a batch
            _checks.check("action", ok, f"expected an int in [0, {n}), got {{}}", shown)

    def reset(self, key, params=None):
        """gymnax's reset after checking ``params``: ``(obs, MDPState)`` with ``time = 0``."""
        return super().reset(key, self._checked_params(params))

    def step_env(self, key, state, action, params):
        """One module step: ``(obs, state, reward, terminated, info)``, no reset, no time
        limit; ``info`` adds ``cost`` and ``discount`` to the module's info."""
        params = self._checked_params(params)
        obs, inner, reward, cost, done, info = self._mdp.step(key, state.inner, action, params.task)
        new = MDPState(time=state.time + 1, inner=inner)
        obs, new = self._apply_transition_gradient_policy(obs, new)
        discount = jnp.where(done, 0.0, 1.0).astype(jnp.result_type(reward))
        return obs, new, reward, done, {**info, "cost": cost, "discount": discount}

    def reset_env(self, key, params):
        """The module's reset, at ``time = 0``."""
        params = self._checked_params(params)
        obs, inner = self._mdp.reset(key, params.task)
        return obs, MDPState(time=jnp.asarray(0, jnp.int32), inner=inner)

    def observe(self, key, state, action, params):
        """The module's observation of ``state.inner``."""
        del key, action, params
        return self._mdp.observe(state.inner)

    @property
    def name(self) -> str:
        """Environment name."""
        return f"safejax-{type(self).__name__}"


class FrozenLake(_TaskMDP):
    """Frozen Lake with a hole cost (:mod:`safejax.envs.frozen_lake`) as a gymnax environment.

    The map is a param (``FrozenLakeEnvParams.task``), so one environment serves every map of a
    size and a batch of maps is a batch of params. Default params: Gymnasium's 4x4 map,
    non-slippery (the thesis's default dynamics), H = 100.
    """

    _mdp = frozen_lake
    _params_cls = FrozenLakeEnvParams
    _task_cls = frozen_lake.FrozenLakeParams

    @property
    def default_params(self) -> FrozenLakeEnvParams:
        """Gymnasium's 4x4 map, non-slippery, ``max_steps_in_episode = 100``."""
        return FrozenLakeEnvParams(task=frozen_lake.make_params(DEFAULT_MAP, False))

    @property
    def num_actions(self) -> int:
        """4: LEFT, DOWN, RIGHT, UP."""
        return 4

    def is_terminated(self, state: MDPState, params: FrozenLakeEnvParams):
        """() bool: the agent is on a hole or on the goal (the absorbing states)."""
        task = self._checked_params(params).task
        pos = state.inner.pos
        return frozen_lake.unsafe_states(task)[pos] | (pos == task.goal)

    def action_space(self, params=None) -> spaces.Discrete:
        """``Discrete(4)``: LEFT 0, DOWN 1, RIGHT 2, UP 3."""
        del params
        return spaces.Discrete(4)

    def observation_space(self, params: FrozenLakeEnvParams) -> spaces.Discrete:
        """``Discrete(n^2)``: the row-major state index of an ``n x n`` map."""
        n = jnp.shape(self._checked_params(params).task.holes)[-1]
        return spaces.Discrete(n * n)


class Acrobot(_TaskMDP):
    """Acrobot with the velocity-torque constraint (:mod:`safejax.envs.acrobot`) as a gymnax
    environment.

    The physics are a param (``AcrobotEnvParams.task``), so a batch of tasks (``vmap`` of
    ``acrobot.sample_task``) is a batch of params. Default params: Gymnasium's constants,
    the thesis's reward, ``max_steps_in_episode = 500``.
    """

    _mdp = acrobot
    _params_cls = AcrobotEnvParams
    _task_cls = acrobot.AcrobotParams

    @property
    def default_params(self) -> AcrobotEnvParams:
        """``acrobot.default_params()`` (book dynamics, thesis reward), 500 steps."""
        return AcrobotEnvParams(task=acrobot.default_params())

    @property
    def num_actions(self) -> int:
        """3: torques -1, 0, +1."""
        return 3

    def is_terminated(self, state: MDPState, params: AcrobotEnvParams):
        """() bool, always False: no state is terminal; an episode ends on the unsafe action,
        which ``step_env`` reports as ``terminated`` (Gymnasium's height rule is off)."""
        del params
        return jnp.zeros(jnp.shape(state.inner.theta1), bool)

    def action_space(self, params=None) -> spaces.Discrete:
        """``Discrete(3)``: torques -1, 0, +1 on the second joint."""
        del params
        return spaces.Discrete(3)

    def observation_space(self, params: AcrobotEnvParams) -> spaces.Box:
        """``Box`` (6,): cosines and sines in [-1, 1], velocities within the task's limits."""
        task = self._checked_params(params).task
        one = jnp.ones(())
        high = jnp.stack([one, one, one, one, task.max_vel1 * one, task.max_vel2 * one])
        return spaces.Box(-high.astype(jnp.float32), high.astype(jnp.float32), (6,), jnp.float32)


class Boat(_TaskMDP):
    """The single Zermelo boat steering to a goal disk (:mod:`safejax.envs.boat`) as a gymnax
    environment, with a continuous steering angle.

    The wind field and the start are params (``BoatEnvParams.task``), so a batch of fields is a
    batch of params. Default params: a field of ``wind.sample`` with ``r_w = 0.4`` (the middle
    of the Ch. 6 family's range) from ``PRNGKey(0)``, the start (20, 50, 0), the default
    ``BoatSpec`` (goal (80, 50), 40 RK4 steps of 0.05 s per step), 100 steps.
    """

    _mdp = boat
    _params_cls = BoatEnvParams
    _task_cls = boat.BoatParams
    _discrete = False

    @property
    def default_params(self) -> BoatEnvParams:
        """The module doc's default task, ``max_steps_in_episode = 100``."""
        spec = boat.BoatSpec()
        field = wind.sample(jax.random.PRNGKey(0), 0.4, spec=spec.params.wind_spec)
        start = jnp.asarray((20.0, 50.0, 0.0), jnp.float32)
        return BoatEnvParams(task=boat.BoatParams(field, start, spec))

    @property
    def num_actions(self) -> int:
        """1: the steering angle."""
        return 1

    def observe(self, key, state, action, params):
        """``boat.observe`` of ``state.inner``."""
        del key, action
        return boat.observe(state.inner, self._checked_params(params).task)

    def is_terminated(self, state: MDPState, params: BoatEnvParams):
        """() bool: the boat has arrived, hit the obstacle or left the domain."""
        del params
        return state.inner.status[0] != zermelo.ACTIVE

    def action_space(self, params=None) -> spaces.Box:
        """``Box`` (): the steering angle in [-0.3 pi, 0.3 pi] (rad), the range of Sec. 4.5."""
        del params
        u = max(abs(c) for c in zermelo.CONTROLS)
        return spaces.Box(-u, u, (), jnp.float32)

    def observation_space(self, params: BoatEnvParams) -> spaces.Box:
        """``Box`` (6,) in [-2, 2]: positions / D in [0, 1] (up to one RK4 step beyond on the
        step that leaves the domain), cos and sin, (goal - position) / D."""
        del params
        return spaces.Box(-2.0, 2.0, (6,), jnp.float32)


_sample_course = jax.jit(courses.sample_course, static_argnums=1)  # one program, not op by op


class Course(_TaskMDP):
    """The Ch. 5 obstacle course (:mod:`safejax.envs.obstacle_course`) as a gymnax environment.

    The course and the episode's disturbances are params (``CourseEnvParams.task``), so a batch
    of courses is a batch of params. Default params: one course of ``courses.sample_course``
    from ``PRNGKey(0)`` with the thesis config (the von Karman disturbance, so no sequence),
    150 steps.
    """

    _mdp = obstacle_course
    _params_cls = CourseEnvParams
    _task_cls = obstacle_course.CourseParams
    _discrete = False

    @property
    def default_params(self) -> CourseEnvParams:
        """The module doc's default task, ``max_steps_in_episode = 150``."""
        cfg = courses.course_config("thesis")
        course = _sample_course(jax.random.PRNGKey(0), cfg)
        return CourseEnvParams(task=obstacle_course.course_params(course, None, cfg))

    @property
    def num_actions(self) -> int:
        """1: the steering command."""
        return obstacle_course.ACTION_SIZE

    def observe(self, key, state, action, params):
        """``obstacle_course.observe`` at the robot's pose."""
        del key, action
        task = self._checked_params(params).task
        return obstacle_course.observe(state.inner.x, task.course, task.cfg)

    def is_terminated(self, state: MDPState, params: CourseEnvParams):
        """() bool: the robot has arrived or collided."""
        del params
        return state.inner.done

    def action_space(self, params=None) -> spaces.Box:
        """``Box`` (1,) in [-1, 1] (the dynamics clip to it)."""
        del params
        return spaces.Box(-1.0, 1.0, (obstacle_course.ACTION_SIZE,), jnp.float32)

    def observation_space(self, params: CourseEnvParams) -> spaces.Box:
        """``Box`` (24,): x1 between the side walls' outer faces, x2 from the bottom wall's
        lower face to one step past the goal line, sin and cos, depths in [0, sensor_range]."""
        cfg = self._checked_params(params).task.cfg
        n = courses.N_BEAMS
        low = np.array([-5.1, -0.1, -1.0, -1.0] + [0.0] * n, np.float32)
        top = cfg.y_goal + cfg.v * cfg.dt
        high = np.array([5.1, top, 1.0, 1.0] + [cfg.sensor_range] * n, np.float32)
        return spaces.Box(jnp.asarray(low), jnp.asarray(high), (len(low),), jnp.float32)
