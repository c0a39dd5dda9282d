"""Type-II maximum likelihood: fit kernel hyperparameters and the noise variance by maximising
the LML.

Every kernel leaf (variances, length scales, constants) is positive, so the optimiser works on
``theta = log(leaf)`` and on ``log(noise_var)``; the objective is ``-log p(y | X, theta)``
(R&W 2006, Sec. 5.4.1, eq. 5.8). Any optax ``GradientTransformation`` can be passed; the
whole optimisation is one ``lax.scan`` (one compilation, any number of steps).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

from safejax.gp import exact
from safejax.gp.kernels import Kernel

__all__ = ["FitResult", "fit"]


class FitResult(NamedTuple):
    """Fitted hyperparameters."""

    kernel: Kernel  # kernel with fitted hyperparameters
    noise_var: jax.Array  # () fitted (or fixed) observation-noise variance
    lml: jax.Array  # (num_steps + 1,) LML before each step and after the last one


def fit(
    kernel,
    X,
    y,
    noise_var,
    *,
    mean=None,
    mask=None,
    optimizer: optax.GradientTransformation | None = None,
    num_steps: int = 200,
    fit_noise: bool = True,
) -> FitResult:
    """Maximise the log marginal likelihood over log-hyperparameters with optax.

    Args:
      kernel: initial kernel (its leaves are the hyperparameters, all > 0).
      X: (n, d) training inputs.
      y: (n,) observations.
      noise_var: initial (or fixed) scalar observation-noise variance (> 0).
      mean: prior mean (kept fixed), as in ``exact.condition``.
      mask: optional (n,) bool of valid rows.
      optimizer: an optax ``GradientTransformation``; default ``optax.adam(0.05)``.
      num_steps: number of optimiser steps (>= 1).
      fit_noise: if False the noise variance stays at its initial value.

    Returns:
      ``FitResult(kernel, noise_var, lml)`` with the LML trace (num_steps + 1,).
    """
    X, y, noise_vec, mean, mask = exact._validate(kernel, X, y, noise_var, mean, mask)
    if jnp.ndim(noise_var) != 0:
        raise ValueError(
            f"noise_var: expected a scalar for fitting, got shape {jnp.shape(noise_var)}"
        )
    if not isinstance(num_steps, int) or num_steps < 1:
        raise ValueError(f"num_steps: expected an int >= 1, got {num_steps!r}")
    if optimizer is None:
        optimizer = optax.adam(0.05)
    if not isinstance(optimizer, optax.GradientTransformation):
        raise ValueError(
            f"optimizer: expected an optax GradientTransformation, got {type(optimizer)}"
        )
    dtype = X.dtype
    params = {
        "kernel": jax.tree_util.tree_map(lambda v: jnp.log(jnp.asarray(v, dtype)), kernel),
        "log_noise_var": jnp.log(noise_vec[0]),
    }
    n = X.shape[0]

    def unpack(p):
        k = jax.tree_util.tree_map(jnp.exp, p["kernel"])
        return k, jnp.exp(p["log_noise_var"])

    def loss(p):
        k, s2 = unpack(p)
        return -exact._lml(k, X, y, jnp.full((n,), s2, dtype), mean, mask)

    def step(carry, _):
        p, opt_state = carry
        value, grads = jax.value_and_grad(loss)(p)
        if not fit_noise:
            grads = {**grads, "log_noise_var": jnp.zeros_like(grads["log_noise_var"])}
        updates, opt_state = optimizer.update(grads, opt_state, p)
        return (optax.apply_updates(p, updates), opt_state), -value

    @jax.jit
    def run(p):
        (p, _), trace = jax.lax.scan(step, (p, optimizer.init(p)), None, length=num_steps)
        return p, jnp.append(trace, -loss(p))

    p, trace = run(params)
    k, s2 = unpack(p)
    return FitResult(k, s2, trace)
