"""dSLAP's constants and what follows from them before a run (dissertation Sec. 4.3, 4.5).

``Config`` holds the static constants of Algorithm 5 (hashable: every jitted piece takes it as
a static argument); the derived quantities are the grid schedule ``p_schedule``, the grid
``level`` with its static padding and box widths, the FR half widths ``fr_half_widths`` and the
broadcast radii ``beta_1`` / ``beta_2``. The GP prior is not a constant here: it is the
method's ``knowledge.Belief`` (a kernel object), read by ``level`` through ``sigma_max``.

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

import math
from typing import NamedTuple

import jax.numpy as jnp

from safejax.dslap import grid as _grid
from safejax.dslap import reach
from safejax.envs import zermelo
from safejax.gp import kernels

__all__ = [
    "METHODS",
    "Config",
    "check_config",
    "p_schedule",
    "fr_half_widths",
    "sigma_max",
    "Level",
    "level",
    "beta_1",
    "beta_2",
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
      m_q: largest bound on the position rates |dx_q / dt| (m/s) (static shapes); each run's
        ``knowledge.Belief.m_q`` is at most this.
      lam_wind: Lipschitz bound of the wind (1/s) (max |grad nu| over 600 fields is 0.017).
      noise_std: standard deviation of the simulated wind measurements (m/s; the thesis's
        sigma_e, spec §6 A17): Execute's labels are ``nu + noise_std * N(0, 1)``. The default
        belief's GP noise variance is ``noise_std**2`` (``knowledge.belief``).
      basis: recursive-GP basis points per position axis.
      r_w_hat: Robust's wind bound as a fraction of v.
      baseline_m: the rate bound m of Vanilla and Robust: "own_model" (default, Algorithm 5:
        the supremum of the method's own model, v and v (1 + r_w_hat)) or "true_wind" (the
        true field's bound, as dSLAP and Known; ``knowledge.rate_bound``).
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
    noise_std: float = 0.01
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
    for name in ("eps", "xi", "gamma", "delta", "m_q", "noise_std"):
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


def sigma_max(cfg: Config, params: zermelo.Params, kernel: kernels.Stationary) -> float:
    """Upper bound of sigma_bar over the run (m/s; static padding and box widths): dSLAP's prior
    standard deviation ``sqrt(kernel.variance)`` (a stationary prior's ``sup_x k(x, x)``, which
    bounds every posterior variance), Robust's ``r_w_hat v / gamma``, 0 for Known and Vanilla.

    ``kernel``: the method's prior (``knowledge.Belief.kernel``, concrete); read by dSLAP only.
    """
    if cfg.method == "dslap":
        if not isinstance(kernel, kernels.Stationary):
            raise ValueError(
                f"kernel: expected a safejax.gp.kernels.Stationary prior (its variance bounds "
                f"sigma_bar), got {type(kernel).__name__}"
            )
        return math.sqrt(kernel.variance)
    if cfg.method == "robust":
        return cfg.r_w_hat * params.speed / cfg.gamma
    return 0.0


class Level(NamedTuple):
    """Static data of one grid level: the grid, the position padding of the box queries and
    the per-axis (min, max) FR box widths."""

    grid: _grid.Grid
    pad: tuple
    widths: tuple


def level(cfg: Config, params: zermelo.Params, p: int, kernel: kernels.Stationary) -> Level:
    """The level-p grid with its static padding (the boxes' reach outside) and box widths.

    ``kernel``: the method's GP prior (``knowledge.Belief.kernel``); its variance bounds dSLAP's
    boxes (``sigma_max``), the baselines do not read it.
    """
    g = _grid.make_grid(p)
    s_max = sigma_max(cfg, params, kernel)
    R = [float(r) for r in fr_half_widths(cfg, params, g.h, s_max, cfg.m_q)]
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


def beta_1(cfg: Config, params: zermelo.Params, h, m_q):
    """Ch. 4, Alg. 8: broadcast radius ``2 xi m + 2 zeta + m eps + 2 h`` in scaled units (with
    ``policy_delay = 0`` a plan covers one iteration, so ``xi m`` replaces ``2 xi m``)."""
    D = params.domain
    xi = cfg.xi * (1 + cfg.policy_delay) / 2
    return reach.ica_radius(h, cfg.eps, xi, m_q / D, params.zeta / D)


def beta_2(cfg: Config, params: zermelo.Params, sigma_bar):
    """Ch. 4, Alg. 8: ``beta_2 = eps gamma sigma_bar`` in scaled units."""
    return cfg.eps * cfg.gamma * sigma_bar / params.domain
