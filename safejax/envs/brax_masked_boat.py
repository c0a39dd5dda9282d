"""Deprecated alias of :mod:`safejax.rl.brax_masked_boat` (the masked boat is an ``rl`` family)."""

import sys
import warnings

from safejax.rl import brax_masked_boat as _moved

warnings.warn(
    "safejax.envs.brax_masked_boat is deprecated: import safejax.rl.brax_masked_boat",
    DeprecationWarning,
    stacklevel=2,
)
sys.modules[__name__] = _moved
