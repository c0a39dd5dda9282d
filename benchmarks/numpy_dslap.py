"""A straightforward NumPy / Python implementation of one robot-iteration of dSLAP (Alg. 5-9).

This is the reference ``safejax.dslap.plan`` is tested against (same safe set, control sets
and policy table out) and timed against in ``bench_dslap``. It covers the default
``dslap.config.Config()`` only (method "dslap", fr_mode "flow", successor "nominal", goal_metric
"euclidean", exit_is_unsafe) and is written for clarity, not speed:

* SL (Sec. 4.3.1): the recursive GP of Huber (2014, eqs. 7-11) in NumPy / SciPy, then the wind's
  mean and std on the grid positions and ``sigma_bar`` (max over the grid and the basis).
* Discrete (Sec. 4.3.2): the FR box ``centre +- R`` of every (cell, control): the exact arc of
  the boat plus ``eps mu`` along x_1, the "flow" radius of ``dslap``, outward rounding.
* OCA + UnsafeUpdate (Alg. 6-7) literally: obstacle-margin seeds, the backward sets
  ``BR[(y, u)]`` as a dict of Python sets, the control sets ``U(x)`` as Python sets and the
  worklist of Alg. 7 (remove u from U(x) for every x in BR(y, u) of an unsafe y; x becomes
  unsafe when U(x) empties). A box that leaves the domain makes its control unsafe from the
  start (spec §6 A7).
* ICA (Alg. 8): the seeds of the higher-priority robots' broadcasts, UnsafeUpdate continued on
  the same U sets; ``ica_radius`` is the broadcast radius beta_1 of Alg. 8, written out here.
* AL (Alg. 9): the nominal-successor dynamic program of the MPC (4.3) (trilinear interpolation
  of V at the box centres), policy = first argmin, -1 off the safe set.

Cells are flat indices ``(i N2 + j) N3 + k`` of the ``(N1, N2, N3)`` grid in scaled coordinates
``(x_q1 / D, x_q2 / D, x_r / pi)``.
"""

from __future__ import annotations

import itertools
import math
import time
from typing import NamedTuple

import numpy as np
from scipy.linalg import cho_solve, solve_triangular

__all__ = ["GPState", "Plan", "sl_init", "sl_update", "sl_predict", "ica_radius", "plan_one"]

TOL = 1e-9  # outward rounding of the box bounds (grid.box_bounds)


class GPState(NamedTuple):
    """Recursive-GP belief on the basis values (Huber 2014): basis (s, 2) scaled positions,
    chol_bb (s, s) lower factor of ``K(B, B) + jitter``, mu (s,), C (s, s), the noise variance,
    the RBF variance and length scale."""

    basis: np.ndarray
    chol_bb: np.ndarray
    mu: np.ndarray
    C: np.ndarray
    noise_var: float
    variance: float
    lengthscale: float


class Plan(NamedTuple):
    """One robot's plan: safe (N1, N2, N3) bool, ok (N1, N2, N3, U) bool, policy (N1, N2, N3)
    int32 (-1 off the safe set), sigma_bar (m/s), the updated GP state and the per-phase wall
    times (s) ``{"SL", "Discrete+OCA", "ICA", "AL"}``."""

    safe: np.ndarray
    ok: np.ndarray
    policy: np.ndarray
    sigma_bar: float
    state: GPState
    times: dict


def _check(cfg):
    want = dict(
        method="dslap",
        fr_mode="flow",
        successor="nominal",
        goal_metric="euclidean",
        exit_is_unsafe=True,
    )
    for name, value in want.items():
        if getattr(cfg, name) != value:
            raise ValueError(f"cfg.{name}: expected {value!r}, got {getattr(cfg, name)!r}")


