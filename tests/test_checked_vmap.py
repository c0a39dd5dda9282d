"""Checked mode under ``vmap``, both ways round, for every public function that loops.

``safejax.checked(jax.vmap(f))`` and ``jax.vmap(safejax.checked(f))`` must give the outputs of
the unchecked ``jax.vmap(f)`` on valid input (the loops run as bounded scans in checked mode:
``safejax._checks.while_loop``) and raise the eager ``ValueError`` when one batch element is bad
(``checkify`` cannot check a batched ``lax.while_loop``, which is what both compositions hit
before). Also: value checks that reach traced arguments (``noise_var`` of ``gp.condition``), and the
jitter a float32 factorization needed, recorded and warned about.
"""

from __future__ import annotations

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import safejax
from safejax._checks import while_loop
from safejax.envs import courses as cs
from safejax.envs import frozen_lake
from safejax.envs import obstacle_course as oc
from safejax.gp import exact, kernels
from safejax.planning import path_safety
from safejax.planning.options import EstimatorOptions
from safejax.rl import masking, soft_pi

KEY = jax.random.PRNGKey(0)
RBF = kernels.RBF(lengthscale=0.5, variance=1.0)
X5 = jnp.linspace(0.0, 1.0, 5)[:, None]
Y5 = jnp.sin(3.0 * X5[:, 0])
COV = jnp.array([[1.0, 0.6, 0.2], [0.6, 1.0, 0.6], [0.2, 0.6, 1.0]])
INDEFINITE = jnp.array([[1.0, 0.9, 0.0], [0.9, 1.0, 0.9], [0.0, 0.9, 1.0]])  # eigenvalue -0.27
POST = exact.condition(RBF, jax.random.uniform(KEY, (12, 2)), jnp.full((12,), 1.0), noise_var=1e-2)
PATH = jnp.array([[0.2, 0.2], [0.8, 0.7]])
# a shorter lengthscale: Algorithm 1 adds points along PATH (its loop and the Fig. A.2 refresh run)
POST_ROUGH = exact.condition(
    kernels.RBF(lengthscale=0.15, variance=1.0),
    jax.random.uniform(KEY, (12, 2)),
    jnp.full((12,), 1.0),
    noise_var=1e-2,
)
T_SMALL = jnp.array(  # (S=3, A=2, S=3): state 2 absorbing and unsafe
    [
        [[0.8, 0.2, 0.0], [0.1, 0.0, 0.9]],
        [[0.5, 0.5, 0.0], [0.0, 0.3, 0.7]],
        [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]],
    ]
)
R_TASKS = jnp.array([[1.0, 0.0, 0.5], [0.2, 0.9, 0.1]])
P_TASKS = jnp.array([[0.7, 0.3], [0.4, 0.6]])
LAKE = frozen_lake.make_params(["SFF", "FHF", "FFG"], is_slippery=False)


def _leaves(out):
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(out)]


def _adaptive_points_and_prob(path):
    opts = EstimatorOptions(n_samples=64, num_candidates=8, max_points=4, selection="intervals")
    r = path_safety.path_safety(KEY, POST_ROUGH, path, opts)
    return r.n_points, r.prob


