"""Input validation at public boundaries, eager and (opt-in) under ``jit``.

Every public function of safejax checks its arguments here *before* tracing where it can, and
raises a ``ValueError`` that names the argument and says what was expected. Shapes and dtypes
are always checked (they are static). Checks on *values* (finiteness, signs, ranges, stochastic
rows) go through :func:`check`, the one place that decides how a failed value check is reported:

- concrete arguments (eager calls): a ``ValueError`` at once;
- traced arguments (inside ``jit`` / ``vmap`` / ``scan``): nothing by default — the check costs
  nothing — or, in **checked mode**, a ``jax.experimental.checkify`` check with the same message,
  so ``checked(f)(...)`` raises the same ``ValueError`` after the compiled call.

Checked mode::

    import safejax
    f = safejax.checked(lambda cov: path_safety.mc_orthant(key, mean, cov, 1000))  # jit inside
    f(bad_cov)  # ValueError: cov: expected a positive-definite matrix

or, to compose with your own ``checkify`` transformations::

    with safejax.checking():
        err, out = checkify.checkify(jax.jit(f))(x)
    err.throw()

Inside :func:`checking` a traced check that is *not* functionalized by ``checkify`` fails at
trace time (JAX's own rule), so turn checked mode on only around ``checkify``-ed calls.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import math
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import checkify


def _checking_state():
    """The checked-mode switch: a JAX config state that is part of the ``jit`` cache key, so a
    function traced without checks is traced again (with them) in checked mode, and the other
    way round; a ``ContextVar`` where this JAX has no such hook (then call :func:`checked` on
    functions not yet traced with the same argument shapes)."""
    try:
        from jax._src import config as jax_config

        return jax_config.bool_state(
            name="safejax_checking",
            default=False,
            help="safejax: value checks on traced arguments become checkify checks",
            include_in_jit_key=True,
            include_in_trace_context=True,
        )
    except (ImportError, AttributeError, TypeError):  # pragma: no cover - other JAX versions
        var = contextvars.ContextVar("safejax_checking", default=False)

        class _Var:
            value = property(lambda self: var.get())

            @contextlib.contextmanager
            def __call__(self, enabled):
                token = var.set(enabled)
                try:
                    yield
                finally:
                    var.reset(token)

        return _Var()


_CHECKING = _checking_state()


@contextlib.contextmanager
def checking(enabled: bool = True):
    """Context manager: while active, value checks on traced arguments become ``checkify``
    checks (see the module docstring). Functions must be *traced* inside it; a jitted function
    traced outside it is traced again inside (checked mode is part of the ``jit`` cache key)."""
    with _CHECKING(bool(enabled)):
        yield


def checking_enabled() -> bool:
    """True inside :func:`checking`."""
    return bool(_CHECKING.value)


def checked(fn: Callable, *, jit: bool = True, **jit_kwargs) -> Callable:
    """``fn`` with its value checks active under tracing: failures raise ``ValueError``.

    Args:
      fn: any function of arrays that calls safejax (public functions, your own compositions).
      jit: compile ``fn`` with ``jax.jit`` (``jit_kwargs`` such as ``static_argnames`` are passed
        on); False checks a traced but uncompiled call.

    Returns:
      A function with ``fn``'s signature and outputs. It traces ``fn`` afresh (its own jit cache,
      never one traced without checks), runs it under ``checkify`` and raises
      ``ValueError(message)`` with the eager message of the first failed check.

    Batching composes both ways: ``checked(jax.vmap(f))`` and ``jax.vmap(checked(f))`` give the
    same outputs and raise the same ``ValueError`` (the second runs as the first: the batch
    moves inside ``checkify``). The library's loops run as bounded scans in checked mode
    (:func:`while_loop`), since ``checkify`` cannot check a batched ``lax.while_loop``; a
    ``while_loop`` of your own inside ``f`` still needs to be unbatched there. A checked
    function is called on concrete arrays or under ``vmap``, not inside ``jit`` / ``grad``
    (put those inside ``fn``).
    """

    def body(*args, **kwargs):
        return fn(*args, **kwargs)

    inner = jax.jit(body, **jit_kwargs) if jit else body
    functional = checkify.checkify(inner, errors=checkify.user_checks)
    batched = {}  # (tree, dynamic mask, static leaves) -> custom_vmap function, reused

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        leaves, tree = jax.tree_util.tree_flatten((args, kwargs))
        if not any(isinstance(x, jax.core.Tracer) for x in leaves):
            with checking():
                err, out = functional(*args, **kwargs)
            _raise(err)
            return out
        # Under a transformation (vmap): the array leaves go through a custom_vmap whose rule
        # runs checked(vmap(fn)) on the batch; the other leaves (static options) are closed over.
        dynamic = tuple(isinstance(x, jax.Array | np.ndarray | np.generic) for x in leaves)
        static = tuple(x for x, d in zip(leaves, dynamic) if not d)

        def call(*dyn):
            it_d, it_s = iter(dyn), iter(static)
            a, k = jax.tree_util.tree_unflatten(
                tree, [next(it_d) if d else next(it_s) for d in dynamic]
            )
            return fn(*a, **k)

        key = (tree, dynamic, static)
        try:
            run = batched[key]
        except KeyError:
            run = batched[key] = _batched(call, jit)
        except TypeError:  # an unhashable static leaf: no reuse
            run = _batched(call, jit)
        return run(*(x for x, d in zip(leaves, dynamic) if d))

    return wrapper


def _raise(err) -> None:
    message = err.get()
    if message is not None:
        raise ValueError(_strip_checkify(message))


def _batched(call: Callable, jit: bool) -> Callable:
    """``call`` as a ``custom_vmap`` function whose batching rule checks ``vmap(call)`` (the
    checked, compiled batch function is kept per batching pattern, so repeated calls reuse it)."""
    compiled = {}

    @jax.custom_batching.custom_vmap
    def run(*dyn):
        # Traced for the output shapes; staged without vmap (jit / grad of a checked function)
        # the unfunctionalized check stops the trace with JAX's own error.
        with checking():
            err, out = checkify.checkify(call, errors=checkify.user_checks)(*dyn)
        err.throw()
        return out

    @run.def_vmap
    def rule(axis_size, in_batched, *dyn):
        axes = [0 if b else None for b in in_batched]
        vcall = jax.vmap(call, in_axes=axes, axis_size=axis_size)
        if any(isinstance(x, jax.core.Tracer) for x in dyn):  # a vmap around this one
            out = _batched(vcall, jit)(*dyn)
        else:
            pattern = (tuple(axes), axis_size)
            if pattern not in compiled:
                inner = jax.jit(vcall) if jit else vcall
                compiled[pattern] = checkify.checkify(inner, errors=checkify.user_checks)
            with checking():
                err, out = compiled[pattern](*dyn)
            _raise(err)
        return out, jax.tree_util.tree_map(lambda _: True, out)

    return run


def while_loop(cond_fun: Callable, body_fun: Callable, init_val, *, max_iter: int):
    """``jax.lax.while_loop(cond_fun, body_fun, init_val)`` for a loop that ends within
    ``max_iter`` passes of ``body_fun``, also in checked mode under ``vmap``.

    Outside checked mode it is exactly ``lax.while_loop``. In checked mode (:func:`checking`)
    it is a ``lax.scan`` of ``max_iter`` passes that each apply ``body_fun`` where ``cond_fun``
    still holds: the same result for a loop that ends within the bound, and a loop that
    ``checkify`` can check when it is batched (it cannot check a batched ``while_loop``). Every
    loop of the library goes through here.

    Args:
      cond_fun, body_fun, init_val: as for ``lax.while_loop``.
      max_iter: (static int) a bound on the passes the loop makes.
    """
    if not checking_enabled():
        return jax.lax.while_loop(cond_fun, body_fun, init_val)

    def step(carry, _):
        go = cond_fun(carry)
        new = body_fun(carry)
        return jax.tree_util.tree_map(lambda a, b: jnp.where(go, a, b), new, carry), None

    return jax.lax.scan(step, init_val, None, length=int(max_iter))[0]


def _strip_checkify(message: str) -> str:
    """The check's own message: checkify appends `` (`check` failed)`` and a location."""
    first = message.split("\n", 1)[0]
    return first.split(" (`check` failed)", 1)[0]


