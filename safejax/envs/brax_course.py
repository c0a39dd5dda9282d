"""The Ch. 5 obstacle course as a ``brax.envs.Env`` (one robot, one course per episode).

Brax's wrappers (``brax.envs.wrappers.training.wrap``: vmap, episode length, auto reset) and its
trainers run on it unchanged. The model is kinematic with purely geometric collision and ray
queries (spec ch5 §7.7), so this subclasses ``Env``, not ``PipelineEnv``; the step is the one of
``envs.obstacle_course`` (``euler_step``, ``collides``, ``observe``). The research loop should
call ``obstacle_course.rollout`` directly; this adapter is for API uniformity with brax.

* reset: a course drawn uniformly from the environment's bank, the start ``cfg.x0``, and the
  episode's i.i.d. disturbance sequence (horizon,) drawn from the reset key
  (``obstacle_course.disturbance_sequence``; zeros for the other disturbances).
* action (1,): as in ``obstacle_course.rollout`` (steering ``clip(u_max a, +-u_max)``, or the
  diff-drive heading rate ``5 clip(a, -1, 1)``).
* observation (24,): ``[x1, x2, sin x3, cos x3, h_1..h_20]``.
* reward: progress ``x2_{t+1} - x2_t`` per step, +10 on arrival (``x2 > y_goal``), -10 on a
  collision; the episode ends (``done = 1``) on either, and the state then stays frozen with
  reward 0. So an episode's return is ``x2_end - x2_0 + 10 arrived - 10 collided``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs import base as brax_base

from safejax.envs import brax_compat
from safejax.envs import obstacle_course as oc

brax_compat.install()  # brax's PPO / SAC / APG on this JAX (see brax_compat)

__all__ = ["CourseEnv"]


class CourseEnv(brax_base.Env):
    """The obstacle course with a bank of courses.

    Args:
      courses: a batch of ``obstacle_course.Course`` (leading axis = bank size), e.g.
        ``jax.vmap(lambda k: obstacle_course.sample_course(k, cfg))(keys)``; None draws
        ``n_courses`` of them from ``key``.
      cfg: the ``obstacle_course.CourseConfig``.
      n_courses: bank size when ``courses`` is None.
      key: PRNG key of the bank when ``courses`` is None (default ``PRNGKey(0)``).
    """

    def __init__(self, courses=None, cfg=None, n_courses: int = 64, key=None):
        cfg = oc.course_config() if cfg is None else cfg
        if not isinstance(cfg, oc.CourseConfig):
            raise ValueError(f"cfg: expected a CourseConfig, got {type(cfg).__name__}")
        if courses is None:
            if isinstance(n_courses, bool) or not isinstance(n_courses, int) or n_courses < 1:
                raise ValueError(f"n_courses: expected an int >= 1, got {n_courses!r}")
            keys = jax.random.split(jax.random.PRNGKey(0) if key is None else key, n_courses)
            courses = jax.vmap(lambda k: oc.sample_course(k, cfg))(keys)
        if not isinstance(courses, oc.Course) or jnp.ndim(courses.radii) != 2:
            raise ValueError("courses: expected a batch of Course (radii of shape (B, N_MAX))")
        self._courses = courses
        self._cfg = cfg

    @property
    def cfg(self) -> oc.CourseConfig:
        return self._cfg

    @property
    def courses(self) -> oc.Course:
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

    def course(self, index) -> oc.Course:
        """The bank's course ``index``."""
        return jax.tree.map(lambda a: a[index], self._courses)

    def reset(self, rng) -> brax_base.State:
        k_course, k_dist = jax.random.split(rng)
        index = jax.random.randint(k_course, (), 0, self._courses.radii.shape[0])
        x = jnp.asarray(self._cfg.x0, jnp.result_type(float))
        zero = jnp.zeros(())
        return brax_base.State(
            pipeline_state={
                "x": x,
                "course": index,
                "t": jnp.zeros((), jnp.int32),
                "d": oc.disturbance_sequence(k_dist, self._cfg),
            },
            obs=oc.observe(x, self.course(index), self._cfg),
            reward=zero,
            done=zero,
            metrics={"arrived": zero, "collided": zero},
        )

    def step(self, state: brax_base.State, action) -> brax_base.State:
        cfg, ps = self._cfg, state.pipeline_state
        x, t = ps["x"], ps["t"]
        course = self.course(ps["course"])
        if cfg.disturbance == "vonkarman":
            d = oc.field_disturbance(x[:2], course, cfg)
        else:
            d = ps["d"][jnp.minimum(t, cfg.horizon - 1)]
        x_new = oc.euler_step(x, jnp.reshape(action, (oc.ACTION_SIZE,)).astype(x.dtype), d, cfg)
        hit = oc.collides(x_new[:2], course, cfg)
        goal = ~hit & (x_new[1] > cfg.y_goal)
        live = state.done == 0
        x_new = jnp.where(live, x_new, x)
        reward = jnp.where(live, x_new[1] - x[1] + 10.0 * goal - 10.0 * hit, 0.0)
        ended = live & (hit | goal)
        return state.replace(
            pipeline_state={**ps, "x": x_new, "t": t + 1},
            obs=oc.observe(x_new, course, cfg),
            reward=reward.astype(jnp.float32),
            done=jnp.maximum(state.done, ended.astype(jnp.float32)),
            metrics={
                **state.metrics,
                "arrived": (live & goal).astype(jnp.float32),
                "collided": (live & hit).astype(jnp.float32),
            },
        )
