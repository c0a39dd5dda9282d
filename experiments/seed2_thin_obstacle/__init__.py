"""Reproduction of the thin-obstacle study of seed 2 (Sec. 7.1, Table 1, Fig. A.3).

The scenario is ``scenarios.thin_wall()`` (a wall 0.008 thick), its implicit-surface data and the
GP of ``surface.THIN_OBSTACLE`` (sigma_g^2 0.5, l 0.05, noise std 0.01; z = 0 on the surface,
1 free, -1 inside). Three path-safety evaluators are compared, one chunk each (``METHODS``):

* ``coarse``: equidistant points at most 0.012 apart (Table 1 "equidistant coarse");
* ``adaptive``: Algorithm 1 (eps 0.01, N 3000) on a dense candidate grid;
* ``fine``: equidistant at most 0.006 apart (Table 1 "equidistant fine").

Per method (one chunk):

1. **Along one path (the mechanism).** ``xi`` of the scenario's perpendicular ``crossing``; the
   fraction of a family of parallel crossings, shifted along the wall and along their own
   direction, that the method calls safe (``p > p_min``); the GP-free synthetic dip of spec §5 C.14.
2. **GP-PRM (Algorithms 2 and 3).** Vertices by farthest-point sampling from a pool of uniform
   points whose posterior mean is positive (the planner sees the GP only, not the signed
   distance); every k-NN pair evaluated with the method and kept when ``p > p_min``; kept edges that
   cross the true obstacles (``geometry.segment_collides``); the waypoint plan (Algorithm 3,
   whole path scored with the same method) from start to goal and whether it collides.

The vertex set and the pairs are the same for every method (they depend on the data only). Each
pair is also probed densely for its smallest posterior mean: a crossing where the GP mean never
goes negative is "GP-invisible" (a model limit: every evaluator of this posterior calls it safe),
one where it does is "GP-visible" (an evaluator that misses it has failed).

Timings are wall-clock on the host, compilation included, so they are noisy and only comparable
within one run.

Package layout: :mod:`~experiments.seed2_thin_obstacle.problem` (Config, the scenario and its GP,
the evaluator options, the offset family and the synthetic dip),
:mod:`~experiments.seed2_thin_obstacle.run` (simulate),
:mod:`~experiments.seed2_thin_obstacle.report` (summarize, metrics, figures, report text).
"""

from experiments import Experiment, Grid
from experiments.seed2_thin_obstacle.problem import METHODS, Config
from experiments.seed2_thin_obstacle.report import summarize
from experiments.seed2_thin_obstacle.run import simulate

EXPERIMENT = Experiment(
    Config,
    simulate,
    summarize,
    description="Seed 2 Sec. 7.1: thin obstacle, adaptive vs equidistant coarse / fine, GP-PRM",
    chunks=Grid(method=lambda config: METHODS),
)
