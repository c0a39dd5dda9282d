"""dSLAP's computation module for one robot and one iteration (Algorithm 5, dissertation Sec. 4.3).

One iteration of one robot is ``SL -> Discrete -> OCA -> ICA -> AL`` (Algorithms 5-9):

* SL (Sec. 4.3.1): a recursive GP (Huber 2014, ``gp.recursive``) of the wind ``nu`` on fixed
  basis positions, built from the method's prior (``knowledge.Belief``: a kernel object and
  the noise variance); the disturbance provider turns it into ``(mu, sigma)`` on the grid. The
  baselines of Sec. 4.5.2 differ only in the provider: Robust ``mu = 0, gamma sigma = r_w_hat
  v``, Known ``mu = nu`` (the wind it is given, ``Belief.wind``), ``sigma = 0``, Vanilla
  ``mu = sigma = 0``.
* Discrete (Sec. 4.3.2): the FR box of every cell and control, ``centre +- R``
  (``config.fr_half_widths``).
* OCA + UnsafeUpdate (Algorithms 6-7) and ICA (Algorithm 8): one least fixed point each
  (``reach.oca_unsafe_update``); ICA continues from OCA's result with the seeds of the
  higher-priority robots' broadcasts ``x_q^j(k xi) + (beta_1^j + beta_2^i) B``.
* AL (Algorithm 9): the exact dynamic program of the MPC (4.3) (``al.al_dynamic_program``).

The true wind enters only the confidence event (4.8) of a ``Plan`` (a log of the simulation).
Constants, levels and the FR half widths are ``config``; units as there.
"""

from __future__ import annotations

import functools
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from safejax import buffers
from safejax.dslap import al as _al
from safejax.dslap import grid as _grid
from safejax.dslap import reach
from safejax.dslap.config import Config, Level, beta_2, fr_half_widths
from safejax.dslap.knowledge import Belief, Truth
from safejax.envs import wind as _wind
from safejax.envs import zermelo
from safejax.gp import exact, recursive

__all__ = [
    "Plan",
    "ExactSL",
    "sl_init",
    "sl_update",
    "GridWind",
    "grid_wind",
    "disturbance",
    "confidence_event",
    "fr_centres",
    "Discrete",
    "discrete",
    "oca",
    "discrete_oca",
    "ica",
    "active_learning",
    "plan",
    "plan_after_oca",
    "assemble_plan",
]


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


# --- SL: a GP of the wind on positions (scaled), and the (mu, sigma) providers -----------------


class ExactSL(NamedTuple):
    """Data buffer of the exact SL backend and its prior.

    Attributes:
      Z: (c, 2) scaled positions.  y: (c,) labels (m/s).  mask: (c,) valid rows.
      count: () rows written.
      kernel: the prior (``Belief.kernel``).  noise_var: () the noise variance ((m/s)^2).
    """

    Z: jax.Array
    y: jax.Array
    mask: jax.Array
    count: jax.Array
    kernel: Any
    noise_var: jax.Array


def sl_init(cfg: Config, belief: Belief, dtype=jnp.float64):
    """The prior of ``belief`` (its ``kernel`` and ``noise_var``): a recursive GP on a
    ``basis x basis`` lattice of scaled positions (choice C4), or an empty buffer for
    ``sl="exact"``."""
    if cfg.sl == "exact":
        cap = cfg.sl_capacity or cfg.tau_bar * (cfg.k_max + 1)
        z = jnp.zeros((cap,), dtype)
        noise_var = jnp.asarray(belief.noise_var, dtype)
        return ExactSL(
            jnp.zeros((cap, 2), dtype),
            z,
            jnp.zeros((cap,), bool),
            jnp.asarray(0),
            belief.kernel,
            noise_var,
        )
    b = jnp.linspace(0.0, 1.0, cfg.basis, dtype=dtype)
    basis = jnp.stack(jnp.meshgrid(b, b, indexing="ij"), -1).reshape(-1, 2)
    return recursive.init(belief.kernel, basis, belief.noise_var)


def sl_update(cfg: Config, state, Z, y, mask):
    """Ch. 4, Alg. 5 (SL): one batch (Z (b, 2) scaled positions, y (b,) m/s, mask (b,)). Only
    dSLAP learns; the baselines keep their fixed providers."""
    if cfg.method != "dslap":
        return state
    if cfg.sl == "exact":
        Z2, y2, mask2 = buffers.write((state.Z, state.y, state.mask), state.count, (Z, y, mask))
        return state._replace(Z=Z2, y=y2, mask=mask2, count=state.count + Z.shape[0])
    return recursive.update(state, Z, y, mask)


class GridWind(NamedTuple):
    """A wind already evaluated on a level's grid positions, ``nu`` (N1, N2) m/s
    (``grid_wind``); accepted wherever a ``WindField`` is only read on the grid."""

    nu: jax.Array


