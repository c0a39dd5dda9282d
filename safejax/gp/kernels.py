"""Covariance functions (kernels) as pytrees.

Each kernel is written for ONE pair of points, ``kernel.evaluate(x, x2)`` with ``x, x2`` of
shape ``(d,)``, and the library vmaps it: ``kernel.matrix(X1, X2)`` gives the ``(n1, n2)``
Gram matrix and ``kernel.diag(X)`` its diagonal ``(n,)``. Kernels are pytrees whose leaves are
the hyperparameters, so they pass through ``jit``, ``vmap`` and ``grad``; ``k1 + k2``,
``k1 * k2`` and ``c * k`` build sums, products and scaled kernels.

Stationary kernels (Rasmussen & Williams 2006, eqs. 4.9 and 4.17), with the scaled distance
``r = |(x - x') / lengthscale|`` (``lengthscale`` a scalar or a ``(d,)`` ARD vector):

* ``RBF``:      ``variance * exp(-r^2 / 2)``
* ``Matern32``: ``variance * (1 + sqrt(3) r) exp(-sqrt(3) r)``
* ``Matern52``: ``variance * (1 + sqrt(5) r + 5 r^2 / 3) exp(-sqrt(5) r)``

A new stationary kernel subclasses :class:`Stationary` and defines only ``profile(r2)``, the
correlation as a function of ``r^2`` with ``profile(0) = 1``; it then has ``evaluate``,
``matrix``, ``diag`` and ``of_sqdist``, and every algorithm that takes a kernel object (the
exact, streaming and recursive GPs, LiDGPR, the surface and toy models) accepts it::

    class Cauchy(kernels.Stationary):
        def profile(self, r2):
            return 1.0 / (1.0 + r2)

Hyperparameters are validated (> 0) when the kernel is built from concrete values. Rebuilding
a kernel from its leaves (``jax.tree_util.tree_unflatten``, as jit/vmap/grad do) skips the
checks, so tracers and sentinels pass through.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from safejax import _checks

__all__ = ["Kernel", "Stationary", "RBF", "Matern32", "Matern52", "Constant", "Sum", "Product"]


class Kernel:
    """Base class: subclasses set ``_fields`` (pytree children) and implement ``evaluate``."""

    _fields: tuple[str, ...] = ()

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        jax.tree_util.register_pytree_node(cls, cls._flatten, cls._unflatten)

    def _flatten(self):
        return tuple(getattr(self, f) for f in self._fields), None

    @classmethod
    def _unflatten(cls, aux, children):
        del aux
        obj = object.__new__(cls)
        for name, value in zip(cls._fields, children, strict=True):
            object.__setattr__(obj, name, value)
        return obj

    def __setattr__(self, name, value):
        raise AttributeError(f"{type(self).__name__} is immutable; build a new kernel instead")

    def _set(self, **values):
        for name, value in values.items():
            object.__setattr__(self, name, value)

    def replace(self, **values) -> Kernel:
        """A copy with some hyperparameters replaced, e.g. ``k.replace(variance=2.0)``.

        Concrete numbers are checked (> 0); traced ones pass through unchecked, as when jit /
        vmap / grad rebuild a kernel from its leaves, so ``replace`` works inside a ``vmap``
        over a hyperparameter.

        Raises:
          ValueError: a name that is not a hyperparameter of this kernel, or a value <= 0.
        """
        unknown = sorted(set(values) - set(self._fields))
        if unknown:
            raise ValueError(
                f"{unknown[0]}: not a hyperparameter of {type(self).__name__}, "
                f"expected one of {self._fields}"
            )
        for name, value in values.items():
            if not isinstance(value, Kernel):
                _checks.positive(name, value)
        children = [values.get(f, getattr(self, f)) for f in self._fields]
        return type(self)._unflatten(None, children)

    def __repr__(self):
        args = ", ".join(f"{f}={getattr(self, f)!r}" for f in self._fields)
        return f"{type(self).__name__}({args})"

    def evaluate(self, x, x2):
        """Kernel value for one pair of points.

        Args:
          x: (d,) first input.
          x2: (d,) second input.

        Returns:
          Scalar ``k(x, x2)``.
        """
        raise NotImplementedError

    def matrix(self, X1, X2):
        """Gram matrix ``K[i, j] = k(X1[i], X2[j])``: (n1, d), (n2, d) -> (n1, n2)."""
        row = jax.vmap(self.evaluate, in_axes=(None, 0))
        return jax.vmap(row, in_axes=(0, None))(X1, X2)

    def diag(self, X):
        """Diagonal ``k(X[i], X[i])``: (n, d) -> (n,)."""
        return jax.vmap(lambda x: self.evaluate(x, x))(X)

    def __call__(self, X1, X2=None):
        """``kernel(X1, X2)`` is ``matrix(X1, X2)``; ``kernel(X1)`` is ``matrix(X1, X1)``."""
        return self.matrix(X1, X1 if X2 is None else X2)

    def __add__(self, other):
        return Sum(self, _as_kernel(other))

    def __radd__(self, other):
        return Sum(_as_kernel(other), self)

    def __mul__(self, other):
        return Product(self, _as_kernel(other))

    def __rmul__(self, other):
        return Product(_as_kernel(other), self)


def _param(name: str, value, ndim):
    """Validate a positive hyperparameter.

    Python and NumPy values are kept as they are (not converted to a jax array), so that they
    take the dtype of the inputs at evaluation time instead of the default dtype at build time.
    """
    checked = _checks.positive(name, _checks.as_array(name, value, ndim=ndim))
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name}: expected a positive number, got a bool")
    if isinstance(value, (int, float, np.generic)):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.astype(np.result_type(value, np.float32))
    return checked


def _as_kernel(value) -> Kernel:
    if isinstance(value, Kernel):
        return value
    return Constant(value)


class Constant(Kernel):
    """Constant kernel ``k(x, x') = value`` (value > 0); ``c * k`` uses it for scaling."""

    _fields = ("value",)

    def __init__(self, value):
        self._set(value=_param("value", value, 0))

    def evaluate(self, x, x2):
        return jnp.asarray(self.value, jnp.result_type(x, x2, self.value))


class _Combination(Kernel):
    """``op(k1(x, x'), k2(x, x'))`` for an elementwise ``op`` (shared by Sum and Product)."""

    _fields = ("k1", "k2")

    @staticmethod
    def op(a, b):
        raise NotImplementedError

    def __init__(self, k1: Kernel, k2: Kernel):
        for name, k in (("k1", k1), ("k2", k2)):
            if not isinstance(k, Kernel):
                raise ValueError(f"{name}: expected a Kernel, got {type(k).__name__}")
        self._set(k1=k1, k2=k2)

    def evaluate(self, x, x2):
        return self.op(self.k1.evaluate(x, x2), self.k2.evaluate(x, x2))

    def matrix(self, X1, X2):
        return self.op(self.k1.matrix(X1, X2), self.k2.matrix(X1, X2))


class Sum(_Combination):
    """Sum kernel ``k1(x, x') + k2(x, x')``."""

    op = staticmethod(jnp.add)


class Product(_Combination):
    """Product kernel ``k1(x, x') * k2(x, x')``."""

    op = staticmethod(jnp.multiply)


_UNROLL_MAX_DIM = 32


class Stationary(Kernel):
    """Stationary kernel ``variance * profile(r^2)`` of the scaled squared distance
    ``r^2 = |(x - x') / lengthscale|^2``: the base of a new kernel.

    Subclass it and define ``profile(r2)`` (elementwise, ``profile(0) = 1``); the constructor,
    ``evaluate``, the vectorised ``matrix``, ``diag`` and ``of_sqdist`` come with it.

    Args:
      variance: signal variance ``k(x, x)`` (> 0), scalar.
      lengthscale: scalar or (d,) per-dimension (ARD) length scale (> 0).
    """

    _fields = ("variance", "lengthscale")

    def __init__(self, variance=1.0, lengthscale=1.0):
        self._set(
            variance=_param("variance", variance, 0),
            lengthscale=_param("lengthscale", lengthscale, (0, 1)),
        )

    def profile(self, r2):
        """Correlation as a function of the scaled squared distance ``r2`` (elementwise), with
        ``profile(0) = 1``; the one method a subclass defines."""
        raise NotImplementedError

    def evaluate(self, x, x2):
        diff = (jnp.asarray(x) - jnp.asarray(x2)) / self.lengthscale
        return self.variance * self.profile(jnp.sum(diff * diff))

    def matrix(self, X1, X2):
        # Same value as the vmapped ``evaluate``, computed as a sum over input dimensions of
        # (n1, n2) planes: exact (no |a|^2 + |b|^2 - 2ab cancellation) and much faster on CPU
        # than a reduction over a short minor axis. Wide inputs fall back to the vmap.
        d = X1.shape[-1]
        if d > _UNROLL_MAX_DIM:
            return super().matrix(X1, X2)
        ls = jnp.broadcast_to(jnp.asarray(self.lengthscale), (d,))
        r2 = None
        for i in range(d):
            diff = (X1[:, i, None] - X2[None, :, i]) / ls[i]
            r2 = diff * diff if r2 is None else r2 + diff * diff
        return self.variance * self.profile(r2)

    def diag(self, X):
        # profile(0) = 1 for every stationary kernel (the subclass contract).
        return self.variance * jnp.ones(X.shape[:1], X.dtype)

    def of_sqdist(self, d2):
        """The kernel as a function of squared Euclidean distances ``d2`` (any shape):
        ``variance * profile(d2 / lengthscale^2)`` elementwise (isotropic lengthscale only).

        Raises:
          ValueError: an ARD (per-dimension) lengthscale, for which a distance alone does not
            determine the kernel.
        """
        if jnp.ndim(self.lengthscale) != 0:
            raise ValueError(
                "lengthscale: of_sqdist needs a scalar lengthscale, got shape "
                f"{jnp.shape(self.lengthscale)}"
            )
        return self.variance * self.profile(jnp.asarray(d2) / self.lengthscale**2)


def _safe_sqrt(r2):
    """sqrt with a zero (not nan) gradient at 0."""
    pos = r2 > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, r2, 1.0)), 0.0)


