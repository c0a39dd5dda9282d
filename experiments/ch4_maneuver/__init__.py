"""Reproduction of Figs. 4.4-4.5 of the dissertation: the multi-robot maneuver Monte Carlo study.

Robots are placed on the square ring [20, 80]^2 and swap positions (spec ch4 §4.7: the eight
slots R1..R8 with their headings; goal disks of radius 6 m, the obstacle [47.5, 52.5] x [45, 55]).
Configuration c = 0 keeps the slot order; c >= 1 permutes the eight slots with seed c; a team of
size n is the first n robots, priority = order. For every r_w in the config, ``n_fields`` Von
Karman fields (``key = fold_in(fold_in(base, r_w index), field index)``) and every method
(dSLAP, Robust r_w_hat = 0.1, Vanilla, Known: only the (mu, sigma) provider differs), Algorithm 5
runs until every robot has arrived, collided, left X, or ``planner.k_max`` iterations have passed
(``dslap.loop.run``). One chunk = one (method, r_w) pair, all team sizes, configurations
and fields, so a long run checkpoints and resumes per chunk.

Per robot: safe arrival = the goal reached before the horizon with no obstacle contact, no
robot contact (centres closer than 2 zeta) and no domain exit; otherwise the cause is recorded.
Theorem 4.3.2's deterministic core is checked in every iteration of every run.

Package layout: :mod:`~experiments.ch4_maneuver.problem` (Config, slots, configurations, wind
fields), :mod:`~experiments.ch4_maneuver.run` (simulate, contact_diagnostic),
:mod:`~experiments.ch4_maneuver.stats` (cluster CIs, paired sign tests),
:mod:`~experiments.ch4_maneuver.report` (metrics, figures, summarize).
"""

from experiments import Experiment, Grid
from experiments.ch4_maneuver.problem import Config
from experiments.ch4_maneuver.report import summarize
from experiments.ch4_maneuver.run import simulate

EXPERIMENT = Experiment(
    Config,
    simulate,
    summarize,
    description="Ch.4 Figs. 4.4-4.5: dSLAP vs Robust / Vanilla / Known, multi-robot Monte Carlo",
    chunks=Grid(method=lambda config: config.methods, r_w=lambda config: config.r_w),
    nan_metrics=("mean_arrival_time.*",),  # nan where no robot of a team size arrived
)
