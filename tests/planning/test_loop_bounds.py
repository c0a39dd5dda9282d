"""Every ``lax.while_loop`` of the planning code ends on legal input and flags a binding bound."""

import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from benchmarks import numpy_path_safety as ref
from safejax import fixpoint
from safejax.planning import path_safety as ps
from safejax.planning.options import EstimatorOptions


def test_interval_cache_returns_when_every_cached_risk_is_zero(x64):
    # 500 samples of 16 N(3, 1) candidates: every residual-risk estimate drops to 0, so the
    # lazy re-check once took argmax(cache) = a selected end point, which never refreshes
    K, N, key = 16, 500, jax.random.PRNGKey(0)
    mean, cov = np.full((K,), 3.0), np.eye(K)
    t0 = time.perf_counter()
    res = ps.adaptive(
        key, mean, cov, EstimatorOptions(eps=1e-3, n_samples=N, selection="intervals")
    )
    assert time.perf_counter() - t0 < 60.0
    # the greedy NumPy transcription on the same normals: same points, same estimate
    k_init, k_rest = jax.random.split(key)
    E = np.asarray(jax.random.normal(k_rest, (N, K), jnp.float32), np.float64)
    E[:, [0, K - 1]] = np.asarray(jax.random.normal(k_init, (N, 2), jnp.float32), np.float64)
    p, order, _ = ref.adaptive(mean, cov, E, 1e-3)
    m = int(res.n_points)
    assert m == len(order) and bool(res.converged) and float(res.residual) == 0.0
    np.testing.assert_array_equal(np.asarray(res.order[:m]), order)
    assert float(res.prob) == pytest.approx(p, rel=1e-12)
    # the exact answer (1 - Phi(-3))^16 = 0.9786, within Monte Carlo error of N = 500
    assert abs(float(res.prob) - 0.99865**16) < 4 * float(res.stderr) + 1e-3


def _chain(n):
    """hits(W)[x] = x + 1 in W (one control): the fixed point from {n - 1} is everything."""
    seed = jnp.zeros((n,), bool).at[n - 1].set(True)

    def hits(w):
        return jnp.concatenate([w[1:], jnp.zeros((1,), bool)])[:, None]

    return hits, seed


def test_fixed_point_converged_flag_and_binding_cap():
    hits, seed = _chain(6)
    full = fixpoint.unsafe_fixed_point(hits, seed)
    assert bool(full.converged) and bool(jnp.all(full.unsafe)) and int(full.passes) == 6
    capped = fixpoint.unsafe_fixed_point(hits, seed, max_passes=2)
    assert not bool(capped.converged) and int(capped.passes) == 2
    np.testing.assert_array_equal(np.asarray(capped.unsafe), [0, 0, 0, 1, 1, 1])
