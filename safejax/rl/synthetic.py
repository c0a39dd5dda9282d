"""Ch. 5, Lemma 5.3.5: synthetic oracles with known basins to check the FedGen theory (spec 5.2).

The objective is a product of Gaussian wells, always in [0, 1] and nonconvex:

    eta(theta) = prod_m ( 1 - a_m exp(-||theta - c_m||^2 / (2 w_m^2)) ),   a_m in (0, 1)

Far from every well eta is ~1 (a plateau where ||grad eta|| < q: learners stop at once, the
"stuck" regime the Cloud rescues); well m has a minimum near ``c_m`` with value ~``1 - a_m``.
The gradient is ``grad eta = eta * sum_m a_m g_m (theta - c_m) / (w_m^2 f_m)`` with
``g_m = exp(.)`` and ``f_m = 1 - a_m g_m > 0``.

The oracle mimics Section 5.3.1 with fresh samples per call: ``y`` is the mean of N Bernoulli
``eta(theta)`` draws (bounded in [0, 1], so Hoeffding applies) and ``z = grad eta + N(0, s^2 I)``
(unbiased, Lemma 5.3.5, with ``E||z - grad eta||^2 = d s^2``, Assumption 5.3.4).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import erfinv

from safejax import _checks
from safejax.rl.fedgen import OracleOutput

__all__ = [
    "WellProblem",
    "make_problem",
    "two_wells",
    "eta",
    "grad_eta",
    "global_min",
    "make_oracle",
]


class WellProblem(NamedTuple):
    """A product-of-Gaussian-wells objective on R^d (NumPy float64 arrays; static data)."""

    centers: np.ndarray  # (M, d) well centres c_m
    depths: np.ndarray  # (M,) a_m in (0, 1)
    widths: np.ndarray  # (M,) w_m > 0


def make_problem(centers, depths, widths) -> WellProblem:
    """Validate and build a ``WellProblem``.

    Args:
      centers: (M, d) well centres.
      depths: (M,) values a_m in (0, 1); the well bottom is eta ~ 1 - a_m.
      widths: (M,) positive widths w_m.
    """
    c = _checks.host_array("centers", centers, ndim=2)
    a = _checks.host_array("depths", depths, ndim=1)
    w = _checks.host_array("widths", widths, ndim=1)
    if c.shape[0] == 0:
        raise ValueError(f"centers: expected at least one row, got shape {c.shape}")
    for name, arr in (("depths", a), ("widths", w)):
        if arr.shape[0] != c.shape[0]:
            raise ValueError(f"{name}: expected {c.shape[0]} entries, got shape {arr.shape}")
    if np.any(a <= 0) or np.any(a >= 1):
        raise ValueError(f"depths: expected values in (0, 1), got {a!r}")
    if np.any(w <= 0):
        raise ValueError(f"widths: expected values > 0, got {w!r}")
    return WellProblem(c, a, w)


def two_wells(dim: int = 1) -> WellProblem:
    """Default test problem in dimension ``dim`` (1 or 2): a local well (eta ~ 0.5) at -1.5 and
    a global one (eta* ~ 0.1) at +1.5 on the first axis, of widths 0.45 and 0.6 (equal curvature
    0.5 / 0.45^2 ~ 0.9 / 0.6^2, so L_grad ~ 2.5 and r <= 0.2)."""
    dim = _checks.count("dim", dim)
    if dim > 2:
        raise ValueError(f"dim: expected 1 or 2, got {dim!r}")
    c = np.zeros((2, dim))
    c[:, 0] = (-1.5, 1.5)
    return make_problem(c, [0.5, 0.9], [0.45, 0.6])


def _params(xp, problem, theta):
    if xp is np:
        return problem.centers, problem.depths, problem.widths
    return tuple(jnp.asarray(v, theta.dtype) for v in problem)


def _factors(xp, problem, theta):
    c, a, w = _params(xp, problem, theta)
    d2 = xp.sum((theta[..., None, :] - c) ** 2, axis=-1)  # (..., M)
    g = xp.exp(-d2 / (2.0 * w**2))
    return g, 1.0 - a * g


def eta(problem: WellProblem, theta):
    """eta(theta) in [0, 1]; theta (..., d) -> (...). Works on jax (traceable) or NumPy arrays."""
    xp = np if isinstance(theta, np.ndarray) else jnp
    _, f = _factors(xp, problem, theta)
    return xp.prod(f, axis=-1)


def grad_eta(problem: WellProblem, theta):
    """Analytic gradient of ``eta``; theta (..., d) -> (..., d)."""
    xp = np if isinstance(theta, np.ndarray) else jnp
    c, a, w = _params(xp, problem, theta)
    g, f = _factors(xp, problem, theta)
    coef = a * g / (w**2 * f)  # (..., M)
    diff = theta[..., None, :] - c  # (..., M, d)
    return xp.prod(f, axis=-1)[..., None] * xp.sum(coef[..., None] * diff, axis=-2)


def global_min(problem: WellProblem, n_iter: int = 200) -> tuple[np.ndarray, float]:
    """Global minimizer and value ``(theta*, eta*)`` (float64), by Newton's method from every
    well centre with finite-difference Hessians of the analytic gradient."""
    n_iter = _checks.count("n_iter", n_iter)
    best = (None, np.inf)
    d = problem.centers.shape[1]
    h = 1e-6
    for c in problem.centers:
        x = c.copy()
        for _ in range(n_iter):
            g = grad_eta(problem, x)
            hess = np.stack(
                [
                    (grad_eta(problem, x + h * e) - grad_eta(problem, x - h * e)) / (2 * h)
                    for e in np.eye(d)
                ],
                axis=1,
            )
            step = np.linalg.solve(0.5 * (hess + hess.T), g)
            x = x - step
            if np.max(np.abs(step)) < 1e-13:
                break
        v = float(eta(problem, x))
        if v < best[1]:
            best = (x, v)
    return best


def make_oracle(problem: WellProblem, n_samples: int, noise_std: float, fail_prob: float = 0.0):
    """Build ``oracle(theta (d,), sigma (d,), key) -> OracleOutput`` for FedGen.

    Args:
      problem: the objective.
      n_samples: N Bernoulli(eta(theta)) draws behind ``y`` (so b = hoeffding_bias(gamma, N)).
      noise_std: per-coordinate std s of the gradient noise; ``sigma_noise = s sqrt(d)``.
      fail_prob: probability that a call fails (``finite`` False, NaN ``y`` and ``z``), to
        exercise the non-finite path of FedGen.

    ``g_sigma`` is zero (the search std is not used here) and ``noise_var = d s^2``.
    """
    n = _checks.count("n_samples", n_samples)
    s = _checks.host_positive("noise_std", noise_std, allow_zero=True)
    p_fail = _checks.host_positive("fail_prob", fail_prob, allow_zero=True)
    if p_fail >= 1.0:
        raise ValueError(f"fail_prob: expected a value in [0, 1), got {fail_prob!r}")
    d = problem.centers.shape[1]

    def oracle(theta, sigma, key) -> OracleOutput:
        del sigma
        # one uniform draw on (-1, 1) feeds the Bernoulli trials, the Gaussian noise (inverse
        # CDF, as jax.random.normal does) and the failure coin
        lo = jnp.nextafter(jnp.asarray(-1.0, theta.dtype), jnp.asarray(0.0, theta.dtype))
        u = jax.random.uniform(key, (n + d + 1,), theta.dtype, minval=lo, maxval=1.0)
        y = jnp.mean((0.5 * (u[:n] + 1.0) < eta(problem, theta)).astype(theta.dtype))
        noise = math.sqrt(2.0) * erfinv(u[n : n + d])
        z = grad_eta(problem, theta) + s * noise
        fail = 0.5 * (u[n + d] + 1.0) < p_fail
        y = jnp.where(fail, jnp.nan, y)
        z = jnp.where(fail, jnp.nan, z)
        finite = jnp.isfinite(y) & jnp.all(jnp.isfinite(z))
        return OracleOutput(
            y, z, jnp.zeros_like(theta), jnp.asarray(d * s * s, theta.dtype), finite
        )

    return oracle
