"""Second source, Sec. A.4.3: the 1-D toy safety model.

Ground truth ``g(x) = 0.3 + (x - 5) / 80 + sin(1000 / x^2) / 4`` on [5, 25], observed with
Gaussian noise; a GP trained on 1000 noisy observations is the safety model of the path
``t1 = 8 -> t2 = 17``. ``g > 0`` everywhere (min 0.053 near x = 5.26), so the path's unsafety
comes from the GP's uncertainty only; on [8, 17] g has minima near 9.53 and 14.45.

The appendix writes the noise as ``N(0, 0.05)``; we read 0.05 as the variance (choices B4):
with standard deviation 0.05 the posterior is certain enough that the path is safe with
probability ~1 and Algorithm 1 stops at its two end points.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from safejax import _checks
from safejax import gp as _gp

__all__ = ["DOMAIN", "PATH", "MINIMA", "HYPERPARAMETERS", "safety", "data", "posterior"]

DOMAIN = (5.0, 25.0)
PATH = (8.0, 17.0)
MINIMA = (9.527, 14.452)  # interior minima of g on [8, 17]

# Maximum-likelihood fit on one draw of 1000 points with noise variance 0.05 (signal variance,
# length scale, noise variance). ML fits of other draws range from length scale 0.44 to 1.1;
# the longer ones smooth the dip at x = 9.5 away (choices B5).
HYPERPARAMETERS = {"variance": 0.17, "lengthscale": 0.445, "noise_var": 0.0543}


def safety(x):
    """The ground truth g(x) (elementwise)."""
    x = jnp.asarray(x)
    return 0.3 + (x - 5.0) / 80.0 + 0.25 * jnp.sin(1000.0 / x**2)


def data(key, n: int = 1000, noise_var: float = 0.05, dtype=None):
    """``n`` inputs uniform on [5, 25] and observations ``g(x) + e``, ``e ~ N(0, noise_var)``.

    Returns:
      ``(X (n, 1), z (n,))``.
    """
    n = _checks.count("n", n)
    noise_var = _checks.positive("noise_var", noise_var)
    dtype = dtype or jnp.result_type(float)
    kx, ke = jax.random.split(key)
    x = jax.random.uniform(kx, (n,), dtype, *DOMAIN)
    z = safety(x) + jnp.sqrt(noise_var) * jax.random.normal(ke, (n,), dtype)
    return x[:, None], z


def posterior(X, z, kernel=None, noise_var=None) -> _gp.Posterior:
    """The GP safety model (zero prior mean).

    Args:
      X: ``(n, 1)`` inputs; z: ``(n,)`` observations (:func:`data`).
      kernel: a ``gp.kernels.Kernel`` (e.g. ``Matern52``); default the RBF of
        ``HYPERPARAMETERS``, ``RBF(variance, lengthscale)``.
      noise_var: observation-noise variance; default ``HYPERPARAMETERS["noise_var"]``.

    Returns:
      ``gp.condition(kernel, X, z, noise_var)``.
    """
    hp = HYPERPARAMETERS
    if kernel is None:
        kernel = _gp.kernels.RBF(variance=hp["variance"], lengthscale=hp["lengthscale"])
    return _gp.condition(kernel, X, z, hp["noise_var"] if noise_var is None else noise_var)
