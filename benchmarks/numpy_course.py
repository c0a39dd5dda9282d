"""A plain NumPy/Python transcription of the Ch. 5 obstacle course, one episode at a time.

This is the reference ``safejax.envs.obstacle_course`` (with ``safejax.envs.courses``) is tested
against (same course, same per-step disturbances in; same trajectory, depths, flags and costs
out) and timed against: like the PyBullet original it steps a single robot, casts each beam
against each shape in a Python loop and evaluates the policy with NumPy. It is written for
clarity, not speed (float64).

Geometry (spec ch5 §4.1-4.4, §7.2): the arena walls are the boxes left [-5.1, -4.9] x [0, 10],
right [4.9, 5.1] x [0, 10] and bottom [-5, 5] x [-0.1, 0.1]; the robot is a disk of radius
``r_robot``; a beam reports the distance to the first obstacle or wall surface, at most
``sensor_range``.
"""

from __future__ import annotations

import math

import numpy as np

WALLS = [(-5.1, -4.9, 0.0, 10.0), (4.9, 5.1, 0.0, 10.0), (-5.0, 5.0, -0.1, 0.1)]


def beam_angles(heading, layout):
    """Absolute beam angles (20,): "symmetric" from heading + pi/3 down to heading - pi/3;
    "literal" heading - pi/3 + (phi - 1) pi/60 for phi = 1..20."""
    if layout == "symmetric":
        return [heading + math.pi / 3 - k * (2 * math.pi / 3) / 19 for k in range(20)]
    return [heading - math.pi / 3 + k * math.pi / 60 for k in range(20)]


def ray_circle(p, d, c, R):
    """Distance along the ray p + t d (t >= 0, |d| = 1) to the circle (c, R), or inf."""
    mx, my = p[0] - c[0], p[1] - c[1]
    b = d[0] * mx + d[1] * my
    disc = b * b - (mx * mx + my * my - R * R)
    if disc < 0:
        return math.inf
    t = -b - math.sqrt(disc)
    return t if t >= 0 else math.inf


def ray_box(p, d, box):
    """Distance along the ray to the box (xmin, xmax, ymin, ymax) by the slab method, or inf."""
    t_enter, t_exit = -math.inf, math.inf
    for axis, (lo, hi) in enumerate((box[0:2], box[2:4])):
        if d[axis] == 0:
            if not lo <= p[axis] <= hi:
                return math.inf
            continue
        t1, t2 = (lo - p[axis]) / d[axis], (hi - p[axis]) / d[axis]
        t_enter, t_exit = max(t_enter, min(t1, t2)), min(t_exit, max(t1, t2))
    start = max(t_enter, 0.0)
    return start if t_exit >= start else math.inf


def depths(x, centers, radii, cfg):
    """The 20 depth readings at state x."""
    out = []
    for a in beam_angles(x[2], cfg.beam_layout):
        d = (math.cos(a), math.sin(a))
        t = math.inf
        for c, R in zip(centers, radii):
            t = min(t, ray_circle(x[:2], d, c, R))
        for box in WALLS:
            t = min(t, ray_box(x[:2], d, box))
        out.append(min(max(t, 0.0), cfg.sensor_range))
    return out


_BOXES = np.array(WALLS)


