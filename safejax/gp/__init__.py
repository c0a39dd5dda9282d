"""Gaussian-process core: kernels, exact posterior, fitting, streaming, recursive GP, aggregation.

Typical use::

    from safejax import gp
    k = gp.kernels.RBF(variance=1.0, lengthscale=0.5)
    post = gp.condition(k, X, y, noise=0.01)
    mean, var = gp.predict(post, Xs)
"""

from safejax.gp import aggregation, kernels, means, recursive, streaming
from safejax.gp.exact import (
    Posterior,
    condition,
    cross_covariance,
    log_marginal_likelihood,
    predict,
    predict_blocks,
    sample,
)
from safejax.gp.fit import FitResult, fit

try:
    from safejax.gp import nn  # noqa: F401
except ImportError:
    pass

__all__ = [
    "FitResult",
    "Posterior",
    "aggregation",
    "condition",
    "cross_covariance",
    "fit",
    "kernels",
    "log_marginal_likelihood",
    "means",
    "predict",
    "predict_blocks",
    "recursive",
    "sample",
    "streaming",
]
