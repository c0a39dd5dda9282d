"""Shared test fixtures.

x64 is enabled per test (``x64`` fixture or the ``dtype`` parametrisation), never globally.
"""

import jax
import jax.numpy as jnp
import pytest

# Tolerances keyed by dtype (as in tinygp's tests).
TOL = {jnp.float32: 1e-4, jnp.float64: 1e-10}


@pytest.fixture
def x64():
    """Run the test with float64 enabled."""
    with jax.enable_x64(True):
        yield


@pytest.fixture(params=[jnp.float32, jnp.float64], ids=["f32", "f64"])
def dtype(request):
    """Run the test in float32 and in float64 (x64 enabled for the latter)."""
    if request.param == jnp.float64:
        with jax.enable_x64(True):
            yield request.param
    else:
        yield request.param