def _level_p(lev) -> int:
    """Grid level of a ``dslap.config.Level``, a ``grid.Grid`` or an int."""
    if hasattr(lev, "grid"):
        lev = lev.grid
    p = getattr(lev, "p", lev)
    if isinstance(p, bool) or not isinstance(p, (int, np.integer)) or p < 1:
        raise ValueError(
            f"lev: expected a dslap.config.Level, a grid.Grid or an int >= 1, got {lev!r}"
        )
    return int(p)


# --- SL ---------------------------------------------------------------------------------------


def _rbf(A, B, variance, lengthscale):
    """``variance exp(-|a - b|^2 / (2 l^2))`` (n, m), summed over input dimensions."""
    r2 = 0.0
    for d in range(A.shape[1]):
        diff = (A[:, d, None] - B[None, :, d]) / lengthscale
        r2 = r2 + diff * diff
    return variance * np.exp(-0.5 * r2)


def sl_init(cfg, belief) -> GPState:
    """Prior ``N(0, K(B, B))`` on a ``basis x basis`` lattice of scaled positions, with the RBF
    prior and noise variance of ``belief`` (a ``dslap.knowledge.Belief``; RBF only)."""
    if type(belief.kernel).__name__ != "RBF":
        raise ValueError(f"belief.kernel: expected an RBF, got {type(belief.kernel).__name__}")
    variance, lengthscale = float(belief.kernel.variance), float(belief.kernel.lengthscale)
    b = np.linspace(0.0, 1.0, cfg.basis)
    basis = np.stack(np.meshgrid(b, b, indexing="ij"), -1).reshape(-1, 2)
    Kbb = _rbf(basis, basis, variance, lengthscale)
    jitter = 1e4 * np.finfo(np.float64).eps * np.mean(np.diag(Kbb))
    chol = np.linalg.cholesky(Kbb + jitter * np.eye(len(basis)))
    return GPState(
        basis, chol, np.zeros(len(basis)), Kbb, float(belief.noise_var), variance, lengthscale
    )


def _inference(state: GPState, X):
    """Eqs. 7-8: ``J = K(X, B) K(B, B)^-1``, ``K(B, X)``, ``mu_p = J mu``, ``J C``."""
    Kbx = _rbf(state.basis, X, state.variance, state.lengthscale)
    J = cho_solve((state.chol_bb, True), Kbx).T
    return J, Kbx, J @ state.mu, J @ state.C


def sl_update(state: GPState, Z, y, mask=None) -> GPState:
    """One batch (Z (b, 2), y (b,); rows with ``mask`` False dropped), eqs. 7-11:
    ``C_p = K(Z, Z) - J K(B, Z) + J C J^T``, ``G = C J^T (C_p + s_e^2 I)^-1``,
    ``mu <- mu + G (y - mu_p)``, ``C <- C - G J C``."""
    Z, y = np.asarray(Z, float), np.asarray(y, float)
    if mask is not None:
        keep = np.asarray(mask, bool)
        Z, y = Z[keep], y[keep]
    if len(Z) == 0:
        return state
    J, Kbx, mu_p, JC = _inference(state, Z)
    Cp = _rbf(Z, Z, state.variance, state.lengthscale) - J @ Kbx + JC @ J.T
    Ls = np.linalg.cholesky(Cp + state.noise_var * np.eye(len(Z)))
    W = solve_triangular(Ls, JC, lower=True)  # L^-1 J C, so G J C = W^T W
    mu = state.mu + W.T @ solve_triangular(Ls, y - mu_p, lower=True)
    C = state.C - W.T @ W
    return state._replace(mu=mu, C=0.5 * (C + C.T))


def sl_predict(state: GPState, X):
    """Predictive mean and variance (m,) of the wind at scaled positions X (m, 2)."""
    J, Kbx, mu_p, JC = _inference(state, np.asarray(X, float))
    var = state.variance - np.sum(J * Kbx.T, axis=1) + np.sum(JC * J, axis=1)
    return mu_p, np.maximum(var, 0.0)


# --- Discrete ---------------------------------------------------------------------------------


