"""Fixed-capacity streaming exact GP: add one observation in O(capacity^2), no refit.

The state keeps a buffer of ``capacity`` slots. Slots ``0 .. count-1`` hold data; the others
are padding, handled exactly as the ``mask`` of ``exact.condition``: the padded
``K_y = where(m_i m_j, K, 0) + diag(where(m, noise_var, 1))`` has the lower Cholesky factor ``L``
whose valid block is the Cholesky factor of the data and whose padded block is the identity.

Appending ``(x, y)`` at slot ``i = count`` grows the factor by one row (bordered Cholesky):

* ``l = L \\ k(X, x)``  (zero on padded slots), ``d = sqrt(k(x, x) + noise_var - l^T l)``
* row ``i`` of ``L`` becomes ``[l^T, d, 0 ...]``
* the whitened residual ``v = L \\ (y - m(X))`` gains ``v_i = (y - m(x) - l^T v) / d``

so ``alpha = L^T \\ v``. Optional tracked test points ``Xs`` keep ``V_s = L \\ k(X, Xs)``, which
gains the row ``w = (k(x, Xs) - l^T V_s) / d``; then ``mean(Xs) += w v_i`` and
``var(Xs) -= w^2`` in O(capacity * m) per append, without any O(n^2 m) re-prediction.

The factor is stored transposed (``R = L^T``, row-major) and exposed as ``state.L``: LAPACK's
triangular solve reads ``R`` as the column-major ``L`` without copying, so an append never
moves the O(capacity^2) factor. Without donation every append still copies the whole state
(factor and ``V_s``, O(capacity^2 + capacity m) memory traffic, several times the update
itself); donate the state so that XLA updates its buffers in place (CPU included)::

    step = jax.jit(streaming.append, donate_argnums=0)
    state = step(state, x, y)  # the old ``state`` is consumed; use only the returned one

(``extend`` scans inside one jitted call, so its carry is updated in place already).

All shapes are fixed, so ``append`` compiles once for every ``count``. Appending to a full
buffer raises ``ValueError`` when ``count`` is concrete (and in checked mode,
``safejax.checked``); under ``jit`` otherwise the observation is dropped and ``overflow``
becomes True.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl

from safejax import _checks
from safejax.gp import exact
from safejax.gp import means as _means

__all__ = ["StreamState", "init", "append", "extend", "posterior", "predict"]


class StreamState(NamedTuple):
    """State of a streaming exact GP with ``capacity`` slots."""

    kernel: Any  # prior covariance (Kernel pytree)
    mean: Any  # prior mean pytree, x (d,) -> ()
    X: jax.Array  # (cap, d) inputs, zero on empty slots
    y: jax.Array  # (cap,) observations, zero on empty slots
    noise_var: jax.Array  # (cap,) observation-noise variance per slot
    R: jax.Array  # (cap, cap) upper Cholesky factor R = L^T of the padded K_y = L L^T
    v: jax.Array  # (cap,) L^{-1} (y - m(X)), zero on empty slots
    count: jax.Array  # () int32 number of filled slots
    mask: jax.Array  # (cap,) bool filled slots
    overflow: jax.Array  # () bool, True once an append hit a full buffer (under jit)
    Xs: jax.Array | None  # (m, d) tracked test points, or None
    Vs: jax.Array | None  # (cap, m) L^{-1} k(X, Xs), or None
    mean_s: jax.Array | None  # (m,) posterior mean at Xs, or None
    var_s: jax.Array | None  # (m,) posterior variance of f at Xs, or None

    @property
    def L(self):
        """(cap, cap) lower Cholesky factor of the padded K_y (a transposed view of ``R``)."""
        return self.R.T


def init(
    kernel, capacity: int, dim: int, noise_var, *, mean=None, dtype=None, test_points=None
) -> StreamState:
    """Empty streaming GP.

    Args:
      kernel: prior covariance (``safejax.gp.kernels.Kernel``).
      capacity: number of slots (static int >= 1).
      dim: input dimension d (static int >= 1).
      noise_var: observation-noise variance (> 0), scalar.
      mean: prior mean, as in ``exact.condition``.
      dtype: floating dtype of the buffers (default: jax's default float).
      test_points: optional (m, d) inputs whose posterior is kept up to date by ``append``.

    Returns:
      A ``StreamState`` with ``count == 0``.
    """
    exact._check_kernel(kernel)
    for name, value in (("capacity", capacity), ("dim", dim)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"{name}: expected an int >= 1, got {value!r}")
    dtype = jnp.asarray(1.0).dtype if dtype is None else jnp.dtype(dtype)
    if not jnp.issubdtype(dtype, jnp.floating):
        raise ValueError(f"dtype: expected a floating dtype, got {dtype}")
    noise_var = _checks.positive("noise_var", _checks.as_array("noise_var", noise_var, ndim=0))
    mean = _means.as_mean(mean)
    cap = capacity
    Xs = Vs = mean_s = var_s = None
    if test_points is not None:
        Xs = exact._check_test_inputs("test_points", test_points, dim).astype(dtype)
        Vs = jnp.zeros((cap, Xs.shape[0]), dtype)
        mean_s = _means.evaluate(mean, Xs).astype(dtype)
        var_s = kernel.diag(Xs).astype(dtype)
    return StreamState(
        kernel=kernel,
        mean=mean,
        X=jnp.zeros((cap, dim), dtype),
        y=jnp.zeros((cap,), dtype),
        noise_var=jnp.full((cap,), noise_var, dtype),
        R=jnp.eye(cap, dtype=dtype),
        v=jnp.zeros((cap,), dtype),
        count=jnp.zeros((), jnp.int32),
        mask=jnp.zeros((cap,), bool),
        overflow=jnp.zeros((), bool),
        Xs=Xs,
        Vs=Vs,
        mean_s=mean_s,
        var_s=var_s,
    )


@jax.jit
def _append(state: StreamState, x, y) -> StreamState:
    """Bordered-Cholesky append (no validation; traceable)."""
    cap = state.X.shape[0]
    full = state.count >= cap
    i = jnp.minimum(state.count, cap - 1)
    k = jnp.where(state.mask, state.kernel.matrix(state.X, x[None])[:, 0], 0.0)
    # R is stored (R = L^T): LAPACK sees L = R.T column-major without copying the factor.
    l = jsl.solve_triangular(state.R.T, k, lower=True)
    schur = state.kernel.evaluate(x, x) + state.noise_var[i] - jnp.dot(l, l)
    # Exactly, schur = k(x,x) - k^T K_y^{-1} k + noise_var >= noise_var; clamp round-off below it.
    d = jnp.sqrt(jnp.maximum(schur, state.noise_var[i]))
    v_i = (y - state.mean(x) - jnp.dot(l, state.v)) / d

    def put(buf, row):
        return buf.at[i].set(jnp.where(full, buf[i], row))

    new = state._replace(
        X=put(state.X, x),
        y=put(state.y, y),
        R=state.R.at[:, i].set(jnp.where(full, state.R[:, i], l.at[i].set(d))),
        v=put(state.v, v_i),
        mask=put(state.mask, True),
        count=state.count + jnp.where(full, 0, 1).astype(state.count.dtype),
        overflow=state.overflow | full,
    )
    if state.Xs is not None:
        ks = state.kernel.matrix(x[None], state.Xs)[0]
        w = (ks - l @ state.Vs) / d
        new = new._replace(
            Vs=put(state.Vs, w),
            mean_s=jnp.where(full, state.mean_s, state.mean_s + w * v_i),
            var_s=jnp.where(full, state.var_s, jnp.maximum(state.var_s - w * w, 0.0)),
        )
    return new


def _check_state(state):
    if not isinstance(state, StreamState):
        raise ValueError(f"state: expected a StreamState, got {type(state).__name__}")


def append(state: StreamState, x, y) -> StreamState:
    """Add one observation in O(capacity^2) (+ O(capacity m) with tracked test points).

    Args:
      state: a ``StreamState``.
      x: (d,) input.
      y: () observation.

    Returns:
      The updated state (``count + 1``).

    Raises:
      ValueError: on a full buffer when ``state.count`` is concrete or in checked mode.
    """
    _check_state(state)
    cap, dim = state.X.shape
    x = _checks.as_array("x", x, ndim=1).astype(state.X.dtype)
    if x.shape[0] != dim:
        raise ValueError(f"x: expected shape ({dim},), got {x.shape}")
    y = _checks.as_array("y", y, ndim=0).astype(state.y.dtype)
    _checks.check("state", state.count < cap, f"buffer is full (capacity {cap}); cannot append")
    return _append(state, x, y)


def extend(state: StreamState, X, y) -> StreamState:
    """Append the rows of ``X`` and ``y`` one by one (a ``lax.scan`` over ``append``).

    Args:
      state: a ``StreamState``.
      X: (b, d) inputs.
      y: (b,) observations.

    Returns:
      The updated state (``count + b``).
    """
    _check_state(state)
    cap, dim = state.X.shape
    X = _checks.as_array("X", X, ndim=2).astype(state.X.dtype)
    if X.shape[1] != dim:
        raise ValueError(f"X: expected {dim} columns, got shape {X.shape}")
    y = _checks.as_array("y", y, ndim=1).astype(state.y.dtype)
    _checks.same_leading("X", X, "y", y)
    _checks.check(
        "X",
        state.count + X.shape[0] <= cap,
        f"{X.shape[0]} rows do not fit: {{}} of {cap} slots are used",
        state.count,
    )

    return _extend(state, X, y)


@jax.jit
def _extend(state, X, y):
    def body(s, xy):
        return _append(s, *xy), None

    return jax.lax.scan(body, state, (X, y))[0]


def posterior(state: StreamState) -> exact.Posterior:
    """The state as an ``exact.Posterior`` (alpha = L^T \\ v), usable by ``exact.predict``."""
    _check_state(state)
    return _posterior(state)


@jax.jit
def _posterior(state):
    alpha = jsl.solve_triangular(state.L, state.v, lower=True, trans="T")
    jitter = jnp.zeros((), state.L.dtype)  # the rank-one updates add none
    return exact.Posterior(
        state.kernel, state.mean, state.X, state.L, alpha, state.noise_var, state.mask, jitter
    )


def predict(state: StreamState, Xs=None, full_cov: bool = False):
    """Posterior mean and (co)variance of f.

    Args:
      state: a ``StreamState``.
      Xs: (m, d) test inputs; None returns the tracked ``(mean_s, var_s)`` in O(m).
      full_cov: as in ``exact.predict`` (not available for the tracked points).

    Returns:
      ``(mean (m,), var (m,))`` or ``(mean (m,), cov (m, m))``.
    """
    _check_state(state)
    if Xs is None:
        if state.Xs is None:
            raise ValueError("Xs: required, the state tracks no test points")
        if full_cov:
            raise ValueError("full_cov: not available for tracked test points; pass Xs")
        return state.mean_s, state.var_s
    return exact.predict(posterior(state), Xs, full_cov)