def depths_vectorized(x, centers, radii, cfg):
    """The 20 depth readings with NumPy arrays over beams x shapes (one robot, one step): the
    same ray-circle and slab formulas as :func:`depths`, as a C batch ray test would run them."""
    a = np.asarray(beam_angles(x[2], cfg.beam_layout))
    d = np.stack([np.cos(a), np.sin(a)], -1)  # (20, 2)
    m = x[:2] - np.asarray(centers).reshape(-1, 2)  # (n, 2)
    b = d @ m.T  # (20, n)
    disc = b * b - (np.sum(m * m, -1) - np.asarray(radii) ** 2)
    with np.errstate(invalid="ignore"):
        t = -b - np.sqrt(np.where(disc >= 0, disc, np.nan))
    t_circ = np.where((disc >= 0) & (t >= 0), t, np.inf).min(-1, initial=np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d  # (20, 2); +-inf on an axis-parallel beam
        t1 = (_BOXES[None, :, 0::2] - x[None, None, :2]) * inv[:, None, :]  # (20, 3, 2) lo
        t2 = (_BOXES[None, :, 1::2] - x[None, None, :2]) * inv[:, None, :]  # hi
        inside = (_BOXES[None, :, 0::2] <= x[:2]) & (x[:2] <= _BOXES[None, :, 1::2])
        lo = np.where(d[:, None, :] == 0, np.where(inside, -np.inf, np.inf), np.fmin(t1, t2))
        hi = np.where(d[:, None, :] == 0, np.where(inside, np.inf, -np.inf), np.fmax(t1, t2))
    enter, leave = lo.max(-1), hi.min(-1)
    start = np.maximum(enter, 0.0)
    t_box = np.where(leave >= start, start, np.inf).min(-1)
    return list(np.clip(np.minimum(t_circ, t_box), 0.0, cfg.sensor_range))


def collides(p, centers, radii, cfg):
    """Disk (p, r_robot) overlaps an obstacle or a wall."""
    r = cfg.r_robot
    for c, R in zip(centers, radii):
        if math.hypot(p[0] - c[0], p[1] - c[1]) < r + R:
            return True
    for xmin, xmax, ymin, ymax in WALLS:
        qx, qy = min(max(p[0], xmin), xmax), min(max(p[1], ymin), ymax)
        if math.hypot(p[0] - qx, p[1] - qy) < r:
            return True
    return False


def mlp(layers, obs):
    """Dense layers (W (in, out), b (out,)) with ReLU between them (the flax Dense layout)."""
    h = np.asarray(obs, float)
    for i, (W, b) in enumerate(layers):
        h = h @ np.asarray(W, float) + np.asarray(b, float)
        if i < len(layers) - 1:
            h = np.maximum(h, 0.0)
    return h


def step(x, a, d, cfg):
    """Explicit Euler step with action a (scalar) and x1 disturbance d."""
    if cfg.dynamics == "thesis":
        u = min(max(cfg.u_max * a, -cfg.u_max), cfg.u_max)
        rate = math.tan(u) / cfg.L
    else:
        rate = 5.0 * min(max(a, -1.0), 1.0)
    return np.array(
        [
            x[0] + cfg.dt * (cfg.v * math.cos(x[2]) + d),
            x[1] + cfg.dt * (cfg.v * math.sin(x[2])),
            x[2] + cfg.dt * rate,
        ]
    )


def rollout_numpy(layers, centers, radii, cfg, disturbances, vectorized=False):
    """One episode from ``cfg.x0`` under the MLP policy ``layers``.

    Args:
      layers: list of (W, b) NumPy arrays, 24 -> ... -> 1.
      centers: (n, 2) obstacle centres (no padding); radii: (n,).
      cfg: an ``envs.courses.CourseConfig`` (read as plain numbers).
      disturbances: (horizon,) the x1 disturbance of each step.
      vectorized: cast the beams with :func:`depths_vectorized` instead of the Python loops.

    Returns:
      dict with J, rho, J_hat, cost_code, arrived, collided, n_steps, x_end, traj
      (horizon + 1, 3; repeats the final state after the end) and obs (updates, 24).
    """
    x = np.array(cfg.x0, float)
    traj, obs_log = [x], []
    arrived = collided = False
    updates = 0
    best = 10.0 - x[1]  # the code's rho: best progress towards the line x2 = 10
    for t in range(cfg.horizon):
        h = (depths_vectorized if vectorized else depths)(x, centers, radii, cfg)
        obs = [x[0], x[1], math.sin(x[2]), math.cos(x[2])] + h
        obs_log.append(obs)
        a = float(mlp(layers, obs)[0])
        x = step(x, a, float(disturbances[t]), cfg)
        updates += 1
        traj.append(x)
        best = min(best, 10.0 - x[1])
        if collides(x[:2], centers, radii, cfg):
            collided = True
            break
        if x[1] > cfg.y_goal:
            arrived = True
            break
    traj += [x] * (cfg.horizon + 1 - len(traj))
    n_steps = updates + cfg.arrival_index_offset
    J = 1.0 - math.exp(-cfg.kruzkov_alpha * cfg.dt * n_steps) if arrived else 1.0
    rho = 0.0 if arrived else max(0.0, cfg.y_goal - x[1])
    return dict(
        J=J,
        rho=rho,
        J_hat=0.1 * rho + J,
        cost_code=0.1 * max(0.0, best) + 0.1 * collided,
        arrived=arrived,
        collided=collided,
        n_steps=n_steps,
        x_end=x,
        traj=np.array(traj),
        obs=np.array(obs_log),
    )