# name: (f of one batch element, valid batch, batch with one bad element, message of the bad one)
CASES = {
    "condition": (
        lambda y: exact.condition(RBF, X5, y, noise_var=1e-2).alpha,
        jnp.stack([Y5, Y5 + 1.0]),
        jnp.stack([Y5, Y5.at[2].set(jnp.nan)]),
        "^y: contains non-finite",
    ),
    "condition_noise": (
        lambda nz: exact.condition(RBF, X5, Y5, noise_var=nz).alpha,
        jnp.array([1e-2, 1e-1]),
        jnp.array([1e-2, -1e-4]),
        "^noise_var: expected values > 0",
    ),
    "log_marginal_likelihood_noise": (
        lambda nz: exact.log_marginal_likelihood(RBF, X5, Y5, noise_var=nz),
        jnp.array([1e-2, 1e-1]),
        jnp.array([1e-2, 0.0]),
        "^noise_var: expected values > 0",
    ),
    "mc_orthant": (
        lambda cov: path_safety.mc_orthant(KEY, jnp.ones(3), cov, 512),
        jnp.stack([COV, 0.5 * COV]),
        jnp.stack([COV, INDEFINITE]),
        "^cov: expected a positive-definite",
    ),
    "path_safety_adaptive": (
        _adaptive_points_and_prob,
        jnp.stack([PATH, 0.5 * PATH + 0.1]),
        jnp.stack([PATH, PATH.at[1, 0].set(jnp.nan)]),
        "^path: contains non-finite",
    ),
    "path_safety_equidistant_eps": (
        lambda eps: (
            path_safety.path_safety(
                KEY,
                POST,
                PATH,
                EstimatorOptions(method="equidistant", eps=eps, n_samples=64, max_points=4),
            ).prob
        ),
        jnp.array([0.01, 0.1]),
        jnp.array([0.01, 1.5]),
        r"^eps: expected a value in \(0, 1\)",
    ),
    "soft_policy_iteration": (
        lambda a: soft_pi.soft_policy_iteration(R_TASKS, P_TASKS, a, 0.9).zeta,
        jnp.array([0.5, 1.0]),
        jnp.array([0.5, -1.0]),
        "^alpha: expected values > 0",
    ),
    "mask_from_model": (
        lambda eps: masking.mask_from_model(T_SMALL, jnp.array([False, False, True]), eps, 3).au,
        jnp.array([0.05, 0.3]),
        jnp.array([0.05, 1.5]),
        "^eps: expected",
    ),
    "frozen_lake_markov_map_step": (
        lambda keep: frozen_lake.markov_map_step(KEY, LAKE, keep, max_tries=50).holes,
        jnp.array([0.2, 0.6]),
        jnp.array([0.2, 1.5]),
        r"^keep: expected values in \[0.0, 1.0\]",
    ),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_checked_vmap_both_ways(name):
    f, good, bad, match = CASES[name]
    want = _leaves(jax.vmap(f)(good))
    if name == "path_safety_adaptive":
        assert np.all(want[0] == 4)  # Algorithm 1 added points: its loops ran
    for composed in (safejax.checked(jax.vmap(f)), jax.vmap(safejax.checked(f))):
        got = _leaves(composed(good))
        assert len(got) == len(want)
        for g, w in zip(got, want):
            np.testing.assert_allclose(g, w, rtol=1e-6, atol=1e-7)
        with pytest.raises(ValueError, match=match):
            composed(bad)


def test_course_rollout_with_its_early_exit_under_checked_vmap():
    """The wheeled robot's rollout (a loop over chunks of steps that exits when the episode
    ends) in checked mode: the same outcome per key as unchecked."""
    cfg = cs.course_config("thesis", horizon=30)
    course = cs.sample_course(KEY, cfg)
    keys = jax.random.split(KEY, 2)

    def f(key):
        r = oc.rollout(lambda obs: jnp.tanh(obs[:1]), course, key, cfg)
        return r.x_end, r.n_steps, r.J

    want = _leaves(jax.vmap(f)(keys))
    for composed in (safejax.checked(jax.vmap(f)), jax.vmap(safejax.checked(f))):
        for g, w in zip(_leaves(composed(keys)), want):
            np.testing.assert_allclose(g, w, rtol=1e-6)


def test_nested_vmap_of_checked():
    f = lambda nz: exact.condition(RBF, X5, Y5, noise_var=nz).alpha
    good = jnp.array([[1e-2, 1e-1], [1e-3, 1.0]])
    np.testing.assert_allclose(
        jax.vmap(jax.vmap(safejax.checked(f)))(good), jax.vmap(jax.vmap(f))(good), rtol=1e-6
    )
    with pytest.raises(ValueError, match="^noise_var: expected values > 0"):
        jax.vmap(jax.vmap(safejax.checked(f)))(good.at[1, 0].set(-1.0))


def test_checked_under_jit_stops_with_a_clear_error():
    f = lambda nz: exact.condition(RBF, X5, Y5, noise_var=nz).alpha
    with pytest.raises(ValueError, match="checkify.check which was not functionalized"):
        jax.jit(safejax.checked(f))(1e-2)


def test_while_loop_is_a_bounded_scan_in_checked_mode():
    """Outside checked mode exactly ``lax.while_loop``; inside, the same carry after a loop that
    ends within ``max_iter`` (Collatz steps of 27: 111 passes)."""

    def collatz_steps(n):
        def body(c):
            x, k = c
            return jnp.where(x % 2 == 0, x // 2, 3 * x + 1), k + 1

        return while_loop(lambda c: c[0] != 1, body, (n, jnp.int32(0)), max_iter=200)

    plain = jax.jit(collatz_steps)(jnp.int32(27))
    with safejax.checking():
        scanned = jax.jit(collatz_steps)(jnp.int32(27))
        jaxpr = str(jax.make_jaxpr(collatz_steps)(jnp.int32(27)))
    assert int(plain[1]) == int(scanned[1]) == 111 and int(scanned[0]) == 1
    assert "scan" in jaxpr and "while" not in jaxpr
    assert "while" in str(jax.make_jaxpr(collatz_steps)(jnp.int32(27)))


# ----------------------------------------------------------------------------------------------
# the jitter a factorization needed


def test_first_cholesky_reports_the_rung_it_used():
    """By hand: diag(1, -0.05) fails with jitter 0.01 (-0.04) and factors with 0.1."""
    A = jnp.diag(jnp.array([1.0, -0.05]))
    L, jitter = exact.first_cholesky(A, jnp.array([0.01, 0.1, 1.0]))
    assert float(jitter) == pytest.approx(0.1)
    np.testing.assert_allclose(L, np.diag(np.sqrt([1.1, 0.05])), rtol=1e-6)
    L, jitter = exact.first_cholesky(A, jnp.array([0.01, 0.02]))
    assert not np.all(np.isfinite(L)) and float(jitter) == pytest.approx(0.02)  # none factors


def test_condition_records_and_warns_about_a_float32_jitter():
    """200 points, lengthscale 0.3: float32 factors noise 1e-2 plainly (jitter 0, no warning)
    and noise 1e-6 only with a retry rung, c eps max K_ii for c in RETRY_JITTERS, more than 10x
    the noise: recorded in ``Posterior.jitter`` and warned about; float64 needs none."""
    X = jnp.linspace(0.0, 1.0, 200)[:, None]
    y = jnp.sin(6.0 * X[:, 0])
    k = kernels.RBF(lengthscale=0.3, variance=1.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning at a legal float32 noise
        assert float(exact.condition(k, X, y, noise_var=1e-2).jitter) == 0.0
    with pytest.warns(RuntimeWarning, match=r"^gp.condition: .* jitter of .*noise \+ jitter"):
        post = exact.condition(k, X, y, noise_var=1e-6)
    rungs = np.asarray(exact.RETRY_JITTERS) * np.finfo(np.float32).eps
    assert np.min(np.abs(rungs / float(post.jitter) - 1.0)) < 1e-5
    assert float(post.jitter) > 10 * 1e-6
    with jax.enable_x64(True):
        k64 = kernels.RBF(lengthscale=jnp.float64(0.3), variance=jnp.float64(1.0))
        X64, y64 = jnp.asarray(np.asarray(X), jnp.float64), jnp.asarray(np.asarray(y), jnp.float64)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            assert float(exact.condition(k64, X64, y64, noise_var=1e-6).jitter) == 0.0


def test_mc_orthant_warns_and_path_safety_records_the_sampling_jitter():
    """A float32 covariance indefinite by 1e-5 of its scale (inside the check's tolerance)
    factors only at the rung 1e-4 of ``sampling_jitters``: ``mc_orthant`` warns, and
    ``path_safety`` records the jitter of each method."""
    q, _ = np.linalg.qr(np.array([[1.0, 2.0, 0.5], [0.3, -1.0, 2.0], [1.5, 0.2, -0.7]]))
    cov = jnp.asarray(q @ np.diag([1.0, 0.5, -1e-5]) @ q.T, jnp.float32)
    with pytest.warns(RuntimeWarning, match="relative jitter of 1e-04"):
        path_safety.mc_orthant(KEY, jnp.ones(3), cov, 256)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        path_safety.mc_orthant(KEY, jnp.ones(3), COV, 256)
    opts = EstimatorOptions(n_samples=256, num_candidates=16, max_points=8)
    eq = path_safety.path_safety(KEY, POST, PATH, opts._replace(method="equidistant"))
    ad = path_safety.path_safety(KEY, POST, PATH, opts._replace(method="adaptive"))
    ub = path_safety.path_safety(KEY, POST, PATH, opts._replace(method="union_bound"))
    assert float(eq.jitter) in [pytest.approx(j) for j in path_safety.sampling_jitters(np.float32)]
    assert float(ad.jitter) == pytest.approx(path_safety.SAMPLING_JITTER)
    assert float(ub.jitter) == 0.0