def _fmt(x):
    arr = np.asarray(x)
    return arr.item() if arr.ndim == 0 else arr


def check(name: str, ok, message: str, *fmt_args) -> None:
    """The one value check: ``ok`` must hold everywhere, else ``ValueError(f"{name}: {message}")``.

    Args:
      name: the argument's name (leads the message).
      ok: bool (array) — the condition, computed from the argument.
      message: what was expected; ``{}`` placeholders are filled with ``fmt_args`` (arrays).
      fmt_args: values shown in the message (e.g. the offending minimum).

    Concrete ``ok``: raises at once. Traced ``ok``: a ``checkify.check`` in checked mode
    (:func:`checking`), otherwise nothing.
    """
    if isinstance(ok, bool) or is_concrete(ok):
        if not bool(np.all(np.asarray(ok))):
            raise ValueError(f"{name}: " + message.format(*(_fmt(a) for a in fmt_args)))
    elif checking_enabled():
        checkify.check(jnp.all(ok), f"{name}: {message}", *fmt_args)


def is_concrete(x) -> bool:
    """True when ``x`` holds concrete values (not a tracer inside jit/vmap/grad)."""
    return not isinstance(x, jax.core.Tracer)


def values(x):
    """``(xp, vals)`` to write a value check once for eager and traced arguments: NumPy and a
    host copy of a concrete ``x``, or jnp and ``x`` itself when traced; compute the condition
    with ``xp`` and pass it to :func:`check`."""
    if is_concrete(x):
        return np, np.asarray(x)
    return jnp, x


