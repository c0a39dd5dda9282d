"""Algorithm 1 (Adaptive Cost Evaluation) of seed 2 on a fixed candidate set.

Given the joint posterior ``N(mean, cov)`` of the safety field at K candidate points ordered
along a path, start from the two end points and repeatedly add the candidate of largest
residual risk (Eq. 4)

    t_{m+1} = argmax_t P(z_t <= 0 | z_1 > 0, ..., z_m > 0) P(z_1 > 0, ..., z_m > 0),

until the largest residual risk is below ``eps`` (Eq. 5, "eps-safe"). By Theorem 1 the safety
estimate ``xi_m = P(z_1 > 0, ..., z_m > 0)`` then drops by exactly the residual risk of the
added point, so the greedy choice lowers ``xi`` the most.

``selection="greedy"`` takes the argmax over all candidates every iteration.
``selection="intervals"`` is the scheme of Fig. A.2: the maximum of each interval between
selected points is cached and only the two intervals next to the new point are recomputed; before
a cached maximum is used it is re-checked ("lazy greedy"): while the best cached value belongs to
an interval that was not recomputed since the last point was added, that interval is refreshed.
By Lemma 1 (``r_{m+1} <= r_m``) stale values are upper bounds, so in exact arithmetic the lazy
scheme selects exactly the greedy point and stops exactly when the greedy rule does; under Monte
Carlo noise the two can differ slightly.

Everything has fixed shapes (``max_points`` is static) and runs in one ``lax.while_loop``, so
``adaptive`` jits and vmaps over edges and keys. The loop adds one point per pass, so it runs at
most ``max_points`` passes; ``converged`` is False when that bound (or the candidate set) ran
out before Eq. (5) held.
"""

from __future__ import annotations

import functools
from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from safejax import _checks
from safejax.planning import qmc as _qmc
from safejax.planning import sequential

StopRule = Literal["point", "ucb"]
Selection = Literal["greedy", "intervals"]

__all__ = ["AdaptiveResult", "adaptive_orthant", "initial_normals", "sequential_orthant"]


class AdaptiveResult(NamedTuple):
    """Outcome of Algorithm 1 on one candidate set.

    Attributes:
      prob: the in-loop estimate ``xi_hat`` at termination (the path's safety probability p).
      stderr: its standard error (``sequential.stderr``: binomial ``sqrt(p (1 - p) / N)`` under
        the indicator, the replicas' spread with randomized QMC normals).
      n_points: m, the number of discretization points used (>= 2).
      order: (max_points,) int32 candidate indices in the order they were added; -1 past m.
      selected: (K,) bool, the candidates used.
      xi_trace: (max_points,) ``xi_hat`` after 1, 2, ..., m points; NaN past m.
      residual_trace: (max_points,) the largest residual risk seen with 1, ..., m points (the
        value of Eq. 5 at each stage; entry 0 is NaN: with one point the algorithm has not yet
        scored anything); NaN past m.
      residual: the largest residual risk at termination.
      converged: True when it stopped by Eq. 5 (``residual < eps``), False when it hit
        ``max_points`` or ran out of candidates first.
    """

    prob: jax.Array
    stderr: jax.Array
    n_points: jax.Array
    order: jax.Array
    selected: jax.Array
    xi_trace: jax.Array
    residual_trace: jax.Array
    residual: jax.Array
    converged: jax.Array


def _stop_value(r, n_samples: int, stop_rule: StopRule):
    if stop_rule == "point":
        return r
    if stop_rule == "ucb":  # Fig. A.15: the estimate plus two Monte Carlo standard errors
        return r + 2.0 * jnp.sqrt(jnp.clip(r * (1.0 - r), 0.0) / n_samples)
    raise ValueError(f"stop_rule: expected 'point' or 'ucb', got {stop_rule!r}")


def _neighbours(selected, j):
    """Indices of the nearest selected candidates left and right of candidate ``j``."""
    idx = jnp.arange(selected.shape[0])
    left = jnp.max(jnp.where(selected & (idx < j), idx, -1))
    right = jnp.min(jnp.where(selected & (idx > j), idx, selected.shape[0]))
    return left, right


def _interval(selected, j):
    """(K,) bool: the unselected candidates of the interval around candidate ``j``."""
    left, right = _neighbours(selected, j)
    idx = jnp.arange(selected.shape[0])
    return (idx > left) & (idx < right) & ~selected


