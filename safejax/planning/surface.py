"""GP implicit-surface model of a 2-D workspace (Zimmer et al. 2020, Sec. 7 and App. A.4.1).

A GP ``g(x)`` models a safety field: ``x`` is safe iff ``g(x) > 0``. Training targets follow
the implicit-surface convention of App. A.4.1:

* Sec. 7.1 / 7.2: ``z = 0`` on an obstacle surface, ``z = 1`` in free space, and in Sec. 7.1 also
  ``z = -1`` inside an obstacle (to shape a thin obstacle);
* Sec. 7.3 (exploration robot): ``z = 0.3`` for a free observation and ``z = -0.2`` where the
  robot touched an obstacle (constant values, independent of the distance).

Hyper-parameters (App. A.4.1, Gaussian kernel ``gp.kernels.RBF(variance, lengthscale)`` with
``variance`` the paper's sigma_g^2 and ``lengthscale`` its l; ``noise_std`` is the observation std
``sigma``):

=============  ==========  ======  =========  ===================
preset         sigma_g^2   l       noise std  targets
=============  ==========  ======  =========  ===================
THIN_OBSTACLE  0.5         0.05    0.01       0 / 1 / -1
SCENARIOS      0.5         0.08    0.1        0 / 1
EXPLORATION    0.5 (*)     0.07    0.05       touched -0.2 / 0.3
=============  ==========  ======  =========  ===================

(*) not stated in the paper; our choice.

Choices B1: the paper writes ``Lambda_g = diag(1/l, ..., 1/l)``; we read ``l`` as the usual
length-scale, ``k(x, x') = sigma_g^2 exp(-|x - x'|^2 / (2 l^2))`` (``gp.kernels.RBF``). The prior
mean is zero (not stated in the paper): far from data the posterior mean tends to the safety
threshold 0 with the prior variance, so unexplored space has a low probability of being safe.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
from scipy import optimize

from safejax import _checks, geometry, gp

__all__ = [
    "SurfaceModel",
    "THIN_OBSTACLE",
    "SCENARIOS",
    "EXPLORATION",
    "as_rng",
    "sample_free",
    "interior_points",
    "implicit_surface_data",
    "stack_observations",
    "medial_values",
    "fit_surface",
    "posterior_mean",
]


@dataclasses.dataclass(frozen=True)
class SurfaceModel:
    """Kernel, noise and training targets of a GP implicit-surface model.

    Attributes:
      kernel: the prior covariance, a ``gp.kernels.Kernel``; the presets use the Gaussian kernel
        ``gp.kernels.RBF(variance, lengthscale)``, ``variance`` the paper's sigma_g^2 and
        ``lengthscale`` its ``l`` (choices B1). Any kernel object works (e.g. ``Matern52``).
      noise_std: observation-noise standard deviation ``sigma``.
      surface_target: ``z`` on an obstacle surface (touched point in Sec. 7.3).
      free_target: ``z`` of a free-space observation.
      inside_target: ``z`` inside an obstacle, or None when the model has no interior points.
    """

    kernel: gp.kernels.Kernel
    noise_std: float
    surface_target: float = 0.0
    free_target: float = 1.0
    inside_target: float | None = None

    def __post_init__(self):
        if not isinstance(self.kernel, gp.kernels.Kernel):
            raise ValueError(
                f"kernel: expected a gp.kernels.Kernel, got {type(self.kernel).__name__}"
            )
        _checks.positive("noise_std", self.noise_std)

    @property
    def noise_var(self) -> float:
        """``noise_std ** 2``, the observation-noise variance (``gp.condition`` takes it)."""
        return float(self.noise_std) ** 2

    @property
    def targets(self) -> tuple:
        """``(surface, free, inside)`` targets as taken by :func:`implicit_surface_data`."""
        return (self.surface_target, self.free_target, self.inside_target)


THIN_OBSTACLE = SurfaceModel(gp.kernels.RBF(0.5, 0.05), 0.01, 0.0, 1.0, -1.0)  # Sec. 7.1
SCENARIOS = SurfaceModel(gp.kernels.RBF(0.5, 0.08), 0.1, 0.0, 1.0, None)  # Sec. 7.2
EXPLORATION = SurfaceModel(gp.kernels.RBF(0.5, 0.07), 0.05, -0.2, 0.3, None)  # Sec. 7.3


# ----------------------------------------------------------------------------------------------
# data


def as_rng(key_or_rng) -> np.random.Generator:
    """A NumPy generator from an int seed, a ``np.random.Generator`` or a ``jax.random`` key."""
    if isinstance(key_or_rng, np.random.Generator):
        return key_or_rng
    if isinstance(key_or_rng, int | np.integer):
        return np.random.default_rng(int(key_or_rng))
    if isinstance(key_or_rng, jax.Array):
        key = key_or_rng
        if jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key):
            key = jax.random.key_data(key)
        return np.random.default_rng(np.asarray(key, dtype=np.uint32).ravel().tolist())
    raise ValueError(
        f"key_or_rng: expected an int, np.random.Generator or jax key, got {type(key_or_rng)}"
    )


def sample_free(obs, rng, n: int, *, margin: float, bounds=geometry.UNIT_SQUARE) -> np.ndarray:
    """``n`` points uniform on ``{x in bounds : signed_distance(x) > margin}`` (rejection).

    Args:
      obs: ``geometry.Obstacles``.
      rng: anything :func:`as_rng` accepts.
      n: number of points >= 0.
      margin: minimum signed distance (>= 0).
      bounds: (2, 2) workspace bounds.

    Returns:
      (n, 2) float64 points.
    """
    geometry.check_obstacles(obs)
    rng, b = as_rng(rng), geometry.check_bounds(bounds)
    margin = _checks.host_positive("margin", margin, allow_zero=True)
    if not isinstance(n, int | np.integer) or n < 0:
        raise ValueError(f"n: expected an int >= 0, got {n!r}")
    out, have = [], 0
    for _ in range(1000):
        if have >= n:
            break
        cand = b[0] + (b[1] - b[0]) * rng.random((max(2 * (n - have), 64), 2))
        cand = cand[geometry.host_signed_distance(obs, cand) > margin]
        out.append(cand)
        have += len(cand)
    if have < n:
        raise ValueError(f"margin: free space too small to draw {n} points at margin {margin}")
    return np.concatenate(out)[:n] if out else np.zeros((0, 2))


def interior_points(obs, spacing: float) -> np.ndarray:
    """Grid points inside the obstacles, at least ``spacing / 2`` deep (host-side).

    Each box gets a grid of spacing <= ``spacing`` on the box shrunk by ``spacing / 2`` (no
    points if it is thinner than ``spacing``); each circle a grid of spacing ``spacing`` centred
    on its centre, keeping points with ``|x - c| <= r - spacing / 2``. The depth keeps the
    interior targets away from the surface targets, so a wall thinner than ``spacing`` is shaped
    by its surface points alone (and the free shell of :func:`implicit_surface_data`).

    Args:
      obs: ``geometry.Obstacles``.
      spacing: grid spacing > 0.

    Returns:
      (n, 2) float64 points with signed distance <= ``-spacing / 2``.
    """
    geometry.check_obstacles(obs)
    s = _checks.host_positive("spacing", spacing)
    pts = []
    for lo, hi in zip(np.asarray(obs.lo, float), np.asarray(obs.hi, float)):
        a, b = lo + 0.5 * s, hi - 0.5 * s
        if np.any(b < a):
            continue
        axes = [_grid_1d(a[i], b[i], s) for i in (0, 1)]
        pts.append(np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 2))
    for c, r in zip(np.asarray(obs.centers, float), np.asarray(obs.radii, float)):
        k = math.floor(r / s)
        g = s * np.arange(-k, k + 1)
        grid = c + np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
        pts.append(grid[np.linalg.norm(grid - c, axis=-1) <= r - 0.5 * s + 1e-12])
    return np.concatenate(pts) if pts else np.zeros((0, 2))


def _grid_1d(a, b, s):
    """Points from ``a`` to ``b`` at spacing <= ``s`` (the midpoint if ``b - a < s``)."""
    n = 1 + math.floor((b - a) / s + 1e-9)
    return np.array([0.5 * (a + b)]) if n == 1 else np.linspace(a, b, n)


def implicit_surface_data(
    obs,
    key_or_rng,
    *,
    n_free: int,
    surface_spacing: float,
    inside_spacing: float | None = None,
    free_margin: float,
    shell_offset: float | None = None,
    targets=(0.0, 1.0, -1.0),
    bounds=geometry.UNIT_SQUARE,
):
    """Implicit-surface training set of App. A.4.1 (Sec. 7.1 / 7.2).

    * surface points every ``surface_spacing`` along the boundaries (inside ``bounds``): ``z =
      targets[0]``;
    * ``n_free`` points uniform in ``bounds`` at signed distance > ``free_margin``: ``targets[1]``;
    * if ``shell_offset = d`` is given, also free points every ``surface_spacing`` on the level
      set ``signed_distance = d`` (a deterministic shell of free observations around each
      obstacle, used to shape thin obstacles): ``targets[1]``;
    * if ``inside_spacing`` is given, :func:`interior_points` at that spacing: ``targets[2]``.

    Deterministic given the seed (the free points are the only random part).

    Args:
      obs: ``geometry.Obstacles``.
      key_or_rng: int seed, ``np.random.Generator`` or ``jax.random`` key.
      n_free: number of free-space points >= 0.
      surface_spacing: arc spacing of the surface points > 0.
      inside_spacing: grid spacing of the interior points, or None for none.
      free_margin: minimum signed distance of a free point (>= 0).
      shell_offset: level ``d > 0`` of the free shell, or None for no shell.
      targets: ``(surface, free, inside)`` values (``inside`` may be None if unused).
      bounds: (2, 2) workspace bounds.

    Returns:
      ``(X (n, 2), z (n,))`` float64 NumPy arrays, ordered surface, free (uniform then shell),
      inside; only points inside ``bounds`` are kept.
    """
    geometry.check_obstacles(obs)
    b = geometry.check_bounds(bounds)
    free_margin = _checks.host_positive("free_margin", free_margin, allow_zero=True)
    if len(targets) != 3:
        raise ValueError(f"targets: expected (surface, free, inside), got {targets!r}")
    in_b = lambda p: p[np.all((p >= b[0]) & (p <= b[1]), axis=-1)]
    surf = in_b(geometry.surface_points(obs, surface_spacing))
    free = sample_free(obs, key_or_rng, n_free, margin=free_margin, bounds=b)
    if shell_offset is not None:
        shell_offset = _checks.host_positive("shell_offset", shell_offset)
        shell = geometry.surface_points(obs, surface_spacing, offset=shell_offset)
        free = np.concatenate([free, in_b(shell)])
    parts = [(surf, targets[0]), (free, targets[1])]
    if inside_spacing is not None:
        if targets[2] is None:
            raise ValueError("targets: an inside target is needed when inside_spacing is given")
        parts.append((interior_points(obs, inside_spacing), targets[2]))
    X = np.concatenate([p for p, _ in parts])
    z = np.concatenate([np.full(len(p), float(t)) for p, t in parts])
    return X, z


def stack_observations(model: SurfaceModel, *, free=None, surface=None, inside=None):
    """Label observed points with the targets of ``model`` (e.g. the Sec. 7.3 robot data).

    Args:
      model: a :class:`SurfaceModel`.
      free: (k_f, 2) free-space observations or None.
      surface: (k_s, 2) on-surface / touched observations or None.
      inside: (k_i, 2) interior observations or None (needs ``model.inside_target``).

    Returns:
      ``(X (n, 2), z (n,))`` float64 NumPy arrays, ordered surface, free, inside.
    """
    parts = []
    for name, pts, target in (
        ("surface", surface, model.surface_target),
        ("free", free, model.free_target),
        ("inside", inside, model.inside_target),
    ):
        if pts is None:
            continue
        pts = _checks.host_array(name, pts, ndim=2)
        if pts.shape[1] != 2:
            raise ValueError(f"{name}: expected shape (k, 2), got {pts.shape}")
        if target is None:
            raise ValueError(f"{name}: the model has no target for {name} observations")
        parts.append((pts, target))
    if not parts:
        return np.zeros((0, 2)), np.zeros((0,))
    X = np.concatenate([p for p, _ in parts])
    z = np.concatenate([np.full(len(p), float(t)) for p, t in parts])
    return X, z


def medial_values(model: SurfaceModel, X, z, axis, *, level: float, ridge: float = 1e-4):
    """Values of interior observations at ``axis`` that hold the posterior mean there below
    ``level`` (a thin obstacle's medial axis; the Sec. 7.1 wall).

    A wall much thinner than the length scale is only negative where the data around it balance
    (its surface zeros against the free shells); near a junction or a free end the mean stays
    positive whatever constant inside value is used. With the data ``(X, z)`` fixed, the
    posterior mean on ``C``, ``axis`` densified four times, is linear in the values ``v`` of
    observations at ``axis``: ``mu(C) = A v + b`` (R&W eq. 2.25 on the stacked data). The
    values are the smallest non-positive ones that keep the mean at or below ``level``::

        v = argmin_{v <= 0}  sum_c (A v + b - level)_+^2 + ridge |v|^2     (L-BFGS-B)

    so where the data already give ``mu <= level`` the values stay 0 (no change) and nowhere is
    the inside labelled free.

    Args:
      model: a :class:`SurfaceModel` (its kernel and noise).
      X: (n, 2), z: (n,) the other observations.
      axis: (M, 2) points of the medial axis, ordered along it (M >= 2).
      level: the bound on the mean (< 0).
      ridge: weight of ``|v|^2`` (> 0): keeps the values small and smooth along the axis.

    Returns:
      (M,) float64 values, all <= 0.
    """
    if not isinstance(model, SurfaceModel):
        raise ValueError(f"model: expected a SurfaceModel, got {type(model).__name__}")
    X, z = _checks.host_array("X", X, ndim=2), _checks.host_array("z", z, ndim=1)
    axis = _checks.host_array("axis", axis, ndim=2)
    if X.shape[1:] != (2,) or z.shape != X.shape[:1]:
        raise ValueError(f"z: expected X (n, 2) and z (n,), got {X.shape} and {z.shape}")
    if axis.shape[1:] != (2,) or len(axis) < 2:
        raise ValueError(f"axis: expected shape (M, 2) with M >= 2, got {axis.shape}")
    if not level < 0:
        raise ValueError(f"level: expected a value < 0, got {level}")
    ridge = _checks.host_positive("ridge", ridge)
    t = np.linspace(0.0, len(axis) - 1.0, 4 * (len(axis) - 1) + 1)  # three points between two
    C = np.stack([np.interp(t, np.arange(len(axis)), axis[:, d]) for d in range(2)], axis=1)
    with jax.enable_x64(True):
        kern = model.kernel
        data = np.concatenate([X, axis])
        K = np.asarray(kern.matrix(data, data)) + model.noise_var * np.eye(len(data))
        W = np.linalg.solve(K, np.asarray(kern.matrix(data, C))).T  # (|C|, n + M)
    A, b = W[:, len(X) :], W[:, : len(X)] @ z - level

    def objective(v):
        e = np.maximum(A @ v + b, 0.0)
        return e @ e + ridge * v @ v, 2.0 * (A.T @ e + ridge * v)

    res = optimize.minimize(
        objective,
        np.zeros(len(axis)),
        jac=True,
        method="L-BFGS-B",
        bounds=[(None, 0.0)] * len(axis),
        options={"maxiter": 10000, "ftol": 1e-15, "gtol": 1e-12},
    )
    if not res.success:
        raise RuntimeError(f"medial_values: the bound-constrained solve failed: {res.message}")
    return res.x  # L-BFGS-B keeps every iterate within the bounds: all <= 0


def fit_surface(model: SurfaceModel, X, z) -> gp.Posterior:
    """Condition the zero-mean GP of ``model`` on ``(X (n, 2), z (n,))``.

    Returns:
      ``gp.condition(model.kernel, X, z, noise_var=model.noise_std ** 2)``; zero prior mean, so
      unexplored space tends to the threshold 0.
    """
    if not isinstance(model, SurfaceModel):
        raise ValueError(f"model: expected a SurfaceModel, got {type(model).__name__}")
    X = _checks.as_array("X", X, ndim=2)
    if X.shape[1:] != (2,):
        raise ValueError(f"X: expected shape (n, 2), got {X.shape}")
    return gp.condition(model.kernel, X, z, noise_var=model.noise_var)


@jax.jit
def _mean(post, P):
    return gp.means.evaluate(post.mean, P) + post.kernel.matrix(P, post.X) @ post.alpha


def posterior_mean(post: gp.Posterior, P, *, chunk: int = 4096):
    """Second source, implicit surface: posterior mean only, ``m(P) + k(P, X) alpha``
    (R&W eq. 2.25), in chunks of rows.

    Cheaper than ``gp.predict`` (no triangular solves) for dense probes such as
    ``scenarios.negative_interval_width``. Assumes an unmasked posterior (``post.mask is None``).

    Args:
      post: a ``gp.Posterior``.
      P: (m, 2) query points.
      chunk: rows per jitted block.

    Returns:
      (m,) posterior mean (jnp, dtype of ``post``).
    """
    if not isinstance(post, gp.Posterior) or post.mask is not None:
        raise ValueError("post: expected an unmasked gp.Posterior")
    P = _checks.as_array("P", P, ndim=2).astype(post.X.dtype)
    if P.shape[1] != post.X.shape[1]:
        raise ValueError(f"P: expected {post.X.shape[1]} columns, got shape {P.shape}")
    parts = [_mean(post, P[i : i + chunk]) for i in range(0, P.shape[0], chunk)]
    return jnp.concatenate(parts) if parts else jnp.zeros((0,), post.X.dtype)