class RBF(Stationary):
    """Squared-exponential kernel ``variance * exp(-|x - x'|^2 / (2 lengthscale^2))``.

    Args:
      variance: signal variance (> 0), scalar.
      lengthscale: scalar or (d,) per-dimension (ARD) length scale (> 0).
    """

    def profile(self, r2):
        return jnp.exp(-0.5 * r2)


class Matern32(Stationary):
    """Matern nu = 3/2 kernel ``variance * (1 + sqrt(3) r) exp(-sqrt(3) r)`` (R&W eq. 4.17).

    Args:
      variance: signal variance (> 0), scalar.
      lengthscale: scalar or (d,) per-dimension (ARD) length scale (> 0).
    """

    def profile(self, r2):
        s = jnp.sqrt(3.0) * _safe_sqrt(r2)
        return (1.0 + s) * jnp.exp(-s)


class Matern52(Stationary):
    """Matern nu = 5/2 kernel ``variance * (1 + sqrt(5) r + 5 r^2 / 3) exp(-sqrt(5) r)``.

    Args:
      variance: signal variance (> 0), scalar.
      lengthscale: scalar or (d,) per-dimension (ARD) length scale (> 0).
    """

    def profile(self, r2):
        s = jnp.sqrt(5.0) * _safe_sqrt(r2)
        return (1.0 + s + s * s / 3.0) * jnp.exp(-s)