def _lazy_refresh(cache, fresh, r, selected):
    """Refresh stale intervals until the best cached value is fresh (lazy greedy).

    Only unselected candidates compete for the top: a selected point belongs to no interval, so
    its entry never turns fresh (when every cached value is 0, ``argmax`` of the raw cache is an
    end point and the loop would never end). Each pass makes the stale top fresh, so at most K
    passes run; the loop is capped at K all the same.
    """

    def score(cache):
        return jnp.where(selected, -jnp.inf, cache)

    def stale_top(c):
        cache, fresh, it = c
        top = jnp.argmax(score(cache))
        return ~fresh[top] & ~selected[top] & (it < selected.shape[0])

    def refresh(c):
        cache, fresh, it = c
        mask = _interval(selected, jnp.argmax(score(cache)))
        return jnp.where(mask, r, cache), fresh | mask, it + 1

    init = (cache, fresh, jnp.asarray(0))
    cache, fresh, _ = _checks.while_loop(stale_top, refresh, init, max_iter=selected.shape[0])
    return cache, fresh


class _Carry(NamedTuple):
    state: sequential.State
    m: jax.Array
    order: jax.Array
    xi_trace: jax.Array
    residual_trace: jax.Array
    cache: jax.Array  # intervals mode: cached residual risk per candidate
    fresh: jax.Array  # intervals mode: cache entry recomputed since the last added point
    residual: jax.Array
    done: jax.Array
    converged: jax.Array


def _add(carry: _Carry, j, estimator) -> _Carry:
    state = sequential.select(carry.state, j, estimator)
    return carry._replace(
        state=state,
        m=carry.m + 1,
        order=carry.order.at[carry.m].set(j.astype(jnp.int32)),
        xi_trace=carry.xi_trace.at[carry.m].set(sequential.xi(state)),
    )


# The marginal certificate stops when max_t P(z_t <= 0) < eps / CERTIFICATE_MARGIN: then r_m(t)
# <= P(z_t <= 0) makes Eq. (5) hold for every m, and the Monte Carlo rule would stop as well
# except with a negligible probability (choices B7).
CERTIFICATE_MARGIN = 10.0


@functools.partial(
    jax.jit,
    static_argnames=(
        "n_samples",
        "max_points",
        "stop_rule",
        "selection",
        "estimator",
        "certify",
        "qmc",
        "replicas",
    ),
)
def adaptive_orthant(
    key,
    mean,
    cov,
    eps,
    *,
    n_samples: int = 3000,
    max_points: int = 64,
    stop_rule: StopRule = "point",
    selection: Selection = "greedy",
    estimator: sequential.Estimator = "indicator",
    initial=None,
    certify: bool = True,
    qmc: bool = False,
    replicas: int = 8,
) -> AdaptiveResult:
    """Second source, Alg. 1: K ordered candidates (no input checks; see ``path_safety.adaptive``).

    Args:
      key: PRNG key.
      mean: (K,) joint posterior mean of the safety field at the candidates, in path order.
      cov: (K, K) joint posterior covariance (latent f, positive semi-definite).
      eps: tolerance of Eq. (5), a scalar in (0, 1) (may be traced).
      n_samples: N, Monte Carlo samples.
      max_points: capacity of the discretization (m never exceeds it).
      stop_rule: "point" (``r_hat < eps``, the paper) or "ucb" (``r_hat + 2 se < eps``).
      selection: "greedy" or "intervals" (Fig. A.2 cache with the lazy re-check).
      estimator: "indicator" (the paper), "rao_blackwell" (the residual risks only) or "genz"
        (truncated draws and weights: ``sequential``'s module doc).
      initial: optional (n0,) int candidate indices to start with (distinct, n0 <= max_points);
        default the two end points ``(0, K - 1)``.
      certify: skip the loop when the marginals already guarantee Eq. (5) (``max_t
        P(z_t <= 0) < eps / CERTIFICATE_MARGIN``); the initial points use the same draws either
        way, so only the MC decision can differ (choices B7). Under ``vmap`` both branches run;
        ``lax.map`` without a batch size skips the loop for real.
      qmc: randomized Sobol normals (``qmc.rqmc_normals``: ``replicas`` independent digital
        shifts of ``n_samples / replicas`` points; the standard error is their spread) instead
        of pseudo-random ones. Candidate columns take Sobol dimensions in bisection order (the
        end points the first two).
      replicas: independent shifts under ``qmc`` (>= 2; must divide ``n_samples``).

    Returns:
      An ``AdaptiveResult``.
    """
    K = mean.shape[0]
    dtype = mean.dtype
    initial = jnp.asarray([0, K - 1] if initial is None else initial, jnp.int32)
    cov = cov + sequential.JITTER * jnp.max(jnp.abs(jnp.diagonal(cov))) * jnp.eye(K, dtype=dtype)
    k_rest, E_init, E_all = initial_normals(key, n_samples, K, initial, dtype, qmc, replicas)
    replicas = replicas if qmc else 1
    sd = jnp.sqrt(jnp.maximum(jnp.diagonal(cov), 0.0))
    marginal = jnp.max(jax.scipy.special.ndtr(-mean / sd))  # >= r_m(t) for every m and t
    certified = _stop_value(marginal, n_samples, stop_rule) < eps / CERTIFICATE_MARGIN
    run = functools.partial(
        _run,
        n_samples=n_samples,
        max_points=max_points,
        stop_rule=stop_rule,
        selection=selection,
        estimator=estimator,
        replicas=replicas,
    )
    if not certify:
        return run(k_rest, mean, cov, eps, initial, E_init, E_all)
    only = functools.partial(_initial_only, estimator=estimator, replicas=replicas)
    return jax.lax.cond(
        certified,
        lambda: only(mean, cov, initial, E_init, marginal, n_samples, max_points, K),
        lambda: run(k_rest, mean, cov, eps, initial, E_init, E_all),
    )


