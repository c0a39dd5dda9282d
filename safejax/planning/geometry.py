"""Deprecated alias of :mod:`safejax.geometry` (the library's one 2-d geometry module)."""

import sys
import warnings

from safejax import geometry as _geometry

warnings.warn(
    "safejax.planning.geometry is deprecated: import safejax.geometry",
    DeprecationWarning,
    stacklevel=2,
)
sys.modules[__name__] = _geometry
