"""Masked FTLPP on the Zermelo boat (beyond the thesis: spec ch6 §7.5, the issue's item 6).

Tasks are Von Karman wind fields with ``r_w ~ U(r_w_lo, r_w_hi)`` drawn per task (i.i.d.); the
boat of Ch. 4 steers with the five angles of Sec. 4.5 from (20, 50) round the obstacle to the
goal disk at (80, 50); the policy is a 6-32-32-5 MLP on the boat's state; the mask of every task
is the dSLAP safe grid under that task's (known) wind — the UnsafeUpdate fixed point of
``planning.reach``, which is Algorithm 12's inevitably-unsafe set under the FR-box transition
model (``rl.meta_zermelo``). Same protocol and four panels as Fig. 6.1 for masked FTLPP and
Meta SRL (``methods`` may add the other two); meta policies are conditioned on the current
task's descriptor (i.i.d. tasks).

Modules: ``problem`` (Config, family, tasks), ``run`` (simulate) and ``report`` (summarize).
"""

from experiments import Experiment
from experiments._ch6 import protocol
from experiments.ch6_zermelo.problem import Config
from experiments.ch6_zermelo.report import summarize
from experiments.ch6_zermelo.run import simulate

EXPERIMENT = Experiment(
    Config,
    simulate,
    summarize,
    description="Ch.6 extension: masked FTLPP vs Meta SRL on the Zermelo boat (masks from dSLAP)",
    chunks=protocol.num_chunks,
    nan_metrics=protocol.NAN_METRICS,
)
