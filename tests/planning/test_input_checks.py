"""Bad input to the planning estimators: Genz's orthant, the randomized QMC inputs and GP-PRM's
options. Each bad input raises a ``ValueError`` naming the argument (before tracing where the
argument is static); good input still gives the closed-form numbers."""

import math
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import safejax
from safejax import gp
from safejax.planning import orthant, path_safety, prm, qmc
from safejax.planning.options import EstimatorOptions

KEY = jax.random.PRNGKey(0)
MEAN = np.zeros(2, np.float32)

# --- genz_orthant: the covariance checks of mc_orthant -----------------------------------------

BAD_COVS = {
    # asymmetric: cov[0, 1] != cov[1, 0] far beyond the float32 tolerance
    "asymmetric": (np.asarray([[1.0, 0.9], [0.1, 1.0]], np.float32), "symmetric"),
    # eigenvalues 1 +- 2: -1 < 0
    "indefinite": (np.asarray([[1.0, 2.0], [2.0, 1.0]], np.float32), "positive-definite"),
    "nan": (np.asarray([[1.0, np.nan], [np.nan, 1.0]], np.float32), "contains non-finite"),
}


@pytest.mark.parametrize("case", list(BAD_COVS))
def test_genz_orthant_rejects_what_mc_orthant_rejects(case):
    cov, what = BAD_COVS[case]
    with pytest.raises(ValueError, match=f"^cov: (expected a )?{what}") as mc:
        path_safety.mc_orthant(KEY, MEAN, cov, 64)
    with pytest.raises(ValueError, match=f"^cov: (expected a )?{what}") as genz:
        orthant.genz_orthant(KEY, MEAN, cov, 64)
    assert str(genz.value) == str(mc.value)  # the same check, the same message


def test_genz_orthant_checks_a_traced_covariance_in_checked_mode():
    f = safejax.checked(lambda c: orthant.genz_orthant(KEY, MEAN, c, 64, replicas=2)[0])
    with pytest.raises(ValueError, match="^cov: expected a positive-definite matrix"):
        f(jnp.asarray(BAD_COVS["indefinite"][0]))
    # a good covariance passes checked mode with Sheppard's value (next test)
    assert abs(float(f(jnp.asarray([[1.0, 0.5], [0.5, 1.0]]))) - 1 / 3) < 0.02


def test_genz_orthant_good_input_gives_the_closed_forms():
    # independent coordinates: every Genz weight is Phi(0)^2 = 1/4 exactly (no sampling error)
    p, se = orthant.genz_orthant(KEY, MEAN, np.eye(2, dtype=np.float32), 64, replicas=4)
    assert abs(float(p) - 0.25) < 1e-6 and float(se) < 1e-6
    # correlation rho: Sheppard's P(z1 > 0, z2 > 0) = 1/4 + arcsin(rho) / (2 pi); rho = 0.5: 1/3
    cov = np.asarray([[1.0, 0.5], [0.5, 1.0]], np.float32)
    p, se = orthant.genz_orthant(KEY, MEAN, cov, 256, replicas=8)
    want = 0.25 + math.asin(0.5) / (2 * math.pi)
    assert abs(float(p) - want) < max(4 * float(se), 1e-4)
    assert 0 < float(se) < 0.01


def test_genz_orthant_rejects_bad_shapes_and_mean():
    with pytest.raises(ValueError, match=r"^cov: expected shape \(2, 2\) to match mean"):
        orthant.genz_orthant(KEY, MEAN, np.eye(3), 64)
    with pytest.raises(ValueError, match="^mean: contains non-finite values"):
        orthant.genz_orthant(KEY, np.asarray([0.0, np.nan]), np.eye(2), 64)


# --- qmc: replicas, lengths, dims --------------------------------------------------------------


def test_rqmc_normals_rejects_zero_replicas_and_uneven_lengths():
    with pytest.raises(ValueError, match=r"^replicas: expected an int >= 1, got 0$"):
        qmc.rqmc_normals(KEY, 64, 2, 0)  # was: ZeroDivisionError (n_samples % 0)
    with pytest.raises(ValueError, match=r"^n_samples: expected an int >= 1, got 0$"):
        qmc.rqmc_normals(KEY, 0, 2, 2)
    with pytest.raises(ValueError, match=r"^n_samples: expected a multiple of replicas = 8"):
        qmc.rqmc_normals(KEY, 65, 2, 8)
    with pytest.raises(ValueError, match=r"^replicas: expected an int >= 1, got 0$"):
        qmc.rqmc_uniforms(KEY, 8, 2, 0)


@pytest.mark.parametrize(
    "dims", [(0, 0), (0, 2), (1,), (0, 1, 2), (-1, 0), (0.0, 1.0)], ids=lambda d: str(d)
)
def test_rqmc_normals_rejects_dims_that_are_not_a_permutation(dims):
    want = re.escape(f"dims: expected a permutation of 0..1 (m = 2), got {tuple(dims)}")
    with pytest.raises(ValueError, match=f"^{want}$"):
        qmc.rqmc_normals(KEY, 16, 2, 2, dims=dims)


