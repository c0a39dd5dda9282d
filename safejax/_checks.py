"""Input validation at public boundaries.

Every public function of safejax checks its arguments here *before* tracing where it can, and
raises a ``ValueError`` that names the argument and says what was expected. Checks on values
(finiteness, signs) are only run on concrete arrays; under ``jit`` the values are tracers and
only shapes and dtypes are checked.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np


def is_concrete(x) -> bool:
    """True when ``x`` holds concrete values (not a tracer inside jit/vmap/grad)."""
    return not isinstance(x, jax.core.Tracer)


def as_array(name: str, x, *, ndim: int | Sequence[int] | None = None, finite: bool = True):
    """Convert ``x`` to a jax array and check its rank and (when concrete) finiteness.

    Args:
      name: argument name used in the error message.
      x: array-like.
      ndim: required rank, or a sequence of allowed ranks.
      finite: if True, concrete non-finite values raise.

    Returns:
      ``jnp.asarray(x)``.
    """
    try:
        arr = jnp.asarray(x)
    except TypeError as err:
        raise ValueError(f"{name}: expected an array, got {type(x).__name__}") from err
    if ndim is not None:
        allowed = (ndim,) if isinstance(ndim, int) else tuple(ndim)
        if arr.ndim not in allowed:
            want = " or ".join(str(a) for a in allowed)
            raise ValueError(f"{name}: expected a {want}-d array, got shape {arr.shape}")
    if finite and is_concrete(arr) and arr.size and jnp.issubdtype(arr.dtype, jnp.inexact):
        if not bool(np.all(np.isfinite(np.asarray(arr)))):
            raise ValueError(f"{name}: contains non-finite values (nan or inf)")
    return arr


def stochastic_rows(name: str, x, what: str = "rows"):
    """``x`` unchanged; when concrete, ``ValueError`` unless its entries are >= 0 and its
    last-axis sums are 1 (to 1e-5): a batch of probability vectors."""
    if is_concrete(x):
        vals = np.asarray(x, dtype=np.float64)
        if vals.size and vals.min() < 0:
            raise ValueError(f"{name}: expected probabilities >= 0, got min {vals.min()!r}")
        sums = vals.sum(-1)
        if not np.allclose(sums, 1.0, rtol=0.0, atol=1e-5):
            raise ValueError(
                f"{name}: expected {what} summing to 1, got sums in "
                f"[{sums.min()!r}, {sums.max()!r}]"
            )
    return x


def positive(name: str, x, *, allow_zero: bool = False):
    """Check that a (possibly array) value is > 0 (or >= 0) when concrete; return it as array."""
    arr = as_array(name, x)
    if is_concrete(arr) and arr.size:
        vals = np.asarray(arr)
        bad = np.any(vals < 0) if allow_zero else np.any(vals <= 0)
        if bad:
            rel = ">= 0" if allow_zero else "> 0"
            raise ValueError(f"{name}: expected values {rel}, got min {vals.min()!r}")
    return arr


def in_range(name: str, x, lo: float, hi: float, *, lo_open=False, hi_open=False):
    """Check lo <= x <= hi (with optional open ends) for a concrete scalar or array."""
    arr = as_array(name, x)
    if is_concrete(arr) and arr.size:
        vals = np.asarray(arr)
        ok_lo = np.all(vals > lo) if lo_open else np.all(vals >= lo)
        ok_hi = np.all(vals < hi) if hi_open else np.all(vals <= hi)
        if not (ok_lo and ok_hi):
            lb = "(" if lo_open else "["
            rb = ")" if hi_open else "]"
            raise ValueError(f"{name}: expected values in {lb}{lo}, {hi}{rb}, got {vals!r}")
    return arr


def same_leading(name_a: str, a, name_b: str, b, axis_a: int = 0, axis_b: int = 0):
    """Check that two arrays agree on a dimension (e.g. X rows and y length)."""
    if a.shape[axis_a] != b.shape[axis_b]:
        raise ValueError(
            f"{name_b}: expected {a.shape[axis_a]} entries along axis {axis_b} to match "
            f"{name_a} (shape {a.shape}), got shape {b.shape}"
        )


def nonempty(name: str, x):
    """Check that an array has at least one row."""
    if x.shape[0] == 0:
        raise ValueError(f"{name}: expected at least one row, got shape {x.shape}")
    return x


def jitter(dtype) -> float:
    """Diagonal jitter tied to the dtype: ~1e-6 relative in float32, ~1e-12 in float64."""
    eps = float(jnp.finfo(dtype).eps)
    return 10.0 * eps if jnp.dtype(dtype) == jnp.float32 else 1e4 * eps


def count(name: str, value, minimum: int = 1) -> int:
    """Check a Python integer option (a size, a count) is an int >= ``minimum``; return it."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name}: expected an int >= {minimum}, got {value!r}")
    return int(value)


def host_array(name: str, x, ndim=None) -> np.ndarray:
    """``x`` as a finite float64 NumPy array of rank ``ndim`` (host-side validation).

    ``as_array`` goes through jnp and would round to float32 when x64 is off.
    """
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}: expected a float array, got {type(x).__name__}") from err
    if ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name}: expected a {ndim}-d array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: contains non-finite values (nan or inf)")
    return arr


def host_positive(name: str, x, *, allow_zero: bool = False) -> float:
    """``x`` as a Python float, checked ``> 0`` (or ``>= 0``)."""
    try:
        v = float(x)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}: expected a number, got {type(x).__name__}") from err
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        rel = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name}: expected a finite value {rel}, got {x!r}")
    return v
