"""Reproduction of the toy example of seed 2 (A.4.3, Figs. A.13-A.15): Algorithm 1 vs bisection.

Ground truth ``g(x) = 0.3 + (x - 5) / 80 + sin(1000 / x^2) / 4``, 1000 noisy observations
(noise variance 0.05, choices B4), a GP with the fixed hyper-parameters ``toy.HYPERPARAMETERS``
and the path ``t1 = 8 -> t2 = 17``. One data draw (``data_seed``), many Monte Carlo seeds, one
chunk per seed. Per seed:

* Algorithm 1 (``path_safety.adaptive``) with the settings ``options`` (an
  ``EstimatorOptions``): tolerance ``options.eps`` and N = ``options.n_samples`` on
  ``options.num_candidates`` equally spaced candidates: the in-loop estimate ``xi_hat``, the
  number of points, the points, the xi and residual-risk traces;
* a fresh re-estimate at the final points with ``n_fresh`` new samples (``mc_orthant`` on the
  selected sub-covariance, spec §5 B.11);
* the bisection benchmark of A.4.3: the points ``8 + 9 * bisection_fractions(bisection_points)``
  (posterior at exactly those points) added in bisection order, ``xi_hat`` after every point from
  one set of draws (``adaptive.sequential_orthant``);
* a dense-grid reference: ``mc_orthant`` on every ``reference_stride``-th candidate with
  ``n_reference`` samples. Every seed draws its own reference samples; the reported reference
  pools them (``n_seeds * n_reference`` samples).

Package layout: :mod:`~experiments.seed2_toy.problem` (Config, the data draw and its GP posterior,
the bisection grid), :mod:`~experiments.seed2_toy.run` (simulate),
:mod:`~experiments.seed2_toy.report` (summarize, metrics, figures, report text).
"""

from experiments import Experiment
from experiments.seed2_toy.problem import Config
from experiments.seed2_toy.report import summarize
from experiments.seed2_toy.run import simulate

EXPERIMENT = Experiment(
    Config,
    simulate,
    summarize,
    description="Seed 2 A.4.3: toy path, Algorithm 1 vs bisection grid, Figs. A.13-A.15",
    chunks=lambda config: config.n_seeds,
    mode="traced",  # simulate is pure jax: one jit(vmap(simulate)) per chunk
    traced=("options.eps",),
)
