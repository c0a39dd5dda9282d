"""Config and problem of ``seed2_toy`` (seed 2, A.4.3): the data draw, its GP posterior on the
path and the bisection grid, shared by simulate and the report."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from experiments.framework.config import FIXED, check_at_least, check_nested, get_path
from safejax.planning import path_safety as ps
from safejax.planning import toy
from safejax.planning.options import EstimatorOptions

_UNREAD = "not read by Algorithm 1"


@dataclasses.dataclass(frozen=True)
class Config:
    """Configuration of the A.4.3 toy study (defaults = paper scale).

    Attributes:
      data_seed: PRNG seed of the training data draw (seed 2 gives xi_ref ~ 0.80; seeds 1 and 3
        an almost safe path, ~0.97).
      n_train: number of noisy training points (paper: 1000).
      noise_var: observation noise variance (the appendix's N(0, 0.05), read as a variance).
      n_seeds: Monte Carlo seeds (chunks).
      options: Algorithm 1's settings (``planning.options.EstimatorOptions``): eps the
        tolerance of Eq. (5) (paper: 1e-3), n_samples its N and the bisection benchmark's
        (paper: 3000), num_candidates the equally spaced candidates on [8, 17], max_points the
        capacity of its discretization, stop_rule, selection, estimator, qmc, replicas.
      n_fresh: samples of the fresh re-estimate at the final adaptive points.
      bisection_points: m_max of the bisection benchmark (paper: 1000 iterations).
      reference_stride: the reference uses every stride-th candidate.
      n_reference: samples of the reference estimate per seed.
      match_tol: |xi_bisection(m) - xi_ref| tolerance for ``bisection_points_to_match``.
      x64: run in float64.
    """

    data_seed: int = 2
    n_train: int = 1000
    noise_var: float = 0.05
    n_seeds: int = 20
    options: EstimatorOptions = dataclasses.field(
        default=EstimatorOptions(eps=1e-3, num_candidates=2049),
        metadata={
            FIXED: {
                "method": "Algorithm 1, 'adaptive'",
                **dict.fromkeys(("spacing", "gamma", "screen", "max_level"), _UNREAD),
            }
        },
    )
    n_fresh: int = 20000
    bisection_points: int = 1000
    reference_stride: int = 2
    n_reference: int = 20000
    match_tol: float = 0.005
    x64: bool = True

    def __post_init__(self):
        check_at_least(self, ("n_train", "n_seeds", "options.n_samples", "n_fresh", "n_reference"))
        if self.data_seed < 0:
            raise ValueError(f"data_seed: expected an integer >= 0, got {self.data_seed}")
        o = self.options
        if o.num_candidates is None:
            raise ValueError("options.num_candidates: expected an integer >= 2, got None")
        for name in ("options.num_candidates", "options.max_points", "bisection_points"):
            if get_path(self, name) < 2:
                raise ValueError(f"{name}: expected an integer >= 2, got {get_path(self, name)}")
        if o.max_points > o.num_candidates:
            raise ValueError(
                f"options.max_points: expected at most options.num_candidates = "
                f"{o.num_candidates}, got {o.max_points}"
            )
        if not 1 <= self.reference_stride < o.num_candidates:
            raise ValueError(
                "reference_stride: expected 1..options.num_candidates - 1, got "
                f"{self.reference_stride}"
            )
        if not 0.0 < o.eps < 1.0:
            raise ValueError(f"options.eps: expected a value in (0, 1), got {o.eps}")
        if o.estimator not in ("indicator", "rao_blackwell"):
            raise ValueError(
                f"options.estimator: expected 'indicator' or 'rao_blackwell', got {o.estimator!r}"
            )
        object.__setattr__(self, "options", o._replace(method="adaptive"))
        check_nested("options", self.options)
        for name in ("noise_var", "match_tol"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected a value > 0, got {getattr(self, name)}")


def _edge(dtype):
    return jnp.asarray([[toy.PATH[0]], [toy.PATH[1]]], dtype)


def problem(config: Config):
    """The data draw, its GP posterior and the candidates of Algorithm 1.

    Returns:
      ``(X (n, 1), z (n,), post, t (K,), mean (K,), cov (K, K))`` with ``t`` equally spaced on
      the path [8, 17] and the joint latent posterior at ``t``.
    """
    X, z = toy.data(jax.random.PRNGKey(config.data_seed), config.n_train, config.noise_var)
    post = toy.posterior(X, z)
    t = jnp.linspace(*toy.PATH, config.options.num_candidates, dtype=X.dtype)
    _, mean, cov = ps.path_posterior(post, _edge(X.dtype), t - toy.PATH[0])
    return X, z, post, t, mean, cov


def bisection_positions(config: Config, dtype=None):
    """(bisection_points,) the bisection grid 8, 17, 12.5, 10.25, 14.75, ... of A.4.3."""
    frac = jnp.asarray(ps.bisection_fractions(config.bisection_points), dtype)
    return toy.PATH[0] + (toy.PATH[1] - toy.PATH[0]) * frac
