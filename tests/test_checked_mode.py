"""Value checks in both modes (``chex.variants``): eagerly a ``ValueError`` naming the argument,
under ``jit`` the same message in checked mode (``safejax.checked``), and, where it is cheap, NaN
instead of a plausible number when the check is off.

The checks of the GP estimators and path safety are proven in ``tests/planning`` and
``tests/gp``; this file covers the consensus, environment, RL and LiDGPR boundaries.
"""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from absl.testing import parameterized

import safejax
from safejax._checks import check
from safejax.consensus import fodac, graphs
from safejax.envs import acrobot, frozen_lake, zermelo
from safejax.gp import aggregation, kernels, nn, streaming
from safejax.lidgpr.constants import make_params as lidgpr_params
from safejax.rl import es, masking, meta_tasks
from safejax.testing import assert_rejects

RBF = kernels.RBF(lengthscale=0.5, variance=1.0)
LAKE = frozen_lake.make_params(["SF", "HG"], is_slippery=False)
UNIFORM = np.full((3, 3), 1.0 / 3.0)
NOT_STOCHASTIC = np.array([[0.5, 0.5, 0.0], [0.5, 0.5, 0.0], [0.0, 0.5, 0.5]])  # columns 1, 1.5, .5


def test_check_is_eager_checkified_or_free():
    """The one primitive: concrete -> ValueError; traced -> checkify check in checked mode and
    nothing (the same result as without the check) otherwise."""
    with pytest.raises(ValueError, match=r"^x: expected > 0, got -2.0$"):
        check("x", np.float32(-2.0) > 0, "expected > 0, got {}", np.float32(-2.0))

    def f(x):
        check("x", x > 0, "expected > 0, got {}", x)
        return 2 * x

    assert float(jax.jit(f)(-2.0)) == -4.0  # unchecked: free
    with pytest.raises(ValueError, match=r"^x: expected > 0, got -2.0$"):
        safejax.checked(f)(-2.0)
    assert float(safejax.checked(f)(3.0)) == 6.0


def test_checked_with_jit_on_a_library_function():
    """``checked(f)`` (jit=True, the default) on a vector function: the valid call equals the
    eager one point for point, a bad entry raises the eager message, and a jit_kwargs
    argument (static_argnames) reaches the compiled call."""

    def poe(means, variances, keep):
        mean, var = aggregation.poe(means, variances)
        return mean[:keep], var[:keep]

    means = jnp.array([[0.0, 1.0, 2.0], [1.0, 1.0, 4.0]])
    good = jnp.array([[1.0, 0.5, 2.0], [1.0, 2.0, 2.0]])
    f = safejax.checked(poe, static_argnames="keep")
    mean, var = f(means, good, keep=3)
    # product of experts by hand: precision 1/v1 + 1/v2, mean var * (m1/v1 + m2/v2)
    var_hand = 1.0 / (1.0 / np.asarray(good[0]) + 1.0 / np.asarray(good[1]))
    mean_hand = var_hand * (np.asarray(means[0] / good[0]) + np.asarray(means[1] / good[1]))
    np.testing.assert_allclose(var, var_hand, rtol=1e-6)
    np.testing.assert_allclose(mean, mean_hand, rtol=1e-6)
    assert f(means, good, keep=2)[0].shape == (2,)
    bad = good.at[1, 2].set(-1.0)
    with pytest.raises(ValueError, match="^variances: expected values > 0"):
        f(means, bad, keep=3)
    with pytest.raises(ValueError, match="^variances: expected values > 0"):
        poe(means, bad, 3)  # the eager message is the same


def test_checking_composes_with_a_users_own_checkify():
    """``safejax.checking()`` around the user's ``checkify(jit(f))``: the library's check is a
    checkify error there (the eager message), and outside the context the same compiled
    function is traced without it (checked mode is part of the jit cache key)."""
    from jax.experimental import checkify

    f = jax.jit(lambda v: aggregation.poe(jnp.zeros((2, 2)), v)[1])
    bad = jnp.array([[1.0, -1.0], [1.0, 1.0]])
    with safejax.checking():
        err, _ = checkify.checkify(f, errors=checkify.user_checks)(bad)
        err_good, out = checkify.checkify(f, errors=checkify.user_checks)(jnp.ones((2, 2)))
    assert err.get() is not None and "variances: expected values > 0" in err.get()
    assert err_good.get() is None
    np.testing.assert_allclose(out, [0.5, 0.5], rtol=1e-6)
    err_off, out_off = checkify.checkify(f, errors=checkify.user_checks)(bad)
    assert err_off.get() is None  # checks off outside the context
    assert np.isnan(np.asarray(out_off)[1])


