"""MLP control policy of the FedGen navigation experiment (thesis §5.5.1).

The policy ``pi_theta`` maps an observation ``(obs_size,)`` (24 in the experiment:
``[x1, x2, sin x3, cos x3, h_1..h_20]``) to an action ``(out,)`` through a flax linen MLP::

    Dense(20) - ReLU - Dense(20) - ReLU - Dense(20) - ReLU - Dense(1)

so ``n_theta = 24*20+20 + 20*20+20 + 20*20+20 + 20*1+1 = 500 + 420 + 420 + 21 = 1361``.
Parameters live as one flat vector ``theta (n_theta,)`` (the NES search space of
:mod:`safejax.rl.es`), flattened with ``jax.flatten_util.ravel_pytree``. For fewer than 11
layers that order is, layer by layer, the bias and then the row-major kernel ``(d_in, d_out)``::

    theta = [b_0, vec(W_0), b_1, vec(W_1), ..., b_L, vec(W_L)]

Initialization (the thesis is silent), ``init="lecun"`` (default): hidden kernels LeCun-normal
(variance 1 / fan-in, flax's default), the output kernel ``U(-init_scale, init_scale)`` with
``init_scale = 0`` by default, biases 0. The initial policy then outputs exactly 0 — it drives
straight, which is what the Init rows of Table 5.2 require (spec ch5 §4.9.3 fact 4) — while a
perturbation of the output layer already changes the action, so NES has a signal from the first
iteration. (The reference
code's U(-0.02, 0.02) on every layer also drives straight, but through three hidden layers it
makes the output, and every perturbation of it, vanish: ES then barely moves; choices D4.)
``init="uniform"`` is that reference initialization: every kernel ``U(-init_scale, init_scale)``,
biases 0 — the code's own one-hidden-layer network (``rl.nav.NETWORKS["code"]``) uses it.

The flax module and the unravel function are built once per :class:`PolicySpec` and cached, so
:func:`apply` does no per-call construction and is cheap under ``vmap`` over ``(theta, obs)``.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from safejax import _checks

__all__ = ["PolicySpec", "n_params", "init", "apply", "unravel", "ravel"]


INITS = ("lecun", "uniform")


class PolicySpec(NamedTuple):
    """Architecture of the MLP policy (hashable, static under jit)."""

    obs_size: int = 24  # input size
    hidden: tuple = (20, 20, 20)  # hidden layer widths, ReLU after each
    out: int = 1  # output size (no output activation)
    init_scale: float = 0.0  # output kernel ~ U(-init_scale, init_scale); hidden LeCun-normal
    init: str = "lecun"  # "lecun" (hidden LeCun-normal) | "uniform" (every kernel U(+-init_scale))


class _MLP(nn.Module):
    """Dense-ReLU stack with a linear output layer."""

    features: tuple  # widths of all Dense layers, the last one is the output
    init_scale: float
    uniform: bool = False  # every kernel U(-init_scale, init_scale), not only the head

    @nn.compact
    def __call__(self, x):
        scale = self.init_scale

        def head_init(key, shape, dtype=jnp.float32):
            return jax.random.uniform(key, shape, dtype, -scale, scale)

        hidden_init = head_init if self.uniform else nn.initializers.lecun_normal()
        for width in self.features[:-1]:
            x = nn.relu(nn.Dense(width, kernel_init=hidden_init)(x))
        return nn.Dense(self.features[-1], kernel_init=head_init)(x)


class _Model(NamedTuple):
    module: _MLP
    unravel: Any  # theta (n,) -> variables pytree (dtype-polymorphic)
    treedef: Any
    shapes: tuple
    n: int


def _check_spec(spec) -> PolicySpec:
    if not isinstance(spec, PolicySpec):
        raise ValueError(f"spec: expected a PolicySpec, got {type(spec).__name__}")
    _checks.count("spec.obs_size", spec.obs_size)
    _checks.count("spec.out", spec.out)
    if not isinstance(spec.hidden, tuple):
        raise ValueError(f"spec.hidden: expected a tuple of ints, got {spec.hidden!r}")
    for width in spec.hidden:
        _checks.count("spec.hidden", width)
    _checks.host_positive("spec.init_scale", spec.init_scale, allow_zero=True)
    if spec.init not in INITS:
        raise ValueError(f"spec.init: expected one of {INITS}, got {spec.init!r}")
    return spec


def _model(spec) -> _Model:
    """Module and unravel function for ``spec`` (validated, then cached)."""
    return _build(_check_spec(spec))


@functools.lru_cache(maxsize=64)
def _build(spec: PolicySpec) -> _Model:
    """Built once per spec; the template is concrete even when first called inside a trace."""
    module = _MLP(
        features=tuple(spec.hidden) + (spec.out,),
        init_scale=float(spec.init_scale),
        uniform=spec.init == "uniform",
    )
    abstract = jax.eval_shape(module.init, jax.random.PRNGKey(0), jnp.zeros((spec.obs_size,)))
    with jax.ensure_compile_time_eval():
        template = jax.tree.map(lambda s: np.zeros(s.shape, np.float32), abstract)
        flat, unravel_fn = ravel_pytree(template)
    leaves, treedef = jax.tree.flatten(template)
    shapes = tuple(leaf.shape for leaf in leaves)
    return _Model(module, unravel_fn, treedef, shapes, int(flat.size))


def n_params(spec: PolicySpec = PolicySpec()) -> int:
    """Number of policy parameters ``n_theta`` (1361 for the default spec)."""
    return _model(spec).n


def _check_theta(theta, model: _Model):
    theta = _checks.as_array("theta", theta, ndim=1, finite=False)
    if theta.shape[0] != model.n:
        raise ValueError(f"theta: expected shape ({model.n},), got shape {theta.shape}")
    if not jnp.issubdtype(theta.dtype, jnp.inexact):
        raise ValueError(f"theta: expected a float array, got dtype {theta.dtype}")
    return theta


def init(spec: PolicySpec, key) -> jax.Array:
    """Initial flat parameters ``theta (n_theta,)`` (float32).

    ``spec.init == "lecun"``: hidden kernels LeCun-normal, the output kernel
    ``U(-init_scale, init_scale)`` (0 by default: the initial policy drives straight);
    ``"uniform"``: every kernel ``U(-init_scale, init_scale)``; biases 0 (see the module doc).
    Draw one key per learner for independent ``theta_0`` (Theorem 5.3.7).
    """
    model = _model(spec)
    variables = model.module.init(key, jnp.zeros((spec.obs_size,), jnp.float32))
    return ravel_pytree(variables)[0]


def unravel(spec: PolicySpec, theta) -> Any:
    """Flat ``theta (n_theta,)`` -> flax variables ``{"params": {"Dense_i": {"bias", "kernel"}}}``.

    The result can be passed to ``flax`` ``module.apply``; leaves keep the dtype of ``theta``.
    """
    model = _model(spec)
    return model.unravel(_check_theta(theta, model))


def ravel(spec: PolicySpec, params) -> jax.Array:
    """Flax variables (as returned by :func:`unravel`) -> flat ``theta (n_theta,)``."""
    model = _model(spec)
    leaves, treedef = jax.tree.flatten(params)
    shapes = tuple(jnp.shape(leaf) for leaf in leaves)
    if treedef != model.treedef or shapes != model.shapes:
        raise ValueError(
            f"params: expected the variables pytree of {spec} with leaf shapes {model.shapes}, "
            f"got structure {treedef} with leaf shapes {shapes}"
        )
    return ravel_pytree(params)[0]


def apply(spec: PolicySpec, theta, obs) -> jax.Array:
    """Policy output ``pi_theta(obs)``.

    Args:
      spec: the architecture.
      theta: ``(n_theta,)`` flat parameters.
      obs: ``(..., obs_size)`` observations; leading axes are batch axes.

    Returns:
      ``(..., out)`` raw network outputs (the environment maps them to a steering command).
    """
    model = _model(spec)
    theta = _check_theta(theta, model)
    obs = _checks.as_array("obs", obs, finite=False)
    if obs.ndim == 0 or obs.shape[-1] != spec.obs_size:
        raise ValueError(f"obs: expected shape (..., {spec.obs_size}), got shape {obs.shape}")
    if not jnp.issubdtype(obs.dtype, jnp.inexact):
        obs = obs.astype(theta.dtype)
    return model.module.apply(model.unravel(theta), obs)