def _points(p):
    """Scaled states (N1, N2, N3, 3) of the level-p grid."""
    h = 2.0**-p
    n = 2**p
    axes = [o + h * np.arange(m) for o, m in zip((0.0, 0.0, -1.0), (n + 1, n + 1, 2 * n))]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)


def _radius(cfg, params, h, sigma_bar, m_q):
    """FR half widths (3,) of ``fr_mode="flow"`` (dslap's module docstring)."""
    D, v = params.domain, params.speed
    r0 = cfg.offset * h
    turn = v * cfg.eps * r0 * math.pi / D
    drift = cfg.lam_wind * math.sqrt(2) * (m_q * cfg.eps**2 / 2 + cfg.eps * r0 * D) / D
    base = r0 + h / 2
    return np.array([base + turn + drift + cfg.eps * cfg.gamma * sigma_bar / D, base + turn, base])


def _centres(cfg, params, s, mu):
    """Box centres (N1, N2, N3, U, 3): the exact arc over eps plus ``eps mu`` along x_1."""
    D, v, eps = params.domain, params.speed, cfg.eps
    out = np.empty(s.shape[:3] + (len(cfg.controls), 3))
    theta = math.pi * s[..., 2]
    for a, u in enumerate(cfg.controls):
        omega = v / params.length * math.tan(u)
        if abs(omega) < 1e-12:
            d1, d2 = v * eps * np.cos(theta), v * eps * np.sin(theta)
        else:
            th1 = theta + omega * eps
            d1 = v / omega * (np.sin(th1) - np.sin(theta))
            d2 = v / omega * (np.cos(theta) - np.cos(th1))
        out[..., a, 0] = s[..., 0] + (d1 / D + eps * mu[:, :, None] / D)
        out[..., a, 1] = s[..., 1] + d2 / D
        out[..., a, 2] = s[..., 2] + omega * eps / math.pi
    return out


def _boxes(h, centres, R, by_position=False):
    """Outward-rounded index boxes ``lo, hi`` (..., 3) of ``[c - R, c + R]``; with
    ``by_position`` (``exit_rule="position"``) a box that leaves the position domain [0, 1]^2
    gets a bound outside the grid (an exit)."""
    o = np.array([0.0, 0.0, -1.0])
    lo = np.ceil((centres - R - o) / h - TOL).astype(np.int64)
    hi = np.floor((centres + R - o) / h + TOL).astype(np.int64)
    n = round(1 / h)  # index of the border point x = 1
    for d in (0, 1) if by_position else ():
        lo[..., d] = np.where((centres[..., d] - R[d]) / h < -TOL, -1, lo[..., d])
        hi[..., d] = np.where((centres[..., d] + R[d]) / h > n + TOL, n + 1, hi[..., d])
    return lo, hi


# --- OCA, UnsafeUpdate, ICA -------------------------------------------------------------------


def ica_radius(cfg, params, h, m_q) -> float:
    """Alg. 8's broadcast radius ``beta_1 = 2 xi m + 2 zeta + m eps + 2 h`` in scaled units.

    A robot broadcasts its position at ``k xi``; ``pi_k`` runs on ``[(k + 1) xi, (k + 2) xi)``,
    so the box must hold the robot over two iterations (``2 xi m``), its size (``2 zeta``),
    one inner step (``m eps``) and the grid margin (``2 h``). With ``cfg.policy_delay == 0`` the
    plan runs in the iteration it is made, so one iteration of travel (``xi m``) is enough.
    ``m_q`` and ``zeta`` are in m/s and m, divided by the domain side; ``h`` is scaled already.
    """
    if cfg.policy_delay not in (0, 1):
        raise ValueError(f"cfg.policy_delay: expected 0 or 1, got {cfg.policy_delay!r}")
    D = params.domain
    travel = (2.0 if cfg.policy_delay == 1 else 1.0) * cfg.xi * m_q
    return (travel + 2.0 * params.zeta + m_q * cfg.eps) / D + 2.0 * h


