"""Reproduction of Sec. 3.5 (Figs. 3.2-3.5): LiDGPR against five benchmarks on 4 robots.

Four robots on spiral trajectories learn a sum-of-sines signal on [1, 10]^2 over the alternating
graph of Sec. 3.5; 10 signals x 10 noise draws = 100 simulations (one chunk per signal, the noise
draws vmapped). Methods: LiDGPR (NN) with the printed fusion weight and with the unit
weight, agent-based GPR (NN), agent-based GPR (full), LiDGPR (full), cNN-GPR, centralized full
GPR. Per iteration we keep, for every robot, the mean over Z* of the latent variance and the
squared error, the gains of LiDGPR (NN) over agent-based GPR (NN) and the bound terms of Theorems
3.3.3 and 3.3.8; at the last iteration the full maps, for the figures.

Package layout: :mod:`~experiments.ch3_lidgpr.problem` (Config, the scenario),
:mod:`~experiments.ch3_lidgpr.run` (simulate, measure), :mod:`~experiments.ch3_lidgpr.report`
(summarize, figures, report text).
"""

from experiments import Experiment
from experiments.ch3_lidgpr.problem import Config
from experiments.ch3_lidgpr.report import summarize
from experiments.ch3_lidgpr.run import measure, simulate

EXPERIMENT = Experiment(
    Config,
    simulate,
    summarize,
    description="Ch.3 Sec. 3.5: LiDGPR (NN) vs five benchmarks, 4 robots, Figs. 3.2-3.5",
    chunks=lambda config: config.n_signals,
    traced=("variance", "snr"),
    # E4 compares the variance gain near other robots' samples with the gain elsewhere; on a
    # small grid (a reduced --set) one of the two sets can be empty and its mean is nan.
    nan_metrics=("checks.E4_gain_near_other_robots_vs_elsewhere.*",),
    measure=measure,
)
