"""Reproduction of Fig. 6.1 (a): online safe meta-RL on Frozen Lake maps from a Markov chain.

4x4 maps of the flip chain (keep 0.2, validity check), non-slippery by default (``slippery``
for the eps > 0 variants), tabular logits, the tabular CRPO step as ``U``, hard masking
(eps = 0) — spec ch6 §4.2. Each seed draws its own training chain and a test chain that
continues from the last training map; the meta policies are conditioned on the previous map.
The four methods share the seed's maps and keys (``experiments._ch6``).

Modules: ``problem`` (Config, family, tasks), ``run`` (simulate) and ``report`` (summarize).
"""

from experiments import Experiment
from experiments._ch6 import protocol
from experiments.ch6_frozen_lake.problem import Config
from experiments.ch6_frozen_lake.report import summarize
from experiments.ch6_frozen_lake.run import simulate

EXPERIMENT = Experiment(
    Config,
    simulate,
    summarize,
    description="Ch.6 Fig. 6.1(a): masked FTLPP vs Meta SRL, masked FTML, SAILR on Frozen Lake",
    chunks=protocol.num_chunks,
    nan_metrics=protocol.NAN_METRICS,
)
