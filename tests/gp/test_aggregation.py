"""Aggregation rules on a hand-worked case: 2 experts, 2 test points."""

import jax.numpy as jnp
import numpy as np
import pytest

from safejax.gp import aggregation as agg

# Expert means / variances, rows = experts, columns = test points.
MU = np.array([[1.0, 2.0], [3.0, -2.0]])
VAR = np.array([[0.5, 1.0], [0.25, 4.0]])
PRIOR = np.array([2.0, 4.0])


def _close(got, want, dtype):
    tol = 1e-6 if dtype == jnp.float32 else 1e-14
    np.testing.assert_allclose(got[0], want[0], rtol=tol, atol=tol)
    np.testing.assert_allclose(got[1], want[1], rtol=tol, atol=tol)


def test_poe_by_hand(dtype):
    # point 0: precisions 2 + 4 = 6 -> var 1/6, mean (2*1 + 4*3)/6 = 14/6
    # point 1: precisions 1 + 1/4 = 5/4 -> var 4/5, mean (1*2 + (1/4)(-2)) * 4/5 = 6/5
    got = agg.poe(jnp.asarray(MU, dtype), jnp.asarray(VAR, dtype))
    _close(got, ([14 / 6, 6 / 5], [1 / 6, 4 / 5]), dtype)


def test_gpoe_default_is_dissertation_eq_3_2_3_3(dtype):
    # beta = 1/2: point 0 precision 3 -> var 1/3, mean (1 + 6)/3 = 7/3;
    # point 1 precision 5/8 -> var 8/5, mean (1 - 1/4) * 8/5 = 6/5.
    got = agg.gpoe(jnp.asarray(MU, dtype), jnp.asarray(VAR, dtype))
    _close(got, ([7 / 3, 6 / 5], [1 / 3, 8 / 5]), dtype)
    # Ch.3 eqs. (3.3), (3.2): var^-1 = (1/n) sum var_i^-1, mean = var (1/n) sum var_i^-1 mu_i.
    prec = np.mean(1 / VAR, axis=0)
    _close(got, (np.mean(MU / VAR, axis=0) / prec, 1 / prec), dtype)
    # Explicit weights per expert: beta = (1, 0) returns expert 0.
    _close(agg.gpoe(MU, VAR, beta=np.array([1.0, 0.0])), (MU[0], VAR[0]), jnp.float32)


def test_bcm_by_hand(dtype):
    # point 0: 6 + (1 - 2)/2 = 5.5 -> var 2/11, mean 14 * 2/11 = 28/11
    # point 1: 5/4 - 1/4 = 1 -> var 1, mean 2 - 1/2 = 3/2
    got = agg.bcm(jnp.asarray(MU, dtype), jnp.asarray(VAR, dtype), jnp.asarray(PRIOR, dtype))
    _close(got, ([28 / 11, 3 / 2], [2 / 11, 1.0]), dtype)


def test_rbcm_by_hand(dtype):
    # beta_ij = 0.5 (log prior_j - log var_ij)
    b = 0.5 * np.log(PRIOR[None, :] / VAR)
    # point 0: b = (0.5 log 4, 0.5 log 8) = (log 2, 1.5 log 2)
    assert np.allclose(b[:, 0], [np.log(2), 1.5 * np.log(2)])
    l2 = np.log(2)
    prec0 = l2 * 2 + 1.5 * l2 * 4 + (1 - 2.5 * l2) / 2
    mean0 = (l2 * 2 * 1 + 1.5 * l2 * 4 * 3) / prec0
    # point 1: b = (0.5 log 4, 0.5 log 1) = (log 2, 0)
    prec1 = l2 * 1 + 0.0 + (1 - l2) / 4
    mean1 = (l2 * 1 * 2) / prec1
    got = agg.rbcm(jnp.asarray(MU, dtype), jnp.asarray(VAR, dtype), jnp.asarray(PRIOR, dtype))
    _close(got, ([mean0, mean1], [1 / prec0, 1 / prec1]), dtype)


def test_grbcm_by_hand(dtype):
    # Communication expert (mu_c, var_c); expert 0 has beta = 1,
    # expert 1 has beta = 0.5 (log var_c - log var_1).
    mu_c, var_c = np.array([0.0, 1.0]), np.array([1.0, 4.0])
    # point 0: beta_1 = 0.5 log 4 = log 2; rest = 1 - 1 - log 2 = -log 2
    l2 = np.log(2)
    prec0 = 2 + l2 * 4 - l2 / 1
    mean0 = (2 * 1 + l2 * 4 * 3 - l2 * 0.0) / prec0
    # point 1: beta_1 = 0.5 log 1 = 0; rest = 0
    prec1 = 1.0
    mean1 = 2.0
    got = agg.grbcm(
        jnp.asarray(MU, dtype),
        jnp.asarray(VAR, dtype),
        jnp.asarray(mu_c, dtype),
        jnp.asarray(var_c, dtype),
    )
    _close(got, ([mean0, mean1], [1 / prec0, 1 / prec1]), dtype)


def test_single_expert_and_bad_inputs():
    # One expert: PoE, gPoE, BCM and rBCM all return it.
    mu, var = MU[:1], VAR[:1]
    for got in (agg.poe(mu, var), agg.gpoe(mu, var), agg.bcm(mu, var, PRIOR)):
        np.testing.assert_allclose(got[0], mu[0], rtol=1e-6)
        np.testing.assert_allclose(got[1], var[0], rtol=1e-6)
    cases = [
        (lambda: agg.poe(MU[0], VAR[0]), "means"),
        (lambda: agg.poe(MU, VAR[:, :1]), "variances"),
        (lambda: agg.poe(MU, -VAR), "variances"),
        (lambda: agg.gpoe(MU, VAR, beta=np.ones(3)), "beta"),
        (lambda: agg.gpoe(MU, VAR, beta=-np.ones(2)), "beta"),
        (lambda: agg.bcm(MU, VAR, np.ones(3)), "prior_var"),
        (lambda: agg.rbcm(MU, VAR, 0.0), "prior_var"),
        (lambda: agg.grbcm(MU, VAR, np.zeros(2), -np.ones(2)), "comm_var"),
        (lambda: agg.poe(np.zeros((0, 2)), np.zeros((0, 2))), "means"),
    ]
    for make, name in cases:
        with pytest.raises(ValueError, match=f"^{name}"):
            make()
