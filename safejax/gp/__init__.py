"""Gaussian-process core: kernels, exact posterior, fitting, streaming, recursive GP, aggregation.

=============== ==============================================================================
``exact``       exact regression, R&W Alg. 2.1 (``condition`` / ``predict`` are re-exported)
``kernels``     RBF, Matern 3/2 and 5/2, sums / products, as pytrees; a new stationary kernel
                subclasses ``kernels.Stationary`` and defines ``profile(r2)``
``means``       prior mean functions
``fit``         type-II maximum likelihood of the hyperparameters (``gp.fit`` is the function)
``nn``          1-NN GP regression on a fixed test set (LiDGPR's local model, Ch. 3 Alg. 2)
``streaming``   fixed-capacity streaming exact GP, O(capacity^2) per observation
``recursive``   Huber's recursive GP on basis vectors (dSLAP's SL, Ch. 4)
``aggregation`` product-of-experts rules
=============== ==============================================================================

Typical use::

    from safejax import gp
    k = gp.kernels.RBF(variance=1.0, lengthscale=0.5)
    post = gp.condition(k, X, y, noise_var=0.01)
    mean, var = gp.predict(post, Xs)
"""

from safejax.gp import aggregation, exact, kernels, means, nn, recursive, streaming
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

__all__ = [
    "FitResult",
    "Posterior",
    "aggregation",
    "condition",
    "cross_covariance",
    "exact",
    "fit",
    "kernels",
    "log_marginal_likelihood",
    "means",
    "nn",
    "predict",
    "predict_blocks",
    "recursive",
    "sample",
    "streaming",
]
