"""Reproduction of Table A.1 of seed 2: GP-PRM runtime, adaptive vs equidistant evaluation.

Four Sec. 7.2-like scenarios (``scenarios.fig2_scenarios()``: fig2b..fig2e, our geometry; the
paper's is not published) with discs raised to the length scale (``min_radius``), the A.4.1
hyper-parameters (sigma_g^2 0.5, l 0.08, noise std 0.1, targets 0 on surfaces / 1 free),
n_V = 100, k_NN = 5, p_min = 0.7, N = 3000, eps = 0.01 and the waypoint planner (Algorithm 3)
from the scenario's start to its goal. Per scenario (one chunk)
and run (a different key: first roadmap vertex and Monte Carlo draws), the wall-clock time of
roadmap creation (Algorithm 2) and of planning, with

* adaptive: Algorithm 1 on every edge and every candidate path;
* equidistant: the Table A.1 baseline, refining equally spaced points until the predictive
  covariance is numerically indefinite and keeping the last valid estimate
  (``path_safety.until_indefinite``, doubling levels, choices B3).

The first ``warmup`` calls of each method per scenario compile; they are timed separately
(``compile_s``) and excluded from the runs, as the paper's NumPy code had nothing to compile.

Package layout: :mod:`~experiments.seed2_runtime.problem` (Config, the scenario set-up),
:mod:`~experiments.seed2_runtime.run` (simulate, the timed runs),
:mod:`~experiments.seed2_runtime.report` (summarize, metrics, figures, report text).
"""

from experiments import Experiment, Grid
from experiments.seed2_runtime.problem import Config
from experiments.seed2_runtime.report import summarize
from experiments.seed2_runtime.run import simulate

EXPERIMENT = Experiment(
    Config,
    simulate,
    summarize,
    description="Seed 2 Table A.1: GP-PRM creation and planning time, adaptive vs equidistant",
    chunks=Grid(scenario=lambda config: config.scenarios),
)
