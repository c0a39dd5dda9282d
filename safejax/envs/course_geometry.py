"""Geometry kernels of the Ch. 5 obstacle course: ray casting and disk overlap (spec ch5 §7.2).

Everything is 2-D and exact: PyBullet was used only as a geometry engine (the robot teleported,
the obstacles are upright cylinders taller than the beam height), so a beam is a ray in the
plane, an obstacle a circle and a wall an axis-aligned box. The kernels work on one robot and
one padded course; the beam x obstacle work is one fused ``(n_beams, n_obstacles)`` array with
no gathers, so ``vmap`` over thousands of courses stays a plain elementwise program.

Conventions: positions ``p`` (2,), beam directions ``dirs`` (n_beams, 2) unit vectors, circle
centres ``centers`` (N, 2), radii (N,), ``mask`` (N,) bool (False rows are padding and never
register), boxes ``(xmin, xmax, ymin, ymax)`` rows.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

__all__ = [
    "WALLS",
    "beam_offsets",
    "beam_directions",
    "ray_circles",
    "ray_boxes",
    "disk_hits_circles",
    "disk_hits_boxes",
]

# the three walls of the arena (left, right, bottom), AABBs (xmin, xmax, ymin, ymax) (spec §4.1)
WALLS = np.array(
    [[-5.1, -4.9, 0.0, 10.0], [4.9, 5.1, 0.0, 10.0], [-5.0, 5.0, -0.1, 0.1]], dtype=np.float64
)

# stands in for +-inf inside the slab arithmetic (finite, so no inf - inf or 0 * inf)
_BIG = 1e30


def beam_offsets(layout: str, n_beams: int = 20) -> np.ndarray:
    """Beam angles relative to the heading x3 (n_beams,), ordered as the observation's h_1..h_n.

    "symmetric": ``linspace(+pi/3, -pi/3, n)``, left to right, a 120 degree field of view (the
    code's layout, spec §4.3 / A3). "literal": the thesis formula ``-pi/3 + (phi - 1) pi/60``,
    phi = 1..n, which spans only [-pi/3, -pi/60] (all to the right of the heading).
    """
    if layout == "symmetric":
        return np.linspace(math.pi / 3, -math.pi / 3, n_beams)
    if layout == "literal":
        return -math.pi / 3 + np.arange(n_beams) * math.pi / 60
    raise ValueError(f"beam_layout: expected 'symmetric' or 'literal', got {layout!r}")


def beam_directions(heading, offsets):
    """Unit directions (n_beams, 2) of the beams at ``heading + offsets``.

    The absolute angles are a rotation of the fixed offsets by the heading, so one sin/cos
    pair per step serves all beams: ``(cos(x3 + o), sin(x3 + o)) = R(x3) (cos o, sin o)``.
    """
    offsets = jnp.asarray(offsets)
    c, s = jnp.cos(heading), jnp.sin(heading)
    co, so = jnp.cos(offsets).astype(c.dtype), jnp.sin(offsets).astype(c.dtype)
    return jnp.stack([c * co - s * so, s * co + c * so], axis=-1)


def ray_circles(p, dirs, centers, radii, mask):
    """First-hit distance of each ray ``p + t d`` (t >= 0) with the active circles.

    Per beam b and circle m (spec §7.2): ``m = p - c``, ``B = d . m``, ``C = |m|^2 - R^2``,
    ``disc = B^2 - C``, ``t = -B - sqrt(disc)``; a hit needs ``mask & disc >= 0 & t >= 0``
    (a ray starting inside a circle reports no hit with it; the robot is colliding then).

    Args:
      p: (2,) ray origin; dirs: (n_beams, 2) unit directions.
      centers: (N, 2); radii: (N,); mask: (N,) bool.

    Returns:
      (n_beams,) distances, ``inf`` where no active circle is hit.
    """
    mx = p[0] - centers[:, 0]  # (N,)
    my = p[1] - centers[:, 1]
    b = dirs[:, 0:1] * mx + dirs[:, 1:2] * my  # (n_beams, N)
    c = mx * mx + my * my - radii * radii  # (N,)
    disc = b * b - c
    t = -b - jnp.sqrt(jnp.maximum(disc, 0.0))
    valid = mask & (disc >= 0) & (t >= 0)
    return jnp.min(jnp.where(valid, t, jnp.inf), axis=-1)


def _slab(p, d, lo, hi):
    """Entry and exit parameters of the ray p + t d with the slab lo <= x <= hi (1-D).

    A direction component of exactly 0 is handled without dividing: the ray is inside the slab
    for all t (entry -BIG, exit +BIG) when lo <= p <= hi, and never otherwise.
    """
    zero = d == 0
    inv = 1.0 / jnp.where(zero, 1.0, d)
    t1, t2 = (lo - p) * inv, (hi - p) * inv
    inside = (lo <= p) & (p <= hi)
    t_in = jnp.where(zero, jnp.where(inside, -_BIG, _BIG), jnp.minimum(t1, t2))
    t_out = jnp.where(zero, jnp.where(inside, _BIG, -_BIG), jnp.maximum(t1, t2))
    return t_in, t_out


def ray_boxes(p, dirs, boxes=WALLS):
    """First-hit distance of each ray with the boxes, by the slab method (spec §7.2).

    ``tmin`` = the later of the two slab entries, ``tmax`` = the earlier exit; a hit when
    ``tmax >= max(tmin, 0)``, at ``max(tmin, 0)`` (0 for an origin inside a box).

    Args:
      p: (2,); dirs: (n_beams, 2); boxes: (K, 4) rows (xmin, xmax, ymin, ymax).

    Returns:
      (n_beams,) distances, ``inf`` where no box is hit.
    """
    boxes = jnp.asarray(boxes, dirs.dtype)
    dx, dy = dirs[:, 0:1], dirs[:, 1:2]  # (n_beams, 1) against (K,)
    xin, xout = _slab(p[0], dx, boxes[:, 0], boxes[:, 1])
    yin, yout = _slab(p[1], dy, boxes[:, 2], boxes[:, 3])
    tmin, tmax = jnp.maximum(xin, yin), jnp.minimum(xout, yout)
    start = jnp.maximum(tmin, 0.0)
    return jnp.min(jnp.where(tmax >= start, start, jnp.inf), axis=-1)


def disk_hits_circles(p, r, centers, radii, mask):
    """True when the disk (p, r) overlaps an active circle: ``||p - c|| < r + R`` (squared)."""
    d2 = (p[0] - centers[:, 0]) ** 2 + (p[1] - centers[:, 1]) ** 2
    return jnp.any(mask & (d2 < (r + radii) ** 2))


def disk_hits_boxes(p, r, boxes=WALLS):
    """True when the disk (p, r) overlaps a box: ``||p - clamp(p, box)|| < r`` (squared)."""
    boxes = jnp.asarray(boxes, jnp.result_type(p))
    qx = jnp.clip(p[0], boxes[:, 0], boxes[:, 1])
    qy = jnp.clip(p[1], boxes[:, 2], boxes[:, 3])
    return jnp.any((p[0] - qx) ** 2 + (p[1] - qy) ** 2 < r * r)