def grid_wind(params: zermelo.Params, g: _grid.Grid, field):
    """``nu`` (N1, N2) m/s on the positions of level ``g`` (``field``: a ``WindField`` or a
    ``GridWind`` already evaluated there)."""
    if isinstance(field, GridWind):
        return field.nu
    q = _grid.points(g)[:, :, 0, :2] * params.domain
    return _wind.speed(field, q, params.wind_spec)


def disturbance(cfg: Config, params: zermelo.Params, g: _grid.Grid, state, known):
    """Ch. 4, Sec. 4.3.1: ``(mu, sigma, sigma_bar)`` of the wind on the grid positions, (N1, N2)
    each (m/s).

    ``state``: the robot's SL state (``sl_init``; read by dSLAP only); ``known``: the wind the
    method is given exactly (``Belief.wind``, a ``WindField`` or a ``GridWind``; read by Known
    only, None for the others).
    """
    q = _grid.points(g)[:, :, 0, :2]
    if cfg.method == "dslap":
        flat = q.reshape(-1, 2)
        if cfg.sl == "exact":
            post = exact.condition(state.kernel, state.Z, state.y, state.noise_var, mask=state.mask)
            mu, var = exact.predict(post, flat)
            sig = jnp.sqrt(jnp.maximum(var, 0.0)).reshape(q.shape[:2])
            return mu.reshape(q.shape[:2]), sig, jnp.max(sig)
        mu, var = recursive.predict(state, flat)
        _, var_b = recursive.predict(state, state.basis)
        sig = jnp.sqrt(var).reshape(q.shape[:2])
        return mu.reshape(q.shape[:2]), sig, jnp.maximum(jnp.max(sig), jnp.sqrt(jnp.max(var_b)))
    zeros = jnp.zeros(q.shape[:2], q.dtype)
    if cfg.method == "known":
        return grid_wind(params, g, known), zeros, jnp.zeros((), q.dtype)
    if cfg.method == "robust":
        s = jnp.asarray(cfg.r_w_hat * params.speed / cfg.gamma, q.dtype)
        return zeros, zeros + s, s
    return zeros, zeros, jnp.zeros((), q.dtype)


def confidence_event(cfg: Config, params: zermelo.Params, g: _grid.Grid, mu, sigma, wind):
    """Ch. 4, eq. (4.8): the event on the grid positions: ``|mu - nu| <= gamma sigma`` everywhere
    (``wind``: the true wind, ``Truth.field`` or its ``GridWind``)."""
    nu = grid_wind(params, g, wind)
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
    cfg: Config,
    params: zermelo.Params,
    lev: Level,
    state,
    truth: Truth,
    belief: Belief,
    goal,
    k,
    centres,
    b1,
    mask,
):
    """The computation module of Alg. 5 for one robot after SL: Discrete, OCA, ICA, AL.

    Args:
      state: the robot's SL state.
      truth: one scenario's ``Truth`` (its wind is read by the event log only).
      belief: the method's ``Belief`` for this scenario (``m_q`` a scalar; Known's ``wind``).
      goal: (2,) goal centre (m); k: iteration index.
      centres: (n, 2) broadcast positions x_q^j(k xi) (scaled); b1: (n,) their radii beta_1^j;
      mask: (n,) bool, the active robots of higher priority.

    Returns:
      ``Plan``.
    """
    mu, sigma, sbar = disturbance(cfg, params, lev.grid, state, belief.wind)
    oca = discrete_oca(cfg, params, lev, mu, sbar, belief.m_q)
    return plan_after_oca(
        cfg, params, lev, (mu, sigma, sbar), oca, truth.field, goal, k, centres, b1, mask
    )


def assemble_plan(cfg, params, lev, dist, W, S, policy, true_wind) -> Plan:
    """The ``Plan`` of one robot from the provider's ``dist = (mu, sigma, sigma_bar)``, OCA's and
    ICA's fixed points ``W``, ``S``, AL's policy table and the true wind (the event (4.8))."""
    mu, sigma, sbar = dist
    event = confidence_event(cfg, params, lev.grid, mu, sigma, true_wind)
    layers = jnp.stack([W.layers, S.layers])
    return Plan(~S.unsafe, S.ok, policy, sbar, beta_2(cfg, params, sbar), event, layers)


def plan_after_oca(cfg, params, lev, dist, oca, true_wind, goal, k, centres, b1, mask):
    """ICA and AL of ``plan`` given the provider's ``dist = (mu, sigma, sigma_bar)`` and
    ``oca = discrete_oca(...)`` (shared by all robots when the provider is); ``true_wind``:
    the truth's wind (``Truth.field`` or its ``GridWind``) for the event (4.8)."""
    lo, hi, seed, W = oca[:4]
    radii = b1 + beta_2(cfg, params, dist[2])
    S = ica(cfg, params, lev, lo, hi, seed, W, centres, radii, mask, oca.index)
    policy = active_learning(cfg, params, lev, S.ok, dist[1], oca, goal, k)
    return assemble_plan(cfg, params, lev, dist, W, S, policy, true_wind)