def _oca(shape, n_u, lo, hi, seed):
    """Alg. 6: the seeds, ``U(x)`` (None on seeds) and the backward sets ``BR[(y, u)]``."""
    N1, N2, N3 = shape
    unsafe = set(np.flatnonzero(seed.reshape(-1)).tolist())
    U = [None] * (N1 * N2 * N3)
    BR: dict = {}
    lo_l, hi_l = lo.tolist(), hi.tolist()
    for i, j, k in itertools.product(range(N1), range(N2), range(N3)):
        x = (i * N2 + j) * N3 + k
        if x in unsafe:
            continue
        Ux = set()
        for u in range(n_u):
            (a1, a2, a3), (b1, b2, b3) = lo_l[i][j][k][u], hi_l[i][j][k][u]
            if a1 < 0 or a2 < 0 or b1 >= N1 or b2 >= N2:
                continue  # the box leaves the domain: u is unsafe from the start
            Ux.add(u)
            heads = {c % N3 for c in range(a3, b3 + 1)}
            for yi in range(a1, b1 + 1):
                for yj in range(a2, b2 + 1):
                    row = (yi * N2 + yj) * N3
                    for yk in heads:
                        BR.setdefault((row + yk, u), set()).add(x)
        U[x] = Ux
        if not Ux:
            unsafe.add(x)
    return unsafe, U, BR


def _unsafe_update(unsafe, todo, U, BR, n_u):
    """Alg. 7 as a worklist: for every unsafe y, u and x in BR(y, u) remove u from U(x); add x
    to the unsafe set (and the worklist) when U(x) empties. Mutates ``unsafe`` and ``U``."""
    todo = list(todo)
    while todo:
        y = todo.pop()
        for u in range(n_u):
            for x in BR.get((y, u), ()):
                Ux = U[x]
                Ux.discard(u)
                if not Ux and x not in unsafe:
                    unsafe.add(x)
                    todo.append(x)


def _outputs(shape, n_u, unsafe, U):
    n = shape[0] * shape[1] * shape[2]
    safe = np.ones(n, bool)
    safe[list(unsafe)] = False
    ok = np.zeros((n, n_u), bool)
    for x in np.flatnonzero(safe).tolist():
        ok[x, list(U[x])] = True
    return safe.reshape(shape), ok.reshape(shape + (n_u,))


# --- AL ---------------------------------------------------------------------------------------


def _interpolate(V, h, c):
    """Trilinear interpolation of V (N1, N2, N3) at scaled points c (..., 3) (positions
    clipped, heading periodic; corners of zero weight skipped)."""
    N = V.shape
    t = (c - np.array([0.0, 0.0, -1.0])) / h
    i0 = np.floor(t)
    t = t - i0
    i0 = i0.astype(np.int64)
    out = np.zeros(c.shape[:-1])
    for corner in itertools.product((0, 1), repeat=3):
        wgt = np.ones(c.shape[:-1])
        for d in range(3):
            wgt = wgt * (t[..., d] if corner[d] else 1 - t[..., d])
        i = np.clip(i0[..., 0] + corner[0], 0, N[0] - 1)
        j = np.clip(i0[..., 1] + corner[1], 0, N[1] - 1)
        k = np.mod(i0[..., 2] + corner[2], N[2])
        pos = wgt > 0
        out[pos] = out[pos] + wgt[pos] * V[i[pos], j[pos], k[pos]]
    return out


