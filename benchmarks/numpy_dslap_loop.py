"""A NumPy / Python transcription of Algorithm 5's closed loop for one scenario of boats.

The peer of ``bench_dslap``'s closed-loop row: every iteration plans each active robot with
``numpy_dslap.plan_one`` (SL, Discrete, OCA, ICA, AL, Algorithms 5-9, on Python sets) and runs
the control module in NumPy (``safejax.dslap.loop.execute``, transcribed):

* Execute (policy delay 1: ``pi_0`` covers ``[0, 2 xi)``): every ``eps`` the robot takes the
  nearest safe cell of its scaled state (infinity norm, heading wrapped, first cell on ties)
  and holds that cell's control; no safe cell: straight ahead.
* The boats (``envs.zermelo``): RK4 with ``dt``, the wind of ``envs.wind`` summed in NumPy (the
  same Horner recursion over the frequencies), events after every step in the order goal,
  obstacle, domain exit, robot contact.
* CollectData: the first ``tau_bar`` states at spacing ``delta`` of the iteration, labelled
  with the wind plus N(0, noise_std^2) noise (NumPy's generator, so the noise differs from
  the JAX loop's and runs are not compared number for number; one plan is, in
  ``bench_dslap``).
* The constants of Assumption 4.2.1 and Alg. 8, computed here: the position rate bound m
  (``rate_bound``: ``v + r_w v + 5 (0.02 v)``, the field's mean and standard deviation measured
  on its standardisation lattice) and the broadcast radius beta_1 (``numpy_dslap.ica_radius``).

It covers what ``numpy_dslap`` covers: method "dslap" with the default modes.
"""

from __future__ import annotations

import math
import time

import numpy as np

from benchmarks import numpy_dslap as ref
from safejax.dslap import knowledge
from safejax.envs import wind as _wind
from safejax.envs.zermelo import ACTIVE, ARRIVED, EXIT, OBSTACLE, ROBOT

__all__ = ["NumpyWind", "wind_speed", "rate_bound", "step", "run"]


class NumpyWind:
    """One ``WindField`` as NumPy arrays (its coefficients and the spec's frequency grid)."""

    def __init__(self, field, spec=_wind.WindSpec()):
        omega, theta, _ = (np.asarray(a, float) for a in _wind.spectral_grid(spec))
        self.omega0 = float(omega[0])
        self.step = float(omega[1] - omega[0]) if len(omega) > 1 else 0.0
        self.cos_t, self.sin_t = np.cos(theta), np.sin(theta)
        self.coef = np.asarray(field.coef, float)
        self.offset, self.scale = float(field.offset), float(field.scale)
        self.raw_mean, self.raw_std = float(field.raw_mean), float(field.raw_std)


def wind_speed(w: NumpyWind, x):
    """``nu`` (m/s) at positions x (..., 2) (m)."""
    x = np.asarray(x, float)
    proj = x[..., 0, None] * w.cos_t + x[..., 1, None] * w.sin_t
    zr, zi = np.cos(w.step * proj), np.sin(w.step * proj)
    pr = np.broadcast_to(w.coef[0, -1], proj.shape)
    pi = np.broadcast_to(w.coef[1, -1], proj.shape)
    for i in range(w.coef.shape[1] - 2, -1, -1):
        pr, pi = pr * zr - pi * zi + w.coef[0, i], pr * zi + pi * zr + w.coef[1, i]
    a = w.omega0 * proj
    raw = np.sum(pr * np.cos(a) - pi * np.sin(a), axis=-1)
    return w.offset + w.scale * (raw - w.raw_mean) / w.raw_std


def rate_bound(params, field, spec=None) -> float:
    """Assumption 4.2.1's a-priori bound m on ``|dx_q / dt|_inf`` (m/s) for dSLAP and Known.

    ``|(v cos x_r + nu, v sin x_r)|_inf <= v + |nu|``, and a field has mean ``r_w v`` and
    standard deviation ``0.02 v`` on its standardisation lattice (Sec. 4.5.1), so
    ``m = v + r_w v + 5 (0.02 v)`` (spec §6 A5 with the field's own r_w, choices C6). Both
    moments are measured here, on the ``spec.lattice x spec.lattice`` lattice of the domain,
    with the NumPy wind (population standard deviation, as the field's standardisation).
    """
    spec = params.wind_spec if spec is None else spec
    g = np.linspace(0.0, spec.domain, spec.lattice)
    nu = wind_speed(NumpyWind(field, spec), np.stack(np.meshgrid(g, g, indexing="ij"), -1))
    return float(params.speed + np.mean(nu) + 5.0 * np.std(nu))


def _dynamics(params, x, u, w):
    v = params.speed
    nu = wind_speed(w, x[:, :2])
    return np.stack(
        [v * np.cos(x[:, 2]) + nu, v * np.sin(x[:, 2]), v / params.length * np.tan(u)], 1
    )


