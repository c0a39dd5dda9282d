"""The baselines of Fig. 6.1 (spec ch6 §4.4), each an ``online.Method``.

* ``meta_srl``: Meta SRL [172] — unmasked CRPO adaptation, meta policy the state-visitation
  weighted average of the adapted policies (tabular) or the last adapted policy (neural).
* ``ftml``: masked FTML [168] — a MAML meta-gradient through the adaptation step on past tasks,
  whose simulators are queried again (the extra samples of claim C3).
* ``sailr``: SAILR [174] + FTLPP — FTLPP's meta update with advantage-based intervention by a
  fixed backup policy instead of the mask.
"""

from safejax.rl.meta_baselines import ftml, meta_srl, sailr

__all__ = ["ftml", "meta_srl", "sailr"]
