"""Baselines of seed 2 against which Algorithm 1 is compared.

* ``bisection_fractions``: the bisection grid of A.4.3 (t1, t2, midpoint, quarter points, ...);
  pair it with ``adaptive.sequential_orthant`` for the estimate after every added point.
* ``until_indefinite``: the equidistant evaluation of Table A.1 that refines until the
  predictive covariance is numerically indefinite, then reports the last valid estimate.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from safejax import _checks
from safejax import gp as _gp
from safejax.planning import paths as _paths

__all__ = ["bisection_fractions", "until_indefinite"]


def bisection_fractions(num_points: int) -> np.ndarray:
    """Second source, A.4.3 baseline: the bisection grid as fractions of the path: 0, 1, 1/2, 1/4,
    3/4, 1/8, ...

    Args:
      num_points: how many points (>= 2).

    Returns:
      (num_points,) float64 numpy array (every dyadic level left to right).
    """
    num_points = _checks.count("num_points", num_points, 2)
    out = [0.0, 1.0]
    level = 1
    while len(out) < num_points:
        out.extend((2 * i + 1) / 2**level for i in range(2 ** (level - 1)))
        level += 1
    return np.asarray(out[:num_points])


@functools.partial(jax.jit, static_argnames=("num", "n_samples"))
def _level(keys, post, paths, masks, *, num, n_samples):
    """One refinement level for B paths: Cholesky without jitter, then the MC estimate."""
    s = (
        jnp.linspace(0.0, 1.0, num, dtype=paths.dtype)[None]
        * jax.vmap(_paths.length)(paths, masks)[:, None]
    )
    pts = jax.vmap(_paths.points_at)(paths, s, masks)
    mean, cov = _gp.exact.predict_blocks(post, pts)
    L = jnp.linalg.cholesky(cov)  # no jitter: failing is the stopping signal
    ok = jnp.all(jnp.isfinite(L), axis=(1, 2)) & jnp.all(
        jnp.diagonal(L, axis1=1, axis2=2) > 0, axis=1
    )

    def estimate(args):
        key, m, L, ok = args
        e = jax.random.normal(key, (n_samples, num), jnp.float32).astype(m.dtype)
        z = m + e @ jnp.where(ok, L, 0.0).T
        return jnp.mean(jnp.all(z > 0, axis=1).astype(m.dtype))

    return ok, jax.lax.map(estimate, (keys, mean, L, ok))


def _bucket(n: int) -> int:
    """Batch sizes are padded to powers of two so that few shapes get compiled."""
    return 1 << max(n - 1, 0).bit_length()


def until_indefinite(
    key,
    post,
    paths,
    masks=None,
    *,
    n_samples: int = 3000,
    max_level: int = 10,
    keys_per_path: bool = False,
):
    """Second source, Table A.1 baseline: equidistant, refined until the predictive covariance is
    indefinite.

    Level l uses ``2**l + 1`` equally spaced points (nested designs, so by Theorem 1 each level
    can only lower the estimate; choices B3). A path stops at the first level whose covariance has
    no Cholesky factor in the working precision and reports the estimate of the last level that
    had one. Runs on the host level by level, each level batched over the paths still refining.

    Args:
      key: PRNG key (level l of path b uses ``fold_in(fold_in(key, b), l)``), or with
        ``keys_per_path`` a (B, 2) array of keys, path b using ``fold_in(key[b], l)``.
      post: ``gp.Posterior``.
      paths: (B, P, d) padded polylines; masks: optional (B, P) bool.
      n_samples: Monte Carlo samples per estimate.
      max_level: last level tried (``2**max_level + 1`` points).

    Returns:
      dict of numpy arrays: ``prob`` (B,), ``stderr`` (B,), ``n_points`` (B,) of the last valid
      level (0 and NaN if even two points failed), ``levels`` (B,) number of valid levels.
    """
    if not isinstance(post, _gp.Posterior):
        raise ValueError(f"post: expected a safejax.gp.Posterior, got {type(post).__name__}")
    paths = _checks.as_array("paths", paths, ndim=3)
    if paths.shape[1] < 2:
        raise ValueError(f"paths: expected at least two points per path, got {paths.shape}")
    n_samples = _checks.count("n_samples", n_samples)
    max_level = _checks.count("max_level", max_level, 1)
    B = paths.shape[0]
    masks = jnp.ones(paths.shape[:2], bool) if masks is None else jnp.asarray(masks)
    if keys_per_path:
        keys = jnp.asarray(key)
    else:
        keys = jax.vmap(lambda b: jax.random.fold_in(key, b))(jnp.arange(B))
    prob = np.full(B, np.nan)
    n_points = np.zeros(B, np.int64)
    levels = np.zeros(B, np.int64)
    alive = np.ones(B, bool)
    for level in range(max_level + 1):
        num = 2**level + 1 if level > 0 else 2
        idx = np.flatnonzero(alive)  # only paths still refining, padded to a power of two
        pad = np.concatenate([idx, np.full(_bucket(idx.size) - idx.size, idx[0])])
        lk = jax.vmap(lambda k, lv=level: jax.random.fold_in(k, lv))(keys[pad])
        ok, p = _level(lk, post, paths[pad], masks[pad], num=num, n_samples=n_samples)
        ok, p = np.asarray(ok)[: idx.size], np.asarray(p)[: idx.size]
        prob[idx[ok]] = p[ok]
        n_points[idx[ok]] = num
        levels[idx[ok]] = level + 1
        alive[idx[~ok]] = False
        if not alive.any():
            break
    stderr = np.sqrt(prob * (1.0 - prob) / n_samples)
    return {"prob": prob, "stderr": stderr, "n_points": n_points, "levels": levels}
