"""Reproduction of Fig. 4.3 of the dissertation: the safe grid X_safe,1 vs the safe region.

Sec. 4.5.1 (spec ch4 §4.6, acceptance checks C13 and C20): one robot, the single obstacle of
``zermelo.Params()``, one wind field ``r_w = 0.2``.

1. **Frozen plan X_safe,1 at p = 5.** The robot starts at (20, 80, pi/2) with goal (80, 20).
   ``pi_0`` is planned at ``p_init`` with the prior (``dslap.loop.plan_team``, k = 0) and executed
   for one iteration (``dslap.loop.execute``), which collects the data batch; SL updates the GP
   (``dslap.plan.sl_update``) and the plan of iteration k = 1 is made at level ``p`` ("force p = 5
   for X_safe,1"). With one robot ICA is a no-op. The measurement noise of that batch is drawn
   from ``fold_in(PRNGKey(wind_seed), 1)``: the whole experiment is a function of the config
   (the runner's key is not used).
2. **Execute with the frozen plan.** Every ``eps`` seconds the state's nearest safe grid cell is
   looked up and its policy control held (``cfg.controls[policy]``; straight ahead if X_safe is
   empty, as ``dslap_loop``). ``al.nearest_safe`` is O(cells) per query, so a table
   ``nearest[cell]`` = nearest safe cell of each grid cell's own state is computed once (exact
   brute force in chunks, infinity norm, heading wrapped, lowest flat index on ties, as
   ``al.nearest_safe``) and a rollout uses ``nearest[round(state)]``. This is exact whenever the
   rounded cell is safe (it is then the nearest safe cell, up to exact half-way ties); otherwise it
   approximates ``Nearest(x, X_safe)`` by the answer for a point at most h/2 away per axis. The
   rollouts count how many decisions took that approximate branch.
3. **Safe region.** For each heading of ``HEADINGS`` and an ``n_region x n_region`` lattice of cell
   centres ``(i + 1/2) D / n_region`` the true dynamics (``zermelo.step``, RK4, one robot per
   rollout, vmapped over a batch in a ``lax.while_loop`` that stops when no rollout is left)
   run for at most ``t_roll`` seconds or until goal / obstacle / exit. "Safe" = no obstacle and
   no domain exit; also reported: obstacle-only ([code]'s label) and safe arrival. Starts inside
   the obstacle are unsafe by definition.
4. **Safe grid vs region.** The same rollouts from every grid position at the four headings (the
   grid's own states; heading pi is the cell of -pi). One heading per chunk; the plan is computed
   once per config (``functools.lru_cache``).

The rollouts of a chunk share ``batch`` slots: queued longest first (distance to the goal), a
slot whose rollout has ended is refilled after every ``SEGMENTS_PER_CALL`` Execute steps, so the
cost is close to the sum of the rollouts' own lengths rather than batches x the longest one.

Package layout: :mod:`~experiments.ch4_safe_grid.problem` (Config, constants, start states),
:mod:`~experiments.ch4_safe_grid.run` (the frozen plan, its tables, the rollouts, simulate),
:mod:`~experiments.ch4_safe_grid.report` (labels, metrics, figures, summarize).
"""

from experiments import Experiment, Grid
from experiments.ch4_safe_grid.problem import HEADINGS, Config
from experiments.ch4_safe_grid.report import summarize
from experiments.ch4_safe_grid.run import simulate

EXPERIMENT = Experiment(
    Config,
    simulate,
    summarize,
    description="Ch. 4 Fig. 4.3: dSLAP safe grid X_safe,1 (p = 5) vs the rollout safe region",
    chunks=Grid(heading=lambda config: HEADINGS),
)
