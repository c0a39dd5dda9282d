"""The NumPy / Python reference of one dSLAP robot-iteration (``benchmarks.numpy_dslap``: SL in
NumPy, Algorithms 6-8 literally on Python sets, the AL dynamic program) against ``dslap.plan.plan``
on a small grid (p = 3, 9 x 9 x 16 cells). The peer computes its own rate bound m and broadcast
radius beta_1 (``numpy_dslap_loop.rate_bound``, ``numpy_dslap.ica_radius``)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from benchmarks import numpy_dslap as ref
from benchmarks import numpy_dslap_loop as ref_loop
from safejax import dslap
from safejax.dslap import grid
from safejax.envs import wind, zermelo

# The default modes ("dslap", "flow", "nominal", "euclidean"). With the default start offset
# (h / 2) the p = 3 boxes reach the neighbours on both sides of every axis, so no set is
# invariant and nothing is safe; a smaller offset and a longer step make the sets non-trivial.
CFG = dslap.config.Config(eps=4.0, offset=0.25)
PARAMS = zermelo.Params()
CENTRES = np.array([[0.2, 0.8], [0.85, 0.5], [0.5, 0.15]])  # broadcast positions (scaled)
# the thesis's prior and noise variance (the rate bound is unread by SL)
PRIOR = dslap.knowledge.Belief(dslap.knowledge.PRIOR, CFG.noise_std**2, CFG.m_q)


def _situation(seed, n_batches):
    """A wind field and ``n_batches`` SL batches of 20 points (10% masked out): the JAX GP after
    all of them, the NumPy GP before the last one, and the last batch."""
    field = wind.sample(jax.random.PRNGKey(seed), 0.1 + 0.2 * seed)
    rng = np.random.default_rng(seed)
    g_jax, g_ref, batch = dslap.plan.sl_init(CFG, PRIOR), ref.sl_init(CFG, PRIOR), None
    for _ in range(n_batches):
        if batch is not None:
            g_ref = ref.sl_update(g_ref, *batch)
        Z = rng.uniform(0.05, 0.95, (20, 2))
        y = np.asarray(wind.speed(field, jnp.asarray(Z * 100))) + 0.01 * rng.standard_normal(20)
        batch = (Z, y, rng.uniform(size=20) < 0.9)
        g_jax = dslap.plan.sl_update(CFG, g_jax, *(jnp.asarray(a) for a in batch))
    return field, g_jax, g_ref, batch


@pytest.mark.parametrize(
    "seed, n_batches, goal, k, mask, exit_rule",
    [
        (1, 1, (80.0, 20.0), 2, (False, False, False), "grid"),  # OCA only: no higher priority
        (2, 3, (20.0, 50.0), 5, (True, True, False), "grid"),  # ICA seeds of two robots
        (1, 1, (80.0, 20.0), 2, (False, False, False), "position"),  # exits by position
    ],
)
def test_reference_equals_plan(x64, seed, n_batches, goal, k, mask, exit_rule):
    CFG = dslap.config.Config(eps=4.0, offset=0.25, exit_rule=exit_rule)
    lev = dslap.config.level(CFG, PARAMS, 3, PRIOR.kernel)
    field, g_jax, g_ref, batch = _situation(seed, n_batches)
    # the library's m and beta_1 feed the library, the peer's own feed the peer
    truth = dslap.knowledge.Truth(field)
    belief = dslap.knowledge.belief(CFG, PARAMS, truth)
    m_q = float(belief.m_q)
    b1 = np.full(3, float(dslap.config.beta_1(CFG, PARAMS, lev.grid.h, m_q)))
    m_ref = ref_loop.rate_bound(PARAMS, field)
    b1_ref = np.full(3, ref.ica_radius(CFG, PARAMS, 2.0**-3, m_ref))
    assert m_ref == pytest.approx(m_q, rel=1e-12) and b1_ref == pytest.approx(b1, rel=1e-12)
    mask = np.asarray(mask)
    ours = dslap.plan.plan(
        CFG,
        PARAMS,
        lev,
        g_jax,
        truth,
        belief,
        jnp.asarray(goal),
        k,
        jnp.asarray(CENTRES),
        jnp.asarray(b1),
        jnp.asarray(mask),
    )
    out = ref.plan_one(CFG, PARAMS, lev, g_ref, batch, goal, k, CENTRES, b1_ref, mask, m_ref)
    # the GP part agrees to rounding
    mu, sigma, sbar = dslap.plan.disturbance(CFG, PARAMS, lev.grid, g_jax, None)
    q = np.asarray(grid.points(lev.grid))[:, :, 0, :2].reshape(-1, 2)
    mu_r, var_r = ref.sl_predict(out.state, q)
    np.testing.assert_allclose(mu_r.reshape(9, 9), np.asarray(mu), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.sqrt(var_r).reshape(9, 9), np.asarray(sigma), rtol=1e-9)
    assert out.sigma_bar == pytest.approx(float(sbar), rel=1e-9)
    # the plans are identical
    np.testing.assert_array_equal(out.safe, np.asarray(ours.safe))
    np.testing.assert_array_equal(out.ok, np.asarray(ours.ok))
    np.testing.assert_array_equal(out.policy, np.asarray(ours.policy))
    # ... and non-trivial: some cells safe, some not, several controls in use
    assert 0 < out.safe.mean() < 1
    assert len(np.unique(out.policy[out.safe])) >= 3
    assert np.all((out.policy >= 0) == out.safe)
    if mask.any():  # ICA removed cells beyond OCA's (Alg. 8 only shrinks the safe set)
        args = (CFG, PARAMS, lev, g_ref, batch, goal, k, CENTRES, b1_ref)
        alone = ref.plan_one(*args, ~mask, m_ref)
        none = ref.plan_one(*args, np.zeros_like(mask), m_ref)
        assert out.safe.sum() < none.safe.sum()
        assert np.all(out.safe <= none.safe) and np.all(alone.safe <= none.safe)


def test_reference_rejects_other_modes():
    with pytest.raises(ValueError, match="successor"):
        ref.plan_one(
            dslap.config.Config(successor="optimistic"),
            PARAMS,
            3,
            ref.sl_init(CFG, PRIOR),
            None,
            (50.0, 50.0),
            1,
            np.zeros((1, 2)),
            np.zeros(1),
            np.zeros(1, bool),
            1.0,
        )


@pytest.mark.parametrize("seed, r_w", [(1, 0.1), (2, 0.3), (4, 1.0)])
def test_peer_rate_bound_and_broadcast_radius_equal_the_library(x64, seed, r_w):
    """Assumption 4.2.1's m and Alg. 8's beta_1 computed by the peer in NumPy against
    ``dslap.knowledge.rate_bound`` and ``dslap.config.beta_1`` (both policy delays, two steps, two
    levels), and against hand-worked values."""
    field = wind.sample(jax.random.PRNGKey(seed), r_w)
    v = PARAMS.speed
    m_ref = ref_loop.rate_bound(PARAMS, field)
    m_lib = float(dslap.knowledge.rate_bound(PARAMS, field))
    assert m_ref == pytest.approx(v * (1 + r_w + 5 * 0.02), rel=1e-12)  # 0.6, 0.7, 1.05
    assert m_ref == pytest.approx(m_lib, rel=1e-12)
    # m bounds |dx_q / dt|_inf <= v + |nu| on the standardisation lattice (1 m spacing) and
    # at the centres of its squares (measured: the fields' maxima lie 2.6-3.7 std above their
    # means, below the 5 std of m)
    w = ref_loop.NumpyWind(field)
    for g in (np.linspace(0.0, 100.0, 101), np.arange(0.5, 100.0, 1.0)):
        nu = ref_loop.wind_speed(w, np.stack(np.meshgrid(g, g), -1))
        assert m_ref > v + np.max(np.abs(nu)) + 0.01
    for delay in (0, 1):
        for eps in (2.0, 4.0):
            cfg = dslap.config.Config(eps=eps, policy_delay=delay)
            for p in (3, 5):
                b1 = ref.ica_radius(cfg, PARAMS, 2.0**-p, m_ref)
                lib = float(dslap.config.beta_1(cfg, PARAMS, 2.0**-p, m_lib))
                assert b1 == pytest.approx(lib, rel=1e-12)
    if r_w == 0.3:  # defaults at p = 5 (h = 1/32), m = 0.7 m/s, zeta = 1.5 m, eps = 2 s, xi = 8 s
        b1 = ref.ica_radius(dslap.config.Config(), PARAMS, 1 / 32, m_ref)
        assert b1 == pytest.approx((2 * 8 * 0.7 + 3 + 0.7 * 2) / 100 + 2 / 32)  # 0.2185
        b0 = ref.ica_radius(dslap.config.Config(policy_delay=0), PARAMS, 1 / 32, m_ref)
        assert b0 == pytest.approx((8 * 0.7 + 3 + 0.7 * 2) / 100 + 2 / 32)  # 0.1625
