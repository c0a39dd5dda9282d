"""2-D geometry: obstacles, signed distance, exact segment and ray tests, boundary points.

The one geometry module of the library: the path-safety planner of the second source
(workspaces, GP-PRM) and the Ch. 5 obstacle course (the 20-beam depth sensor, the robot disk's
collision test) both use it. Boxes are always ``(lo, hi)`` corner pairs.

Obstacles are a small pytree (:class:`Obstacles`) of circles ``(centers (nc, 2), radii (nc,))``
and axis-aligned boxes ``(lo (nb, 2), hi (nb, 2))``; either set may be empty. Thin walls are
boxes of small thickness. Obstacles are **closed** sets: a point on the boundary is in
collision, and so is a segment that only touches one.

* ``signed_distance``: circle ``|x - c| - r``; box with centre ``c``, half-widths ``h`` and
  ``q = |x - c| - h``: ``|max(q, 0)| + min(max(q_1, q_2), 0)`` (the exact box SDF); the
  workspace value is the minimum over obstacles (exact outside the union; inside overlapping
  obstacles it is the depth into the deepest one). ``+inf`` when there are no obstacles.
* ``segment_collides``: circle hit iff the distance from the centre to the closed segment is
  ``<= r``; box hit by slab (Liang-Barsky) clipping of ``a + t (b - a)``, ``t in [0, 1]``.
* ``first_contact``: the smallest ``t in [0, 1]`` with ``a + t (b - a)`` in an obstacle (the
  smaller root of ``|a + t d - c|^2 = r^2`` for circles, the slab entry time for boxes).

All jnp functions broadcast over leading axes of the points and work under ``jit`` / ``vmap``;
``host_signed_distance`` / ``host_first_contact`` are float64 NumPy twins (the same code with
``xp = np``) for host-side data generation, and ``surface_points`` (NumPy) also gives points on
the level set ``signed_distance = d`` (``offset = d``).
The workspace is the unit square ``[0, 1]^2`` (``UNIT_SQUARE``) unless a scenario says otherwise;
bounds are ``(2, 2)`` arrays ``[[x_min, y_min], [x_max, y_max]]``.

Ray fans (the Ch. 5 depth sensor, spec ch5 §7.2): ``ray_circles`` / ``ray_boxes`` give the
first-hit distance of rays ``p + t d`` (t >= 0) from one origin ``p`` (2,) along unit directions
``dirs`` (n_beams, 2); circles come with a ``mask`` (N,) bool (False rows are padding and never
register), so a padded course is one fused ``(n_beams, N)`` elementwise program under ``vmap``.
``disk_hits_circles`` / ``disk_hits_boxes`` test the overlap of a disk with them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from safejax import _checks
from safejax._checks import host_array, host_positive

__all__ = [
    "UNIT_SQUARE",
    "Obstacles",
    "make_obstacles",
    "check_bounds",
    "check_obstacles",
    "signed_distance",
    "host_signed_distance",
    "inside",
    "segment_collides",
    "first_contact",
    "host_first_contact",
    "polyline_collides",
    "surface_points",
    "beam_offsets",
    "beam_directions",
    "ray_circles",
    "ray_boxes",
    "disk_hits_circles",
    "disk_hits_boxes",
]

UNIT_SQUARE = np.array([[0.0, 0.0], [1.0, 1.0]])


class Obstacles(NamedTuple):
    """Circles and axis-aligned boxes (a pytree; build it with :func:`make_obstacles`)."""

    centers: jax.Array  # (nc, 2) circle centres
    radii: jax.Array  # (nc,) circle radii > 0
    lo: jax.Array  # (nb, 2) lower-left box corners
    hi: jax.Array  # (nb, 2) upper-right box corners, hi > lo


# ----------------------------------------------------------------------------------------------
# construction and validation


def _host(name, x, ndim, shape_tail=None):
    arr = host_array(name, x, ndim)
    if shape_tail is not None and arr.shape[1:] != shape_tail:
        raise ValueError(f"{name}: expected shape (n, {shape_tail[0]}), got {arr.shape}")
    return arr


def make_obstacles(centers=None, radii=None, lo=None, hi=None) -> Obstacles:
    """Validate and pack circles and boxes.

    Args:
      centers: (nc, 2) circle centres (None: no circles).
      radii: (nc,) circle radii > 0.
      lo: (nb, 2) lower box corners (None: no boxes).
      hi: (nb, 2) upper box corners, ``hi > lo`` componentwise.

    Returns:
      An :class:`Obstacles` with float64 NumPy leaves (converted by jnp on use).
    """
    if (centers is None) != (radii is None):
        raise ValueError("radii: centers and radii must be given together")
    if (lo is None) != (hi is None):
        raise ValueError("hi: lo and hi must be given together")
    centers = np.zeros((0, 2)) if centers is None else _host("centers", centers, 2, (2,))
    radii = np.zeros((0,)) if radii is None else _host("radii", radii, 1)
    if radii.shape[0] != centers.shape[0]:
        raise ValueError(f"radii: expected {centers.shape[0]} entries, got shape {radii.shape}")
    _checks.positive("radii", radii)
    lo = np.zeros((0, 2)) if lo is None else _host("lo", lo, 2, (2,))
    hi = np.zeros((0, 2)) if hi is None else _host("hi", hi, 2, (2,))
    if hi.shape != lo.shape:
        raise ValueError(f"hi: expected shape {lo.shape} to match lo, got {hi.shape}")
    if np.any(hi <= lo):
        raise ValueError("hi: expected hi > lo componentwise for every box")
    return Obstacles(centers, radii, lo, hi)


def check_bounds(bounds) -> np.ndarray:
    """Validate workspace bounds ``[[x_min, y_min], [x_max, y_max]]`` -> (2, 2) float64."""
    b = host_array("bounds", bounds, ndim=2)
    if b.shape != (2, 2) or np.any(b[1] <= b[0]):
        raise ValueError(f"bounds: expected [[x_min, y_min], [x_max, y_max]], max > min, got {b}")
    return b


def check_obstacles(obs) -> None:
    """Raise ``ValueError`` unless ``obs`` is an :class:`Obstacles`."""
    if not isinstance(obs, Obstacles):
        raise ValueError(f"obs: expected an Obstacles (make_obstacles), got {type(obs).__name__}")


def _check_points(name, x):
    x = _checks.as_array(name, x, finite=False)
    if x.ndim < 1 or x.shape[-1] != 2:
        raise ValueError(f"{name}: expected shape (..., 2), got {x.shape}")
    if not jnp.issubdtype(x.dtype, jnp.inexact):
        x = x.astype(jnp.asarray(1.0).dtype)
    return x


# ----------------------------------------------------------------------------------------------
# core (broadcasting jnp)


def _sd(obs, x, xp=jnp):
    """Signed distance core, written once for ``xp = jnp`` (traced) and ``xp = np`` (host)."""
    x = x[..., None, :]  # (..., 1, 2)
    lo, hi = xp.asarray(obs.lo), xp.asarray(obs.hi)
    d_circ = xp.linalg.norm(x - xp.asarray(obs.centers), axis=-1) - xp.asarray(obs.radii)
    q = xp.abs(x - 0.5 * (lo + hi)) - 0.5 * (hi - lo)  # (..., nb, 2)
    d_box = xp.linalg.norm(xp.maximum(q, 0.0), axis=-1) + xp.minimum(xp.max(q, axis=-1), 0.0)
    return xp.minimum(
        xp.min(d_circ, axis=-1, initial=xp.inf), xp.min(d_box, axis=-1, initial=xp.inf)
    )


# stands in for +-inf inside the slab arithmetic (finite, so no inf - inf or 0 * inf)
_BIG = 1e30


def _slab(a, d, lo, hi, xp=jnp):
    """Entry and exit parameters of the line ``a + t d`` with the slabs ``lo <= x <= hi``
    (componentwise). A direction component of exactly 0 is handled without dividing: the line
    is inside the slab for all t (entry -BIG, exit +BIG) when ``lo <= a <= hi``, never otherwise."""
    zero = d == 0
    inv = 1.0 / xp.where(zero, 1.0, d)
    t1, t2 = (lo - a) * inv, (hi - a) * inv
    inside = (lo <= a) & (a <= hi)
    t_in = xp.where(zero, xp.where(inside, -_BIG, _BIG), xp.minimum(t1, t2))
    t_out = xp.where(zero, xp.where(inside, _BIG, -_BIG), xp.maximum(t1, t2))
    return t_in, t_out


def _box_clip(lo, hi, a, d, xp=jnp, t_max=1.0):
    """Slab clipping of ``a + t d``, ``t in [0, t_max]`` against the boxes ``(lo, hi)`` (nb, 2):
    entry time (..., nb) and hit flag (Liang-Barsky; ``t_max = inf`` for rays)."""
    a, d = a[..., None, :], d[..., None, :]  # (..., 1, 2)
    t_in, t_out = _slab(a, d, xp.asarray(lo), xp.asarray(hi), xp)
    t_in = xp.maximum(xp.max(t_in, axis=-1), 0.0)
    t_out = xp.minimum(xp.min(t_out, axis=-1), t_max)
    return t_in, t_in <= t_out


def _segment_hits(obs, a, b):
    d = b - a
    f = a[..., None, :] - obs.centers  # (..., nc, 2)
    dd = jnp.sum(d * d, axis=-1)[..., None]
    t = jnp.clip(-jnp.sum(f * d[..., None, :], axis=-1) / jnp.where(dd > 0, dd, 1.0), 0.0, 1.0)
    dist = jnp.linalg.norm(f + t[..., None] * d[..., None, :], axis=-1)
    circ = jnp.any(dist <= obs.radii, axis=-1)
    _, box_hit = _box_clip(obs.lo, obs.hi, a, d)
    return circ | jnp.any(box_hit, axis=-1)


def _first_contact(obs, a, b, xp=jnp):
    """First-contact core, written once for ``xp = jnp`` (traced) and ``xp = np`` (host)."""
    d = b - a
    f = a[..., None, :] - xp.asarray(obs.centers)  # (..., nc, 2)
    A = xp.sum(d * d, axis=-1)[..., None]
    B = xp.sum(f * d[..., None, :], axis=-1)
    C = xp.sum(f * f, axis=-1) - xp.asarray(obs.radii) ** 2
    disc = B * B - A * C
    root = (-B - xp.sqrt(xp.maximum(disc, 0.0))) / xp.where(A > 0, A, 1.0)
    ok = (A > 0) & (disc >= 0) & (root >= 0.0) & (root <= 1.0)
    t_circ = xp.where(C <= 0, 0.0, xp.where(ok, root, xp.inf))
    t_in, box_hit = _box_clip(obs.lo, obs.hi, a, d, xp)
    t_box = xp.where(box_hit, t_in, xp.inf)
    return xp.minimum(
        xp.min(t_circ, axis=-1, initial=xp.inf), xp.min(t_box, axis=-1, initial=xp.inf)
    )


_sd_jit = jax.jit(_sd)
_hits_jit = jax.jit(_segment_hits)
_contact_jit = jax.jit(_first_contact)


# ----------------------------------------------------------------------------------------------
# public API


def signed_distance(obs: Obstacles, x):
    """Signed distance to the obstacles (negative inside), minimum over obstacles.

    Args:
      obs: :class:`Obstacles`.
      x: (..., 2) points.

    Returns:
      (...,) signed distances; ``+inf`` if there are no obstacles.
    """
    check_obstacles(obs)
    return _sd_jit(obs, _check_points("x", x))


def host_signed_distance(obs: Obstacles, x) -> np.ndarray:
    """:func:`signed_distance` in float64 NumPy on the host: (..., 2) -> (...,)."""
    check_obstacles(obs)
    x = np.asarray(x, dtype=np.float64)
    if x.ndim < 1 or x.shape[-1] != 2:
        raise ValueError(f"x: expected shape (..., 2), got {x.shape}")
    return _sd(obs, x, np)


def inside(obs: Obstacles, x):
    """(...,) bool: ``x`` (..., 2) lies in a (closed) obstacle, i.e. signed distance ``<= 0``."""
    return signed_distance(obs, x) <= 0.0


def segment_collides(obs: Obstacles, a, b):
    """Exact test whether the closed segments ``a -> b`` meet any (closed) obstacle.

    Args:
      obs: :class:`Obstacles`.
      a: (..., 2) segment starts.
      b: (..., 2) segment ends (broadcast against ``a``).

    Returns:
      (...,) bool.
    """
    check_obstacles(obs)
    return _hits_jit(obs, _check_points("a", a), _check_points("b", b))


def first_contact(obs: Obstacles, a, b):
    """Smallest ``t in [0, 1]`` with ``a + t (b - a)`` in an obstacle, ``+inf`` when none.

    Args:
      obs: :class:`Obstacles`.
      a: (..., 2) segment starts (``t = 0`` if ``a`` is already in an obstacle).
      b: (..., 2) segment ends.

    Returns:
      (...,) contact parameters; the contact point ``a + t (b - a)`` lies on the boundary.
    """
    check_obstacles(obs)
    return _contact_jit(obs, _check_points("a", a), _check_points("b", b))


def host_first_contact(obs: Obstacles, a, b) -> np.ndarray:
    """:func:`first_contact` in float64 NumPy on the host: (..., 2), (..., 2) -> (...,)."""
    check_obstacles(obs)
    a, b = host_array("a", a), host_array("b", b)
    if a.shape[-1:] != (2,) or b.shape[-1:] != (2,):
        raise ValueError(f"b: expected a and b of shape (..., 2), got {a.shape} and {b.shape}")
    return _first_contact(obs, a, b, np)


def polyline_collides(obs: Obstacles, path, mask=None):
    """Whether the polyline ``path[0] -> path[1] -> ...`` meets an obstacle.

    Args:
      obs: :class:`Obstacles`.
      path: (P, 2) vertices, P >= 1 (a single vertex is tested as a point).
      mask: optional (P,) bool valid vertices (padding); segment ``i`` is used iff
        ``mask[i] & mask[i + 1]``.

    Returns:
      () bool.
    """
    check_obstacles(obs)
    path = _check_points("path", path)
    if path.ndim != 2 or path.shape[0] == 0:
        raise ValueError(f"path: expected shape (P, 2) with P >= 1, got {path.shape}")
    if mask is None:
        mask = jnp.ones(path.shape[0], bool)
    mask = _checks.as_array("mask", mask, ndim=1)
    if mask.dtype != jnp.bool_ or mask.shape[0] != path.shape[0]:
        raise ValueError(f"mask: expected a ({path.shape[0]},) bool array, got {mask.shape}")
    return _polyline_jit(obs, path, mask)


@jax.jit
def _polyline_jit(obs, path, mask):
    a = jnp.concatenate([path[:1], path[:-1]])
    b = jnp.concatenate([path[:1], path[1:]])
    valid = jnp.concatenate([mask[:1], mask[:-1] & mask[1:]])
    return jnp.any(_segment_hits(obs, a, b) & valid)


def surface_points(
    obs: Obstacles, spacing: float, *, offset: float = 0.0, drop_hidden: bool = True
) -> np.ndarray:
    """Points on the obstacle boundaries at about the given arc spacing (host-side NumPy).

    Circles get ``max(8, ceil(2 pi r / spacing))`` equally spaced points; each box side of
    length ``s`` is split into ``ceil(s / spacing)`` equal pieces (corners included once).
    With ``offset = d > 0`` the points lie on the boundary of the obstacle grown by ``d`` (the
    level set ``signed_distance = d``: circles of radius ``r + d``; box sides shifted out by ``d``
    joined by quarter circles of radius ``d`` at the corners).

    Args:
      obs: :class:`Obstacles`.
      spacing: target arc-length spacing > 0.
      offset: level ``d >= 0`` of the signed distance the points lie on.
      drop_hidden: drop points closer than ``offset`` to another obstacle (not on the level set
        of the union).

    Returns:
      (n, 2) float64 points.
    """
    check_obstacles(obs)
    spacing = host_positive("spacing", spacing)
    d = host_positive("offset", offset, allow_zero=True)
    pts = []
    for c, r in zip(np.asarray(obs.centers, float), np.asarray(obs.radii, float)):
        pts.append(_arc(c, r + d, 0.0, 2.0 * math.pi, spacing, min_points=8))
    for lo, hi in zip(np.asarray(obs.lo, float), np.asarray(obs.hi, float)):
        corners = np.array([lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]])
        normals = np.array([[0.0, -1.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]])
        for k in range(4):
            p, q = corners[k] + d * normals[k], corners[(k + 1) % 4] + d * normals[k]
            n = max(1, math.ceil(np.linalg.norm(q - p) / spacing))
            pts.append(p + np.arange(n)[:, None] / n * (q - p))  # excludes q
            if d > 0:  # corner arc from normal k to normal k + 1, excluding both ends
                a0 = math.atan2(normals[k][1], normals[k][0])
                arc = _arc(corners[(k + 1) % 4], d, a0, a0 + 0.5 * math.pi, spacing)
                pts.append(arc[1:])
    if not pts:
        return np.zeros((0, 2))
    pts = np.concatenate(pts)
    if drop_hidden:
        pts = pts[_sd(obs, pts, np) > d - 1e-9]
    return pts


def _arc(c, r, a0, a1, spacing, min_points=1):
    """Points ``c + r (cos a, sin a)`` for ``a`` in ``[a0, a1)`` at about ``spacing`` apart."""
    n = max(min_points, math.ceil(r * (a1 - a0) / spacing))
    ang = a0 + (a1 - a0) * np.arange(n) / n
    return c + r * np.stack([np.cos(ang), np.sin(ang)], axis=-1)


# ----------------------------------------------------------------------------------------------
# ray fans and disks (the Ch. 5 depth sensor and robot; traced, one origin)


def beam_offsets(layout: str, n_beams: int = 20) -> np.ndarray:
    """Beam angles relative to the heading x3 (n_beams,), ordered as the observation's h_1..h_n.

    "symmetric": ``linspace(+pi/3, -pi/3, n)``, left to right, a 120 degree field of view (the
    code's layout, spec ch5 §4.3 / A3). "literal": the thesis formula ``-pi/3 + (phi - 1) pi/60``,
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

    Per beam b and circle m (spec ch5 §7.2): ``m = p - c``, ``B = d . m``, ``C = |m|^2 - R^2``,
    ``disc = B^2 - C``, ``t = -B - sqrt(disc)``; a hit needs ``mask & disc >= 0 & t >= 0``
    (unlike ``first_contact``, a ray starting inside a circle reports no hit with it: the
    robot is colliding then).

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


def ray_boxes(p, dirs, lo, hi):
    """First-hit distance of each ray ``p + t d`` (t >= 0) with the boxes (slab method): 0 for
    an origin inside a box.

    Args:
      p: (2,); dirs: (n_beams, 2); lo, hi: (K, 2) box corners.

    Returns:
      (n_beams,) distances, ``inf`` where no box is hit.
    """
    lo, hi = jnp.asarray(lo, dirs.dtype), jnp.asarray(hi, dirs.dtype)
    a = jnp.broadcast_to(p, dirs.shape)
    t_in, hit = _box_clip(lo, hi, a, dirs, t_max=jnp.inf)
    return jnp.min(jnp.where(hit, t_in, jnp.inf), axis=-1)


def disk_hits_circles(p, r, centers, radii, mask):
    """True when the disk (p, r) overlaps an active circle: ``||p - c|| < r + R`` (squared)."""
    d2 = (p[0] - centers[:, 0]) ** 2 + (p[1] - centers[:, 1]) ** 2
    return jnp.any(mask & (d2 < (r + radii) ** 2))


def disk_hits_boxes(p, r, lo, hi):
    """True when the disk (p, r) overlaps a box (lo, hi (K, 2)): ``||p - clamp(p, box)|| < r``."""
    lo, hi = jnp.asarray(lo, jnp.result_type(p)), jnp.asarray(hi, jnp.result_type(p))
    q = jnp.clip(p, lo, hi)
    return jnp.any(jnp.sum((p - q) ** 2, axis=-1) < r * r)