def test_rqmc_normals_dims_permute_the_sobol_columns():
    plain = np.asarray(qmc.rqmc_normals(KEY, 16, 3, 2))
    swapped = np.asarray(qmc.rqmc_normals(KEY, 16, 3, 2, dims=(2, 0, 1)))
    np.testing.assert_allclose(swapped, plain[:, [2, 0, 1]], rtol=0, atol=0)


def test_replica_stderr_checks_and_matches_numpy():
    values = np.arange(12, dtype=np.float32) ** 2
    with pytest.raises(ValueError, match=r"^values: expected a length divisible by replicas = 5"):
        qmc.replica_stderr(values, 5)  # was: a reshape TypeError
    with pytest.raises(ValueError, match=r"^replicas: expected an int >= 2, got 1$"):
        qmc.replica_stderr(values, 1)  # was: a silent nan (ddof = 1 over one mean)
    with pytest.raises(ValueError, match=r"^values: expected a 1-d array, got shape \(3, 4\)"):
        qmc.replica_stderr(values.reshape(3, 4), 3)
    # NumPy: the spread of the 3 replica means (rows of 4) / sqrt(3)
    means = values.reshape(3, 4).mean(1)
    want = means.std(ddof=1) / math.sqrt(3)
    np.testing.assert_allclose(float(qmc.replica_stderr(values, 3)), want, rtol=1e-6)


# --- prm: bad options before any compilation ---------------------------------------------------


@pytest.fixture(scope="module")
def small_world():
    X = np.asarray([[0.2, 0.2], [0.8, 0.8], [0.5, 0.5]])
    post = gp.condition(gp.kernels.RBF(1.0, 0.3), X, np.ones(3), 0.01)
    pool = np.random.default_rng(0).uniform(0, 1, (20, 2))
    return post, pool


class _Compiles:
    """Counts JAX's compile events (tracing to a jaxpr, lowering, backend compile) while on."""

    def __init__(self):
        self.events = []

    def __call__(self, name, *args, **kwargs):
        if name.startswith("/jax/core/compile"):
            self.events.append(name)

    def __enter__(self):
        jax.monitoring.register_event_duration_secs_listener(self)
        return self

    def __exit__(self, *exc):
        jax.monitoring.unregister_event_duration_listener(self)


def test_prm_bad_options_are_refused_before_compiling(small_world):
    post, pool = small_world
    with _Compiles() as counter:
        jax.jit(lambda x: x + 1.0)(jnp.ones(5))  # the counter sees a compilation
    assert counter.events
    segs = np.zeros((1, 2, 2))
    bad = {
        "method": (EstimatorOptions(method="bogus"), r"^method: expected one of 'adaptive', "),
        "eps": (EstimatorOptions(eps=1.0), r"^eps: expected a value in \(0, 1\)"),
        "n_samples": (EstimatorOptions(n_samples=0), "^n_samples: expected an int >= 1"),
        "num_candidates": (EstimatorOptions(num_candidates=1), "^num_candidates: expected an int"),
        "stop_rule": (EstimatorOptions(stop_rule="early"), "^stop_rule: expected 'point'"),
        "replicas": (EstimatorOptions(qmc=True, n_samples=10, replicas=3), "^n_samples: expected"),
        "screen": (EstimatorOptions(screen="yes"), "^screen: expected a bool"),
        "options": ({"eps": 0.01}, "^options: expected a safejax.planning.options"),
    }
    calls = {
        "build": lambda o: prm.build(KEY, post, pool, n_vertices=5, k_nn=2, options=o),
        "evaluate_paths": lambda o: prm.evaluate_paths(KEY, post, segs, options=o),
        "plan_weighted": lambda o: prm.plan_weighted(KEY, post, None, pool[0], pool[1], options=o),
        "path_safety": lambda o: path_safety.path_safety(KEY, post, segs[0], o),
    }
    for name, call in calls.items():
        for field, (options, match) in bad.items():
            with _Compiles() as counter, pytest.raises(ValueError, match=match):
                call(options)
            assert counter.events == [], (name, field)  # nothing was traced or compiled
    # a name that is no option is Python's TypeError naming it, in the record and the calls
    with pytest.raises(TypeError, match="foo"):
        EstimatorOptions(foo=1)
    with pytest.raises(TypeError, match="foo"):
        prm.build(KEY, post, pool, n_vertices=5, foo=1)
    # until_indefinite is a batch method: one path refuses it, naming the method
    with pytest.raises(ValueError, match="^method: expected 'adaptive', 'equidistant'"):
        path_safety.path_safety(KEY, post, segs[0], EstimatorOptions(method="until_indefinite"))
