"""Ch. 6, Sec. 6.6: SAILR + FTLPP (spec ch6 §4.4), FTLPP's meta update, SAILR's shield instead
of the mask.

SAILR [174] executes the learner's proposal ``a ~ pi_theta`` unless the fixed backup policy's
cost advantage ``A^c_mu(s, a)`` exceeds ``eta = eps / (2H)``; then the backup ``mu`` controls
the rest of the episode and the learner's surrogate episode ends with reward 0
(``metaenv.rollout(..., execution="shielded")``; the backups and advantages are the task
family's ``MetaEnv.shield``). Adaptation ``U`` learns from the surrogate data; FTLPP's ``R-hat``
is the return of the shielded execution.
"""

from __future__ import annotations

from safejax.rl import ftlpp
from safejax.rl.metaenv import MetaEnv

__all__ = ["method"]


def method(env: MetaEnv, cfg: ftlpp.FTLPPConfig, ctx_dim: int, name: str = "sailr_ftlpp"):
    """SAILR + FTLPP as an ``online.Method`` (``cfg`` as for masked FTLPP)."""
    return ftlpp.method(env, cfg._replace(execution="shielded"), ctx_dim, name)
