"""Shared test fixtures.

x64 is enabled per test (``x64`` fixture or the ``dtype`` parametrisation), never globally.

The session shares one persistent XLA compilation cache (a temporary folder, removed at the end)
between the xdist workers and the subprocesses the tests start, so a program compiled by one is
not compiled again by the others; ``JAX_COMPILATION_CACHE_DIR`` set by the caller is kept.

The suite is compile-bound (most tests compile small programs and run them once), so it asks
XLA's CPU backend for its lowest code-generation optimisation level
(``--xla_backend_optimization_level=0``, appended to ``XLA_FLAGS`` and inherited by the workers
and subprocesses): about a third less time, the same HLO-level programs. A caller's own
``--xla_backend_optimization_level`` in ``XLA_FLAGS`` is kept (e.g. ``=3`` to test the default
code generation).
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


_OPT_FLAG = "--xla_backend_optimization_level"


def _fast_compile_flags() -> None:
    """Append the low code-generation optimisation level to XLA_FLAGS unless the caller set one
    (before the first computation, which reads the flags)."""
    flags = os.environ.get("XLA_FLAGS", "")
    if _OPT_FLAG not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} {_OPT_FLAG}=0".strip()


def pytest_configure(config):
    if hasattr(config, "workerinput"):
        return  # an xdist worker: inherits the controller's environment
    _fast_compile_flags()
    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return  # the caller's own cache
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