def initial_normals(key, n_samples, K, initial, dtype, qmc=False, replicas=8):
    """The normals of the initial points, shared by the certified branch and the loop.

    Returns ``(k_rest, E_init (N, n0), E_all)``: pseudo-random, ``E_init`` comes from its own
    key and ``E_all`` is None (the loop draws the other columns from ``k_rest``); under ``qmc``
    ``E_all`` (N, K) holds every column and ``E_init`` is its initial columns.
    """
    k_init, k_rest = jax.random.split(key)
    if qmc:
        E_all = _qmc.rqmc_normals(k_rest, n_samples, K, replicas, dtype, dims=_bisection_dims(K))
        return k_rest, E_all[:, initial], E_all
    E_init = jax.random.normal(k_init, (n_samples, initial.shape[0]), jnp.float32)
    return k_rest, E_init.astype(dtype), None


def _bisection_dims(K: int) -> tuple:
    """(K,) Sobol dimension of each candidate: 0, K - 1, then the integer midpoints level by
    level (on K = 2^n + 1 candidates the order of ``path_baselines.bisection_fractions``; on
    other K it keeps every interval split at its own midpoint, which rounding the fractions
    does not: measured 9.5-11x against 6.5x in the equal-SE benchmark)."""
    order, seen, queue = [0, K - 1], {0, K - 1}, [(0, K - 1)]
    while queue:
        lo, hi = queue.pop(0)
        mid = (lo + hi) // 2
        if mid not in seen:
            order.append(mid)
            seen.add(mid)
        if mid - lo > 1:
            queue.append((lo, mid))
        if hi - mid > 1:
            queue.append((mid, hi))
    order += [j for j in range(K) if j not in seen]
    return tuple(int(d) for d in np.argsort(order))


def _initial_only(
    mean, cov, initial, E_init, marginal, n_samples, max_points, K, *, estimator, replicas
):
    """Algorithm 1 when Eq. (5) holds before any point is added: only the initial points."""
    state = sequential.init(None, mean[initial], cov[initial][:, initial], n_samples, 0.0, E_init)
    n0 = initial.shape[0]
    xi = []
    for i in range(n0):
        state = sequential.select(state, i, estimator)
        xi.append(sequential.xi(state))
    nan = jnp.full((max_points,), jnp.nan, mean.dtype)
    prob = xi[-1]
    return AdaptiveResult(
        prob=prob,
        stderr=sequential.stderr(state, replicas),
        n_points=jnp.asarray(n0, jnp.int32),
        order=jnp.full((max_points,), -1, jnp.int32).at[:n0].set(initial),
        selected=jnp.zeros((K,), bool).at[initial].set(True),
        xi_trace=nan.at[:n0].set(jnp.stack(xi)),
        residual_trace=nan.at[n0 - 1].set(marginal),
        residual=marginal,
        converged=jnp.asarray(True),
    )


