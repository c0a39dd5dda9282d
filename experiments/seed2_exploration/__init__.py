"""Reproduction of seed 2, Sec. 7.3 and A.4.2 (Figs. A.4-A.12): a vacuum-cleaning robot explores a
room with a contact sensor, learns a GP implicit surface and plans the 36 target-pair paths.

World: ``scenarios.exploration_world`` (our furniture and targets; the paper's geometry is not
published). One run per chunk (10 in the paper, different seeds), ``n_iterations`` iterations (51).
Iteration k, with the data D_k of the first k moves:

1. GP (``surface.EXPLORATION``: l = 0.07, noise std 0.05, z = 0.3 free / -0.2 touched) on D_k;
   D_0 is ``n_start`` free points on a circle of radius ``start_radius`` around the start.
2. One vertex set: the robot, the 9 targets and farthest-point samples of a pool (``pool_size``
   uniform points of the room with posterior mean > 0, i.e. P(g > 0) > 0.5). Every kNN pair is
   evaluated once (Algorithm 1, N = 1000, eps = 0.02); the exploration roadmap keeps p > 0.7, the
   evaluation roadmap p > 0.8 (same vertices and edge probabilities, two thresholds).
3. Evaluation: weighted-planner paths (w = d + rho (1 - p), rho = 10, one Dijkstra tree per
   target) between the 36 target pairs on the 0.8 roadmap, scored jointly in one batched call,
   checked against the TRUE obstacles; the metric counts paths that exist and are collision-free.
4. Exploration (not after the last iteration): probes ``q = v + leg_length (cos a, sin a)`` for
   every vertex v reachable from the robot on the 0.7 roadmap and ``n_directions`` angles; the
   goal is the probe of largest posterior variance (the most unexplored place next to the safe
   region; probes within 1 % of the best variance tie and the one of least weighted roadmap cost
   wins). The robot follows the weighted path to v and then the straight leg to q with
   ``scenarios.traverse`` (free points every ``sensor_step``, a touched point at the first
   contact), stops at its last free point (after a contact: ``BACKOFF`` free points back), and
   the free points at least ``min_separation`` away from all stored data are added (touched
   points always).

All random draws derive from the chunk key; the GP data live in a fixed-capacity masked buffer
(sizes rounded up to ``bucket`` to bound recompilation). Host-side (numpy / scipy) between the
jitted pieces, hence the host-side mode; ``--seeds`` is not supported.

Package layout: :mod:`~experiments.seed2_exploration.problem` (Config, constants, the GP on the
data buffer), :mod:`~experiments.seed2_exploration.run` (simulate and its host-side pieces),
:mod:`~experiments.seed2_exploration.report` (summarize, metrics, figures, report text).
"""

from experiments import Experiment
from experiments.seed2_exploration.problem import Config
from experiments.seed2_exploration.report import summarize
from experiments.seed2_exploration.run import simulate

EXPERIMENT = Experiment(
    Config,
    simulate,
    summarize,
    description=(
        "Seed 2 Sec. 7.3 / A.4.2: GP-PRM exploration robot, 36 target paths, Figs. A.4-A.12"
    ),
    chunks=lambda config: config.n_runs,
)
