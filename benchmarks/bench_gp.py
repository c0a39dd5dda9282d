"""GP core benchmarks: exact fit + predict against peers, and streaming updates against refits.

``run(quick)`` returns a list of rows ``{benchmark, case, ours_s, peer, peer_s, ratio}`` with
``ratio = peer_s / ours_s`` (> 1: safejax is faster). Every timing is the median of several
repetitions after a warm-up (compilation excluded), with ``block_until_ready``.

(a) ``exact_fit_predict``: condition on n points in 2-d and predict mean and variance at 1600
    test points, against scikit-learn (``optimizer=None``), tinygp and the LAPACK floor
    (numpy Cholesky + scipy ``solve_triangular`` on precomputed matrices of the same sizes),
    in float64 and float32; plus a batch of 64 GPs (n = 500) against loops of peers, both
    ``jax.vmap`` over the whole batch (``exact_batch_vmap``) and ``lax.map`` with
    ``batch_size=8`` (``exact_batch_map8``, a vmap over chunks of 8).
(b) ``streaming_append``: add one point to an n = 2000 posterior and read the updated mean and
    variance at 1600 tracked test points, against a full refit + predict.
"""

from __future__ import annotations

import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg as sla

from benchmarks import row
from safejax import gp

NOISE = 0.01
VARIANCE, LENGTHSCALE = 1.0, 0.3


def _median_times(fns: dict, reps: int) -> dict:
    """Median wall time of each zero-argument callable, interleaved over repetitions.

    Interleaving (ours, peer, ours, peer, ...) makes every contender see the same machine
    load, so the ratios stay meaningful on a shared machine.
    """
    for fn in fns.values():
        jax.block_until_ready(fn())  # warm-up (compilation, caches)
    times = {name: [] for name in fns}
    for _ in range(reps):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn())
            times[name].append(time.perf_counter() - t0)
    return {name: statistics.median(ts) for name, ts in times.items()}


