"""Ch. 5, Sec. 5.5: the obstacle courses of FedGen's navigation task (spec ch5 §4.1, §4.3,
§4.6, §7.2): the course and robot constants, the course distribution P_E, and the geometric
queries a robot makes of a course (its 20 depth beams, disk collisions, the disturbance field).

The arena is [-5, 5] x [0, 10] with walls on the left, right and bottom; the top is open. A
course E has ``n_obs ~ UniformInt{n_obs_min..n_obs_max}`` obstacles with centres
``U([-5, 5] x [2, 10])`` and radii ``U[radius_min, radius_max]`` (overlaps allowed), padded to
``N_MAX`` rows with a mask, and a disturbance ``d_E`` on x1-dot: for ``disturbance="vonkarman"``
(A6) a zero-mean field per course from ``envs.wind`` (isotropic, few modes, standardised to std
``sigma_d`` over the arena), looked up at the robot's position (``field_disturbance``).

The robot (a disk of radius ``r_robot``) sees the course through 20 depth beams (``depth``) and
collides with an obstacle or a wall (``collides``); its dynamics, episodes and costs are
``envs.obstacle_course``'s. The ray and disk queries are ``safejax.geometry``'s. Presets:
``course_config("thesis")`` (the text) and ``course_config("paper_code")`` (the generator,
dynamics, noise and index offset that reproduce Table 5.2).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from safejax import _checks
from safejax import geometry as geo
from safejax.envs import wind as _wind

__all__ = [
    "WALLS",
    "N_MAX",
    "N_BEAMS",
    "CourseConfig",
    "course_config",
    "as_config",
    "wind_spec",
    "Course",
    "sample_course",
    "make_course",
    "depth",
    "beam_depths",
    "collides",
    "field_disturbance",
]

N_MAX = 30
N_BEAMS = 20

# the three walls of the arena (left, right, bottom) (spec §4.1)
WALLS = geo.make_obstacles(
    lo=[[-5.1, 0.0], [4.9, 0.0], [-5.0, -0.1]], hi=[[-4.9, 10.0], [5.1, 10.0], [5.0, 0.1]]
)

_PAD_CENTER = (0.0, -100.0)  # padding rows, far below the arena (masked anyway)
_FIELD_SHIFT = (5.5, 0.5)  # arena + shift = the von Karman field's domain [0, 11]^2


class CourseConfig(NamedTuple):
    """Static course, robot and cost constants (hashable; pass as a static argument).

    Build it with ``course_config`` (which validates). Defaults: the thesis (spec §4, A1-A6).
    ``preset`` is only a label. ``arrival_index_offset`` is added to the number of Euler updates
    to give ``n_steps`` (0: thesis definition, -1: the code's loop index, Table 5.2).
    """

    preset: str = "thesis"
    n_obs_min: int = 15
    n_obs_max: int = 30
    radius_min: float = 0.1
    radius_max: float = 0.25
    dynamics: str = "thesis"
    beam_layout: str = "symmetric"
    disturbance: str = "vonkarman"
    sigma_d: float = 0.1
    d_uniform: float = 0.2
    length_scale: float = 1.0
    v: float = 2.5
    L: float = 0.08
    u_max: float = math.pi / 4
    dt: float = 0.05
    horizon: int = 150
    y_goal: float = 10.1
    r_robot: float = 0.27
    sensor_range: float = 5.0
    kruzkov_alpha: float = 0.1
    arrival_index_offset: int = 0
    x0: tuple = (0.0, 1.0, math.pi / 2)

    def check(self) -> CourseConfig:
        """This config, validated as ``course_config`` validates (``ValueError`` naming the
        field)."""
        fields = self._asdict()
        return course_config(fields.pop("preset"), **fields)


_PRESETS = {
    "thesis": {},
    "paper_code": dict(
        n_obs_min=15,
        n_obs_max=25,
        radius_min=0.1,
        radius_max=0.2,
        dynamics="diffdrive_code",
        disturbance="iid_uniform",
        arrival_index_offset=-1,
    ),
}
_CHOICES = {
    "dynamics": ("thesis", "diffdrive_code"),
    "beam_layout": ("symmetric", "literal"),
    "disturbance": ("vonkarman", "iid_uniform", "none"),
}
_POSITIVE = ("length_scale", "v", "L", "u_max", "dt", "sensor_range", "kruzkov_alpha")
_NONNEGATIVE = ("sigma_d", "d_uniform", "r_robot")


def course_config(preset: str = "thesis", **overrides) -> CourseConfig:
    """The preset's ``CourseConfig`` with keyword overrides, validated.

    Args:
      preset: "thesis" (defaults) or "paper_code" (15..25 obstacles, R in [0.1, 0.2],
        diff-drive heading rate, i.i.d. U(-0.2, 0.2) noise, arrival index offset -1).
      **overrides: any ``CourseConfig`` field.

    Raises:
      ValueError: naming the field, for an unknown preset or field or an invalid value.
    """
    if preset not in _PRESETS:
        raise ValueError(f"preset: expected one of {tuple(_PRESETS)}, got {preset!r}")
    unknown = set(overrides) - set(CourseConfig._fields)
    if unknown:
        raise ValueError(f"{sorted(unknown)[0]}: not a CourseConfig field")
    fields = {**_PRESETS[preset], **overrides, "preset": preset}
    for name, allowed in _CHOICES.items():
        if name in fields and fields[name] not in allowed:
            raise ValueError(f"{name}: expected one of {allowed}, got {fields[name]!r}")
    for name in ("n_obs_min", "n_obs_max", "horizon"):
        if name in fields:
            fields[name] = _checks.count(name, fields[name], 1 if name == "horizon" else 0)
    for name in _POSITIVE + _NONNEGATIVE + ("radius_min", "radius_max"):
        if name in fields:
            zero_ok = name in _NONNEGATIVE
            fields[name] = _checks.host_positive(name, fields[name], allow_zero=zero_ok)
    if "y_goal" in fields:
        fields["y_goal"] = float(_checks.host_array("y_goal", fields["y_goal"], 0))
    if "arrival_index_offset" in fields:
        off = fields["arrival_index_offset"]
        if isinstance(off, bool) or not isinstance(off, (int, np.integer)):
            raise ValueError(f"arrival_index_offset: expected an int, got {off!r}")
        fields["arrival_index_offset"] = int(off)
    if "x0" in fields:
        fields["x0"] = tuple(float(v) for v in _checks.host_array("x0", fields["x0"], 1))
        if len(fields["x0"]) != 3:
            raise ValueError(f"x0: expected 3 numbers (x1, x2, x3), got {fields['x0']!r}")
    cfg = CourseConfig(**fields)
    if cfg.n_obs_max > N_MAX:
        raise ValueError(f"n_obs_max: expected <= N_MAX = {N_MAX}, got {cfg.n_obs_max}")
    if cfg.n_obs_min > cfg.n_obs_max:
        raise ValueError(f"n_obs_min: expected <= n_obs_max = {cfg.n_obs_max}, got {cfg.n_obs_min}")
    if cfg.radius_min > cfg.radius_max:
        raise ValueError(
            f"radius_min: expected <= radius_max = {cfg.radius_max}, got {cfg.radius_min}"
        )
    return cfg


def as_config(cfg) -> CourseConfig:
    """``cfg`` itself after checking that it is a ``CourseConfig`` (``ValueError`` otherwise)."""
    if not isinstance(cfg, CourseConfig):
        raise ValueError(f"cfg: expected a CourseConfig, got {type(cfg).__name__}")
    return cfg


def wind_spec(cfg: CourseConfig) -> _wind.WindSpec:
    """The ``envs.wind.WindSpec`` of the von Karman disturbance: 8 frequencies (wavelengths
    22 m .. 1 m) x 6 directions, Von Karman scale ``cfg.length_scale``, domain [0, 11]^2 (the
    arena shifted by (5.5, 0.5)), standardised on a 23 x 23 lattice (0.5 m spacing).

    Isotropic: the directions are spread uniformly over a half circle ("cos2s" with s = 0). For
    a real field that is the same as the full circle (theta + pi with phase phi is theta with
    phase -phi), with no direction evaluated twice, which halves the cost per lookup."""
    return _wind.WindSpec(
        n_omega=8,
        n_theta=6,
        omega_min=2 * math.pi / 22.0,
        omega_max=2 * math.pi / 1.0,
        length_scale=float(cfg.length_scale),
        spreading="cos2s",
        s=0.0,
        domain=11.0,
        lattice=23,
    )


class Course(NamedTuple):
    """One course (a pytree; a batch has leading axes on every leaf).

    Attributes:
      centers: (N_MAX, 2) obstacle centres; padding rows are (0, -100).
      radii: (N_MAX,) obstacle radii; padding 0.
      mask: (N_MAX,) bool, True for the ``n_obs`` real obstacles.
      field: ``envs.wind.WindField`` of the von Karman disturbance (std ``sigma_d``, mean 0);
        for the other disturbances a zero field of the same shapes (so batches share one
        structure), which evaluates to 0.
    """

    centers: jax.Array
    radii: jax.Array
    mask: jax.Array
    field: Any


def _dtype():
    return jnp.result_type(float)


def _zero_field(cfg) -> _wind.WindField:
    spec, dt = wind_spec(cfg), _dtype()
    z, shape = jnp.zeros((), dt), (spec.n_omega, spec.n_theta)
    coef, one = jnp.zeros((2,) + shape, dt), jnp.ones((), dt)
    return _wind.WindField(jnp.zeros(shape, dt), z, z, one, z, coef)


def _field(phases, cfg) -> _wind.WindField:
    """The von Karman field with the given phases (n_omega, n_theta) in [0, 2 pi), standardised
    to mean 0 and std ``sigma_d`` on its lattice (``envs.wind``'s spectral sum and lattice)."""
    return _wind.from_phases(phases, 0.0, cfg.sigma_d, wind_spec(cfg))


def sample_course(key, cfg: CourseConfig) -> Course:
    """Draw one course from P_E (spec §4.1); ``jax.vmap(lambda k: sample_course(k, cfg))(keys)``
    gives a batch.

    One uniform draw feeds everything (the obstacle count, centres, radii and the field's
    phases): each separate PRNG call costs a compilation of its own on CPU.
    """
    cfg = as_config(cfg)
    dt = _dtype()
    spec = wind_spec(cfg)
    n_phases = spec.n_omega * spec.n_theta if cfg.disturbance == "vonkarman" else 0
    u = jax.random.uniform(key, (1 + 3 * N_MAX + n_phases,), dt)
    span = cfg.n_obs_max - cfg.n_obs_min + 1
    n = jnp.minimum(cfg.n_obs_min + jnp.floor(u[0] * span).astype(jnp.int32), cfg.n_obs_max)
    mask = jnp.arange(N_MAX) < n
    c = u[1 : 1 + 2 * N_MAX].reshape(N_MAX, 2) * jnp.array([10.0, 8.0], dt)
    centers = c + jnp.array([-5.0, 2.0], dt)
    radii = cfg.radius_min + (cfg.radius_max - cfg.radius_min) * u[1 + 2 * N_MAX : 1 + 3 * N_MAX]
    if n_phases:
        phases = 2 * math.pi * u[1 + 3 * N_MAX :].reshape(spec.n_omega, spec.n_theta)
        field = _field(phases, cfg)
    else:
        field = _zero_field(cfg)
    return Course(
        centers=jnp.where(mask[:, None], centers, jnp.asarray(_PAD_CENTER, dt)),
        radii=jnp.where(mask, radii, 0.0),
        mask=mask,
        field=field,
    )


def make_course(centers, radii, cfg: CourseConfig, key=None) -> Course:
    """A course with the given obstacles (padded to N_MAX).

    Args:
      centers: (n, 2) centres, n <= N_MAX (n = 0 gives an empty arena).
      radii: (n,) radii >= 0.
      cfg: the config (its disturbance decides whether a field is drawn).
      key: PRNG key of the von Karman field; None gives the zero field (no disturbance).
    """
    cfg = as_config(cfg)
    c = _checks.host_array("centers", centers)
    if c.size == 0:
        c = c.reshape(0, 2)
    if c.ndim != 2 or c.shape[1] != 2:
        raise ValueError(f"centers: expected shape (n, 2), got {c.shape}")
    r = _checks.host_array("radii", radii, 1)
    if c.shape[0] > N_MAX:
        raise ValueError(f"centers: expected at most N_MAX = {N_MAX} obstacles, got {c.shape[0]}")
    if r.shape[0] != c.shape[0]:
        raise ValueError(f"radii: expected {c.shape[0]} entries, got shape {r.shape}")
    if np.any(r < 0):
        raise ValueError(f"radii: expected values >= 0, got min {r.min()!r}")
    n, dt = c.shape[0], _dtype()
    if cfg.disturbance == "vonkarman" and key is not None:
        field = sample_course(key, cfg).field
    else:
        field = _zero_field(cfg)
    pc = np.tile(np.asarray(_PAD_CENTER), (N_MAX, 1))
    pc[:n] = c
    pr = np.zeros(N_MAX)
    pr[:n] = r
    return Course(
        centers=jnp.asarray(pc, dt),
        radii=jnp.asarray(pr, dt),
        mask=jnp.asarray(np.arange(N_MAX) < n),
        field=field,
    )


def beam_depths(pos, dirs, course: Course, cfg: CourseConfig):
    """Depth (n,) along given unit directions ``dirs`` (n, 2) from ``pos`` (2,): the first hit
    with an active obstacle or a wall, clipped to [0, sensor_range] (spec §7.2)."""
    t = jnp.minimum(
        geo.ray_circles(pos, dirs, course.centers, course.radii, course.mask),
        geo.ray_boxes(pos, dirs, WALLS.lo, WALLS.hi),
    )
    return jnp.clip(t, 0.0, cfg.sensor_range)


def depth(pos, heading, course: Course, cfg: CourseConfig):
    """The 20 depth readings h_1..h_20 (20,) (spec §4.3, §7.2): distance from ``pos`` (2,) along
    each beam to the first obstacle or wall surface, clipped to [0, sensor_range] (no hit:
    sensor_range); beams at ``heading + beam_offsets(cfg.beam_layout)``."""
    pos = jnp.asarray(pos)
    dirs = geo.beam_directions(heading, geo.beam_offsets(cfg.beam_layout, N_BEAMS))
    return beam_depths(pos, dirs.astype(pos.dtype), course, cfg)


def collides(pos, course: Course, cfg: CourseConfig):
    """True when the robot disk at ``pos`` (2,) overlaps an active obstacle
    (``||p - c|| < r_robot + R``) or a wall (``dist(p, box) < r_robot``) (spec §4.4)."""
    pos = jnp.asarray(pos)
    return geo.disk_hits_circles(
        pos, cfg.r_robot, course.centers, course.radii, course.mask
    ) | geo.disk_hits_boxes(pos, cfg.r_robot, WALLS.lo, WALLS.hi)


def field_disturbance(pos, course: Course, cfg: CourseConfig):
    """The von Karman disturbance d_E at ``pos`` (2,) (the course's field; 0 for the zero field)."""
    shift = jnp.asarray(_FIELD_SHIFT, jnp.result_type(pos))
    return _wind.speed(course.field, pos + shift, wind_spec(cfg))
