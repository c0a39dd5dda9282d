"""Prior mean functions as pytrees.

A mean function maps one input ``x`` of shape ``(d,)`` to a scalar. ``Zero`` and ``Constant``
are pytrees (``Constant.value`` is a leaf, so it can be fitted or vmapped); any other callable
``x -> scalar`` is accepted and wrapped in ``Function`` (the callable is static data).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from safejax import _checks

__all__ = ["Zero", "Constant", "Function", "as_mean", "evaluate"]


class Zero(NamedTuple):
    """Zero prior mean ``m(x) = 0``."""

    def __call__(self, x):
        return jnp.zeros((), jnp.asarray(x).dtype)


class Constant(NamedTuple):
    """Constant prior mean ``m(x) = value``."""

    value: Any  # () scalar

    def __call__(self, x):
        return jnp.asarray(self.value, jnp.result_type(jnp.asarray(x).dtype, self.value))


class Function:
    """Wraps a callable ``x (d,) -> scalar`` as a pytree with no leaves."""

    def __init__(self, fn):
        self.fn = fn

    def __call__(self, x):
        return self.fn(x)

    def __eq__(self, other):
        return isinstance(other, Function) and other.fn is self.fn

    def __hash__(self):
        return hash(self.fn)


jax.tree_util.register_pytree_node(Function, lambda f: ((), f.fn), lambda fn, _: Function(fn))


def as_mean(mean):
    """Normalise a user ``mean`` argument: None -> Zero(), number -> Constant, callable -> as is.

    Args:
      mean: None, a Python/array scalar, a mean pytree (Zero, Constant) or a callable.

    Returns:
      A callable pytree ``x (d,) -> scalar``.
    """
    if mean is None:
        return Zero()
    if isinstance(mean, (Zero, Constant, Function)):
        return mean
    if callable(mean):
        return Function(mean)
    try:
        value = _checks.as_array("mean", mean, ndim=0)
    except ValueError as err:
        raise ValueError(
            f"mean: expected None, a scalar or a callable x -> scalar, got {type(mean).__name__}"
        ) from err
    return Constant(value)


def evaluate(mean, X):
    """Mean at each row of ``X``: (n, d) -> (n,), in the dtype of ``X`` (or wider)."""
    values = jax.vmap(mean)(X)
    if values.shape != X.shape[:1]:
        raise ValueError(
            f"mean: expected a callable returning a scalar per point, got shape {values.shape[1:]}"
        )
    return values.astype(jnp.result_type(values, X))