def _problem(n, m, dtype, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.uniform(0, 1, (n, 2))
    y = np.sin(6 * X[:, 0]) * np.cos(4 * X[:, 1]) + 0.1 * rng.standard_normal(n)
    Xs = rng.uniform(0, 1, (m, 2))
    return X.astype(dtype), y.astype(dtype), Xs.astype(dtype)


def _ours_fn():
    kernel = gp.kernels.RBF(VARIANCE, LENGTHSCALE)

    def fit_predict(X, y, Xs):
        return gp.predict(gp.condition(kernel, X, y, NOISE), Xs)

    return fit_predict


def _tinygp_fn():
    import tinygp

    kernel = VARIANCE * tinygp.kernels.ExpSquared(scale=LENGTHSCALE)

    def fit_predict(X, y, Xs):
        g = tinygp.GaussianProcess(kernel, X, diag=NOISE)
        return g.predict(y, Xs, return_var=True)

    return fit_predict


def _sklearn_fit_predict(X, y, Xs):
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process import kernels as skk

    kernel = skk.ConstantKernel(VARIANCE, "fixed") * skk.RBF(LENGTHSCALE, "fixed")
    reg = GaussianProcessRegressor(kernel, alpha=NOISE, optimizer=None).fit(X, y)
    return reg.predict(Xs, return_std=True)


def _floor_inputs(X, y, Xs):
    """Kernel matrices for the LAPACK floor (built outside the timed region)."""
    k = gp.kernels.RBF(VARIANCE, LENGTHSCALE)
    dtype = X.dtype
    K = np.asarray(k.matrix(jnp.asarray(X), jnp.asarray(X)), dtype) + NOISE * np.eye(len(X))
    Ks = np.asarray(k.matrix(jnp.asarray(X), jnp.asarray(Xs)), dtype)
    return K.astype(dtype), Ks, y


def _floor(K, Ks, y):
    L = np.linalg.cholesky(K)
    a = sla.solve_triangular(L, y, lower=True, check_finite=False)
    alpha = sla.solve_triangular(L, a, lower=True, trans="T", check_finite=False)
    V = sla.solve_triangular(L, Ks, lower=True, check_finite=False)
    return Ks.T @ alpha, VARIANCE - np.einsum("ij,ij->j", V, V)


def _exact_rows(sizes, m, reps, dtypes):
    rows = []
    ours = jax.jit(_ours_fn())
    tiny = jax.jit(_tinygp_fn())
    for dtype in dtypes:
        name = "f64" if dtype == np.float64 else "f32"
        with jax.enable_x64(dtype == np.float64):
            for n in sizes:
                X, y, Xs = _problem(n, m, dtype)
                Xj, yj, Xsj = (jnp.asarray(a) for a in (X, y, Xs))
                case = f"n={n} m={m} {name}"
                K, Ks, yy = _floor_inputs(X, y, Xs)
                fns = {
                    "ours": lambda: ours(Xj, yj, Xsj),  # noqa: B023
                    "tinygp": lambda: tiny(Xj, yj, Xsj),  # noqa: B023
                    "lapack_floor": lambda: _floor(K, Ks, yy),  # noqa: B023
                }
                if dtype == np.float64:  # scikit-learn computes in float64 only
                    fns["sklearn"] = lambda: _sklearn_fit_predict(X, y, Xs)  # noqa: B023
                t = _median_times(fns, reps)
                for peer in list(fns)[1:]:
                    rows.append(row("exact_fit_predict", case, t["ours"], peer, t[peer]))
    return rows


def _batch_rows(batch, n, m, reps):
    rows = []
    with jax.enable_x64(True):
        data = [_problem(n, m, np.float64, seed=s) for s in range(batch)]
        Xb = jnp.asarray(np.stack([d[0] for d in data]))
        yb = jnp.asarray(np.stack([d[1] for d in data]))
        Xsb = jnp.asarray(np.stack([d[2] for d in data]))
        fit_predict = _ours_fn()
        ours = jax.jit(jax.vmap(fit_predict))
        # vmap over chunks of 8 inside a scan: smaller intermediates stay in cache.
        chunked = jax.jit(
            lambda X, y, Xs: jax.lax.map(lambda a: fit_predict(*a), (X, y, Xs), batch_size=8)
        )
        tiny = jax.jit(_tinygp_fn())
        floor_in = [_floor_inputs(*d) for d in data]
        case = f"batch={batch} n={n} m={m} f64"
        t = _median_times(
            {
                "ours": lambda: ours(Xb, yb, Xsb),
                "ours_chunked": lambda: chunked(Xb, yb, Xsb),
                "tinygp loop": lambda: [tiny(Xb[i], yb[i], Xsb[i]) for i in range(batch)],
                "lapack_floor loop": lambda: [_floor(*f) for f in floor_in],
                "sklearn loop": lambda: [_sklearn_fit_predict(*d) for d in data],
            },
            reps,
        )
        for peer in ("tinygp loop", "lapack_floor loop", "sklearn loop"):
            rows.append(row("exact_batch_vmap", case, t["ours"], peer, t[peer]))
            rows.append(row("exact_batch_map8", case, t["ours_chunked"], peer, t[peer]))
    return rows


def _streaming_rows(n, m, reps, dtypes, block=4):
    """Append + tracked re-prediction vs refit, timed in alternating blocks.

    The append is jitted with ``donate_argnums=0`` (the state's buffers are updated in place).
    Appends are timed in runs of ``block`` consecutive calls (the streaming use), alternated with
    one refit, so both contenders see the same machine load; warm-up appends come first.
    """
    rows = []
    kernel = gp.kernels.RBF(VARIANCE, LENGTHSCALE)
    warm = 3
    for dtype in dtypes:
        name = "f64" if dtype == np.float64 else "f32"
        with jax.enable_x64(dtype == np.float64):
            cap = n + warm + reps
            X, y, Xs = (jnp.asarray(a) for a in _problem(cap, m, dtype, seed=1))
            state = gp.streaming.init(kernel, cap, 2, NOISE, dtype=dtype, test_points=Xs)
            state = jax.block_until_ready(gp.streaming.extend(state, X[:n], y[:n]))
            step = jax.jit(gp.streaming.append, donate_argnums=0)
            refit = jax.jit(_ours_fn())
            Xr, yr = X[: n + 1], y[: n + 1]
            new_x = [X[n + i] for i in range(warm + reps)]  # sliced outside the timed region
            new_y = [y[n + i] for i in range(warm + reps)]
            for i in range(warm):  # compilation and first touch of the donated buffers
                state = jax.block_until_ready(step(state, new_x[i], new_y[i]))
            jax.block_until_ready(refit(Xr, yr, Xs))
            t_append, t_refit = [], []
            for i in range(warm, warm + reps):
                t0 = time.perf_counter()
                state = step(state, new_x[i], new_y[i])
                jax.block_until_ready(gp.streaming.predict(state))
                t_append.append(time.perf_counter() - t0)
                if (i - warm) % block == block - 1:
                    t0 = time.perf_counter()
                    jax.block_until_ready(refit(Xr, yr, Xs))
                    t_refit.append(time.perf_counter() - t0)
            rows.append(
                row(
                    "streaming_append",
                    f"n={n} m={m} {name}",
                    statistics.median(t_append),
                    "safejax exact refit",
                    statistics.median(t_refit),
                )
            )
    return rows


def run(quick: bool) -> list[dict]:
    """Run the GP benchmarks.

    Args:
      quick: small sizes and few repetitions (well under a minute on 2 CPU cores).

    Returns:
      A list of rows ``{benchmark, case, ours_s, peer, peer_s, ratio}``.
    """
    if quick:
        rows = _exact_rows(sizes=(500, 1000), m=400, reps=3, dtypes=(np.float64, np.float32))
        rows += _batch_rows(batch=16, n=200, m=400, reps=3)
        rows += _streaming_rows(n=500, m=400, reps=8, dtypes=(np.float64, np.float32))
    else:
        rows = _exact_rows(
            sizes=(1000, 2000, 4000), m=1600, reps=5, dtypes=(np.float64, np.float32)
        )
        rows += _batch_rows(batch=64, n=500, m=1600, reps=3)
        rows += _streaming_rows(n=2000, m=1600, reps=24, dtypes=(np.float64, np.float32))
    return rows


if __name__ == "__main__":
    for r in run(quick=True):
        print(f"{r['benchmark']:<20} {r['case']:<28} {r['peer']:<20} ratio {r['ratio']:8.2f}")
