"""Shared test fixtures.

x64 is enabled per test (``x64`` fixture or the ``dtype`` parametrisation), never globally.

The session shares one persistent XLA compilation cache (a temporary folder, removed at the end)
between the xdist workers and the subprocesses the tests start, so a program compiled by one is
not compiled again by the others; ``JAX_COMPILATION_CACHE_DIR`` set by the caller is kept.
"""

import os
import shutil
import tempfile

import jax
import jax.numpy as jnp
import pytest

_CACHE_ENV = {
    "JAX_COMPILATION_CACHE_DIR": None,  # filled in by pytest_configure
    "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0.2",
}


def pytest_configure(config):
    if hasattr(config, "workerinput") or os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return  # an xdist worker (inherits the controller's folder) or the caller's own cache
    folder = tempfile.mkdtemp(prefix="safejax-test-xla-cache-")
    config._safejax_xla_cache = folder
    for name, value in {**_CACHE_ENV, "JAX_COMPILATION_CACHE_DIR": folder}.items():
        os.environ.setdefault(name, value)
    jax.config.update("jax_compilation_cache_dir", folder)  # this process imported jax already
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.2)


def pytest_unconfigure(config):
    folder = getattr(config, "_safejax_xla_cache", None)
    if folder:
        shutil.rmtree(folder, ignore_errors=True)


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
