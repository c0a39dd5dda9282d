"""Ch. 5, eq. 5.1, Sec. 5.5: FedGen's obstacle course, a car-like robot crossing a random field
of round obstacles, seen through 20 depth beams (spec ch5 §4.1-4.6).

The arena is [-5, 5] x [0, 10] with walls on the left, right and bottom; the top is open and the
goal is the half-plane ``x2 > y_goal``. A course E has ``n_obs ~ UniformInt{n_obs_min..n_obs_max}``
obstacles with centres ``U([-5, 5] x [2, 10])`` and radii ``U[radius_min, radius_max]`` (overlaps
allowed), padded to ``N_MAX`` rows with a mask, and a disturbance ``d_E`` on x1-dot. The robot,
a disk of radius ``r_robot``, drives at constant speed (eq. 5.1 with the Sec. 5.5.1 model):

    x_{t+1} = x_t + dt [v cos x3 + d_E(x_t), v sin x3, tan(u_t) / L],  u = clip(u_max a, +-u_max)

(``dynamics="diffdrive_code"``: heading rate ``5 clip(a, -1, 1)`` rad/s instead). Per step
(spec §4.4, ``step`` on a ``RobotState``: the one transition of ``rollout`` and of the brax
``CourseEnv``): observe, act, Euler update, collision test, then arrival (``x2 > y_goal`` and
not collided); the state freezes after either (``lax.scan`` over the horizon with ``where``). Costs
(spec §4.5, A1, A8): ``J = 1 - exp(-alpha dt n_steps)`` on arrival and 1 otherwise (the Kruzkov
transform of the arrival time, Sec. 5.2.1), ``rho = max(0, y_goal - x2_end)`` (0 on arrival),
``J_hat = 0.1 rho + J`` (Sec. 5.5.1) and the code's ``cost_code = 0.1 rho_code + 0.1 collided``
with ``rho_code = max(0, min_tau (10 - x2_tau))`` (what Table 5.2 reports as "0.1 E[rho]").

Disturbances (A6): "vonkarman" is a zero-mean field per course from ``envs.wind`` (isotropic,
few modes, standardised to std ``sigma_d`` over the arena), looked up at the current position;
"iid_uniform" is the code's ``U(-d_uniform, d_uniform)`` drawn every step from the rollout key;
"none" is 0. Presets: ``course_config("thesis")`` (the text) and ``course_config("paper_code")``
(the generator, dynamics, noise and index offset that reproduce Table 5.2).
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
    "OBS_SIZE",
    "ACTION_SIZE",
    "CourseConfig",
    "course_config",
    "wind_spec",
    "Course",
    "sample_course",
    "make_course",
    "depth",
    "beam_depths",
    "observe",
    "collides",
    "euler_step",
    "field_disturbance",
    "disturbance_sequence",
    "RobotState",
    "initial_state",
    "step_disturbance",
    "step",
    "outcome",
    "Rollout",
    "rollout",
]

N_MAX = 30
N_BEAMS = 20
OBS_SIZE = 24
ACTION_SIZE = 1

# the three walls of the arena (left, right, bottom) (spec §4.1)
WALLS = geo.make_obstacles(
    lo=[[-5.1, 0.0], [4.9, 0.0], [-5.0, -0.1]], hi=[[-4.9, 10.0], [5.1, 10.0], [5.0, 0.1]]
)

_CODE_GOAL_LINE = 10.0  # the code measures rho_code to x2 = 10 (its arrival test uses 10.1)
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


def _cfg(cfg) -> CourseConfig:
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
    cfg = _cfg(cfg)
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
    cfg = _cfg(cfg)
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


def observe(x, course: Course, cfg: CourseConfig):
    """The network input (24,) ``[x1, x2, sin x3, cos x3, h_1..h_20]`` at x (3,) (spec §4.3)."""
    x = jnp.asarray(x)
    h = depth(x[:2], x[2], course, cfg)
    return jnp.concatenate([x[:2], jnp.sin(x[2:]), jnp.cos(x[2:]), h])


def collides(pos, course: Course, cfg: CourseConfig):
    """True when the robot disk at ``pos`` (2,) overlaps an active obstacle
    (``||p - c|| < r_robot + R``) or a wall (``dist(p, box) < r_robot``) (spec §4.4)."""
    pos = jnp.asarray(pos)
    return geo.disk_hits_circles(
        pos, cfg.r_robot, course.centers, course.radii, course.mask
    ) | geo.disk_hits_boxes(pos, cfg.r_robot, WALLS.lo, WALLS.hi)


def euler_step(x, action, d, cfg: CourseConfig):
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


def field_disturbance(pos, course: Course, cfg: CourseConfig):
    """The von Karman disturbance d_E at ``pos`` (2,) (the course's field; 0 for the zero field)."""
    shift = jnp.asarray(_FIELD_SHIFT, jnp.result_type(pos))
    return _wind.speed(course.field, pos + shift, wind_spec(cfg))


def disturbance_sequence(key, cfg: CourseConfig):
    """The per-step x1 disturbances (horizon,) that ``rollout`` draws from ``key``:
    ``U(-d_uniform, d_uniform)`` for "iid_uniform", zeros otherwise (the von Karman disturbance
    depends on the path; ``rollout(..., record=True).disturbances`` returns the values used)."""
    cfg = _cfg(cfg)
    if cfg.disturbance == "iid_uniform":
        return jax.random.uniform(key, (cfg.horizon,), _dtype(), -cfg.d_uniform, cfg.d_uniform)
    return jnp.zeros((cfg.horizon,), _dtype())


class RobotState(NamedTuple):
    """One robot's episode state (spec §4.4); leading batch axes under vmap.

    Attributes:
      x: (3,) pose ``(x1, x2, heading)``; frozen after arrival or a collision.
      done, collided, arrived: () bool (at most one of collided / arrived).
      n_live: () int32 Euler updates applied (they stop with ``done``).
      best: () ``min_tau (10 - x2_tau)`` over the applied states, from x0 (for ``rho_code``).
    """

    x: jax.Array
    done: jax.Array
    collided: jax.Array
    arrived: jax.Array
    n_live: jax.Array
    best: jax.Array


def initial_state(cfg: CourseConfig) -> RobotState:
    """The episode's start: the pose ``cfg.x0``, nothing ended yet."""
    x0 = jnp.asarray(_cfg(cfg).x0, _dtype())
    false = jnp.zeros((), bool)
    return RobotState(x0, false, false, false, jnp.zeros((), jnp.int32), _CODE_GOAL_LINE - x0[1])


def step_disturbance(state: RobotState, d, course: Course, cfg: CourseConfig):
    """The x1 disturbance of the next step: the course's von Karman field at the robot for
    ``cfg.disturbance == "vonkarman"``, else the given draw ``d`` (of ``disturbance_sequence``)."""
    if cfg.disturbance == "vonkarman":
        return field_disturbance(state.x[:2], course, cfg).astype(state.x.dtype)
    return jnp.asarray(d, state.x.dtype)


def step(state: RobotState, action, d, course: Course, cfg: CourseConfig):
    """One step of the robot (spec §4.4), the one transition of ``rollout`` and ``CourseEnv``.

    The Euler update with action (1,) and x1 disturbance ``d`` (``step_disturbance``), then the
    collision test, then arrival (``x2 > y_goal`` and not collided). After either the state is
    frozen (``where``), so a scan over a fixed horizon is one episode.

    Returns:
      ``(state, reward)``: the reward is ``x2' - x2 + 10 arrived - 10 collided`` on a live step
      and 0 after the end (the ``CourseEnv`` reward; its episode sum is
      ``x2_end - x2_0 + 10 arrived - 10 collided``).
    """
    x = state.x
    x_new = euler_step(x, jnp.asarray(action, x.dtype), d, cfg)
    hit = collides(x_new[:2], course, cfg)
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
    )
    reward = jnp.where(live, x_new[1] - x[1] + 10.0 * goal - 10.0 * hit, 0.0)
    return new, reward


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


