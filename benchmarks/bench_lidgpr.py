"""LiDGPR (NN) step-time benchmark at t = 1000 local points per agent (Sec. 3.5 setting).

Problem: 4 agents, Z* a 40 x 40 grid on [1, 10]^2 (S = 1600), Z_agg = Z*[::2, ::2] (M = 400),
kernel ``3 exp(-2 r^2)`` (``RBF(3, 0.5)``), noise variances ``[0.05, 0.1, 0.15, 0.2]``, the
alternating weights of Sec. 3.5, random local points on [1, 10]^2.

Ours: the jitted :func:`safejax.lidgpr.step` after :func:`safejax.lidgpr.run` over t = 1000 steps.
Its local GPR keeps a streaming nearest-neighbour state on Z*, so a step is O(|Z*|).

Peer: a straightforward vectorised NumPy implementation of the same iteration, done the paper's
way: every agent stores its t local points and searches them by brute force for the nearest
neighbour of every test point at every iteration (O(t |Z*|)), then the FODAC step on Z_agg
(Alg. 3) and the fusion with the nearest qualified aggregation point of every test point (Alg. 4,
a masked argmin over the ``(S, M)`` distance table). Before timing, the reference is checked
against ours (fused mean and variance, ``allclose``) on the same state and data, and over a short
run from scratch, so both sides compute the same algorithm.

Rows: (i) step time per agent, ours vs the NumPy reference; (ii) seconds per agent-step (S test
predictions) against the 1 kHz prediction rate reported in the dissertation (peer_s = S / 1000).
"""

from __future__ import annotations

import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks import row
from safejax import gp, lidgpr
from safejax.consensus import graphs
from safejax.lidgpr import fgpr, scenarios

N_AGENTS = 4
GRID = 40
VARIANCE, LENGTHSCALE = 3.0, 0.5
NOISE_VAR = (0.05, 0.1, 0.15, 0.2)
T_LOCAL = 1000
PAPER_RATE = 1000.0  # predictions per second per agent reported in the dissertation


def _problem(T, dtype, seed=0):
    """Params, inputs ``(T + 1, n, 2)``, observations ``(T + 1, n)`` and ``W_seq (T + 1, n, n)``."""
    ZS = scenarios.grid(GRID, dtype=dtype)
    agg = scenarios.subgrid_indices(GRID, 2)
    kernel = gp.kernels.RBF(VARIANCE, LENGTHSCALE)
    params = lidgpr.make_params(ZS, agg, kernel, jnp.asarray(NOISE_VAR, dtype))
    rng = np.random.default_rng(seed)
    Z = rng.uniform(1.0, 10.0, (T + 1, N_AGENTS, 2)).astype(dtype)
    Y = rng.standard_normal((T + 1, N_AGENTS)).astype(dtype)
    W = jax.vmap(lambda s: graphs.lidgpr_alternating(s, dtype))(jnp.arange(T + 1))
    return params, jnp.asarray(Z), jnp.asarray(Y), W


# ---------------------------------------------------------------------------------------------
# NumPy reference (the paper's brute-force local search)


