"""Reproduction of Tables 4.1 and 4.2 of the dissertation: dSLAP's computation time.

The 8-robot configuration of Fig. 4.4b (configuration 0 of ``ch4_maneuver``) in one r_w = 0.2
field. The closed loop of Algorithm 5 is driven robot by robot so that each phase of the
computation module can be timed on its own (jitted, warmed up, ``block_until_ready``):

* SL: the recursive-GP update with the previous iteration's batch and the provider's
  (mu, sigma, sigma_bar) on the grid;
* Discrete + OCA: the FR boxes and the obstacle fixed point;
* ICA: the seeds of the higher-priority robots' broadcasts and the continued fixed point;
* AL: the MPC (4.3) policy table.

Table 4.1 = per robot, the mean +- std over the iterations at p = 5 (k >= 2) of each phase;
Table 4.2 = the total per robot and iteration for teams of n = 1, 2, 4, 6, 8 (one chunk each).
Retired robots are not timed. The paper ran Python on a Xeon Silver 4112; only the shares and
the trends (D + OCA largest, ICA growing with the priority index, flat in n) compare.

Package layout: :mod:`~experiments.ch4_timing.problem` (Config, PHASES),
:mod:`~experiments.ch4_timing.run` (the timed phases, run_team, simulate),
:mod:`~experiments.ch4_timing.report` (metrics, figure, summarize).
"""

from experiments import Experiment, Grid
from experiments.ch4_timing.problem import Config
from experiments.ch4_timing.report import summarize
from experiments.ch4_timing.run import simulate

EXPERIMENT = Experiment(
    Config,
    simulate,
    summarize,
    description="Ch.4 Tables 4.1-4.2: per-robot, per-iteration time of SL, Discrete+OCA, ICA, AL",
    chunks=Grid(team_size=lambda config: config.team_sizes),
    # [mean, std] is nan for a robot / team size with no timed iteration
    nan_metrics=("phase_seconds.*", "total_seconds_by_n.*", "phase_share.*"),
)
