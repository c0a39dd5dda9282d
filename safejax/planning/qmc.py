"""Randomized quasi-Monte Carlo inputs for the Gaussian estimators of the second source
(Sec. 4's ``xi_m``; an option beside the paper's pseudo-random normals).

The first n points of the m-dimensional Sobol sequence (Joe-Kuo directions, scipy's generator,
built at trace time) under ``replicas`` independent random digital shifts. Each shifted point set
is uniformly distributed on [0, 1)^m point by point, so an estimate from one replica is unbiased,
and the replicas' spread is an honest standard error; ``n`` a power of 2 gives balanced nets.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import ndtri

from safejax import _checks

__all__ = ["rqmc_uniforms", "rqmc_normals", "replica_stderr"]

_BITS = 30  # scipy's Sobol points are multiples of 2^-30


@functools.lru_cache(maxsize=32)
def _sobol_ints(n: int, m: int) -> np.ndarray:
    """(n, m) uint32 integer parts of the first n unscrambled Sobol points (x 2^30)."""
    from scipy.stats import qmc

    eng = qmc.Sobol(d=m, scramble=False, bits=_BITS)
    pts = eng.random(n) if n & (n - 1) else eng.random_base2(int(np.log2(n)))
    return np.round(pts * 2.0**_BITS).astype(np.uint32)


def rqmc_uniforms(key, n: int, m: int, replicas: int, dtype=jnp.float32):
    """(replicas, n, m) uniforms in (0, 1): Sobol points with independent random digital shifts.

    A digital shift XORs every point's 30-bit coordinates with one random 30-bit word per
    dimension and replica; it keeps the Sobol net structure.
    """
    for name, v in (("n", n), ("m", m), ("replicas", replicas)):
        _checks.count(name, v)
    base = jnp.asarray(_sobol_ints(int(n), int(m)))
    shift = jax.random.bits(key, (replicas, 1, m), jnp.uint32) >> (32 - _BITS)
    ints = jnp.bitwise_xor(base[None], shift)
    eps = jnp.finfo(dtype).eps
    return jnp.clip((ints.astype(dtype) + 0.5) / 2.0**_BITS, eps, 1.0 - eps)


def rqmc_normals(key, n_samples: int, m: int, replicas: int, dtype=jnp.float32, dims=None):
    """(n_samples, m) standard normals from ``replicas`` shifted Sobol sets, replica by replica
    (rows ``r * n : (r + 1) * n`` are replica r, ``n = n_samples / replicas``).

    ``dims``: optional (m,) static permutation, column j takes Sobol dimension ``dims[j]`` (the
    first dimensions are the best equidistributed: give them to the coordinates that matter
    most).
    """
    n_samples = _checks.count("n_samples", n_samples)
    replicas = _checks.count("replicas", replicas)
    m = _checks.count("m", m)
    if n_samples % replicas:
        raise ValueError(
            f"n_samples: expected a multiple of replicas = {replicas}, got {n_samples}"
        )
    dims = None if dims is None else _check_dims(dims, m)
    u = rqmc_uniforms(key, n_samples // replicas, m, replicas, dtype).reshape(n_samples, m)
    if dims is not None:
        u = u[:, np.asarray(dims)]
    return ndtri(u)


def _check_dims(dims, m: int) -> tuple[int, ...]:
    """``dims`` as a tuple of ints, checked to be a permutation of ``0 .. m - 1`` (static)."""
    try:
        got = tuple(np.asarray(dims).tolist()) if np.ndim(dims) else (dims,)
    except (TypeError, ValueError, jax.errors.TracerArrayConversionError) as err:
        raise ValueError(
            f"dims: expected a static permutation of 0..{m - 1}, got {dims!r}"
        ) from err
    ints = all(isinstance(d, int) and not isinstance(d, bool) for d in got)
    if not ints or sorted(got) != list(range(m)):
        raise ValueError(f"dims: expected a permutation of 0..{m - 1} (m = {m}), got {got}")
    return got


def replica_stderr(values, replicas: int):
    """Standard error of ``mean(values)`` for (N,) per-sample values grouped by replica as
    ``rqmc_normals`` lays them out: the spread of the replica means / sqrt(replicas).

    ``replicas`` >= 2 (a spread needs two means) must divide N."""
    replicas = _checks.count("replicas", replicas, 2)
    values = _checks.as_array("values", values, ndim=1, finite=False)
    if values.shape[0] % replicas:
        raise ValueError(
            f"values: expected a length divisible by replicas = {replicas}, "
            f"got shape {values.shape}"
        )
    means = jnp.mean(values.reshape(replicas, -1), axis=1)
    return jnp.std(means, ddof=1) / jnp.sqrt(replicas)