def step(params, x, status, t, stop_time, goals, u, w):
    """One RK4 step of the team; returns ``(x, status, stop_time)``."""
    dt = params.dt
    active = status == ACTIVE
    k1 = _dynamics(params, x, u, w)
    k2 = _dynamics(params, x + 0.5 * dt * k1, u, w)
    k3 = _dynamics(params, x + 0.5 * dt * k2, u, w)
    k4 = _dynamics(params, x + dt * k3, u, w)
    moved = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    moved[:, 2] = (moved[:, 2] + math.pi) % (2 * math.pi) - math.pi
    x = np.where(active[:, None], moved, x)
    q = x[:, :2]
    (lo1, lo2), (hi1, hi2) = params.obstacle
    arrived = active & (np.linalg.norm(q - goals, axis=1) <= params.goal_radius)
    inside = (q[:, 0] >= lo1) & (q[:, 0] <= hi1) & (q[:, 1] >= lo2) & (q[:, 1] <= hi2)
    obstacle = active & ~arrived & inside
    exit_ = active & ~arrived & ~obstacle & np.any((q < 0) | (q > params.domain), axis=1)
    still = active & ~arrived
    d = np.linalg.norm(q[:, None] - q[None], axis=-1)
    close = (d < 2 * params.zeta) & still[:, None] & still[None, :] & ~np.eye(len(q), dtype=bool)
    robot = still & ~obstacle & ~exit_ & np.any(close, axis=1)
    new = status.copy()
    for flag, code in ((exit_, EXIT), (robot, ROBOT), (obstacle, OBSTACLE), (arrived, ARRIVED)):
        new[flag] = code
    stop_time = np.where(new != status, t + dt, stop_time)
    return x, new, stop_time


def _control(cfg, pts, period, plan, s):
    """Execute's control at the nearest safe cell of the scaled state ``s`` (3,)."""
    d = np.abs(pts - s)
    d[..., 2] = np.minimum(d[..., 2], period - d[..., 2])
    dist = np.where(plan.safe, np.max(d, axis=-1), np.inf)
    flat = int(np.argmin(dist))
    if not np.isfinite(dist.reshape(-1)[flat]):
        return 0.0
    a = int(plan.policy.reshape(-1)[flat])
    return float(cfg.controls[a]) if a >= 0 else 0.0


def run(cfg, params, starts, goals, field, k_iters: int, seed: int = 0, noise=None) -> dict:
    """Algorithm 5 for one scenario (``starts`` (n, 3), ``goals`` (n, 2)) for at most
    ``k_iters`` iterations (it stops earlier when no robot is active).

    ``noise``: optional ``(k, shape) -> array``, the standard normal draws of iteration k's
    labels (default: NumPy's generator seeded with ``seed``).

    Returns:
      ``{"status", "time", "iterations", "seconds", "plan_seconds", "robot_iterations",
      "path", "m_q", "beta_1"}`` (``path`` (K, n_seg, n, 2): the positions at every Execute
      segment start; ``m_q`` (m/s) and ``beta_1`` (n,) (scaled): the rate bound and the
      broadcast radii used).
    """
    if cfg.policy_delay != 1:
        raise ValueError(
            f"cfg.policy_delay: expected 1 (the peer's Execute), got {cfg.policy_delay}"
        )
    rng = np.random.default_rng(seed)
    w = NumpyWind(field, params.wind_spec)
    p, D = cfg.p_max, params.domain
    h = 2.0**-p
    pts = ref._points(p)
    period = 2.0  # the scaled heading x_r / pi lives in [-1, 1)
    n = len(starts)
    x = np.asarray(starts, float).copy()
    goals = np.asarray(goals, float)
    status, stop_time, t = np.zeros(n, int), np.zeros(n), 0.0
    m_q = rate_bound(params, field)
    b1 = np.full(n, ref.ica_radius(cfg, params, h, m_q))
    prior = knowledge.Belief(knowledge.PRIOR, cfg.noise_std**2, m_q)  # the thesis's prior
    gps = [ref.sl_init(cfg, prior) for _ in range(n)]
    data = [None] * n
    n_seg, sub = round(cfg.xi / cfg.eps), round(cfg.eps / params.dt)
    every = round(cfg.delta / params.dt)
    prev, plan_s, robot_its, path, t0 = None, 0.0, 0, [], time.perf_counter()
    k = 0
    for k in range(k_iters):
        active = status == ACTIVE
        centres = x[:, :2] / D
        tp = time.perf_counter()
        plans = []
        for i in range(n):
            if not active[i]:
                plans.append(None)
                continue
            higher = (np.arange(n) < i) & active
            out = ref.plan_one(
                cfg, params, p, gps[i], data[i], goals[i], k, centres, b1, higher, m_q
            )
            gps[i] = out.state
            plans.append(out)
            robot_its += 1
        plan_s += time.perf_counter() - tp
        run_plans = plans if k == 0 else prev
        traj, stats = [x.copy()], [status.copy()]
        seg_starts = []
        for _ in range(n_seg):
            seg_starts.append(x[:, :2].copy())
            s = np.concatenate([x[:, :2] / D, x[:, 2:] / math.pi], axis=1)
            u = np.array(
                [
                    _control(cfg, pts, period, run_plans[i], s[i]) if run_plans[i] else 0.0
                    for i in range(n)
                ]
            )
            for _ in range(sub):
                x, status, stop_time = step(params, x, status, t, stop_time, goals, u, w)
                t += params.dt
                traj.append(x.copy())
                stats.append(status.copy())
        take = np.arange(cfg.tau_bar) * every
        q = np.stack(traj)[take, :, :2]
        z = rng.standard_normal(q.shape[:2]) if noise is None else np.asarray(noise(k, q.shape[:2]))
        y = wind_speed(w, q) + cfg.noise_std * z
        mask = np.stack(stats)[take] == ACTIVE
        data = [(q[:, i] / D, y[:, i], mask[:, i]) for i in range(n)]
        path.append(np.stack(seg_starts))
        prev = plans
        if not np.any(status == ACTIVE):
            break
    return {
        "status": status,
        "time": stop_time,
        "iterations": k + 1,
        "seconds": time.perf_counter() - t0,
        "plan_seconds": plan_s,
        "robot_iterations": robot_its,
        "path": np.stack(path),
        "m_q": m_q,
        "beta_1": b1,
    }
