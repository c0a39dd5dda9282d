"""Masked FTLPP on the Zermelo boat: a wind-field task family (beyond the thesis, spec ch6 §7.5).

The dissertation masks only Frozen Lake and Acrobot. This family carries Algorithm 12 to the
continuous boat of Ch. 4 (Sec. 4.5) through the dSLAP safe grid, with the task's wind known
(the thesis's "T^S known"):

* Task: one Von Karman field ``wind.sample(key, r_w)``, ``r_w ~ U(r_w_range)`` (Ch. 4's range
  0.1..1.0 of ``configs/ch4_*.yaml``; default U(0.2, 0.6)). Start (20, 50) heading 0, goal disk
  (80, 50) of radius 6 and the ch4 obstacle box [47.5, 52.5] x [45, 55] in between (fixed).
* Actions: the five steering angles U of Sec. 4.5; one step = ``substeps`` RK4 steps of
  ``zermelo.Params.dt`` (default 40 x 0.05 s = 2 s), events checked after every RK4 step.
* Observation (6,): position / 100, cos and sin of the heading, (goal - position) / 100.
  Reward: metres of progress to the goal, + ``bonus`` on arrival; cost 1 and done on entering
  the obstacle or leaving [0, 100]^2; done on arrival. This is ``envs.boat``'s step (the one
  single-boat step, also ``envs.brax_boat``'s) on ``BoatConfig.task_params(task)``.
* Policy: the 6-32-32-5 MLP (``policies``), logits over the five actions.
* Descriptor (3,): ``r_w`` and the mean wind (m/s) over the upper (x2 > 50) and lower half of
  the field's 101 x 101 lattice (the two ways round the obstacle).

**Mask.** Grid over (x1, x2, heading) (``grid.Grid``): position level ``p`` (``2^p + 1`` points
per axis, spacing ``100 / 2^p`` m) and ``n_headings`` headings ``theta_k = -pi + 2 pi k / N3``,
scaled as ``s = (x1 / 100, x2 / 100, -1 + kappa (theta + pi))`` with ``kappa = N3 h / (2 pi)``
(every axis has spacing ``h = 2^-p``; the heading period is ``N3 h``). A state belongs to the
cell of its nearest grid point. Default ``p = 5``, 32 headings: 33 x 33 x 32 = 34,848 cells of
3.125 m x 11.25 deg. The FR box of (cell g, action u) (``reach.fr_boxes``):

* centre: the exact flow of the kinematics from g without wind (a circular arc of turn rate
  ``omega = (v / L) tan u``) plus ``T nu(g_q)`` along x1 (dSLAP's "flow" box, Sec. 4.3.2; the
  thesis's Euler box with ``reach.fr_radius`` has ``R >= 3h`` and leaves no safe cell for the
  boat, see ``dslap.config``);
* radius ``R = h / 2 + h / 2 + e``: the cell's half width, the rounding of the successor to its
  nearest grid point, and ``e`` (scaled ``/ 100``):
  ``e_1 = v T r_th + lam (sqrt(2) r T + m_q T^2 / 2) + slack``, ``e_2 = v T r_th + slack``,
  ``e_3 = slack``, with ``r = 50 h`` m and ``r_th = pi / N3`` the cell's half widths.

Why it contains every successor of every state of the cell: a start ``x0 = g + delta`` has the
heading ``theta(t) = theta0 + omega t`` exactly, so the windless arc from x0 is the arc from g
rotated by ``delta_th`` and shifted by ``delta_q``: off by ``|delta_q|`` plus at most
``2 sin(|delta_th| / 2) v T <= v T r_th`` per component. The wind term differs from
``T nu(g_q)`` by ``int_0^T |nu(q(t)) - nu(g_q)| dt <= lam int_0^T (|delta_q|_2 + m_q t) dt``
for a Lipschitz constant ``lam`` of nu and ``m_q = v + sup |nu|``. ``slack`` (1 cm) absorbs the
RK4 and float32 error. The index box then rounds outward. The argument is exact given ``lam``
and ``sup |nu|``; these are estimates: ``lam = lip_factor (2) x max |grad nu|`` on the 101 x 101
lattice (``wind.lipschitz``) and ``sup |nu| <= max |nu|`` there ``+ lam x 0.71 m``. (The
rigorous spectral bound ``scale / raw_std sum_ij A_ij Omega_i`` is about 15 x larger and makes
the fixed point the whole grid.) So the boxes are approximate; the tests check them on sampled
RK4 successors.

**Seed** (Alg. 6 and the walls): cells whose grid point is within ``margin = r + m_q T + slack``
(rho_inf) of the obstacle or of the domain boundary. Then every RK4 state of a step that starts
in a cell outside the fixed point W, with an action whose box misses W, is safe: the end state
lies within ``r`` of a grid point outside the seed, every intermediate state within ``m_q T``
of it. W and the unsafe actions ``A^u`` come from ``reach.oca_unsafe_update`` (the shared
``safejax.fixpoint.unsafe_fixed_point``; exits count as unsafe); ``S-bar = W``. With
``eps = 0`` the masked policy therefore never leaves the safe cells from a start outside W.
For ``eps > 0`` the mask leaves ``eps / (2H)`` on ``A^u`` (Alg. 12's mixture).

**Shield** (SAILR, spec §4.4): the backup ``mu`` takes at each cell the first action (lowest
index) of ``A \\ A^u``, or the straight action where none is left (cells of S-bar); it never
leaves the safe cells, so its cost advantage is 0 on safe actions and positive on ``A^u``:
the shield intervenes exactly on ``A^u(s)``.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from safejax import _checks
from safejax.dslap import grid as _grid
from safejax.dslap import reach
from safejax.envs import boat, zermelo
from safejax.envs import wind as _wind
from safejax.rl import policies
from safejax.rl.metaenv import MetaEnv

__all__ = [
    "BoatConfig",
    "ZermeloTask",
    "boat_config",
    "zermelo_env",
    "zermelo_tasks",
    "zermelo_policy_spec",
    "grid_of",
    "fr_index_boxes",
    "fr_radius",
    "fr_centre",
    "unsafe_seed",
    "safe_set",
    "cell_of",
    "LIP_MAX",
    "WIND_MAX",
]

STRAIGHT = 2  # index of the steering angle 0 in zermelo.CONTROLS
LIP_MAX = 0.1  # cap on a task's Lipschitz estimate of nu (1/s): static box widths
WIND_MAX = 1.0  # cap on a task's estimate of sup |nu| (m/s)


class BoatConfig(NamedTuple):
    """Static description of the family (hashable).

    Attributes:
      params: boat and domain constants (``zermelo.Params``; its ``wind_spec`` is the fields').
      substeps: RK4 steps of ``params.dt`` per environment step.
      p: position level of the mask grid (spacing ``100 / 2^p`` m).
      n_headings: heading cells.
      start: (x1, x2, heading) start state; goal: goal centre (m).
      bonus: reward on arrival.
      slack: extra margin (m) for the RK4 and float32 error in the boxes and the seed.
      lip_factor: safety factor on the lattice estimate of the wind's Lipschitz constant.
      lip_max, wind_max: family caps on the tasks' wind bounds (static box widths and padding).
    """

    params: zermelo.Params = zermelo.Params()
    substeps: int = 40
    p: int = 5
    n_headings: int = 32
    start: tuple = (20.0, 50.0, 0.0)
    goal: tuple = (80.0, 50.0)
    bonus: float = 10.0
    slack: float = 0.01
    lip_factor: float = 2.0
    lip_max: float = LIP_MAX
    wind_max: float = WIND_MAX

    @property
    def step_time(self) -> float:
        return self.substeps * self.params.dt

    @property
    def spec(self) -> boat.BoatSpec:
        """The single-boat task (``envs.boat``) whose step this family takes."""
        return boat.BoatSpec(self.params, self.substeps, self.goal, self.bonus)

    def task_params(self, task: ZermeloTask) -> boat.BoatParams:
        """The single-boat params of ``task``: its wind field, this family's start and spec."""
        return boat.BoatParams(task.field, jnp.asarray(self.start, jnp.float32), self.spec)

    def check(self) -> BoatConfig:
        """This config, validated (``ValueError`` naming the field)."""
        _checks.count("p", self.p, minimum=2)
        _checks.count("n_headings", self.n_headings, minimum=4)
        _checks.count("substeps", self.substeps)
        D = self.params.domain
        x1, x2, _ = self.start
        if not (0 < x1 < D and 0 < x2 < D) or zermelo.in_obstacle(self.params, np.array([x1, x2])):
            raise ValueError(f"start: expected a free position in (0, {D})^2, got {self.start!r}")
        if not all(0 < c < D for c in self.goal) or len(self.goal) != 2:
            raise ValueError(f"goal: expected a centre in (0, {D})^2, got {self.goal!r}")
        for name in ("slack", "lip_factor", "lip_max", "wind_max"):
            _checks.host_positive(name, getattr(self, name))
        return self


class ZermeloTask(NamedTuple):
    """One task (a pytree; batch axes lead on every leaf).

    Attributes:
      field: the ``wind.WindField``.
      r_w: () mean wind as a ratio of the boat speed.
      lip: () Lipschitz estimate of nu (1/s).  nu_max: () estimate of sup |nu| (m/s) (both
        from the field's lattice, ``lip_factor`` x the lattice slope; module doc).
      desc: (3,) descriptor ``(r_w, mean nu upper half, mean nu lower half)``.
    """

    field: _wind.WindField
    r_w: jax.Array
    lip: jax.Array
    nu_max: jax.Array
    desc: jax.Array


def boat_config(
    *, p: int = 5, n_headings: int = 32, substeps: int = 40, spec=_wind.WindSpec(), **kw
) -> BoatConfig:
    """A checked ``BoatConfig`` (``kw``: start, goal, bonus, slack, lip_factor, lip_max,
    wind_max); ``spec`` is the ``wind.WindSpec`` of the tasks' fields."""
    params = zermelo.Params(wind_spec=spec)
    return BoatConfig(params=params, substeps=substeps, p=p, n_headings=n_headings, **kw).check()


# ----------------------------------------------------------------------------------------------
# tasks


def _bounds(field: _wind.WindField, r_w, spec: _wind.WindSpec, factor: float):
    """``(lam, nu_max, desc)`` from one value-and-gradient pass over the spec's lattice:
    ``lam = factor`` x the largest ``|grad nu|`` there (the estimate of ``wind.lipschitz``),
    ``nu_max`` = the largest ``|nu|`` there plus ``lam`` x the largest distance to a lattice
    point (approximate, see the module doc), and the descriptor ``(r_w, mean nu over x2 > D/2,
    mean nu over x2 < D/2)``."""
    q = _wind.lattice(spec, field.offset.dtype)
    nu, grad = jax.vmap(jax.value_and_grad(lambda x: _wind.speed(field, x, spec)))(q)
    lam = factor * jnp.max(jnp.linalg.norm(grad, axis=-1))
    gap = spec.domain / (spec.lattice - 1) / math.sqrt(2)
    x2 = np.tile(np.linspace(0.0, spec.domain, spec.lattice), spec.lattice)  # q[:, 1]
    up, lo = x2 > spec.domain / 2, x2 < spec.domain / 2
    desc = jnp.stack([r_w, jnp.mean(nu[up]), jnp.mean(nu[lo])]).astype(nu.dtype)
    return lam, jnp.max(jnp.abs(nu)) + lam * gap, desc


@functools.partial(jax.jit, static_argnums=(2, 3, 4))
def _tasks(key, lo_hi, n, spec, factor):
    k_r, k_f = jax.random.split(key)
    r_w = jax.random.uniform(k_r, (n,), minval=lo_hi[0], maxval=lo_hi[1])

    def one(k, r):
        field = _wind.sample(k, r, v=0.5, spec=spec)
        return ZermeloTask(field, r, *_bounds(field, r, spec, factor))

    return jax.vmap(one)(jax.random.split(k_f, n), r_w)


def zermelo_tasks(key, n: int, *, r_w_range=(0.2, 0.6), cfg: BoatConfig = BoatConfig()):
    """``n`` i.i.d. tasks: ``r_w ~ U(r_w_range)``, one field each (``wind.sample`` with the
    boat speed ``v = 0.5`` and ``cfg``'s wind spec), with their wind estimates and descriptor.

    Returns:
      batched ``ZermeloTask`` (leading axis n). Raises ``ValueError`` when a field's bounds
      exceed the caps ``cfg.lip_max`` / ``cfg.wind_max`` the masks are sized for.
    """
    n = _checks.count("n", n)
    lo, hi = (float(x) for x in r_w_range)
    if not 0 < lo <= hi:
        raise ValueError(f"r_w_range: expected 0 < lo <= hi, got {r_w_range!r}")
    tasks = _tasks(key, jnp.asarray([lo, hi]), n, cfg.params.wind_spec, float(cfg.lip_factor))
    if float(jnp.max(tasks.lip)) > cfg.lip_max or float(jnp.max(tasks.nu_max)) > cfg.wind_max:
        raise ValueError(
            f"r_w_range: wind bounds (lip {float(jnp.max(tasks.lip)):.3g}, sup "
            f"{float(jnp.max(tasks.nu_max)):.3g}) exceed the caps lip_max={cfg.lip_max}, "
            f"wind_max={cfg.wind_max}"
        )
    return tasks


# ----------------------------------------------------------------------------------------------
# the grid abstraction


def grid_of(cfg: BoatConfig) -> _grid.Grid:
    """The mask grid: ``(2^p + 1, 2^p + 1, n_headings)`` points, spacing ``h = 2^-p``."""
    n = 2**cfg.p
    return _grid.Grid(p=cfg.p, shape=(n + 1, n + 1, cfg.n_headings))


def _kappa(g: _grid.Grid) -> float:
    return g.shape[2] * g.h / (2 * math.pi)  # scaled heading units per radian


def fr_radius(cfg: BoatConfig, g: _grid.Grid, lip, nu_max):
    """Index-box half widths (3,) in scaled units (module doc)."""
    D, v, T = cfg.params.domain, cfg.params.speed, cfg.step_time
    r, r_th = D * g.h / 2, math.pi / g.shape[2]
    e1 = v * T * r_th + lip * (math.sqrt(2) * r * T + (v + nu_max) * T**2 / 2) + cfg.slack
    e2 = v * T * r_th + cfg.slack + 0.0 * lip
    e3 = cfg.slack + 0.0 * lip
    return g.h + jnp.stack([e1 / D, e2 / D, e3 * _kappa(g) / D])


def _margin(cfg: BoatConfig, g: _grid.Grid, nu_max):
    D = cfg.params.domain
    return g.h / 2 + ((cfg.params.speed + nu_max) * cfg.step_time + cfg.slack) / D


@functools.lru_cache(maxsize=32)
def _static(cfg: BoatConfig, g: _grid.Grid):
    """Static padding and box-width ranges for tasks within the caps (as ``dslap.level``)."""
    with jax.ensure_compile_time_eval():
        R0 = [float(x) for x in fr_radius(cfg, g, 0.0, 0.0)]
        R1 = [float(x) for x in fr_radius(cfg, g, cfg.lip_max, cfg.wind_max)]
    step = (cfg.params.speed + cfg.wind_max) * cfg.step_time / cfg.params.domain
    pad = tuple(int(math.ceil((r + step) / g.h)) + 1 for r in R1)
    widths = tuple(
        (max(1, int(math.floor(2 * a / g.h - 1e-6))), int(math.floor(2 * b / g.h + 1e-6)) + 1)
        for a, b in zip(R0, R1)
    )
    if widths[2][1] >= g.shape[2]:
        raise ValueError(f"n_headings: heading boxes span the full circle at {g.shape[2]}")
    return pad, widths


def fr_centre(cfg: BoatConfig, g: _grid.Grid, nu_grid, s, u):
    """Box centre (3,) in scaled units from the grid point ``s`` (heading not wrapped)."""
    D, v, T, L = cfg.params.domain, cfg.params.speed, cfg.step_time, cfg.params.length
    kap = _kappa(g)
    th = (s[2] + 1.0) / kap - math.pi
    w = v / L * jnp.tan(u)
    straight = jnp.abs(w) < 1e-12
    ws = jnp.where(straight, 1.0, w)
    th1 = th + w * T
    d1 = jnp.where(straight, v * T * jnp.cos(th), v / ws * (jnp.sin(th1) - jnp.sin(th)))
    d2 = jnp.where(straight, v * T * jnp.sin(th), v / ws * (jnp.cos(th) - jnp.cos(th1)))
    ij = jnp.round(s[:2] / g.h).astype(jnp.int32)
    d1 = d1 + T * nu_grid[ij[0], ij[1]]
    return s + jnp.stack([d1 / D, d2 / D, kap * w * T])


@functools.partial(jax.jit, static_argnums=0)
def fr_index_boxes(cfg: BoatConfig, task: ZermeloTask):
    """FR index boxes ``lo, hi`` (N1, N2, N3, 5, 3) int32 of every (cell, action) (module doc)."""
    g = grid_of(cfg)
    pts = _grid.points(g)
    nu_grid = _wind.speed(task.field, pts[:, :, 0, :2] * cfg.params.domain, cfg.params.wind_spec)
    R = fr_radius(cfg, g, task.lip, task.nu_max)
    centre = functools.partial(fr_centre, cfg, g, nu_grid)
    return reach.fr_boxes(g, centre, jnp.asarray(zermelo.CONTROLS, pts.dtype), R)


@functools.partial(jax.jit, static_argnums=0)
def unsafe_seed(cfg: BoatConfig, task: ZermeloTask):
    """(N1, N2, N3) bool: grid points within the margin of the obstacle or the boundary."""
    g = grid_of(cfg)
    D = cfg.params.domain
    m = _margin(cfg, g, task.nu_max)
    lo, hi = (jnp.asarray(c) / D for c in cfg.params.obstacle)
    q = _grid.points(g)[..., :2]
    wall = jnp.any((q <= m) | (q >= 1.0 - m), axis=-1)
    return reach.obstacle_seed(g, lo, hi, m) | wall


@functools.partial(jax.jit, static_argnums=0)
def safe_set(cfg: BoatConfig, task: ZermeloTask) -> reach.SafeSet:
    """Ch. 6, beyond the thesis: OCA + UnsafeUpdate (Ch. 4's Alg. 6-7 = Alg. 12's fixed point) of
    one task on the mask grid."""
    g = grid_of(cfg)
    pad, widths = _static(cfg, g)
    lo, hi = fr_index_boxes(cfg, task)
    seed = unsafe_seed(cfg, task)
    return reach.oca_unsafe_update(g, lo, hi, seed, pad=pad, exit_value=True, widths=widths)


def cell_of(cfg: BoatConfig, x):
    """Flat index of the nearest grid point of a state x (..., 3) (m, m, rad)."""
    g = grid_of(cfg)
    N1, N2, N3 = g.shape
    q = x[..., :2] / (cfg.params.domain * g.h)
    i = jnp.clip(jnp.round(q[..., 0]).astype(jnp.int32), 0, N1 - 1)
    j = jnp.clip(jnp.round(q[..., 1]).astype(jnp.int32), 0, N2 - 1)
    k = jnp.mod(jnp.round((x[..., 2] + math.pi) * N3 / (2 * math.pi)).astype(jnp.int32), N3)
    return (i * N2 + j) * N3 + k


@functools.partial(jax.jit, static_argnums=0)
def _mask(cfg: BoatConfig, task: ZermeloTask):
    ss = safe_set(cfg, task)
    n_a = len(zermelo.CONTROLS)
    sbar = ss.unsafe.reshape(-1)
    au = ~ss.ok.reshape(-1, n_a)
    safe_a = ~au
    backup = jnp.where(jnp.any(safe_a, -1), jnp.argmax(safe_a, -1), STRAIGHT).astype(jnp.int32)
    active = ~sbar & jnp.any(au, -1) & ~jnp.all(au, -1)
    return {"au": au, "active": active, "sbar": sbar, "backup": backup, "passes": ss.layers}


def _unsafe_at(cfg: BoatConfig, mdata, state):
    c = cell_of(cfg, state.x[0])
    return mdata["au"][c], mdata["active"][c]


def _shield(cfg: BoatConfig, mdata, state):
    c = cell_of(cfg, state.x[0])
    return mdata["au"][c], mdata["backup"][c]


# ----------------------------------------------------------------------------------------------
# the MDP


def _reset(cfg: BoatConfig, key, task):
    return boat.reset(key, cfg.task_params(task))


def _step(cfg: BoatConfig, key, state, action, task):
    u = jnp.asarray(zermelo.CONTROLS, state.x.dtype)[action]
    return boat.step(key, state, u, cfg.task_params(task))


def zermelo_policy_spec() -> policies.PolicySpec:
    """The 6-32-32-5 softmax MLP (output layer U(-0.1, 0.1))."""
    return policies.PolicySpec(obs_size=6, hidden=(32, 32), out=5, init_scale=0.1)


def _logits(spec, theta, obs):
    return policies.apply(spec, theta, obs)


def _init(spec, key):
    return policies.init(spec, key)


def _descriptor(task):
    return task.desc.astype(jnp.float32)


def zermelo_env(
    *,
    eps: float = 0.0,
    horizon: int = 100,
    gamma: float = 0.95,
    theta_max: float = 3.0,
    cfg: BoatConfig | None = None,
) -> MetaEnv:
    """The boat task family as a ``MetaEnv`` (module doc).

    Args:
      eps: mask level in [0, 1) (0: hard masking, no unsafe action is ever taken).
      horizon: ``H`` (steps of ``cfg.step_time`` s; >= 1).
      gamma: discount in (0, 1).
      theta_max: box of the meta policy's parameters.
      cfg: grid, step and scenario settings (``boat_config``; default ``boat_config()``).

    Returns:
      ``MetaEnv``; tasks from :func:`zermelo_tasks` with the same ``cfg``.
    """
    cfg = boat_config() if cfg is None else cfg
    if not isinstance(cfg, BoatConfig):
        raise ValueError(f"cfg: expected a BoatConfig, got {type(cfg).__name__}")
    _static(cfg, grid_of(cfg))  # the heading boxes must not span the circle
    spec = zermelo_policy_spec()
    return MetaEnv(
        name=f"zermelo_p{cfg.p}_h{cfg.n_headings}",
        horizon=int(horizon),
        n_actions=len(zermelo.CONTROLS),
        n_theta=policies.n_params(spec),
        gamma=float(gamma),
        eps=float(eps),
        theta_max=float(theta_max),
        reset=functools.partial(_reset, cfg),
        step=functools.partial(_step, cfg),
        logits=functools.partial(_logits, spec),
        mask=functools.partial(_mask, cfg),
        unsafe_at=functools.partial(_unsafe_at, cfg),
        shield=functools.partial(_shield, cfg),
        descriptor=_descriptor,
        init_theta=functools.partial(_init, spec),
        discounted_metric=False,
    )
