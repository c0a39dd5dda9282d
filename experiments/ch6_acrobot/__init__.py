"""Reproduction of Fig. 6.1 (b): online safe meta-RL on Acrobot tasks of random masses.

Gymnasium's Acrobot (book dynamics, RK4, dt 0.2) with masses and centres of mass |1 + n|,
|0.5 + n|, n ~ N(0, 0.2^2) i.i.d. per task; the thesis's reward y + 2 (0 once violated); the
direction-0 velocity-torque constraint with its rule mask (eps = 0.5, H = 200); the 6-64-64-3
MLP policy; ``U`` = one REINFORCE-CRPO step on 10 episodes (spec ch6 §4.2, the cheap option of
A11 instead of TRPO). Tasks are i.i.d., so the meta policies are conditioned on the current
task's descriptor (spec A16).

Modules: ``problem`` (Config, family, tasks), ``run`` (simulate) and ``report`` (summarize).
"""

from experiments import Experiment
from experiments._ch6 import protocol
from experiments.ch6_acrobot.problem import Config
from experiments.ch6_acrobot.report import summarize
from experiments.ch6_acrobot.run import simulate

EXPERIMENT = Experiment(
    Config,
    simulate,
    summarize,
    description="Ch.6 Fig. 6.1(b): masked FTLPP vs Meta SRL, masked FTML, SAILR on Acrobot",
    chunks=protocol.num_chunks,
    nan_metrics=protocol.NAN_METRICS,
)