def as_array(
    name: str,
    x,
    *,
    ndim: int | Sequence[int] | None = None,
    shape: tuple[int, ...] | None = None,
    finite: bool = True,
):
    """Convert ``x`` to a jax array and check its rank (or exact shape) and finiteness.

    Args:
      name: argument name used in the error message.
      x: array-like.
      ndim: required rank, or a sequence of allowed ranks.
      shape: required shape (static, checked always).
      finite: if True, non-finite values fail (eagerly, or in checked mode under tracing).

    Returns:
      ``jnp.asarray(x)``; concrete when ``x`` holds no tracer, also inside ``jit`` (so a Python
      or NumPy option of a jitted caller is checked at trace time, not skipped as traced).
    """
    try:
        with jax.ensure_compile_time_eval():
            arr = jnp.asarray(x)
    except TypeError as err:
        raise ValueError(f"{name}: expected an array, got {type(x).__name__}") from err
    if ndim is not None:
        allowed = (ndim,) if isinstance(ndim, int) else tuple(ndim)
        if arr.ndim not in allowed:
            want = " or ".join(str(a) for a in allowed)
            raise ValueError(f"{name}: expected a {want}-d array, got shape {arr.shape}")
    if shape is not None and arr.shape != tuple(shape):
        raise ValueError(f"{name}: expected shape {tuple(shape)}, got {arr.shape}")
    if finite and arr.size and jnp.issubdtype(arr.dtype, jnp.inexact):
        xp, vals = values(arr)
        check(name, xp.all(xp.isfinite(vals)), "contains non-finite values (nan or inf)")
    return arr


def stochastic_rows(name: str, x, what: str = "rows"):
    """``x`` unchanged, checked to have entries >= 0 and last-axis sums of 1 (to 1e-5): a batch
    of probability vectors."""
    xp, vals = values(x)
    if xp is np:
        vals = vals.astype(np.float64)
    if vals.size:
        check(name, vals.min() >= 0, "expected probabilities >= 0, got min {}", vals.min())
        sums = vals.sum(-1)
        check(
            name,
            xp.all(xp.abs(sums - 1.0) <= 1e-5),
            f"expected {what} summing to 1, got sums in [{{}}, {{}}]",
            sums.min(),
            sums.max(),
        )
    return x


def index_or_distribution(name: str, x, n: int, dtype):
    """``x`` as an ``(n,)`` probability vector of ``dtype``: an int index in ``[0, n)`` (one-hot)
    or an ``(n,)`` vector of probabilities summing to 1 (e.g. a start state or distribution)."""
    x = as_array(name, x, ndim=(0, 1))
    if x.ndim == 0:
        if not jnp.issubdtype(x.dtype, jnp.integer):
            raise ValueError(f"{name}: expected an index or ({n},) distribution, got {x}")
        check(name, (x >= 0) & (x < n), f"expected an index in [0, {n}), got {{}}", x)
        return jax.nn.one_hot(x, n, dtype=dtype)
    if x.shape != (n,):
        raise ValueError(f"{name}: expected an index or ({n},) distribution, got shape {x.shape}")
    return stochastic_rows(name, x, "a distribution").astype(dtype)


def positive(name: str, x, *, allow_zero: bool = False):
    """Check that a (possibly array) value is > 0 (or >= 0); return it as an array."""
    arr = as_array(name, x)
    if arr.size:
        xp, vals = values(arr)
        ok = xp.all(vals >= 0) if allow_zero else xp.all(vals > 0)
        rel = ">= 0" if allow_zero else "> 0"
        check(name, ok, f"expected values {rel}, got min {{}}", vals.min())
    return arr


def in_range(name: str, x, lo: float, hi: float, *, lo_open=False, hi_open=False):
    """Check lo <= x <= hi (with optional open ends) for a scalar or array."""
    arr = as_array(name, x)
    if arr.size:
        xp, vals = values(arr)
        ok_lo = xp.all(vals > lo) if lo_open else xp.all(vals >= lo)
        ok_hi = xp.all(vals < hi) if hi_open else xp.all(vals <= hi)
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        check(
            name,
            ok_lo & ok_hi,
            f"expected values in {lb}{lo}, {hi}{rb}, got values in [{{}}, {{}}]",
            vals.min(),
            vals.max(),
        )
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
