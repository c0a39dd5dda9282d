"""Static 2-D wind fields from the Von Karman spectrum (dissertation Sec. 4.5).

"We randomly generate 2D spatial wind fields, with average speed nu = r_w v ... and standard
deviation 2% of the robots' speed, using the Von Karman power spectral density function." The
field is a random-phase spectral sum over spatial frequencies ``Omega_i`` and directions
``theta_j`` (Cole & Wickenheiser 2019; spec ch4 §4.5):

    nu~(x) = sum_ij A_ij cos(Omega_i (x_1 cos theta_j + x_2 sin theta_j) + phi_ij),
    A_ij = sqrt(2 Phi_u(Omega_i) dOmega D(theta_j) dtheta),

with the longitudinal Von Karman PSD
``Phi_u(Omega) = sigma^2 (2 L / pi) / (1 + (1.339 L Omega)^2)^(5/6)`` (MIL-HDBK-1797, sigma = 1)
and a directional spreading ``D(theta) ~ cos^{2s}(theta)`` normalised
to ``sum_j D(theta_j) dtheta = 1`` (or isotropic). It is then standardised on the 101 x 101
lattice of the domain, ``nu(x) = r_w v + 0.02 v (nu~(x) - mean) / std``, so the domain mean is
exactly ``r_w v`` and the standard deviation exactly ``0.02 v`` there.

A field is a small pytree (phases, their complex amplitudes and the standardisation), so a
batch of 600 fields is one array and ``nu`` is a closed-form differentiable function of
position (``jax.grad`` gives the Lipschitz constant the planner needs).
"""

from __future__ import annotations

import functools
import math
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp

from safejax import _checks

__all__ = [
    "WindSpec",
    "WindField",
    "von_karman_psd",
    "sample",
    "from_phases",
    "speed",
    "gradient",
    "lipschitz",
    "spectral_grid",
    "lattice",
]


class WindSpec(NamedTuple):
    """Static description of the spectral sum (hashable; shapes depend on it).

    Attributes:
      n_omega, n_theta: frequency and direction bins.
      omega_min, omega_max: spatial frequency range (rad / m).
      length_scale: Von Karman scale L_u (m).
      spreading: "cos2s" (directional, exponent ``s``) or "isotropic" (theta over [-pi, pi)).
      s: spreading exponent (11.5 (U / c_p)^-2.5 with U = 15, c_p = 7.5).
      domain: side of the square domain [0, domain]^2 (m).
      lattice: points per side of the standardisation lattice.
    """

    n_omega: int = 64
    n_theta: int = 32
    omega_min: float = 2 * math.pi / 200
    omega_max: float = 2 * math.pi / 4
    length_scale: float = 30.0
    spreading: Literal["cos2s", "isotropic"] = "cos2s"
    s: float = 11.5 * (15.0 / 7.5) ** -2.5
    domain: float = 100.0
    lattice: int = 101


class WindField(NamedTuple):
    """One field (a pytree; leading batch axes allowed on every leaf).

    Attributes:
      phases: (n_omega, n_theta) random phases in [0, 2 pi).
      offset, raw_mean, raw_std: ``nu = offset + scale (nu~ - raw_mean) / raw_std``.
      scale: the target standard deviation (0.02 v).
      coef: (2, n_omega, n_theta) ``A_ij (cos phi_ij, sin phi_ij)``, kept so that evaluating
        the field needs no trigonometry per term (see ``_raw``).
    """

    phases: jax.Array
    offset: jax.Array
    raw_mean: jax.Array
    raw_std: jax.Array
    scale: jax.Array
    coef: jax.Array


def von_karman_psd(omega, length_scale, sigma=1.0):
    """Longitudinal Von Karman PSD ``sigma^2 (2 L / pi) / (1 + (1.339 L Omega)^2)^(5/6)``."""
    omega = jnp.asarray(omega)
    return (
        sigma**2
        * (2 * length_scale / math.pi)
        / (1 + (1.339 * length_scale * omega) ** 2) ** (5 / 6)
    )


def spectral_grid(spec: WindSpec = WindSpec()):
    """The spectral sum's bins: frequencies ``omega`` (n_omega,) (rad/m, bin centres),
    directions ``theta`` (n_theta,) (rad) and amplitudes ``A`` (n_omega, n_theta) from the
    Von Karman spectrum and the spreading function."""
    d_omega = (spec.omega_max - spec.omega_min) / spec.n_omega
    omega = spec.omega_min + (jnp.arange(spec.n_omega) + 0.5) * d_omega
    if spec.spreading == "isotropic":
        d_theta = 2 * math.pi / spec.n_theta
        theta = -math.pi + (jnp.arange(spec.n_theta) + 0.5) * d_theta
        D = jnp.full((spec.n_theta,), 1.0 / (2 * math.pi))
    elif spec.spreading == "cos2s":
        d_theta = math.pi / spec.n_theta
        theta = -math.pi / 2 + (jnp.arange(spec.n_theta) + 0.5) * d_theta
        D = jnp.cos(theta) ** (2 * spec.s)
        D = D / (jnp.sum(D) * d_theta)
    else:
        raise ValueError(f"spreading: expected 'cos2s' or 'isotropic', got {spec.spreading!r}")
    amp = jnp.sqrt(
        2 * von_karman_psd(omega, spec.length_scale)[:, None] * d_omega * D[None, :] * d_theta
    )
    return omega, theta, amp


