"""Plain NumPy transcription of Algorithms 1-4 (Chapter 3), used as the test oracle.

Stored data, brute-force nearest neighbours (first index among ties), Python loops over agents
and test points, written directly from the algorithm listings (not from the library code).
"""

from __future__ import annotations

import numpy as np


def k(z1, z2, variance, ell):
    """SE kernel ``variance exp(-|z1 - z2|^2 / (2 ell^2))`` for one pair."""
    d = np.asarray(z1, float) - np.asarray(z2, float)
    return variance * np.exp(-np.dot(d, d) / (2.0 * ell**2))


def nearest(z, Z):
    """First index of the nearest row of ``Z`` to ``z`` (brute force)."""
    best, best_d = -1, np.inf
    for j in range(len(Z)):
        d = np.sum((np.asarray(Z[j]) - z) ** 2)
        if d < best_d:
            best, best_d = j, d
    return best, best_d


def agpr_nn(Zi, yi, ZS, s2, variance, ell):
    """Algorithm 2: for each z*, full GPR on the single nearest pair."""
    mu, var = np.zeros(len(ZS)), np.zeros(len(ZS))
    for s, zs in enumerate(ZS):
        j, _ = nearest(zs, Zi)
        zp, yp = Zi[j], yi[j]
        kk = k(zp, zp, variance, ell) + s2
        mu[s] = k(zs, zp, variance, ell) / kk * yp
        var[s] = k(zs, zs, variance, ell) - k(zs, zp, variance, ell) ** 2 / kk
    return mu, var


def full_gpr(Z, y, noise, ZS, variance, ell):
    """Eq. (2.1) with a diagonal of per-point noise; latent variance."""
    Z = np.asarray(Z, float)
    K = np.array([[k(a, b, variance, ell) for b in Z] for a in Z]) + np.diag(noise)
    Ks = np.array([[k(a, b, variance, ell) for b in Z] for a in ZS])
    mu = Ks @ np.linalg.solve(K, np.asarray(y, float))
    var = variance - np.einsum("sj,js->s", Ks, np.linalg.solve(K, Ks.T))
    return mu, var


def fgpr(mu_c, var_c, mu_hat, var_hat, var_ave, ZS, agg_idx, w, variance, ell):
    """Algorithm 4 for one agent, printed form (strict comparisons beyond 16 eps variance)."""
    tol = 16 * np.finfo(float).eps * variance
    qual = [m for m in range(len(agg_idx)) if var_hat[m] < var_c[agg_idx[m]] - tol]
    qual = [m for m in qual if var_ave[m] < var_c[agg_idx[m]] - tol]
    mask = np.zeros(len(agg_idx), bool)
    mask[qual] = True
    if not qual:
        return mu_c.copy(), var_c.copy(), mask, -np.ones(len(ZS), int)
    mu_f, var_f, near = mu_c.copy(), var_c.copy(), np.zeros(len(ZS), int)
    ZA = [ZS[agg_idx[m]] for m in qual]
    for s, zs in enumerate(ZS):
        j, _ = nearest(zs, ZA)
        m = qual[j]
        near[s] = m
        a = agg_idx[m]
        g = min(var_c[s], var_c[a]) * w / k(zs, zs, variance, ell)
        gk = g * k(zs, ZS[a], variance, ell)
        v = gk / var_c[a]
        mu_f[s] = mu_c[s] + v * (mu_hat[m] - mu_c[a])
        var_f[s] = var_c[s] + v**2 * (var_hat[m] - var_c[a])
    return mu_f, var_f, mask, near


