"""The simulation scenario of Section 3.5: sum-of-sines signals, spiral trajectories, grids.

Everything here is a pure function of keys and static sizes, so a Monte Carlo study is a
``vmap`` over keys.

* Signal (Sec. 3.5): ``eta(z) = beta * sum_m alpha_m sin(w_m1 z1 + w_m2 z2)``, ``m = 1..10``,
  with ``alpha_m ~ N(0, 0.01)`` (variance 0.01) and ``w_m ~ N(0, I_2)``; ``beta`` sets the SNR.
  The printed SNR ``int eta^2 dz / sigma_e^2 = 2`` is read as
  ``mean_{Z*} eta^2 = snr * E[sigma_e^2]`` with ``E[sigma_e^2] = 0.125`` for
  ``sigma_e^2 ~ U(0, 0.25)`` (docs/choices.md, choices A7).
* Trajectories (Sec. 3.5, Fig. 3.2a): ``z(t) = z(t-1) + 0.05 t [sin(0.5 t), cos(0.5 t)]`` from
  (2.5, 2.5), (2.5, 7.5), (7.5, 7.5), (7.5, 2.5); samples are taken at ``t >= 1``.
* Test set ``Z*``: a 40 x 40 uniform grid on [1, 10]^2; ``Z_agg = Z*[::2, ::2]`` (400 points).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

SPIRAL_STARTS = ((2.5, 2.5), (2.5, 7.5), (7.5, 7.5), (7.5, 2.5))


class SineSignal(NamedTuple):
    """``eta(z) = beta * sum_m alpha_m sin(w_m . z)``.

    Attributes:
      alpha: ``(m,)`` amplitudes.
      w: ``(m, 2)`` frequencies.
      beta: ``()`` scale.
    """

    alpha: jax.Array
    w: jax.Array
    beta: jax.Array

    def __call__(self, z):
        """Evaluate at ``z`` of shape ``(..., 2)``; returns shape ``(...)``."""
        return self.beta * jnp.sin(z @ self.w.T) @ self.alpha


def sine_signal(key, Zs, *, mean_square=0.25, n_terms: int = 10, dtype=None) -> SineSignal:
    """Draw a Sec. 3.5 signal, scaled so that ``mean_{Zs} eta^2 = mean_square``.

    Args:
      key: PRNG key.
      Zs: ``(S, 2)`` points over which the mean square is taken (the test set ``Z*``).
      mean_square: target ``mean eta^2`` (``snr * E[sigma_e^2]``); may be traced.
      n_terms: number of sines (10 in the seed).
      dtype: float dtype (default: that of ``Zs``).

    Returns:
      A :class:`SineSignal`.
    """
    dtype = dtype or jnp.asarray(Zs).dtype
    ka, kw = jax.random.split(key)
    alpha = 0.1 * jax.random.normal(ka, (n_terms,), dtype)
    w = jax.random.normal(kw, (n_terms, 2), dtype)
    raw = SineSignal(alpha, w, jnp.ones((), dtype))
    beta = jnp.sqrt(mean_square / jnp.mean(raw(Zs) ** 2))
    return SineSignal(alpha, w, beta.astype(dtype))


def spiral_trajectories(num_steps: int, starts=SPIRAL_STARTS, *, dtype=jnp.float32):
    """Positions ``z^i(t)`` for ``t = 1..num_steps`` of the Sec. 3.5 spiral dynamics.

    Args:
      num_steps: horizon ``T``.
      starts: ``(n, 2)`` initial positions ``z^i(0)``.
      dtype: float dtype.

    Returns:
      ``(T, n, 2)`` positions (row ``t-1`` holds ``z(t)``).
    """
    t = jnp.arange(1, num_steps + 1, dtype=dtype)
    steps = 0.05 * t[:, None] * jnp.stack([jnp.sin(0.5 * t), jnp.cos(0.5 * t)], axis=-1)
    offsets = jnp.cumsum(steps, axis=0)  # (T, 2), the same for every robot
    return jnp.asarray(starts, dtype)[None, :, :] + offsets[:, None, :]


def grid(num_per_side: int, lo: float = 1.0, hi: float = 10.0, *, dtype=jnp.float32):
    """``(num_per_side**2, 2)`` uniform grid on ``[lo, hi]^2`` (row-major, x varying slowest)."""
    g = jnp.linspace(lo, hi, num_per_side, dtype=dtype)
    gx, gy = jnp.meshgrid(g, g, indexing="ij")
    return jnp.stack([gx.ravel(), gy.ravel()], axis=-1)


def subgrid_indices(num_per_side: int, stride: int = 2):
    """Indices into :func:`grid` of the sub-grid ``Z*[::stride, ::stride]`` (``Z_agg``)."""
    idx = jnp.arange(num_per_side * num_per_side).reshape(num_per_side, num_per_side)
    return idx[::stride, ::stride].ravel()


def observations(key, signal: SineSignal, Z_traj, noise_var):
    """Ch. 3, eq. 3.1: noisy samples ``y^i(t) = eta(z^i(t)) + e^i(t)``,
    ``e^i(t) ~ N(0, noise_var[i])``.

    Args:
      key: PRNG key.
      signal: the latent function.
      Z_traj: ``(T, n, 2)`` positions.
      noise_var: ``(n,)`` per-agent noise variances.

    Returns:
      ``(T, n)`` observations.
    """
    e = jax.random.normal(key, Z_traj.shape[:2], Z_traj.dtype) * jnp.sqrt(noise_var)[None, :]
    return signal(Z_traj) + e