def _active_learning(cfg, params, s, h, ok, sigma, centres, goal, k):
    """Alg. 9 / (4.3) with nominal successors: ``V_phi = (1 - w) rho + w min_u r``,
    ``V_j = min_u [w r + V_{j+1}(centre(x, u))]``; the policy is the argmin of the j = 0
    bracket (first control on ties), -1 where ``U(x)`` is empty."""
    g, r_g = np.asarray(goal, float) / params.domain, params.goal_radius / params.domain
    rho = np.maximum(np.linalg.norm(s[..., :2] - g, axis=-1) - r_g, 0.0)
    w = math.exp(-cfg.psi * k)
    r = np.where(ok, w * np.broadcast_to(-sigma[:, :, None, None], ok.shape), np.inf)
    V = (1 - w) * rho + np.min(r, axis=-1)
    q = r
    for _ in range(cfg.phi):
        succ = np.full(ok.shape, np.inf)
        succ[ok] = _interpolate(V, h, centres[ok])
        q = np.where(ok, r + succ, np.inf)
        V = np.min(q, axis=-1)
    return np.where(np.any(ok, axis=-1), np.argmin(q, axis=-1), -1).astype(np.int32)


# --- one robot-iteration ----------------------------------------------------------------------


def plan_one(cfg, params, lev, state: GPState, data, goal, k, centres, b1, mask, m_q) -> Plan:
    """SL, Discrete, OCA, ICA and AL of one robot in one iteration (Alg. 5).

    Args:
      cfg: ``dslap.config.Config`` (the defaults' method / modes); params: ``zermelo.Params``.
      lev: the grid level (``dslap.config.Level``, ``grid.Grid`` or p).
      state: the robot's ``GPState`` before SL; data: ``(Z (b, 2) scaled, y (b,) m/s[, mask])``
        or None (no SL batch).
      goal: (2,) goal centre (m); k: iteration index (``w = e^{-psi k}``).
      centres: (n, 2) broadcast positions of the team (scaled); b1: (n,) their radii beta_1;
      mask: (n,) bool, the active robots of higher priority; m_q: position rate bound (m/s).

    Returns:
      ``Plan``.
    """
    _check(cfg)
    p = _level_p(lev)
    h = 2.0**-p
    D = params.domain
    times = {}

    t0 = time.perf_counter()
    if data is not None:
        state = sl_update(state, *data)
    s = _points(p)
    shape, n_u = s.shape[:3], len(cfg.controls)
    mu, var = sl_predict(state, s[:, :, 0, :2].reshape(-1, 2))
    _, var_b = sl_predict(state, state.basis)
    sigma = np.sqrt(var).reshape(shape[:2])
    mu = mu.reshape(shape[:2])
    sigma_bar = max(float(np.max(sigma)), math.sqrt(float(np.max(var_b))))
    times["SL"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    R = _radius(cfg, params, h, sigma_bar, m_q)
    box_c = _centres(cfg, params, s, mu)
    lo, hi = _boxes(h, box_c, R, cfg.exit_rule == "position")
    rect_lo, rect_hi = (np.asarray(c, float) / D for c in params.obstacle)
    gap = np.maximum(np.abs(s[..., :2] - (rect_lo + rect_hi) / 2) - (rect_hi - rect_lo) / 2, 0)
    seed = np.max(gap, axis=-1) <= (m_q / D) * cfg.eps + h  # m eps + h (Alg. 6)
    unsafe, U, BR = _oca(shape, n_u, lo, hi, seed)
    _unsafe_update(unsafe, list(unsafe), U, BR, n_u)
    times["Discrete+OCA"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    radii = np.asarray(b1, float) + cfg.eps * cfg.gamma * sigma_bar / D
    centres, mask = np.asarray(centres, float).reshape(-1, 2), np.asarray(mask, bool)
    d = np.max(np.abs(s[..., None, :2] - centres), axis=-1)  # (N1, N2, N3, n)
    extra = np.any((d <= radii) & mask, axis=-1)
    new = [x for x in np.flatnonzero(extra.reshape(-1)).tolist() if x not in unsafe]
    unsafe.update(new)
    _unsafe_update(unsafe, new, U, BR, n_u)
    safe, ok = _outputs(shape, n_u, unsafe, U)
    times["ICA"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    policy = _active_learning(cfg, params, s, h, ok, sigma, box_c, goal, k)
    times["AL"] = time.perf_counter() - t0
    return Plan(safe, ok, policy, sigma_bar, state, times)
