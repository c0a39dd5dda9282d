"""Shared cases of the orthant-probability tests: random correlated Gaussians and scipy's
multivariate normal CDF as the reference."""

import numpy as np
from scipy import stats


def case(seed, m):
    """A random (mean (m,), cov (m, m)) with mean around 1 and a well-conditioned covariance."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((m, m))
    return 1.0 + 0.5 * rng.standard_normal(m), A @ A.T / m + 0.5 * np.eye(m)


def scipy_orthant(mean, cov):
    """``P(z > 0)`` for ``z ~ N(mean, cov)`` by scipy's ``multivariate_normal.cdf``."""
    mvn = stats.multivariate_normal(mean=-mean, cov=cov, maxpts=10**7, abseps=1e-9, releps=1e-9)
    return float(mvn.cdf(np.zeros(len(mean))))