def _coef(spec: WindSpec, phases):
    _, _, amp = spectral_grid(spec)
    return jnp.stack([amp * jnp.cos(phases), amp * jnp.sin(phases)])


def _raw(spec: WindSpec, coef, x):
    """The unstandardised sum nu~ at positions x (..., 2).

    The frequencies are equally spaced, ``Omega_i = Omega_0 + i dOmega``, so along each
    direction ``sum_i A_i cos(Omega_i p + phi_i) = Re(e^{i Omega_0 p} sum_i c_i z^i)`` with
    ``c_i = A_i e^{i phi_i}`` and ``z = e^{i dOmega p}``: a Horner recursion over the
    frequencies, two sin/cos pairs per direction instead of one cosine per term.
    """
    omega, theta, _ = spectral_grid(spec)
    proj = x[..., 0, None] * jnp.cos(theta) + x[..., 1, None] * jnp.sin(theta)  # (..., n_theta)
    step = omega[1] - omega[0] if spec.n_omega > 1 else 0.0
    zr, zi = jnp.cos(step * proj), jnp.sin(step * proj)
    pr = jnp.broadcast_to(coef[0, -1], proj.shape)
    pi = jnp.broadcast_to(coef[1, -1], proj.shape)
    for i in range(spec.n_omega - 2, -1, -1):
        pr, pi = pr * zr - pi * zi + coef[0, i], pr * zi + pi * zr + coef[1, i]
    a = omega[0] * proj
    return jnp.sum(pr * jnp.cos(a) - pi * jnp.sin(a), axis=-1)


def lattice(spec: WindSpec = WindSpec(), dtype=jnp.float32):
    """The standardisation lattice: ``spec.lattice ** 2`` positions (n, 2) (m) covering the
    domain, x_1 major (the fields' mean and std are exact there)."""
    g = jnp.linspace(0.0, spec.domain, spec.lattice, dtype=dtype)
    return jnp.stack(jnp.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)


def from_phases(phases, offset, scale, spec: WindSpec = WindSpec()) -> WindField:
    """The field with the given phases (n_omega, n_theta), standardised on the spec's lattice to
    mean ``offset`` and standard deviation ``scale``. Pure and unchecked (jit / vmap it); use
    :func:`sample` for a checked random draw."""
    dtype = phases.dtype
    coef = _coef(spec, phases)
    raw = jax.lax.map(lambda x: _raw(spec, coef, x), lattice(spec, dtype), batch_size=1024)
    return WindField(
        coef=coef,
        phases=phases,
        offset=jnp.asarray(offset, dtype),
        raw_mean=jnp.mean(raw),
        raw_std=jnp.std(raw),
        scale=jnp.asarray(scale, dtype),
    )


@functools.partial(jax.jit, static_argnames=("spec",))
def _sample(key, r_w, v, spec: WindSpec):
    dtype = jnp.result_type(float)
    phases = jax.random.uniform(key, (spec.n_omega, spec.n_theta), dtype, 0.0, 2 * math.pi)
    return from_phases(phases, r_w * v, 0.02 * v, spec)


def sample(key, r_w, *, v: float = 0.5, spec: WindSpec = WindSpec()) -> WindField:
    """Ch. 4, Sec. 4.5.1: draw a field with domain mean ``r_w v`` and standard deviation ``0.02 v``.

    Args:
      key: PRNG key (vmap over keys for a batch of fields).
      r_w: mean wind speed as a ratio of the robot speed, > 0 (may be traced).
      v: robot speed (m/s); the dissertation's boat has 0.5.
      spec: the spectral discretisation (static).

    Returns:
      ``WindField``.
    """
    if not isinstance(spec, WindSpec):
        raise ValueError(f"spec: expected a WindSpec, got {type(spec).__name__}")
    for name in ("n_omega", "n_theta", "lattice"):
        _checks.count(f"spec.{name}", getattr(spec, name), 2 if name == "lattice" else 1)
    if not 0 < spec.omega_min < spec.omega_max:
        raise ValueError(f"spec: expected 0 < omega_min < omega_max, got {spec[2:4]}")
    r_w = _checks.positive("r_w", r_w)
    v = float(_checks.positive("v", v))
    return _sample(key, r_w, v, spec)


def speed(field: WindField, x, spec: WindSpec = WindSpec()):
    """Ch. 4, Sec. 4.5.1: wind speed nu(x) along x_1 at positions x (..., 2) (m/s); one field
    (no batch axes)."""
    x = jnp.asarray(x)
    return field.offset + field.scale * (_raw(spec, field.coef, x) - field.raw_mean) / (
        field.raw_std
    )


def gradient(field: WindField, x, spec: WindSpec = WindSpec()):
    """``grad nu`` at positions x (..., 2): (..., 2), by automatic differentiation."""
    g = jax.grad(lambda p: speed(field, p, spec))
    flat = jnp.reshape(jnp.asarray(x), (-1, 2))
    return jax.vmap(g)(flat).reshape(jnp.shape(x))


def lipschitz(field: WindField, spec: WindSpec = WindSpec(), points: int = 101):
    """max ||grad nu||_2 over a ``points x points`` lattice of the domain (a Lipschitz estimate)."""
    g = jnp.linspace(0.0, spec.domain, points)
    x = jnp.stack(jnp.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
    return jnp.max(jnp.linalg.norm(gradient(field, x, spec), axis=-1))