def outcome(state: RobotState, cfg: CourseConfig, traj=None, disturbances=None) -> Rollout:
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
    policy, course: Course, key, cfg: CourseConfig, record: bool = False, disturbances=None
) -> Rollout:
    """Run one episode of ``cfg.horizon`` steps from ``cfg.x0`` (spec §7.4): a ``lax.scan`` of
    ``observe``, the policy and ``step`` (without ``record``, one that exits early when the
    episode, or under ``vmap`` every episode of the batch, has ended).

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
    cfg = _cfg(cfg)
    dt = _dtype()
    use_field = disturbances is None and cfg.disturbance == "vonkarman"
    if disturbances is None:
        ds = disturbance_sequence(key, cfg)
    else:
        ds = jnp.asarray(disturbances, dt)
        if ds.shape != (cfg.horizon,):
            raise ValueError(f"disturbances: expected shape ({cfg.horizon},), got {ds.shape}")

    def body(state, d):
        a = policy(observe(state.x, course, cfg))
        if jnp.shape(a) != (ACTION_SIZE,):
            raise ValueError(
                f"policy: expected an action of shape ({ACTION_SIZE},), got {jnp.shape(a)}"
            )
        if use_field:
            d = step_disturbance(state, d, course, cfg)
        state, _ = step(state, a, d, course, cfg)
        return state, ((state.x, d) if record else None)

    init = initial_state(cfg)
    if not record:
        return outcome(_run_until_done(body, init, ds), cfg)
    end, (xs, used) = jax.lax.scan(body, init, ds)
    return outcome(end, cfg, jnp.concatenate([init.x[None], xs]), used)


STEP_CHUNK = 10  # steps between the early-exit tests of ``rollout``


def _run_until_done(body, state: RobotState, ds) -> RobotState:
    """``lax.scan(body, state, ds)[0]`` that stops once the episode has ended.

    A ``while_loop`` over chunks of ``STEP_CHUNK`` steps (a scan each) that exits when
    ``state.done``; the remainder of the horizon is one more scan. A finished state is frozen
    by ``step``, so the result equals the full scan. Under ``vmap`` the loop runs until every
    episode of the batch has ended: a batch stops paying for the horizon once its last robot
    arrived or collided (the full scan always runs ``horizon`` steps).
    """
    n_full = ds.shape[0] // STEP_CHUNK
    chunks = ds[: n_full * STEP_CHUNK].reshape(n_full, STEP_CHUNK)

    def chunk_body(carry):
        i, st = carry
        st, _ = jax.lax.scan(body, st, chunks[i])
        return i + 1, st

    def live(carry):
        i, st = carry
        return (i < n_full) & ~st.done

    init = (jnp.zeros((), jnp.int32), state)
    _, state = _checks.while_loop(live, chunk_body, init, max_iter=n_full)
    rest = ds[n_full * STEP_CHUNK :]
    if rest.shape[0]:
        state = jax.lax.cond(
            state.done, lambda st: st, lambda st: jax.lax.scan(body, st, rest)[0], state
        )
    return state
