"""dSLAP's computation module for the Zermelo boats (Algorithm 5, dissertation Sec. 4.3).

One iteration of one robot is ``SL -> Discrete -> OCA -> ICA -> AL`` (Algorithms 5-9):

* SL (Sec. 4.3.1): a recursive GP (Huber 2014, ``gp.recursive``) of the wind ``nu`` on fixed
  basis positions; the disturbance provider turns it into ``(mu, sigma)`` on the grid. The
  baselines of Sec. 4.5.2 differ only in the provider: Robust ``mu = 0, gamma sigma = r_w_hat v``,
  Known ``mu = nu, sigma = 0``, Vanilla ``mu = sigma = 0``.
* Discrete (Sec. 4.3.2): the FR box of every cell and control, ``centre +- R``.
* OCA + UnsafeUpdate (Algorithms 6-7) and ICA (Algorithm 8): one least fixed point each
  (``reach.oca_unsafe_update``); ICA continues from OCA's result with the seeds of the
  higher-priority robots' broadcasts ``x_q^j(k xi) + (beta_1^j + beta_2^i) B``.
* AL (Algorithm 9): the exact dynamic program of the MPC (4.3) (``al.al_dynamic_program``).

FR boxes (choices C2-C3 in docs/choices.md). ``fr_mode="euler"`` is the thesis's Discrete:
centre ``x + eps (f + mu)`` and radius ``eps gamma sigma_bar + alpha_p + h`` with the
per-dimension ``alpha`` of spec §6 A1 (``reach.fr_radius``). For the boat it is degenerate at
every grid we can store: ``R >= 3h`` while the boat moves ``eps v <= 4 m`` per step, and a
cell's box then reaches ``R - h`` beyond the extreme safe cell in the direction of travel,
so no non-empty set is invariant (the fixed point is the whole grid; a test keeps this).
``fr_mode="flow"`` (default) is a sound, tighter box: the centre is the exact flow of the
known kinematics (a circular arc of turn rate ``(v / L) tan u``) plus ``eps mu`` along x_1,
and the radius covers a start anywhere within ``r0 = offset h`` of the cell (Execute's ball
condition, Lemma 4.4.9), the rounding to the nearest grid point (``h / 2``), the heading
offset's rotation of the arc (``v eps r0``), the wind error ``eps gamma sigma_bar`` and its
variation along the way (``l sqrt 2 (m eps^2 / 2 + eps r0)``, ``l`` a Lipschitz bound of nu).

Units: grids are in scaled coordinates ``s = (x_q1 / D, x_q2 / D, x_r / pi)`` (spec §6 A2);
``mu``, ``sigma`` in m/s; the AL utility is ``r = -sigma`` (m/s) and the goal distance is in
scaled units (spec §6 A15).
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from safejax import buffers
from safejax.envs import wind as _wind
from safejax.envs import zermelo
from safejax.gp import exact, kernels, recursive
from safejax.planning import al as _al
from safejax.planning import grid as _grid
from safejax.planning import reach

__all__ = [
    "METHODS",
    "Config",
    "Level",
    "Plan",
    "fr_centres",
    "fr_half_widths",
    "Discrete",
    "discrete",
    "oca",
    "level",
    "p_schedule",
    "ExactSL",
    "GridWind",
    "grid_wind",
    "sl_init",
    "sl_update",
    "disturbance",
    "discrete_oca",
    "ica",
    "active_learning",
    "plan",
    "plan_after_oca",
    "beta_1",
    "beta_2",
    "assemble_plan",
    "check_config",
    "confidence_event",
]

METHODS = ("dslap", "robust", "known", "vanilla")


class Config(NamedTuple):
    """dSLAP constants (Sec. 4.5 and spec ch4 §4.4, §6 A4-A5; hashable, static under jit).

    Attributes:
      method: disturbance provider, one of ``METHODS``.
      eps: inner step epsilon (s), divides ``xi``.  xi: iteration length (s).
      gamma: reliability factor.  p_init, p_max: grid levels (p_1 = p_init, p_k = min(p+1, p_max)).
      phi: MPC horizon.  psi: exploration decay, ``w = exp(-psi k)``.
      delta: sampling period (s); tau_bar: samples per iteration.  k_max: iterations.
      m_q: largest bound on the position rates |dx_q / dt| (m/s) (static shapes); each run
        passes its own ``m_q <= Config.m_q`` (``dslap_loop.rate_bound``).
      lam_wind: Lipschitz bound of the wind (1/s) (max |grad nu| over 600 fields is 0.017).
      sigma_f2, lengthscale, sigma_e: GP prior (signal) variance, length scale (scaled units)
        and the noise standard deviation (a std, as the thesis's sigma_e; the GP's noise
        variance is ``sigma_e**2``).
      basis: recursive-GP basis points per position axis.
      r_w_hat: Robust's wind bound as a fraction of v.
      baseline_m: the rate bound m of Vanilla and Robust: "own_model" (default, Algorithm 5:
        the supremum of the method's own model, v and v (1 + r_w_hat)) or "true_wind" (the
        true field's bound, as dSLAP and Known; ``dslap_loop.rate_bound``).
      fr_mode: "flow" (default) or "euler" (the thesis's Discrete; see the module docstring).
      offset: start offset r0 covered by the FR boxes, as a fraction of h (ball condition).
      policy_delay: 1 (thesis: pi_k runs in iteration k + 1) or 0 (plan, then execute it).
      exit_is_unsafe: leaving the domain counts as unsafe (spec §6 A7).
      exit_rule: when an FR box leaves the domain: "grid" (default: its outward-rounded index
        box reaches a grid point outside, so a box ending between the border point and the
        next point does not) or "position" (its continuous extent leaves ``[0, 100]^2``:
        ``grid.box_exits``; sound at the border, and smaller safe sets: choices C16).
      controls: the steering angles U (rad), each in (-pi/2, pi/2), distinct.
      goal_metric: the goal distance of (4.3): "euclidean" (default, choice C7) or "inf"
        (the thesis's rho; its level sets are squares, so moving along one axis often leaves
        it unchanged and a horizon-2 MPC cannot choose among the controls).
      sl: the SL backend: "recursive" (default: Huber's recursive GP on a fixed basis, constant
        cost per batch) or "exact" (``gp.condition`` on a buffer of the data).
      sl_capacity: points the exact backend keeps, a multiple of tau_bar (the oldest are
        overwritten); 0 = every sample of the run, ``tau_bar (k_max + 1)`` (the thesis).
      successor: the MPC's successor states: "nominal" (default, choice C8: the value at the
        FR box centre, interpolated) or "optimistic" (the thesis: any grid state in the box;
        with boxes wider than a step's motion every control then reaches the same best cell).
    """

    method: str = "dslap"
    eps: float = 2.0
    xi: float = 8.0
    gamma: float = 1.0
    p_init: int = 4
    p_max: int = 5
    phi: int = 2
    psi: float = 1.0
    delta: float = 0.1
    tau_bar: int = 20
    k_max: int = 200
    m_q: float = 1.05
    lam_wind: float = 0.02
    sigma_f2: float = 0.0025
    lengthscale: float = 1.0
    sigma_e: float = 0.01
    basis: int = 5
    r_w_hat: float = 0.1
    baseline_m: str = "own_model"
    fr_mode: str = "flow"
    offset: float = 0.5
    policy_delay: int = 1
    exit_is_unsafe: bool = True
    controls: tuple = zermelo.CONTROLS
    goal_metric: str = "euclidean"
    successor: str = "nominal"
    sl: str = "recursive"
    sl_capacity: int = 0
    exit_rule: str = "grid"

    def check(self, params: zermelo.Params) -> Config:
        """This config, validated against the boats' ``params`` (``ValueError`` naming the
        field): ``check_config(self, params)``."""
        return check_config(self, params)


def check_config(cfg: Config, params: zermelo.Params) -> Config:
    """Validate a configuration (``ValueError`` naming the field)."""
    if cfg.method not in METHODS:
        raise ValueError(f"method: expected one of {METHODS}, got {cfg.method!r}")
    if cfg.goal_metric not in ("euclidean", "inf"):
        raise ValueError(f"goal_metric: expected 'euclidean' or 'inf', got {cfg.goal_metric!r}")
    if cfg.sl not in ("recursive", "exact"):
        raise ValueError(f"sl: expected 'recursive' or 'exact', got {cfg.sl!r}")
    if cfg.sl_capacity < 0 or cfg.sl_capacity % cfg.tau_bar:
        raise ValueError(f"sl_capacity: expected 0 or a multiple of tau_bar, got {cfg.sl_capacity}")
    if cfg.successor not in ("nominal", "optimistic"):
        raise ValueError(f"successor: expected 'nominal' or 'optimistic', got {cfg.successor!r}")
    if cfg.baseline_m not in ("own_model", "true_wind"):
        raise ValueError(f"baseline_m: expected 'own_model' or 'true_wind', got {cfg.baseline_m!r}")
    if cfg.exit_rule not in ("grid", "position"):
        raise ValueError(f"exit_rule: expected 'grid' or 'position', got {cfg.exit_rule!r}")
    if cfg.fr_mode not in ("flow", "euler"):
        raise ValueError(f"fr_mode: expected 'flow' or 'euler', got {cfg.fr_mode!r}")
    for name in ("eps", "xi", "gamma", "delta", "m_q", "sigma_f2", "lengthscale", "sigma_e"):
        if not getattr(cfg, name) > 0:
            raise ValueError(f"{name}: expected > 0, got {getattr(cfg, name)}")
    ratio = cfg.xi / cfg.eps
    if abs(ratio - round(ratio)) > 1e-9:
        raise ValueError(f"eps: expected a divisor of xi = {cfg.xi}, got {cfg.eps}")
    for name, val in (("eps", cfg.eps), ("delta", cfg.delta)):
        steps = val / params.dt
        if abs(steps - round(steps)) > 1e-9:
            raise ValueError(f"{name}: expected a multiple of the RK4 step {params.dt}, got {val}")
    if cfg.tau_bar * cfg.delta > cfg.xi + 1e-9:
        raise ValueError(f"tau_bar: expected tau_bar * delta <= xi, got {cfg.tau_bar}")
    if not 1 <= cfg.p_init <= cfg.p_max <= 7:
        raise ValueError(
            f"p_init, p_max: expected 1 <= p_init <= p_max <= 7 (grids up to 129 x 129 x 256), "
            f"got {cfg.p_init}, {cfg.p_max}"
        )
    if cfg.phi < 1 or cfg.k_max < 1 or cfg.tau_bar < 1 or cfg.basis < 2:
        raise ValueError("phi, k_max, tau_bar: expected >= 1 and basis >= 2")
    if cfg.policy_delay not in (0, 1):
        raise ValueError(f"policy_delay: expected 0 or 1, got {cfg.policy_delay}")
    if not 0 < cfg.offset <= 1:
        raise ValueError(f"offset: expected a fraction of h in (0, 1], got {cfg.offset}")
    u = [float(c) for c in cfg.controls]
    if (
        not u
        or len(set(u)) != len(u)
        or not all(math.isfinite(c) and abs(c) < math.pi / 2 for c in u)
    ):
        raise ValueError(
            "controls: expected distinct finite steering angles in (-pi/2, pi/2), "
            f"got {cfg.controls}"
        )
    return cfg


def p_schedule(cfg: Config, k: int) -> int:
    """Grid level of iteration k: ``p_0 = p_1 = p_init``, ``p_{k+1} = min(p_k + 1, p_max)``."""
    return min(cfg.p_init + max(k - 1, 0), cfg.p_max)


def _m_theta(cfg: Config, params: zermelo.Params) -> float:
    return params.speed / params.length * max(math.tan(abs(u)) for u in cfg.controls)


def fr_half_widths(cfg: Config, params: zermelo.Params, h, sigma_bar, m_q):
    """FR half widths (3,) in scaled units for a level of spacing h (see the module docstring)."""
    D, v = params.domain, params.speed
    if cfg.fr_mode == "euler":
        lam_q = v * math.pi / D
        Lam = jnp.asarray([[cfg.lam_wind, cfg.lam_wind, lam_q], [0.0, 0.0, lam_q], [0, 0, 0]])
        m = jnp.stack([m_q / D, m_q / D, _m_theta(cfg, params) / math.pi + 0.0 * m_q])
        sb = jnp.stack([sigma_bar / D, 0.0 * sigma_bar, 0.0 * sigma_bar])
        return reach.fr_radius(h, cfg.eps, cfg.gamma, sb, m, Lam)
    r0 = cfg.offset * h
    turn = v * cfg.eps * r0 * math.pi / D
    drift = cfg.lam_wind * math.sqrt(2) * (m_q * cfg.eps**2 / 2 + cfg.eps * r0 * D) / D
    base = r0 + h / 2
    r1 = base + turn + drift + cfg.eps * cfg.gamma * sigma_bar / D
    return jnp.stack([r1, base + turn + 0.0 * sigma_bar, base + 0.0 * sigma_bar])


def _sigma_max(cfg: Config, params: zermelo.Params) -> float:
    """Upper bound of sigma_bar over the run (static padding and box widths)."""
    if cfg.method == "dslap":
        return math.sqrt(cfg.sigma_f2)
    if cfg.method == "robust":
        return cfg.r_w_hat * params.speed / cfg.gamma
    return 0.0


class Level(NamedTuple):
    """Static data of one grid level: the grid, the position padding of the box queries and
    the per-axis (min, max) FR box widths."""

    grid: _grid.Grid
    pad: tuple
    widths: tuple


def level(cfg: Config, params: zermelo.Params, p: int) -> Level:
    """The level-p grid with its static padding (the boxes' reach outside) and box widths."""
    g = _grid.make_grid(p)
    R = [float(r) for r in fr_half_widths(cfg, params, g.h, _sigma_max(cfg, params), cfg.m_q)]
    step = [cfg.m_q * cfg.eps / params.domain] * 2 + [_m_theta(cfg, params) * cfg.eps / math.pi]
    pad = tuple(int(math.ceil((r + s) / g.h)) + 1 for r, s in zip(R, step))
    # a closed interval of length 2R holds floor(2R / h) or floor(2R / h) + 1 grid points
    R0 = [float(r) for r in fr_half_widths(cfg, params, g.h, 0.0, 0.0)]
    widths = tuple(
        (max(1, int(math.floor(2 * a / g.h - 1e-6))), int(math.floor(2 * b / g.h + 1e-6)) + 1)
        for a, b in zip(R0, R)
    )
    if widths[2][1] >= g.shape[2]:
        raise ValueError(f"p: heading boxes span the full circle at level {p}; refine the grid")
    return Level(g, pad, widths)


class Plan(NamedTuple):
    """One robot's plan of one iteration (leading robot / scenario axes allowed).

    Attributes:
      safe: (N1, N2, N3) bool X_safe.   ok: (N1, N2, N3, U) bool U_k(x).
      policy: (N1, N2, N3) int32 control index of the AL table (-1 off X_safe).
      sigma_bar: sup predictive std (m/s).   beta_2: ``eps gamma sigma_bar`` (scaled).
      event: the confidence event (4.8) on the grid (simulation only: the truth is known).
      layers: (2,) passes of the OCA and ICA fixed points.
    """

    safe: jax.Array
    ok: jax.Array
    policy: jax.Array
    sigma_bar: jax.Array
    beta_2: jax.Array
    event: jax.Array
    layers: jax.Array


def beta_1(cfg: Config, params: zermelo.Params, h, m_q):
    """Ch. 4, Alg. 8: broadcast radius ``2 xi m + 2 zeta + m eps + 2 h`` in scaled units (with
    ``policy_delay = 0`` a plan covers one iteration, so ``xi m`` replaces ``2 xi m``)."""
    D = params.domain
    xi = cfg.xi * (1 + cfg.policy_delay) / 2
    return reach.ica_radius(h, cfg.eps, xi, m_q / D, params.zeta / D)


# --- SL: recursive GP of the wind on positions (scaled), and the (mu, sigma) providers --------


class ExactSL(NamedTuple):
    """Data buffer of the exact SL backend: inputs Z (c, 2) (scaled positions), labels y (c,),
    valid rows mask (c,), and the number of rows written."""

    Z: jax.Array
    y: jax.Array
    mask: jax.Array
    count: jax.Array


def _kernel(cfg: Config):
    return kernels.RBF(variance=cfg.sigma_f2, lengthscale=cfg.lengthscale)


def sl_init(cfg: Config, dtype=jnp.float64):
    """The prior: a recursive GP on a ``basis x basis`` lattice of scaled positions (choice
    C4), or an empty buffer for ``sl="exact"``."""
    if cfg.sl == "exact":
        cap = cfg.sl_capacity or cfg.tau_bar * (cfg.k_max + 1)
        z = jnp.zeros((cap,), dtype)
        return ExactSL(jnp.zeros((cap, 2), dtype), z, jnp.zeros((cap,), bool), jnp.asarray(0))
    b = jnp.linspace(0.0, 1.0, cfg.basis, dtype=dtype)
    basis = jnp.stack(jnp.meshgrid(b, b, indexing="ij"), -1).reshape(-1, 2)
    return recursive.init(_kernel(cfg), basis, cfg.sigma_e**2)


def sl_update(cfg: Config, state, Z, y, mask):
    """Ch. 4, Alg. 5 (SL): one batch (Z (b, 2) scaled positions, y (b,) m/s, mask (b,)). Only
    dSLAP learns; the baselines keep their fixed providers."""
    if cfg.method != "dslap":
        return state
    if cfg.sl == "exact":
        rows = buffers.write((state.Z, state.y, state.mask), state.count, (Z, y, mask))
        return ExactSL(*rows, state.count + Z.shape[0])
    return recursive.update(state, Z, y, mask)


class GridWind(NamedTuple):
    """The true wind already evaluated on a level's grid positions, ``nu`` (N1, N2) m/s
    (``grid_wind``); accepted wherever a ``WindField`` is only read on the grid."""

    nu: jax.Array


def grid_wind(params: zermelo.Params, g: _grid.Grid, field):
    """``nu`` (N1, N2) m/s on the positions of level ``g`` (``field``: a ``WindField`` or a
    ``GridWind`` already evaluated there)."""
    if isinstance(field, GridWind):
        return field.nu
    q = _grid.points(g)[:, :, 0, :2] * params.domain
    return _wind.speed(field, q, params.wind_spec)


def disturbance(cfg: Config, params: zermelo.Params, g: _grid.Grid, state, field):
    """Ch. 4, Sec. 4.3.1: ``(mu, sigma, sigma_bar)`` of the wind on the grid positions, (N1, N2)
    each (m/s) (``field``: the true wind, a ``WindField`` or a ``GridWind``, read by Known
    only)."""
    q = _grid.points(g)[:, :, 0, :2]
    if cfg.method == "dslap":
        flat = q.reshape(-1, 2)
        if cfg.sl == "exact":
            post = exact.condition(_kernel(cfg), state.Z, state.y, cfg.sigma_e**2, mask=state.mask)
            mu, var = exact.predict(post, flat)
            sig = jnp.sqrt(jnp.maximum(var, 0.0)).reshape(q.shape[:2])
            return mu.reshape(q.shape[:2]), sig, jnp.max(sig)
        mu, var = recursive.predict(state, flat)
        _, var_b = recursive.predict(state, state.basis)
        sig = jnp.sqrt(var).reshape(q.shape[:2])
        return mu.reshape(q.shape[:2]), sig, jnp.maximum(jnp.max(sig), jnp.sqrt(jnp.max(var_b)))
    zeros = jnp.zeros(q.shape[:2], q.dtype)
    if cfg.method == "known":
        return grid_wind(params, g, field), zeros, jnp.zeros((), q.dtype)
    if cfg.method == "robust":
        s = jnp.asarray(cfg.r_w_hat * params.speed / cfg.gamma, q.dtype)
        return zeros, zeros + s, s
    return zeros, zeros, jnp.zeros((), q.dtype)


def confidence_event(cfg: Config, params: zermelo.Params, g: _grid.Grid, mu, sigma, field):
    """Ch. 4, eq. (4.8): the event on the grid positions: ``|mu - nu| <= gamma sigma`` everywhere
    (``field``: a ``WindField`` or a ``GridWind``)."""
    nu = grid_wind(params, g, field)
    return jnp.all(jnp.abs(mu - nu) <= cfg.gamma * sigma + 1e-12)


# --- Discrete, OCA, ICA, AL --------------------------------------------------------------------


def _arc_table(cfg: Config, params: zermelo.Params, g: _grid.Grid):
    """The known kinematics' displacement ``(d1, d2, dth)`` (m, m, rad) over one step for every
    heading of the grid and every control, (1, 1, N3, U) each: NumPy constants, so that XLA
    never re-evaluates the trigonometry inside the (cell, control) loops that use them."""
    v, eps = params.speed, cfg.eps
    theta = math.pi * (g.origin[2] + g.h * np.arange(g.shape[2]))[None, None, :, None]
    omega = v / params.length * np.tan(np.asarray(cfg.controls, float))
    if cfg.fr_mode == "euler":
        d1, d2 = v * eps * np.cos(theta), v * eps * np.sin(theta)
    else:
        straight = np.abs(omega) < 1e-12
        w = np.where(straight, 1.0, omega)
        th1 = theta + omega * eps
        d1 = np.where(straight, v * eps * np.cos(theta), v / w * (np.sin(th1) - np.sin(theta)))
        d2 = np.where(straight, v * eps * np.sin(theta), v / w * (np.cos(theta) - np.cos(th1)))
    shape = theta.shape[:3] + omega.shape
    return tuple(np.broadcast_to(a, shape) for a in (d1, d2, omega * eps))


def _centre_parts(cfg: Config, params: zermelo.Params, g: _grid.Grid, mu):
    """FR box centre components ``(c1, c2, c3)`` in scaled units (heading not wrapped),
    broadcastable to (N1, N2, N3, U): (N1, N2, N3, U), (1, N2, N3, U), (1, 1, N3, U).

    The displacement of the known kinematics depends only on the heading and the control
    (``_arc_table``); ``mu`` (N1, N2) m/s adds the drift ``eps mu`` along x_1.
    """
    D = params.domain
    dt = mu.dtype
    s1, s2, s3 = _grid.axes(g, dt)
    d1, d2, dth = (jnp.asarray(a, dt) for a in _arc_table(cfg, params, g))
    drift = cfg.eps * mu[:, :, None, None] / D
    c1 = s1[:, None, None, None] + (d1 / D + drift)
    c2 = s2[None, :, None, None] + d2 / D
    c3 = s3[None, None, :, None] + dth / math.pi
    return c1, c2, c3


def fr_centres(cfg: Config, params: zermelo.Params, g: _grid.Grid, mu):
    """FR box centres (N1, N2, N3, U, 3) in scaled units (heading not wrapped)."""
    return jnp.stack(jnp.broadcast_arrays(*_centre_parts(cfg, params, g, mu)), axis=-1)


def _obstacle(params: zermelo.Params):
    lo, hi = (jnp.asarray(c) / params.domain for c in params.obstacle)
    return lo, hi


class Discrete(NamedTuple):
    """Discrete(p) and OCA of one disturbance model (``discrete``, then ``oca``).

    Attributes:
      lo, hi: (N1, N2, N3, U, 3) int32 FR index boxes.
      seed: (N1, N2, N3) bool obstacle-margin seeds of Alg. 6.
      W: ``reach.SafeSet`` of OCA (None before ``oca``).
      centres: (N1, N2, N3, U, 3) FR box centres (scaled).
      index: ``grid.BoxIndex`` of the boxes (the box queries of OCA, ICA and AL); under
        ``exit_rule="position"`` the boxes that leave the domain by position are flagged.
      corners: ``al.Corners`` of the centres (AL's nominal successors).
    """

    lo: jax.Array
    hi: jax.Array
    seed: jax.Array
    W: reach.SafeSet | None
    centres: jax.Array
    index: _grid.BoxIndex
    corners: _al.Corners


@functools.partial(jax.jit, static_argnums=(0, 1, 2))
def discrete(cfg: Config, params: zermelo.Params, lev: Level, mu, sigma_bar, m_q) -> Discrete:
    """Ch. 4, Sec. 4.3.2: Discrete(p), the FR boxes of every cell and control and the obstacle
    seeds (``W`` is None: ``oca`` adds it).

    ``mu`` (N1, N2) m/s, ``sigma_bar`` and the rate bound ``m_q`` (m/s) scalars. The boxes
    are built per axis (``_centre_parts``): only x_1 depends on ``mu`` and ``sigma_bar``.
    """
    g = lev.grid
    R = fr_half_widths(cfg, params, g.h, sigma_bar, m_q)
    parts = _centre_parts(cfg, params, g, mu)
    lo, hi = _grid.box_bounds(g, parts, R)
    exits = _grid.box_exits(g, parts, R) if cfg.exit_rule == "position" else None
    rect_lo, rect_hi = _obstacle(params)
    margin = reach.oca_margin(g.h, cfg.eps, m_q / params.domain)
    seed = reach.obstacle_seed(g, rect_lo, rect_hi, margin)
    full = jnp.broadcast_shapes(*(c.shape for c in parts))
    stack = lambda xs: jnp.stack([jnp.broadcast_to(x, full) for x in xs], axis=-1)  # noqa: E731
    return Discrete(
        stack(lo),
        stack(hi),
        seed,
        None,
        stack(parts),
        _grid.box_index(g, lo, hi, pad=lev.pad, widths=lev.widths, exits=exits),
        _al.interpolation_weights(g, parts),
    )


@functools.partial(jax.jit, static_argnums=(0, 1))
def oca(cfg: Config, lev: Level, boxes: Discrete) -> Discrete:
    """Ch. 4, Alg. 6-7: OCA + UnsafeUpdate on the boxes of ``discrete``: ``boxes`` with ``W``."""
    W = reach.oca_unsafe_update(
        lev.grid,
        None,
        None,
        boxes.seed,
        pad=lev.pad,
        exit_value=cfg.exit_is_unsafe,
        widths=lev.widths,
        index=boxes.index,
    )
    return boxes._replace(W=W)


def discrete_oca(cfg: Config, params: zermelo.Params, lev: Level, mu, sigma_bar, m_q) -> Discrete:
    """Ch. 4, Alg. 6-7: Discrete(p) and OCA: ``oca(cfg, lev, discrete(...))``."""
    return oca(cfg, lev, discrete(cfg, params, lev, mu, sigma_bar, m_q))


@functools.partial(jax.jit, static_argnums=(0, 1, 2))
def ica(
    cfg: Config,
    params: zermelo.Params,
    lev: Level,
    lo,
    hi,
    seed,
    W,
    centres,
    radii,
    mask,
    index=None,
):
    """Ch. 4, Alg. 8 (ICA): seeds ``rho_inf(x_q, c_j) <= radii_j`` of the active higher-priority
    robots (``mask``), one fixed point continued from OCA's ``W`` (``index``: the boxes'
    ``grid.BoxIndex``, computed from ``lo, hi`` when not given)."""
    extra = reach.ica_seed(lev.grid, centres, radii, mask)
    return reach.oca_unsafe_update(
        lev.grid,
        lo,
        hi,
        seed | extra,
        pad=lev.pad,
        exit_value=cfg.exit_is_unsafe,
        start=W.unsafe | extra,
        widths=lev.widths,
        index=index,
    )


@functools.partial(jax.jit, static_argnums=(0, 1, 2))
def active_learning(cfg: Config, params: zermelo.Params, lev: Level, ok, sigma, oca, goal, k):
    """Ch. 4, Alg. 9 (AL): the policy table of the MPC (4.3) with ``r = -sigma``, ``w = e^{-psi k}``
    (``oca``: the output of ``discrete_oca``)."""
    lo, hi = oca[0], oca[1]
    g = lev.grid
    q = _grid.points(g)[:, :, 0, :2]  # the goal distance depends on the position only
    goal, r_g = jnp.asarray(goal) / params.domain, params.goal_radius / params.domain
    if cfg.goal_metric == "inf":
        rho = _al.goal_distance_inf(q, goal, r_g)
    else:
        rho = jnp.maximum(jnp.linalg.norm(q - goal, axis=-1) - r_g, 0.0)
    rho = jnp.broadcast_to(rho[:, :, None], g.shape)
    reward = jnp.broadcast_to(-sigma[:, :, None, None], ok.shape)
    w = jnp.exp(-cfg.psi * jnp.asarray(k, rho.dtype))
    if cfg.successor == "optimistic":
        _, policy = _al.al_dynamic_program(
            g, rho, reward, ok, lo, hi, w, phi=cfg.phi, widths=lev.widths, pad=lev.pad
        )
    else:
        _, policy = _al.al_nominal_program(g, rho, reward, ok, oca.corners, w, phi=cfg.phi)
    return policy


def plan(
    cfg: Config, params: zermelo.Params, lev: Level, state, field, goal, k, centres, b1, mask, m_q
):
    """The computation module of Alg. 5 for one robot after SL: Discrete, OCA, ICA, AL.

    Args:
      state: the robot's recursive-GP state; field: the true wind (Known, the event log).
      goal: (2,) goal centre (m); k: iteration index.
      centres: (n, 2) broadcast positions x_q^j(k xi) (scaled); b1: (n,) their radii beta_1^j;
      mask: (n,) bool, the active robots of higher priority.
      m_q: the position rate bound (m/s), at most ``cfg.m_q``.

    Returns:
      ``Plan``.
    """
    mu, sigma, sbar = disturbance(cfg, params, lev.grid, state, field)
    oca = discrete_oca(cfg, params, lev, mu, sbar, m_q)
    return plan_after_oca(
        cfg, params, lev, (mu, sigma, sbar), oca, field, goal, k, centres, b1, mask
    )


def beta_2(cfg: Config, params: zermelo.Params, sigma_bar):
    """Ch. 4, Alg. 8: ``beta_2 = eps gamma sigma_bar`` in scaled units."""
    return cfg.eps * cfg.gamma * sigma_bar / params.domain


def assemble_plan(cfg, params, lev, dist, W, S, policy, field) -> Plan:
    """The ``Plan`` of one robot from the provider's ``dist = (mu, sigma, sigma_bar)``, OCA's and
    ICA's fixed points ``W``, ``S`` and AL's policy table."""
    mu, sigma, sbar = dist
    event = confidence_event(cfg, params, lev.grid, mu, sigma, field)
    layers = jnp.stack([W.layers, S.layers])
    return Plan(~S.unsafe, S.ok, policy, sbar, beta_2(cfg, params, sbar), event, layers)


def plan_after_oca(cfg, params, lev, dist, oca, field, goal, k, centres, b1, mask):
    """ICA and AL of ``plan`` given the provider's ``dist = (mu, sigma, sigma_bar)`` and
    ``oca = discrete_oca(...)`` (shared by all robots when the provider is)."""
    lo, hi, seed, W = oca[:4]
    radii = b1 + beta_2(cfg, params, dist[2])
    S = ica(cfg, params, lev, lo, hi, seed, W, centres, radii, mask, oca.index)
    policy = active_learning(cfg, params, lev, S.ok, dist[1], oca, goal, k)
    return assemble_plan(cfg, params, lev, dist, W, S, policy, field)