def lidgpr(
    ZS, agg_idx, Z_traj, Y, W_seq, noise, variance, ell, weight="theory", delay=0, local="nn"
):
    """Algorithm 1 for all agents and steps; returns a list (over t) of dicts of arrays."""
    ZS = np.asarray(ZS, float)
    T, n = np.asarray(Y).shape
    M = len(agg_idx)
    s2h = 1.0 / np.mean(1.0 / noise)
    c = variance / (variance + s2h)
    psi = variance / (variance + noise)
    if weight == "theory":
        w = np.maximum(0.0, c - psi)
    elif weight == "gated_unit":
        w = (c > psi).astype(float)
    else:
        w = np.ones(n)
    # theta, xi, lambda
    r0 = np.stack([np.zeros(M), np.full(M, 1.0 / variance), np.full(M, variance)])
    if delay == 0:
        x = np.stack([r0] * n)
        r_prev = np.stack([r0] * n)  # R(t-1)
    else:
        x = np.zeros((n, 3, M))
        r_prev = np.stack([r0] * n)  # R(t-1)
        r_prev2 = np.zeros((n, 3, M))  # R(t-2)
    data = [([], []) for _ in range(n)]
    out = []
    for t in range(T):
        A = np.asarray(W_seq[t])
        rec = {k_: [] for k_ in ("mu_local", "var_local", "mu", "var", "qualified", "nearest")}
        r = np.zeros((n, 3, M))
        loc = []
        for i in range(n):
            data[i][0].append(np.asarray(Z_traj[t][i], float))
            data[i][1].append(float(Y[t][i]))
            if local == "nn":
                mu_c, var_c = agpr_nn(data[i][0], data[i][1], ZS, noise[i], variance, ell)
            else:
                mu_c, var_c = full_gpr(
                    data[i][0], data[i][1], np.full(t + 1, noise[i]), ZS, variance, ell
                )
            loc.append((mu_c, var_c))
            va = var_c[agg_idx]
            r[i] = np.stack([mu_c[agg_idx] / va, 1.0 / va, va])
        x_new = np.zeros_like(x)
        for i in range(n):  # Alg. 3 lines 4, 6, 8
            mixing = x[i].copy()
            for j in range(n):
                if j != i:
                    mixing += A[i, j] * (x[j] - x[i])
            dr = r[i] - r_prev[i] if delay == 0 else r_prev[i] - r_prev2[i]
            x_new[i] = mixing + dr
        x = x_new
        if delay == 1:
            r_prev2 = r_prev
        r_prev = r
        rec["mu_hat"], rec["var_hat"], rec["var_ave"] = [], [], []
        for i in range(n):
            var_hat = 1.0 / x[i, 1]
            mu_hat = var_hat * x[i, 0]
            var_ave = x[i, 2]
            mu_f, var_f, mask, near = fgpr(
                loc[i][0], loc[i][1], mu_hat, var_hat, var_ave, ZS, agg_idx, w[i], variance, ell
            )
            for key, val in zip(
                ("mu_local", "var_local", "mu_hat", "var_hat", "var_ave", "mu", "var"),
                (*loc[i], mu_hat, var_hat, var_ave, mu_f, var_f),
                strict=True,
            ):
                rec[key].append(val)
            rec["qualified"].append(mask)
            rec["nearest"].append(near)
        out.append({key: np.stack(val) for key, val in rec.items()})
    return out


# ---------------------------------------------------------------------------------------------
# small problems shared by the tests (Sec. 3.5 setting, reduced)

A1 = np.array([[0.5, 0, 0.5, 0], [0, 0.5, 0, 0.5], [0.5, 0, 0.5, 0], [0, 0.5, 0, 0.5]])
A2 = np.array(
    [[0.5, 0.25, 0, 0.25], [0.25, 0.5, 0.25, 0], [0, 0.25, 0.5, 0.25], [0.25, 0, 0.25, 0.5]]
)


def alternating(T):
    """``W_seq[k] = A(k)`` of Sec. 3.5 for ``k = 0..T-1`` (A_1 at odd, A_2 at even k)."""
    return np.stack([A1 if k % 2 else A2 for k in range(T)])


def grid(side, lo=0.0, step=0.5):
    """``side x side`` grid with exact binary coordinates (distance ties are exact)."""
    g = lo + step * np.arange(side)
    X, Yg = np.meshgrid(g, g, indexing="ij")
    return np.stack([X.ravel(), Yg.ravel()], axis=1)


def spiral(T, scale=0.5):
    """Sec. 3.5 spiral trajectories for 4 robots, shrunk by ``scale``: ``(T, 4, 2)``."""
    z = np.array([[2.5, 2.5], [2.5, 7.5], [7.5, 7.5], [7.5, 2.5]]) * scale
    out = []
    for t in range(1, T + 1):
        z = z + scale * 0.05 * t * np.array([np.sin(0.5 * t), np.cos(0.5 * t)])
        out.append(z.copy())
    return np.stack(out)


def signal(Z, seed=0):
    """A sum-of-sines signal as in Sec. 3.5."""
    rng = np.random.default_rng(seed)
    alpha = rng.normal(0, 0.1, 10)
    w = rng.normal(0, 1, (10, 2))
    return np.sum(alpha * np.sin(np.asarray(Z) @ w.T), axis=-1) * 5.0