class CheckedModeTest(parameterized.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_fodac_update_rejects_weights_that_are_not_doubly_stochastic(self):
        state = fodac.init(jnp.arange(3.0))
        f = self.variant(lambda w: fodac.update(state, jnp.ones(3), w).estimate)
        np.testing.assert_allclose(f(UNIFORM), [2.0, 1.0, 0.0], rtol=1e-6)  # A x + r - r_prev
        assert_rejects(
            self.variant, f, NOT_STOCHASTIC, match=r"^weights: not doubly stochastic.*columns"
        )

    @chex.variants(with_jit=True, without_jit=True)
    def test_fodac_update_rejects_nonfinite_references(self):
        state = fodac.init(jnp.arange(3.0))
        f = self.variant(lambda r: fodac.update(state, r, UNIFORM).estimate)
        assert_rejects(self.variant, f, jnp.array([0.0, jnp.nan, 1.0]), match="^r: .*non-finite")

    @chex.variants(with_jit=True, without_jit=True)
    def test_check_weights_nondegeneracy(self):
        f = self.variant(lambda w: graphs.check_weights(w, alpha=0.3))
        assert_rejects(self.variant, f, NOT_STOCHASTIC, match="^W: not doubly stochastic")
        W = np.array([[0.8, 0.2, 0.0], [0.2, 0.6, 0.2], [0.0, 0.2, 0.8]])
        assert_rejects(self.variant, f, W, match=r"^W: violates non-degeneracy.*alpha is 0\.2")

    @chex.variants(with_jit=True, without_jit=True)
    def test_metropolis_hastings_rejects_a_directed_graph(self):
        f = self.variant(graphs.metropolis_hastings)
        directed = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
        assert_rejects(self.variant, f, directed, match="^adjacency: expected a symmetric")

    @chex.variants(with_jit=True, without_jit=True)
    def test_nn_predict_rejects_bad_noise(self):
        X = jnp.array([[0.0, 0.0], [1.0, 1.0]])
        state = nn.batch(X, X, jnp.array([1.0, -1.0]))
        f = self.variant(lambda noise: nn.predict(state, X, RBF, noise)[1])
        assert_rejects(self.variant, f, -0.1, match="^noise_var: expected values > 0")
        if (
            self.variant.type == chex.ChexVariantType.WITH_JIT
        ):  # unchecked: NaN, not a negative variance
            assert np.all(np.isnan(f(-0.1)))

    @chex.variants(with_jit=True, without_jit=True)
    def test_poe_rejects_negative_variances(self):
        means = jnp.array([[0.0, 1.0], [1.0, 1.0]])
        f = self.variant(lambda v: aggregation.poe(means, v)[1])
        bad = jnp.array([[1.0, -0.5], [1.0, 1.0]])
        assert_rejects(self.variant, f, bad, match="^variances: expected values > 0")
        if self.variant.type == chex.ChexVariantType.WITH_JIT:
            out = np.asarray(f(bad))
            assert out[0] == pytest.approx(0.5) and np.isnan(out[1])  # only the bad point

    @chex.variants(with_jit=True, without_jit=True)
    def test_bcm_rejects_a_prior_below_the_experts(self):
        """prior_var below the experts' variances made the BCM precision negative: a negative
        'variance' came back."""
        means, var = jnp.zeros((3, 1)), jnp.full((3, 1), 1.0)
        f = self.variant(lambda pv: aggregation.bcm(means, var, pv)[1])
        np.testing.assert_allclose(f(1.0), [1.0])  # M experts equal to the prior: the prior
        assert_rejects(self.variant, f, 0.5, match="^prior_var: expected a prior variance")

    @chex.variants(with_jit=True, without_jit=True)
    def test_frozen_lake_step_rejects_action_5(self):
        _, s = frozen_lake.reset(jax.random.PRNGKey(0), LAKE)
        f = self.variant(lambda a: frozen_lake.step(jax.random.PRNGKey(0), s, a, LAKE)[1].pos)
        assert int(f(jnp.int32(2))) == 1
        assert_rejects(self.variant, f, jnp.int32(5), match=r"^action: expected 0 \(LEFT\)")

    @chex.variants(with_jit=True, without_jit=True)
    def test_acrobot_step_rejects_a_nan_state(self):
        params = acrobot.default_params()
        f = self.variant(
            lambda th: (
                acrobot.step_dynamics(params, acrobot.AcrobotState(th, 0.0, 0.0, 0.0), 1).theta1
            )
        )
        assert_rejects(self.variant, f, jnp.nan, match="^state: .*non-finite")

    @chex.variants(with_jit=True, without_jit=True)
    def test_acrobot_step_rejects_action_3(self):
        params, s = acrobot.default_params(), acrobot.AcrobotState(0.0, 0.0, 0.0, 0.0)
        f = self.variant(lambda a: acrobot.step_dynamics(params, s, a).theta1)
        assert_rejects(self.variant, f, jnp.int32(3), match="^action: expected 0, 1 or 2")

    @chex.variants(with_jit=True, without_jit=True)
    def test_zermelo_reset_rejects_a_start_in_the_obstacle(self):
        params = zermelo.Params()
        goals = jnp.array([[80.0, 20.0]])
        f = self.variant(lambda s: zermelo.reset(params, s, goals).x)
        bad = jnp.array([[50.0, 50.0, 0.0]])
        assert_rejects(self.variant, f, bad, match="^starts: a start lies inside the obstacle")

    @chex.variants(with_jit=True, without_jit=True)
    def test_stream_append_rejects_a_full_buffer(self):
        state = streaming.init(RBF, 1, 1, 0.1)
        state = streaming.append(state, jnp.zeros(1), 0.0)
        f = self.variant(lambda st, x: streaming.append(st, x, 1.0).count)
        assert_rejects(self.variant, f, state, jnp.ones(1), match="^state: buffer is full")

    @chex.variants(with_jit=True, without_jit=True)
    def test_masked_log_probs_rejects_nan_logits(self):
        au, active = jnp.array([False, True]), jnp.asarray(True)
        f = self.variant(lambda z: masking.masked_log_probs(z, au, active, 0.1, 5))
        assert_rejects(self.variant, f, jnp.array([jnp.nan, 0.0]), match="^logits: contains nan")

    @chex.variants(with_jit=True, without_jit=True)
    def test_mask_from_model_rejects_a_fractional_horizon(self):
        T = jnp.broadcast_to(jnp.eye(2)[:, None, :], (2, 2, 2))
        f = self.variant(lambda H: masking.mask_from_model(T, jnp.array([False, True]), 0.1, H))
        assert_rejects(self.variant, f, 10.5, match="^H: expected an integer horizon >= 1")

    @chex.variants(with_jit=True, without_jit=True)
    def test_lidgpr_params_reject_repeated_aggregation_indices(self):
        ZS = jnp.stack([jnp.linspace(0.0, 1.0, 4)] * 2, axis=1)
        f = self.variant(lambda idx: lidgpr_params(ZS, idx, RBF, jnp.full(3, 0.1)).kernel.variance)
        assert_rejects(self.variant, f, jnp.array([1, 1]), match="^agg_idx: expected distinct")
        assert_rejects(
            self.variant, f, jnp.array([0, 4]), match=r"^agg_idx: expected indices in \[0, 4\)"
        )

    @chex.variants(with_jit=True, without_jit=True)
    def test_nes_gradient_rejects_a_nonfinite_fitness(self):
        def fitness(theta):
            return jnp.where(theta[0] > 0, jnp.nan, jnp.sum(theta**2))

        f = self.variant(
            lambda mu: (
                es.nes_gradient(
                    fitness, mu, jnp.full(2, 0.1), jax.random.PRNGKey(0), n_pairs=4
                ).g_mu
            )
        )
        assert_rejects(self.variant, f, jnp.zeros(2), match="^fitness: returned non-finite values")


# --- eager holes: each a ValueError naming the argument ---------------------------------------


def test_nn_batch_rejects_num_valid_outside_the_rows():
    X = jnp.zeros((3, 2))
    for bad in (-1, 4):
        with pytest.raises(ValueError, match=r"^num_valid: expected an int in \[0, 3\]"):
            nn.batch(X, X, jnp.zeros(3), num_valid=bad)


def test_fodac_update_rejects_a_non_square_weight_matrix():
    state = fodac.init(jnp.zeros(4))
    with pytest.raises(ValueError, match=r"^weights: expected a \(4, 4\) matrix"):
        fodac.update(state, jnp.ones(4), jnp.full((4, 5), 0.2))


def test_exact_eval_rejects_policy_rows_that_do_not_sum_to_one():
    """Rows summing to 2 gave a 'probability' of 111."""
    T = frozen_lake.transition_matrix(LAKE)
    probs = jnp.full((4, 4), 0.5)
    with pytest.raises(ValueError, match="^probs: "):
        frozen_lake.exact_eval(T, LAKE.holes.reshape(-1), probs, 3, 1.0)
    ok = frozen_lake.exact_eval(T, LAKE.holes.reshape(-1), probs / 2, 3, 1.0)
    assert 0.0 <= float(ok.violation) <= 1.0


def test_frozen_lake_chain_rejects_keep_above_one():
    with pytest.raises(ValueError, match=r"^keep: expected values in \[0.0, 1.0\]"):
        meta_tasks.frozen_lake_chain(jax.random.PRNGKey(0), 2, 1, keep=1.5)


def test_rejection_sampling_is_bounded_and_flags_failure():
    """Every map of a 2x2 lake with p_hole = 1 is invalid: the bounded rejection returns the
    all-frozen fallback with found = False instead of looping."""
    params, found = frozen_lake.first_map(
        jax.random.PRNGKey(0), 2, 1.0, max_tries=3, with_flag=True
    )
    assert not bool(found) and not np.any(np.asarray(params.holes))
    _, found = frozen_lake.first_map(jax.random.PRNGKey(0), 4, 0.2, with_flag=True)
    assert bool(found)