class _Ref:
    """Vectorised NumPy LiDGPR (NN), fusion weight ``max{0, c - psi_i}``, FODAC ``X(0) = R(0)``."""

    def __init__(self, params, dtype):
        self.dtype = dtype
        self.ZS = np.asarray(params.ZS, dtype)  # (S, 2)
        self.agg = np.asarray(params.agg_idx)  # (M,)
        self.D2_SA = np.asarray(params.D2_SA, dtype)  # (S, M)
        s2 = np.asarray(NOISE_VAR, dtype)
        self.s2 = s2[:, None]  # (n, 1)
        psi = VARIANCE / (VARIANCE + s2)
        c = VARIANCE / (VARIANCE + 1.0 / np.mean(1.0 / s2))
        self.w = np.maximum(0.0, c - psi).astype(dtype)[:, None]  # (n, 1)
        self.tol = fgpr.qualify_tol(VARIANCE, dtype)
        self.inv2l2 = dtype(0.5 / LENGTHSCALE**2)

    def kappa(self, d2):
        return self.dtype(VARIANCE) * np.exp(-self.inv2l2 * d2)

    def init(self):
        M = self.agg.shape[0]
        r0 = np.stack(
            [np.zeros(M), np.full(M, 1.0 / VARIANCE), np.full(M, VARIANCE)], axis=0
        ).astype(self.dtype)
        r0 = np.broadcast_to(r0, (N_AGENTS, 3, M)).copy()
        return {
            "Z": np.zeros((N_AGENTS, 0, 2), self.dtype),
            "Y": np.zeros((N_AGENTS, 0), self.dtype),
            "X": r0,
            "R": r0,
        }

    def step(self, st, z_t, y_t, W):
        """One iteration for all agents; returns ``(state, (mu (n, S), var (n, S)))``."""
        Z = np.concatenate([st["Z"], z_t[:, None, :]], axis=1)  # (n, t, 2) local data
        Y = np.concatenate([st["Y"], y_t[:, None]], axis=1)  # (n, t)
        # Alg. 2: brute-force nearest neighbour of every test point among the t local points.
        dx = self.ZS[None, :, None, 0] - Z[:, None, :, 0]  # (n, S, t)
        dy = self.ZS[None, :, None, 1] - Z[:, None, :, 1]
        d2 = dx * dx + dy * dy
        j = np.argmin(d2, axis=2)  # (n, S)
        d2j = np.take_along_axis(d2, j[..., None], axis=2)[..., 0]
        yj = np.take_along_axis(Y, j, axis=1)
        k = self.kappa(d2j)
        gain = k / (VARIANCE + self.s2)
        mu = gain * yj
        var = VARIANCE - gain * k
        # Alg. 3: FODAC on Z_agg, references (mu / var, 1 / var, var).
        mu_a, var_a = mu[:, self.agg], var[:, self.agg]
        R = np.stack([mu_a / var_a, 1.0 / var_a, var_a], axis=1)  # (n, 3, M)
        X = np.einsum("ij,jkm->ikm", W, st["X"]) + R - st["R"]
        var_hat = 1.0 / X[:, 1]
        mu_hat = X[:, 0] * var_hat
        var_ave = X[:, 2]
        # Alg. 4: nearest qualified aggregation point of every test point, then the correction.
        q = (var_hat < var_a - self.tol) & (var_ave < var_a - self.tol)  # (n, M)
        D = np.where(q[:, None, :], self.D2_SA[None], np.inf)  # (n, S, M)
        a = np.argmin(D, axis=2)  # (n, S)
        any_q = q.any(axis=1, keepdims=True)
        d2a = np.take_along_axis(self.D2_SA[None], a[..., None], axis=2)[..., 0]
        var_za = np.take_along_axis(var_a, a, axis=1)
        g = np.minimum(var, var_za) * self.w / VARIANCE
        v = np.where(any_q, g * self.kappa(d2a) / var_za, 0.0)
        mu_f = mu + v * (np.take_along_axis(mu_hat, a, axis=1) - np.take_along_axis(mu_a, a, 1))
        var_f = var + v * v * (np.take_along_axis(var_hat, a, axis=1) - var_za)
        return {"Z": Z, "Y": Y, "X": X, "R": R}, (mu_f, var_f)


def _ref_state(ours_state, Z, Y):
    """The reference state holding the same local data and FODAC state as ``ours_state``."""
    f = ours_state.dgpr.fodac
    return {
        "Z": np.swapaxes(np.asarray(Z), 0, 1),
        "Y": np.asarray(Y).T,
        "X": np.asarray(f.estimate),
        "R": np.asarray(f.reference),
    }


def _check_run(params, Z, Y, W, ref, rtol, atol, T0=30):
    """Assert the reference equals ours over a ``T0``-step run from scratch."""
    _, out = lidgpr.run(params, Z[:T0], Y[:T0], W[:T0])
    st = ref.init()
    for t in range(T0):
        st, (mu_r, var_r) = ref.step(st, np.asarray(Z[t]), np.asarray(Y[t]), np.asarray(W[t]))
    np.testing.assert_allclose(mu_r, np.asarray(out.mu[-1]), rtol=rtol, atol=atol)
    np.testing.assert_allclose(var_r, np.asarray(out.var[-1]), rtol=rtol, atol=atol)


