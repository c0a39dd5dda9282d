"""Named 2-D workspaces for GP-PRM (Zimmer et al. 2020, Sec. 7): Fig. 2b-e, thin wall, room.

The paper does not publish its geometries, so these are analogues (all in the unit square):

* ``fig2_scenarios()``: four Sec. 7.2 workspaces "fig2b".."fig2e" of 4-5 circles and boxes, start
  and goal in free space on opposite sides, each with two hand-given collision-free routes that
  are not homotopic (they pass an obstacle on different sides). Data: surface points ``z = 0``
  and free points ``z = 1``, model ``surface.SCENARIOS``.
* ``thin_wall()``: the Sec. 7.1 thin obstacle. A wall 0.008 thick from a base block up to
  ``y = 0.75`` (so a path around its upper end exists); start and goal on either side. Data
  (App. A.4.1, Fig. A.3): surface points every 0.01 (``z = 0``), 1000 uniform free points at
  distance > 0.06 and a free shell at distance 0.03 (``z = 1``), interior points every 0.02 at
  least 0.01 deep (``z = -1``; these fall in the base block, the wall is too thin for them).
  Tuned so that with ``surface.THIN_OBSTACLE`` the posterior mean along a perpendicular
  crossing of the wall is negative on an interval 0.0075-0.0095 wide at 0.3 <= y <= 0.65: an
  equidistant check at spacing 0.012 can step over it, one at 0.006 cannot (the Table 1 coarse
  / fine spacings). Those data alone leave the mean positive on the wall near the base block
  and at the free end (the surface zeros and the free shells balance differently there), so
  observations on the wall's medial axis every 0.005 from the base to the cap
  (:class:`MedialSpec`) get the smallest non-positive values that hold the mean on the axis
  at or below -0.02 (``surface.medial_values``; -0.01 to -0.05 along the middle, down to
  about -0.3 at the ends). The mean is then negative across the wall at every height
  (``wall_axis``), with crossings 0.014-0.019 wide within about 0.05 of the base and of the
  free end.
* ``exploration_world(seed)``: the Sec. 7.3 room of a vacuum-cleaning robot with furniture,
  9 fixed targets (36 pairs) and a contact sensor :func:`traverse`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from safejax import _checks, geometry
from safejax.planning import surface

__all__ = [
    "MedialSpec",
    "DataSpec",
    "Scenario",
    "ExplorationWorld",
    "fig2_scenarios",
    "resolvable",
    "thin_wall",
    "scenario_data",
    "negative_interval_width",
    "wall_axis",
    "exploration_world",
    "traverse",
]


class MedialSpec(NamedTuple):
    """Interior observations along a thin obstacle's medial axis (``surface.medial_values``).

    Attributes:
      start, end: (2,) ends of the axis segment.
      spacing: largest spacing of the observations along it.
      level: the bound on the posterior mean along the axis (< 0).
      ridge: weight of the values' squared norm.
    """

    start: tuple
    end: tuple
    spacing: float
    level: float
    ridge: float = 1e-4

    def points(self) -> np.ndarray:
        """(M, 2) equally spaced observation points from ``start`` to ``end``."""
        a, b = np.asarray(self.start, float), np.asarray(self.end, float)
        m = math.ceil(np.linalg.norm(b - a) / self.spacing - 1e-9) + 1
        return a + np.linspace(0.0, 1.0, m)[:, None] * (b - a)


class DataSpec(NamedTuple):
    """Keyword arguments of ``surface.implicit_surface_data`` (besides obstacles, seed, bounds),
    and optional medial-axis observations (:class:`MedialSpec`, appended last)."""

    n_free: int
    surface_spacing: float
    free_margin: float
    inside_spacing: float | None = None
    shell_offset: float | None = None
    targets: tuple = (0.0, 1.0, -1.0)
    medial: MedialSpec | None = None


class Scenario(NamedTuple):
    """A named workspace with start, goal and its implicit-surface data recipe.

    Attributes:
      name: identifier ("fig2b", ..., "thin_wall").
      obstacles: ``geometry.Obstacles``.
      start: (2,) start in free space.
      goal: (2,) goal in free space.
      bounds: (2, 2) workspace bounds.
      data: :class:`DataSpec` for :func:`scenario_data`.
      model: ``surface.SurfaceModel`` preset (App. A.4.1).
      routes: hand-given collision-free polylines start -> goal, each (P, 2).
      crossing: (2, 2) segment ``[a, b]`` crossing the thin obstacle perpendicularly, or None.
    """

    name: str
    obstacles: geometry.Obstacles
    start: np.ndarray
    goal: np.ndarray
    bounds: np.ndarray
    data: DataSpec
    model: surface.SurfaceModel
    routes: tuple
    crossing: np.ndarray | None = None


_FIG2_DATA = DataSpec(n_free=300, surface_spacing=0.02, free_margin=0.05, targets=(0.0, 1.0, None))


def _scenario(name, circles, boxes, start, goal, routes, data, model, crossing=None):
    circles = np.asarray(circles, float).reshape(-1, 3)
    boxes = np.asarray(boxes, float).reshape(-1, 4)
    obs = geometry.make_obstacles(circles[:, :2], circles[:, 2], boxes[:, :2], boxes[:, 2:])
    routes = tuple(np.asarray(r, float) for r in routes)
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    return Scenario(
        name, obs, start, goal, geometry.UNIT_SQUARE.copy(), data, model, routes, crossing
    )


def fig2_scenarios() -> tuple[Scenario, ...]:
    """The four Sec. 7.2 analogues "fig2b".."fig2e" (circles ``(x, y, r)``, boxes ``(lo, hi)``)."""
    m = surface.SCENARIOS
    b = _scenario(
        "fig2b",
        [(0.5, 0.5, 0.15), (0.25, 0.25, 0.07), (0.75, 0.75, 0.07)],
        [(0.7, 0.15, 0.85, 0.3), (0.2, 0.75, 0.3, 0.95)],
        (0.05, 0.5),
        (0.95, 0.5),
        [
            [(0.05, 0.5), (0.3, 0.7), (0.5, 0.72), (0.75, 0.6), (0.95, 0.5)],
            [(0.05, 0.5), (0.3, 0.4), (0.5, 0.28), (0.65, 0.38), (0.95, 0.5)],
        ],
        _FIG2_DATA,
        m,
    )
    c = _scenario(
        "fig2c",
        [(0.2, 0.75, 0.1), (0.8, 0.25, 0.1)],
        [(0.3, 0.45, 0.7, 0.55), (0.05, 0.3, 0.2, 0.4), (0.75, 0.7, 0.95, 0.8)],
        (0.5, 0.05),
        (0.5, 0.95),
        [
            [(0.5, 0.05), (0.25, 0.45), (0.26, 0.6), (0.4, 0.7), (0.5, 0.95)],
            [(0.5, 0.05), (0.65, 0.3), (0.8, 0.55), (0.65, 0.7), (0.5, 0.95)],
        ],
        _FIG2_DATA,
        m,
    )
    d = _scenario(
        "fig2d",
        [(0.5, 0.5, 0.05), (0.85, 0.2, 0.07)],
        [(0.28, 0.0, 0.38, 0.55), (0.62, 0.45, 0.72, 1.0)],
        (0.1, 0.3),
        (0.9, 0.7),
        [
            [
                (0.1, 0.3),
                (0.22, 0.62),
                (0.415, 0.62),
                (0.415, 0.4),
                (0.6, 0.3),
                (0.78, 0.38),
                (0.9, 0.7),
            ],
            [
                (0.1, 0.3),
                (0.22, 0.62),
                (0.45, 0.64),
                (0.585, 0.58),
                (0.585, 0.4),
                (0.6, 0.3),
                (0.78, 0.38),
                (0.9, 0.7),
            ],
        ],
        _FIG2_DATA,
        m,
    )
    e = _scenario(
        "fig2e",
        [(0.5, 0.5, 0.12), (0.75, 0.6, 0.06), (0.4, 0.15, 0.05)],
        [(0.15, 0.55, 0.3, 0.85), (0.6, 0.15, 0.85, 0.3)],
        (0.08, 0.08),
        (0.92, 0.92),
        [
            [(0.08, 0.08), (0.1, 0.45), (0.34, 0.5), (0.36, 0.75), (0.5, 0.85), (0.92, 0.92)],
            [(0.08, 0.08), (0.5, 0.3), (0.65, 0.4), (0.9, 0.45), (0.92, 0.92)],
        ],
        _FIG2_DATA,
        m,
    )
    return (b, c, d, e)


def resolvable(scenario: Scenario, min_radius: float) -> Scenario:
    """``scenario`` with every disc's radius raised to at least ``min_radius`` (ours: discs the
    kernel can resolve, e.g. ``min_radius`` = the length scale 0.08 of A.4.1; the Fig. 2
    analogues have discs of radius 0.05-0.07). The data recipe follows the new geometry; the
    hand-given routes that now collide are dropped.

    Raises:
      ValueError: ``min_radius`` < 0, or a raised disc covers the start or the goal.
    """
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario: expected a Scenario, got {type(scenario).__name__}")
    min_radius = float(min_radius)
    if not min_radius >= 0:
        raise ValueError(f"min_radius: expected a value >= 0, got {min_radius}")
    obs = scenario.obstacles
    radii = np.maximum(np.asarray(obs.radii, float), min_radius)
    new = geometry.make_obstacles(np.asarray(obs.centers), radii, np.asarray(obs.lo), obs.hi)
    for name, q in (("start", scenario.start), ("goal", scenario.goal)):
        if geometry.host_signed_distance(new, q[None])[0] <= 0:
            raise ValueError(f"min_radius: {min_radius} puts the {name} {q} inside an obstacle")
    routes = tuple(r for r in scenario.routes if not geometry.polyline_collides(new, r))
    return scenario._replace(obstacles=new, routes=routes)


def thin_wall() -> Scenario:
    """The Sec. 7.1 thin-obstacle analogue (see the module docstring for the tuning)."""
    half, top, base_top = 0.004, 0.75, 0.12
    return _scenario(
        "thin_wall",
        [],
        [(0.5 - half, 0.1, 0.5 + half, top), (0.44, 0.0, 0.56, base_top)],
        (0.25, 0.45),
        (0.75, 0.45),
        [[(0.25, 0.45), (0.45, 0.82), (0.55, 0.82), (0.75, 0.45)]],
        DataSpec(
            n_free=1000,
            surface_spacing=0.01,
            free_margin=0.06,
            inside_spacing=0.02,
            shell_offset=0.03,
            targets=(0.0, 1.0, -1.0),
            # from a half thickness above the base to a quarter thickness below the cap
            medial=MedialSpec(
                (0.5, base_top + half), (0.5, top - half / 2), spacing=0.005, level=-0.02
            ),
        ),
        surface.THIN_OBSTACLE,
        crossing=np.array([[0.4, 0.45], [0.6, 0.45]]),
    )


def scenario_data(scenario: Scenario, seed=0):
    """``surface.implicit_surface_data`` for a scenario: ``(X (n, 2), z (n,))``, followed by
    the medial-axis observations of ``scenario.data.medial`` when it has them."""
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario: expected a Scenario, got {type(scenario).__name__}")
    spec = scenario.data
    kwargs = {k: v for k, v in spec._asdict().items() if k != "medial"}
    X, z = surface.implicit_surface_data(scenario.obstacles, seed, bounds=scenario.bounds, **kwargs)
    if spec.medial is None:
        return X, z
    axis = spec.medial.points()
    v = surface.medial_values(
        scenario.model, X, z, axis, level=spec.medial.level, ridge=spec.medial.ridge
    )
    return np.concatenate([X, axis]), np.concatenate([z, v])


def negative_interval_width(post, a, b, num: int = 20001) -> float:
    """Length of ``{t in [0, 1] : mu(a + t (b - a)) < 0}`` along the segment (host-side).

    Counts the negative posterior means on ``num`` equally spaced points, times the spacing
    ``|b - a| / (num - 1)``.

    Args:
      post: a ``gp.Posterior`` of the safety field.
      a: (2,) segment start.
      b: (2,) segment end.
      num: number of probe points >= 2.

    Returns:
      The total negative length (a float, same units as ``a``, ``b``).
    """
    a, b = _checks.host_array("a", a, ndim=1), _checks.host_array("b", b, ndim=1)
    if a.shape != (2,) or b.shape != (2,):
        raise ValueError(f"b: expected a and b of shape (2,), got {a.shape} and {b.shape}")
    if not isinstance(num, int) or num < 2:
        raise ValueError(f"num: expected an int >= 2, got {num!r}")
    t = np.linspace(0.0, 1.0, num)[:, None]
    mu = np.asarray(surface.posterior_mean(post, a + t * (b - a)))
    return float(np.count_nonzero(mu < 0.0) * np.linalg.norm(b - a) / (num - 1))


def wall_axis(scenario: Scenario, step: float = 5e-4) -> np.ndarray:
    """(P, 2) points every ``step`` on the medial axis of ``thin_wall()``'s wall (its first box),
    from the top of the base block (its second box) to half a thickness below the free end:
    every height at which the wall stands free."""
    if not isinstance(scenario, Scenario) or scenario.name != "thin_wall":
        raise ValueError("scenario: expected scenarios.thin_wall()")
    step = _checks.host_positive("step", step)
    lo, hi = np.asarray(scenario.obstacles.lo[0]), np.asarray(scenario.obstacles.hi[0])
    base_top = float(scenario.obstacles.hi[1][1])
    half = (hi[0] - lo[0]) / 2
    y = np.arange(base_top, hi[1] - half + 1e-12, step)
    return np.stack([np.full_like(y, lo[0] + half), y], axis=1)


# ----------------------------------------------------------------------------------------------
# Sec. 7.3 exploration room


class ExplorationWorld(NamedTuple):
    """The Sec. 7.3 room.

    Attributes:
      name: "room".
      obstacles: ``geometry.Obstacles`` (the furniture; the room walls are the bounds).
      bounds: (2, 2) the unit square.
      targets: (9, 2) evaluation targets in free space (36 pairs).
      start: (2,) initial robot position (drawn from the seed, clearance >= 0.05).
      model: ``surface.EXPLORATION``.
    """

    name: str
    obstacles: geometry.Obstacles
    bounds: np.ndarray
    targets: np.ndarray
    start: np.ndarray
    model: surface.SurfaceModel


_ROOM_CIRCLES = np.array([[0.25, 0.25, 0.08], [0.75, 0.8, 0.05], [0.2, 0.6, 0.05]])
_ROOM_BOXES = np.array(  # (lo_x, lo_y, hi_x, hi_y): table, sofa, cupboard, shelf
    [
        [0.38, 0.4, 0.62, 0.58],
        [0.05, 0.82, 0.35, 0.95],
        [0.88, 0.3, 0.98, 0.6],
        [0.6, 0.0, 0.75, 0.1],
    ]
)
_ROOM_TARGETS = np.array(
    [
        [0.1, 0.1],
        [0.5, 0.2],
        [0.9, 0.15],
        [0.1, 0.45],
        [0.5, 0.7],
        [0.75, 0.45],
        [0.1, 0.75],
        [0.5, 0.9],
        [0.92, 0.9],
    ]
)


def exploration_world(seed=0) -> ExplorationWorld:
    """The Sec. 7.3 room: fixed furniture and targets, robot start drawn from ``seed``."""
    obs = geometry.make_obstacles(
        _ROOM_CIRCLES[:, :2], _ROOM_CIRCLES[:, 2], _ROOM_BOXES[:, :2], _ROOM_BOXES[:, 2:]
    )
    bounds = geometry.UNIT_SQUARE.copy()
    start = surface.sample_free(obs, seed, 1, margin=0.05, bounds=[[0.05, 0.05], [0.95, 0.95]])[0]
    return ExplorationWorld("room", obs, bounds, _ROOM_TARGETS.copy(), start, surface.EXPLORATION)


def traverse(obs: geometry.Obstacles, path, step: float):
    """Move a contact-sensing robot along a polyline (host-side NumPy, float64).

    The robot records a free observation at arc lengths ``0, step, 2 step, ...`` and stops at
    the first contact with an obstacle: the touched point is that contact, on the obstacle
    surface (the exact first intersection, ``geometry.first_contact``); free observations are
    only those strictly before it. Without contact the end of the path is recorded too.

    Args:
      obs: ``geometry.Obstacles`` (the true world).
      path: (P, 2) polyline, P >= 1.
      step: arc-length step > 0.

    Returns:
      ``(free_points (k, 2), touched_point (2,) or None)``.
    """
    geometry.check_obstacles(obs)
    path = _checks.host_array("path", path, ndim=2)
    if path.shape[0] == 0 or path.shape[1] != 2:
        raise ValueError(f"path: expected shape (P, 2) with P >= 1, got {path.shape}")
    step = _checks.host_positive("step", step)
    if len(path) == 1:
        inside = geometry.host_signed_distance(obs, path[0]) <= 0.0
        return (np.zeros((0, 2)), path[0]) if inside else (path.copy(), None)
    a, b = path[:-1], path[1:]
    seg = np.linalg.norm(b - a, axis=-1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    t = geometry.host_first_contact(obs, a, b)
    hit = np.flatnonzero(np.isfinite(t))
    if hit.size:
        k = hit[0]
        touched = a[k] + t[k] * (b[k] - a[k])
        s_stop = cum[k] + t[k] * seg[k]
        s = step * np.arange(math.ceil(s_stop / step)) if s_stop > 0 else np.zeros(0)
        s = s[s < s_stop]
    else:
        touched, s_stop = None, cum[-1]
        s = step * np.arange(math.floor(s_stop / step) + 1)
        if s_stop - s[-1] > 1e-12 * max(1.0, s_stop):
            s = np.append(s, s_stop)
    free = np.stack([np.interp(s, cum, path[:, i]) for i in (0, 1)], axis=-1)
    return free.reshape(-1, 2), touched
