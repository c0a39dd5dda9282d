"""simulate of ``seed2_toy`` (seed 2, A.4.3): one Monte Carlo seed per chunk."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from experiments.seed2_toy.problem import Config, _edge, bisection_positions, problem
from safejax.planning import adaptive as ad
from safejax.planning import path_safety as ps
from safejax.planning import toy


def fresh_estimate(key, mean, cov, order, n_samples: int):
    """``mc_orthant`` at the points ``order`` (-1 = padding) with fresh draws.

    Padding coordinates become independent, unit-variance and far positive (they never fail),
    so the padded problem has the orthant probability of the selected sub-vector.

    Args:
      key: PRNG key; mean: (K,); cov: (K, K); order: (P,) int, -1 past the used points.

    Returns:
      ``(p, stderr)``.
    """
    valid = order >= 0
    idx = jnp.maximum(order, 0)
    scale = jnp.max(jnp.diagonal(cov))
    sub_mean = jnp.where(valid, mean[idx], 1e3 * jnp.sqrt(scale))
    pair = valid[:, None] & valid[None, :]
    sub_cov = jnp.where(pair, cov[idx][:, idx], 0.0)
    sub_cov = sub_cov + jnp.diag(jnp.where(valid, 0.0, scale))
    return ps.mc_orthant(key, sub_mean, sub_cov, n_samples)


def simulate(config: Config, key, chunk, traced):
    """One Monte Carlo seed: Algorithm 1, its fresh re-estimate, the bisection trace, reference."""
    del chunk  # the runner already folded it into the key
    opts = config.options
    eps = traced.get("options.eps", opts.eps)
    k_ad, k_fresh, k_bis, k_ref = jax.random.split(key, 4)
    X, z, post, t, mean, cov = problem(config)

    res = ps.adaptive(k_ad, mean, cov, opts._replace(eps=eps))
    fresh, fresh_se = fresh_estimate(k_fresh, mean, cov, res.order, config.n_fresh)

    tb = bisection_positions(config, t.dtype)
    _, mean_b, cov_b = ps.path_posterior(post, _edge(t.dtype), tb - toy.PATH[0])
    order_b = jnp.arange(config.bisection_points)
    bis = ad.sequential_orthant(k_bis, mean_b, cov_b, order_b, n_samples=opts.n_samples)

    sl = slice(None, None, config.reference_stride)
    ref, ref_se = ps.mc_orthant(k_ref, mean[sl], cov[sl, sl], config.n_reference)

    points = jnp.where(res.order >= 0, t[jnp.maximum(res.order, 0)], jnp.nan)
    return {
        "adaptive": {
            "prob": res.prob,
            "stderr": res.stderr,
            "n_points": res.n_points,
            "order": res.order,
            "points": points,
            "xi_trace": res.xi_trace,
            "residual_trace": res.residual_trace,
            "residual": res.residual,
            "converged": res.converged,
        },
        "fresh": {"prob": fresh, "stderr": fresh_se},
        "bisection": {"xi_trace": bis},
        "reference": {"prob": ref, "stderr": ref_se},
        # the same in every chunk (one data draw); kept for the figures
        "model": {
            "t": t,
            "mean": mean,
            "sd": jnp.sqrt(jnp.maximum(jnp.diagonal(cov), 0.0)),
            "X": X[:, 0],
            "z": z,
        },
    }