def _median_times(ours, peer, reps: int, inner: int) -> tuple[float, float]:
    """Median wall times ``(ours, peer)`` of single calls, after one warm-up call of each.

    Interleaved: every repetition times ``peer`` once and ``ours`` ``inner`` times, so both see
    the same machine load.
    """
    jax.block_until_ready(ours())
    jax.block_until_ready(peer())
    t_ours, t_peer = [], []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(peer())
        t_peer.append(time.perf_counter() - t0)
        for _ in range(inner):
            t0 = time.perf_counter()
            jax.block_until_ready(ours())
            t_ours.append(time.perf_counter() - t0)
    return statistics.median(t_ours), statistics.median(t_peer)


def _rows(dtype, reps_ref, inner, rtol, atol):
    name = "f64" if dtype == np.float64 else "f32"
    params, Z, Y, W = _problem(T_LOCAL, dtype)
    ref = _Ref(params, dtype)
    _check_run(params, Z, Y, W, ref, rtol, atol)
    state, _ = lidgpr.run(params, Z[:T_LOCAL], Y[:T_LOCAL], W[:T_LOCAL])

    @jax.jit
    def ours(state, z, y, W):
        new, out = lidgpr.step(state, z, y, W, params)
        return new, out.mu, out.var

    @jax.jit
    def ours_local_var(state, z, y, W):
        return lidgpr.step(state, z, y, W, params)[1].var_local

    z, y, w = Z[T_LOCAL], Y[T_LOCAL], W[T_LOCAL]
    st = _ref_state(state, Z[:T_LOCAL], Y[:T_LOCAL])
    zn, yn, wn = np.asarray(z), np.asarray(y), np.asarray(w)
    # same algorithm: the reference's step t = 1001 from the same state equals ours
    _, mu, var = ours(state, z, y, w)
    _, (mu_r, var_r) = ref.step(st, zn, yn, wn)
    np.testing.assert_allclose(mu_r, np.asarray(mu), rtol=rtol, atol=atol)
    np.testing.assert_allclose(var_r, np.asarray(var), rtol=rtol, atol=atol)
    # the fusion is active (some test points are corrected), so the check covers Alg. 3-4
    assert np.any(np.asarray(var) < np.asarray(ours_local_var(state, z, y, w)))
    t_ours, t_ref = _median_times(
        lambda: ours(state, z, y, w), lambda: ref.step(st, zn, yn, wn), reps_ref, inner
    )
    S = params.ZS.shape[0]
    M = params.agg_idx.shape[0]
    per_agent = t_ours / N_AGENTS
    case = f"t={T_LOCAL} S={S} M={M} n={N_AGENTS} {name}, per agent"
    return [
        row("lidgpr_nn_step", case, per_agent, "numpy brute-force NN", t_ref / N_AGENTS),
        row("lidgpr_nn_predictions", case, per_agent, "paper (1 kHz, Xeon)", S / PAPER_RATE),
    ]


def run(quick: bool) -> list[dict]:
    """Run the LiDGPR benchmark.

    Args:
      quick: fewer repetitions (well under 30 s on 2 CPU cores).

    Returns:
      A list of rows ``{benchmark, case, ours_s, peer, peer_s, ratio}``.
    """
    reps = {"reps_ref": 3 if quick else 15, "inner": 8 if quick else 16}
    with jax.enable_x64(True):
        rows = _rows(np.float64, **reps, rtol=1e-9, atol=1e-9)
    rows += _rows(np.float32, **reps, rtol=2e-3, atol=2e-4)
    return rows


if __name__ == "__main__":
    for r in run(quick=True):
        print(
            f"{r['benchmark']:<22} {r['case']:<38} {r['ours_s']:.3g} s  {r['peer']:<21} "
            f"{r['peer_s']:.3g} s  ratio {r['ratio']:8.2f}"
        )
