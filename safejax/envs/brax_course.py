"""The Ch. 5 obstacle course as a ``brax.envs.Env`` (one robot, one course per episode).

Brax's wrappers (``brax.envs.wrappers.training.wrap``: vmap, episode length, auto reset) and its
trainers run on it unchanged. The model is kinematic with purely geometric collision and ray
queries (spec ch5 §7.7), so this subclasses ``Env``, not ``PipelineEnv``. Its ``reset`` and
``step`` are ``obstacle_course.reset`` / ``step`` (the pure step that ``obstacle_course.rollout``
scans for FedGen's rollouts, one implementation) on the ``RobotState`` in
``pipeline_state["robot"]``, with the episode's ``CourseParams`` rebuilt from the bank index
``pipeline_state["course"]`` and the disturbances ``pipeline_state["d"]``.

* reset: a course drawn uniformly from the environment's bank, the start ``cfg.x0``, and the
  episode's i.i.d. disturbance sequence (horizon,) drawn from the reset key
  (``obstacle_course.disturbance_sequence``; zeros for the other disturbances, and the von
  Karman disturbance is the course's field).
* action (1,), finite: as in ``obstacle_course.rollout`` (steering ``clip(u_max a, +-u_max)``,
  or the diff-drive heading rate ``5 clip(a, -1, 1)``). A wrong shape raises a ``ValueError``
  always, a non-finite value eagerly (and in checked mode under ``jit``).
* observation (24,): ``[x1, x2, sin x3, cos x3, h_1..h_20]``.
* reward (``obstacle_course.step``): progress ``x2_{t+1} - x2_t`` per step, +10 on arrival
  (``x2 > y_goal``), -10 on a collision; the episode ends (``done = 1``) on either, and the
  state then stays frozen with reward 0. So an episode's return is
  ``x2_end - x2_0 + 10 arrived - 10 collided``.
* metrics: ``arrived`` / ``collided`` 1 on the step that ends the episode that way.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs import base as brax_base

from safejax import _checks
from safejax.envs import courses as _courses
from safejax.envs import obstacle_course as oc
from safejax.envs._goal_state import reset_state, step_state

__all__ = ["CourseEnv"]


class CourseEnv(brax_base.Env):
    """The obstacle course with a bank of courses.

    Args:
      courses: a batch of ``envs.courses.Course`` (leading axis = bank size), e.g.
        ``jax.vmap(lambda k: courses.sample_course(k, cfg))(keys)``; None draws
        ``n_courses`` of them from ``key``.
      cfg: the ``envs.courses.CourseConfig``.
      n_courses: bank size when ``courses`` is None.
      key: PRNG key of the bank when ``courses`` is None (default ``PRNGKey(0)``).
    """

    def __init__(self, courses=None, cfg=None, n_courses: int = 64, key=None):
        cfg = _courses.course_config() if cfg is None else cfg
        if not isinstance(cfg, _courses.CourseConfig):
            raise ValueError(f"cfg: expected a CourseConfig, got {type(cfg).__name__}")
        if courses is None:
            if isinstance(n_courses, bool) or not isinstance(n_courses, int) or n_courses < 1:
                raise ValueError(f"n_courses: expected an int >= 1, got {n_courses!r}")
            keys = jax.random.split(jax.random.PRNGKey(0) if key is None else key, n_courses)
            courses = jax.vmap(lambda k: _courses.sample_course(k, cfg))(keys)
        if not isinstance(courses, _courses.Course) or jnp.ndim(courses.radii) != 2:
            raise ValueError("courses: expected a batch of Course (radii of shape (B, N_MAX))")
        self._courses = courses
        self._cfg = cfg

    @property
    def cfg(self) -> _courses.CourseConfig:
        return self._cfg

    @property
    def courses(self) -> _courses.Course:
        return self._courses

    @property
    def observation_size(self) -> int:
        return oc.OBS_SIZE

    @property
    def action_size(self) -> int:
        return oc.ACTION_SIZE

    @property
    def backend(self) -> str:
        return "kinematic"

    def course(self, index) -> _courses.Course:
        """The bank's course ``index``."""
        return jax.tree.map(lambda a: a[index], self._courses)

    def task(self, index, d) -> oc.CourseParams:
        """The ``CourseParams`` of an episode on the bank's course ``index`` with the
        disturbance sequence ``d`` (horizon,) (unused by the von Karman disturbance)."""
        ds = None if self._cfg.disturbance == "vonkarman" else d
        return oc.CourseParams(self.course(index), ds, self._cfg)

    def reset(self, rng) -> brax_base.State:
        k_course, k_dist = jax.random.split(rng)
        index = jax.random.randint(k_course, (), 0, self._courses.radii.shape[0])
        d = oc.disturbance_sequence(k_dist, self._cfg)
        obs, robot = oc.reset(k_dist, self.task(index, d))
        return reset_state({"robot": robot, "course": index, "d": d}, obs)

    def step(self, state: brax_base.State, action) -> brax_base.State:
        """One step; ``action`` (1,) finite (a wrong shape raises always, a non-finite value
        eagerly, and in checked mode under ``jit``)."""
        action = _checks.as_array("action", action, shape=(oc.ACTION_SIZE,))
        ps = state.pipeline_state
        params = self.task(ps["course"], ps["d"])
        obs, new, reward, _, done, info = oc.step(None, ps["robot"], action, params)
        reward, done = reward.astype(jnp.float32), done.astype(jnp.float32)
        ps = {**ps, "robot": new}
        return step_state(state, ps, obs, reward, done, info["arrived"], info["collided"])