def _run(
    key,
    mean,
    cov,
    eps,
    initial,
    E_init,
    E=None,
    *,
    n_samples,
    max_points,
    stop_rule,
    selection,
    estimator,
    replicas,
):
    """The loop of Algorithm 1 (``cov`` already carries the nugget; ``E`` the QMC normals)."""
    K = mean.shape[0]
    dtype = mean.dtype
    if E is None:
        E = jax.random.normal(key, (n_samples, K), jnp.float32).astype(dtype)
        E = E.at[:, initial].set(E_init)
    nan = jnp.full((max_points,), jnp.nan, dtype)
    carry = _Carry(
        state=sequential.init(None, mean, cov, n_samples, 0.0, E),
        m=jnp.asarray(0, jnp.int32),
        order=jnp.full((max_points,), -1, jnp.int32),
        xi_trace=nan,
        residual_trace=nan,
        cache=jnp.zeros((K,), dtype),
        fresh=jnp.ones((K,), bool),
        residual=jnp.asarray(jnp.nan, dtype),
        done=jnp.asarray(False),
        converged=jnp.asarray(False),
    )

    carry = jax.lax.fori_loop(
        0, initial.shape[0], lambda i, c: _add(c, initial[i], estimator), carry
    )

    def body(c: _Carry) -> _Carry:
        r = sequential.residual_risk(c.state, estimator)
        if selection == "greedy":
            score, cache, fresh = r, c.cache, c.fresh
        elif selection == "intervals":
            # entries marked fresh (all at first, then the two intervals next to the last added
            # point, Fig. A.2) take the current values; stale tops are re-checked lazily
            cache = jnp.where(c.fresh, r, c.cache)
            cache, fresh = _lazy_refresh(cache, c.fresh, r, c.state.selected)
            score = cache
        else:
            raise ValueError(f"selection: expected 'greedy' or 'intervals', got {selection!r}")
        score = jnp.where(c.state.selected, -jnp.inf, score)
        j = jnp.argmax(score)
        rmax = jnp.maximum(score[j], 0.0)
        converged = _stop_value(rmax, n_samples, stop_rule) < eps
        done = converged | (c.m >= max_points) | jnp.all(c.state.selected)
        c = c._replace(
            residual_trace=c.residual_trace.at[c.m - 1].set(rmax),
            residual=rmax,
            done=done,
            converged=converged,
        )

        def grow(c):
            left, right = _neighbours(c.state.selected, j)
            c = _add(c, j, estimator)
            if selection == "intervals":  # Fig. A.2: the two intervals next to t* are recomputed
                idx = jnp.arange(K)
                c = c._replace(cache=cache, fresh=(idx > left) & (idx < right))
            return c

        return jax.lax.cond(done, lambda c: c, grow, c)

    carry = _checks.while_loop(lambda c: ~c.done, body, carry, max_iter=max_points + 1)
    prob = sequential.xi(carry.state)
    return AdaptiveResult(
        prob=prob,
        stderr=sequential.stderr(carry.state, replicas),
        n_points=carry.m,
        order=carry.order,
        selected=carry.state.selected,
        xi_trace=carry.xi_trace,
        residual_trace=carry.residual_trace,
        residual=carry.residual,
        converged=carry.converged,
    )


@functools.partial(jax.jit, static_argnames=("n_samples",))
def sequential_orthant(key, mean, cov, order, *, n_samples: int = 3000):
    """``xi_hat_m`` for m = 1..len(order) when the candidates are added in a fixed ``order``.

    The same machinery as Algorithm 1 with the argmax replaced by a given order, e.g. the
    bisection grid of A.4.3; all m share the same draws (common random numbers), so the trace is
    non-increasing (Theorem 1).

    Args:
      key: PRNG key.
      mean: (K,) joint mean; cov: (K, K) joint covariance.
      order: (m,) int candidate indices, distinct.
      n_samples: N.

    Returns:
      (m,) the estimates after each added point.
    """
    state = sequential.init(key, mean, cov, n_samples)

    def step(state, j):
        state = sequential.select(state, j)
        return state, sequential.xi(state)

    return jax.lax.scan(step, state, order)[1]
