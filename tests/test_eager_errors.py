"""Eager calls that used to fail deep inside JAX with a message not naming the argument: a PRNG
key that is not one, a missing kernel, a missing oracle. Each raises a ``ValueError`` naming the
argument and what was expected; the good call still gives the hand-worked numbers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax import gp
from safejax.gp import nn
from safejax.rl import fedgen

X = np.asarray([[0.0], [1.0]])
POST = gp.condition(gp.kernels.RBF(1.0, 0.5), X, np.asarray([0.0, 1.0]), 0.01)
KEY_MSG = r"^key: expected a PRNG key \(jax\.random\.key\(seed\) or jax\.random\.PRNGKey\(seed\)\)"


@pytest.mark.parametrize(
    "key, got",
    [
        (0, "int"),
        (1.5, "float"),
        (None, "NoneType"),
        (np.zeros(3, np.float32), r"float32 array of shape \(3,\)"),
        (jnp.zeros(2, jnp.int32), r"int32 array of shape \(2,\)"),
        (jnp.zeros((2, 2), jnp.uint32), r"uint32 array of shape \(2, 2\)"),
        (jax.random.split(jax.random.key(0), 2), r"key<fry> array of shape \(2,\)"),
    ],
    ids=["int", "float", "none", "float-array", "int32-pair", "uint32-batch", "typed-batch"],
)
def test_gp_sample_rejects_what_is_not_one_prng_key(key, got):
    # was: TypeError "JAX encountered invalid PRNG key data: expected key_data.ndim >= 1 ..."
    with pytest.raises(ValueError, match=f"{KEY_MSG}, got {got}$"):
        gp.sample(key, POST, np.asarray([[0.5]]))


def test_gp_sample_takes_both_kinds_of_key():
    Xs = np.asarray([[0.5]])
    raw = gp.sample(jax.random.PRNGKey(3), POST, Xs, 4000)
    typed = gp.sample(jax.random.key(3), POST, Xs, 4000)
    np.testing.assert_allclose(np.asarray(raw), np.asarray(typed), rtol=1e-6, atol=1e-6)
    mean, var = gp.predict(POST, Xs)
    # 4000 draws of N(mean, var): the sample mean within 4 standard errors
    assert abs(float(np.mean(raw)) - float(mean[0])) < 4 * float(np.sqrt(var[0] / 4000))


def test_nn_predict_rejects_a_missing_kernel():
    Xs = np.asarray([[0.0], [0.5]], np.float32)
    state = nn.update(nn.init(2, dim=1), Xs, np.asarray([0.0], np.float32), 2.0)
    with pytest.raises(ValueError, match=r"^kernel: expected a safejax\.gp\.kernels\.Kernel"):
        nn.predict(state, Xs, None, 0.1)  # was: AttributeError 'NoneType' ... 'evaluate'
    with pytest.raises(ValueError, match=r"^kernel: expected a safejax\.gp\.kernels\.Kernel"):
        nn.predict(state, Xs, "rbf", 0.1)
    # eq. 3.5 by hand: both test points' nearest sample is x' = 0, y' = 2; k = RBF(1, 1)
    mean, var = nn.predict(state, Xs, gp.kernels.RBF(1.0, 1.0), 0.1)
    k = np.exp(-0.5 * np.asarray([0.0, 0.25]))  # k(z*, x') at distances 0 and 0.5
    np.testing.assert_allclose(np.asarray(mean), k / 1.1 * 2.0, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(var), 1.0 - k**2 / 1.1, rtol=1e-5)


def _oracle(theta, sigma, key):
    del sigma, key
    # f(theta) = |theta|^2: y and its gradient, always finite
    return fedgen.OracleOutput(
        y=jnp.sum(theta**2),
        z=2.0 * theta,
        g_sigma=jnp.zeros_like(theta),
        noise_var=jnp.zeros(()),
        finite=jnp.asarray(True),
    )


@pytest.mark.parametrize("oracle", [None, 3, "es"], ids=["none", "int", "str"])
def test_fedgen_run_rejects_an_oracle_that_is_not_callable(oracle):
    cfg = fedgen.FedGenConfig(K=2)
    theta0, sigma0 = jnp.ones((2, 3)), jnp.full((2, 3), 0.1)
    with pytest.raises(ValueError, match=r"^oracle: expected a callable \(theta, sigma, key\)"):
        fedgen.run(theta0, sigma0, jax.random.PRNGKey(0), oracle, cfg)  # was: a vmap TypeError
    with pytest.raises(ValueError, match=r"^oracle: expected a callable"):
        fedgen.step(fedgen.init(theta0, sigma0, cfg), 1, jax.random.PRNGKey(0), oracle, cfg, [0, 1])


def test_fedgen_run_with_a_good_oracle_steps_downhill():
    # K = 1: theta_1 = theta_0 - r z with z = 2 theta_0 (optax's schedule at k = 1: r / 1^rho)
    cfg = fedgen.FedGenConfig(K=1, r=0.1, q=1e-9)
    theta0 = jnp.asarray([[1.0, -2.0, 0.5]])
    state, _ = fedgen.run(theta0, jnp.full((1, 3), 0.1), jax.random.PRNGKey(0), _oracle, cfg)
    np.testing.assert_allclose(np.asarray(state.theta), np.asarray(theta0) * (1 - 0.2), rtol=1e-6)
