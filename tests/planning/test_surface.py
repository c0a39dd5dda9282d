"""Implicit-surface data and GP: labels vs signed distance, App. A.4.1 presets, exact posterior."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax import geometry as G
from safejax import gp
from safejax.planning import surface as S


def _world():
    return G.make_obstacles(
        centers=[[0.3, 0.3]],
        radii=[0.1],
        lo=[[0.6, 0.5], [0.2, 0.7]],
        hi=[[0.8, 0.6], [0.5, 0.705]],
    )


def test_presets_are_appendix_a41():
    # (sigma_g^2, l, noise std, surface, free, inside) as stated in App. A.4.1
    for model in (S.THIN_OBSTACLE, S.SCENARIOS, S.EXPLORATION):
        assert type(model.kernel) is gp.kernels.RBF  # the Gaussian kernel
    k = S.THIN_OBSTACLE.kernel
    assert (k.variance, k.lengthscale) == (0.5, 0.05)
    assert S.THIN_OBSTACLE.noise_std == 0.01 and S.THIN_OBSTACLE.targets == (0.0, 1.0, -1.0)
    k = S.SCENARIOS.kernel
    assert (k.variance, k.lengthscale, S.SCENARIOS.noise_std) == (0.5, 0.08, 0.1)
    assert S.SCENARIOS.targets == (0.0, 1.0, None)
    assert (S.EXPLORATION.kernel.lengthscale, S.EXPLORATION.noise_std) == (0.07, 0.05)
    assert S.EXPLORATION.targets == (-0.2, 0.3, None)
    assert S.SCENARIOS.noise_var == pytest.approx(0.01)
    k = S.THIN_OBSTACLE.kernel
    # choices B1: k = s^2 exp(-|x - x'|^2 / (2 l^2))
    x, y = jnp.array([0.1, 0.2]), jnp.array([0.13, 0.24])
    assert float(k.evaluate(x, y)) == pytest.approx(0.5 * np.exp(-(0.05**2) / (2 * 0.05**2)))


def test_labels_consistent_with_signed_distance(x64):
    obs = _world()
    X, z = S.implicit_surface_data(
        obs, 3, n_free=200, surface_spacing=0.02, inside_spacing=0.02, free_margin=0.04
    )
    sd = G.host_signed_distance(obs, X)
    np.testing.assert_allclose(sd[z == 0.0], 0.0, atol=1e-9)
    assert (z == 1.0).sum() == 200 and np.all(sd[z == 1.0] > 0.04)
    assert (z == -1.0).sum() > 0 and np.all(sd[z == -1.0] <= -0.01 + 1e-12)
    assert np.all((X >= 0.0) & (X <= 1.0))
    assert set(np.unique(z)) == {-1.0, 0.0, 1.0}
    # the thin box (0.005 thick) gets no interior point
    thin = (X[:, 1] > 0.69) & (X[:, 1] < 0.72) & (X[:, 0] > 0.2) & (X[:, 0] < 0.5)
    assert not np.any(thin & (z == -1.0))


def test_free_points_uniform_and_deterministic():
    obs = G.make_obstacles(centers=[[0.5, 0.5]], radii=[0.2])
    X1, z1 = S.implicit_surface_data(obs, 7, n_free=4000, surface_spacing=0.05, free_margin=0.0)
    X2, _ = S.implicit_surface_data(obs, 7, n_free=4000, surface_spacing=0.05, free_margin=0.0)
    X3, _ = S.implicit_surface_data(obs, 8, n_free=4000, surface_spacing=0.05, free_margin=0.0)
    Xk, _ = S.implicit_surface_data(
        obs, jax.random.key(7), n_free=10, surface_spacing=0.05, free_margin=0.0
    )
    Xk2, _ = S.implicit_surface_data(
        obs, jax.random.key(7), n_free=10, surface_spacing=0.05, free_margin=0.0
    )
    np.testing.assert_array_equal(X1, X2)
    np.testing.assert_array_equal(Xk, Xk2)
    assert not np.array_equal(X1, X3)
    free = X1[z1 == 1.0]
    # uniform on the square minus the disc: left half holds half of the points (binomial, 4 sd)
    frac = np.mean(free[:, 0] < 0.5)
    assert abs(frac - 0.5) < 4 * np.sqrt(0.25 / 4000)


def test_shell_points(x64):
    obs = _world()
    X, z = S.implicit_surface_data(
        obs, 0, n_free=0, surface_spacing=0.02, free_margin=0.05, shell_offset=0.03
    )
    sd = G.host_signed_distance(obs, X[z == 1.0])
    np.testing.assert_allclose(sd, 0.03, atol=1e-9)


def test_interior_points_hand_counted():
    # a 0.1 x 0.1 box at spacing 0.02: grid on [lo + 0.01, hi - 0.01] = 5 x 5 points
    box = G.make_obstacles(lo=[[0.1, 0.1]], hi=[[0.2, 0.2]])
    p = S.interior_points(box, 0.02)
    assert p.shape == (25, 2)
    np.testing.assert_allclose(np.unique(p[:, 0]), 0.11 + 0.02 * np.arange(5))
    # a box 0.03 wide: one column on its mid-line
    col = S.interior_points(G.make_obstacles(lo=[[0.1, 0.1]], hi=[[0.13, 0.2]]), 0.02)
    np.testing.assert_allclose(col[:, 0], 0.115)
    assert len(col) == 5
    # a circle of radius 0.05 at spacing 0.02: grid points with |g| <= 0.04
    g = 0.02 * np.arange(-2, 3)
    n_ref = sum(1 for a in g for b in g if np.hypot(a, b) <= 0.04 + 1e-12)
    circ = G.make_obstacles(centers=[[0.5, 0.5]], radii=[0.05])
    assert len(S.interior_points(circ, 0.02)) == n_ref


def test_fit_surface_equals_direct_solve(x64):
    obs = _world()
    X, z = S.implicit_surface_data(obs, 1, n_free=80, surface_spacing=0.05, free_margin=0.05)
    post = S.fit_surface(S.SCENARIOS, X, z)
    P = np.random.default_rng(0).random((30, 2))

    def k(A, B):
        d2 = ((A[:, None] - B[None]) ** 2).sum(-1)
        return 0.5 * np.exp(-d2 / (2 * 0.08**2))

    Ky = k(X, X) + 0.1**2 * np.eye(len(X))
    mu_ref = k(P, X) @ np.linalg.solve(Ky, z)
    var_ref = 0.5 - np.einsum("ij,ji->i", k(P, X), np.linalg.solve(Ky, k(X, P)))
    mu, var = gp.predict(post, P)
    np.testing.assert_allclose(mu, mu_ref, atol=1e-8)
    np.testing.assert_allclose(var, var_ref, atol=1e-8)
    np.testing.assert_allclose(S.posterior_mean(post, P, chunk=7), mu_ref, atol=1e-8)
    # zero prior mean: far from the data the mean is the threshold 0, the variance sigma_g^2
    mu_far, var_far = gp.predict(post, np.array([[5.0, 5.0]]))
    assert abs(float(mu_far[0])) < 1e-12 and float(var_far[0]) == pytest.approx(0.5)
    # the fitted field separates free space from the obstacle interiors
    assert float(S.posterior_mean(post, np.array([[0.3, 0.3]]))[0]) < 0.0
    mu_free = np.asarray(S.posterior_mean(post, X[z == 1.0]))
    assert np.median(mu_free) > 0.6


def _matern52(A, B, variance, lengthscale):
    """Matern 5/2 (R&W eq. 4.17) as a dense NumPy matrix."""
    s = np.sqrt(5.0) * np.sqrt(((A[:, None] - B[None]) ** 2).sum(-1)) / lengthscale
    return variance * (1.0 + s + s**2 / 3.0) * np.exp(-s)


def test_surface_model_takes_a_kernel_object(x64):
    """A Matern 5/2 surface model: ``fit_surface``, ``posterior_mean`` and ``medial_values``
    use the model's kernel object, checked against the dense NumPy formulas."""
    obs = _world()
    X, z = S.implicit_surface_data(obs, 1, n_free=60, surface_spacing=0.05, free_margin=0.05)
    model = S.SurfaceModel(gp.kernels.Matern52(0.5, 0.1), noise_std=0.1)
    P = np.random.default_rng(1).random((25, 2))
    Ky = _matern52(X, X, 0.5, 0.1) + 0.1**2 * np.eye(len(X))
    Ks = _matern52(P, X, 0.5, 0.1)
    mu_ref = Ks @ np.linalg.solve(Ky, z)
    var_ref = 0.5 - np.einsum("ij,ji->i", Ks, np.linalg.solve(Ky, Ks.T))
    post = S.fit_surface(model, X, z)
    mu, var = gp.predict(post, P)
    np.testing.assert_allclose(mu, mu_ref, atol=1e-9)
    np.testing.assert_allclose(var, var_ref, atol=1e-9)
    np.testing.assert_allclose(S.posterior_mean(post, P, chunk=8), mu_ref, atol=1e-9)
    # medial_values: KKT conditions of its problem with A v + b, the mean on the densified
    # axis, built from the dense Matern formula
    _, Xm, zm, axis = _medial_case()
    level, ridge = -0.05, 1e-4
    v = S.medial_values(model, Xm, zm, axis, level=level, ridge=ridge)
    data = np.concatenate([Xm, axis])
    C = np.stack([0.03 + 0.03 * np.linspace(0.0, 2.0, 9), np.zeros(9)], axis=1)
    Kd = _matern52(data, data, 0.5, 0.1) + 0.1**2 * np.eye(len(data))
    W = np.linalg.solve(Kd, _matern52(data, C, 0.5, 0.1)).T  # (|C|, n + M)
    A, b = W[:, len(Xm) :], W[:, : len(Xm)] @ zm - level
    grad = 2 * (A.T @ np.maximum(A @ v + b, 0.0) + ridge * v)
    free = v < -1e-9
    assert np.all(v <= 0.0) and v.min() < -1e-3
    assert np.all(np.abs(grad[free]) < 1e-6) and np.all(grad[~free] <= 1e-6)


def test_stack_observations_exploration_targets():
    free = np.array([[0.1, 0.1], [0.2, 0.2]])
    touched = np.array([[0.5, 0.5]])
    X, z = S.stack_observations(S.EXPLORATION, free=free, surface=touched)
    np.testing.assert_array_equal(X, np.vstack([touched, free]))
    np.testing.assert_array_equal(z, [-0.2, 0.3, 0.3])
    with pytest.raises(ValueError, match="^inside:"):
        S.stack_observations(S.EXPLORATION, inside=free)


def test_validation():
    obs = _world()
    with pytest.raises(ValueError, match="^lengthscale:"):
        S.SurfaceModel(gp.kernels.RBF(variance=0.5, lengthscale=0.0), noise_std=0.1)
    with pytest.raises(ValueError, match="^kernel:"):
        S.SurfaceModel(0.5, noise_std=0.1)
    with pytest.raises(ValueError, match="^noise_std:"):
        S.SurfaceModel(gp.kernels.RBF(0.5, 0.08), noise_std=-0.1)
    with pytest.raises(ValueError, match="^targets:"):
        S.implicit_surface_data(
            obs,
            0,
            n_free=5,
            surface_spacing=0.05,
            inside_spacing=0.02,
            free_margin=0.0,
            targets=(0.0, 1.0, None),
        )
    with pytest.raises(ValueError, match="^free_margin:"):
        S.implicit_surface_data(obs, 0, n_free=5, surface_spacing=0.05, free_margin=-1.0)
    with pytest.raises(ValueError, match="^key_or_rng:"):
        S.as_rng("seed")
    with pytest.raises(ValueError, match="^X:"):
        S.fit_surface(S.SCENARIOS, np.zeros((3, 3)), np.zeros(3))
    with pytest.raises(ValueError, match="^margin:"):
        S.sample_free(G.make_obstacles(lo=[[-1, -1]], hi=[[2, 2]]), 0, 3, margin=0.0)


def _medial_case():
    X = np.array([[0.0, 0.0], [0.12, 0.0], [0.06, 0.05]])
    z = np.array([1.0, 0.0, 1.0])
    axis = np.array([[0.03, 0.0], [0.06, 0.0], [0.09, 0.0]])
    return S.THIN_OBSTACLE, X, z, axis


def test_medial_values_kkt_against_direct_fits(x64):
    """The values solve min_{v <= 0} |(A v + b - level)_+|^2 + ridge |v|^2: check the KKT
    conditions with A, b built from separate fits (one per unit value at each axis point)."""
    model, X, z, axis = _medial_case()
    level, ridge = -0.05, 1e-4
    v = S.medial_values(model, X, z, axis, level=level, ridge=ridge)
    assert v.shape == (3,) and np.all(v <= 0.0) and v.min() < -0.05
    t = np.linspace(0.0, 2.0, 9)
    C = np.stack([0.03 + 0.03 * t, np.zeros_like(t)], axis=1)  # the axis densified four times
    XX = np.concatenate([X, axis])

    def mean(values):
        post = S.fit_surface(model, XX, np.concatenate([z, values]))
        return np.asarray(S.posterior_mean(post, C))

    b = mean(np.zeros(3)) - level
    A = np.stack([mean(e) - (b + level) for e in np.eye(3)], axis=1)
    e = np.maximum(A @ v + b, 0.0)
    grad = 2 * (A.T @ e + ridge * v)
    free = v < -1e-9
    assert np.all(np.abs(grad[free]) < 1e-6)
    assert np.all(grad[~free] <= 1e-6)
    # the mean on the densified axis is held at the level up to the ridge's small give
    assert (A @ v + b).max() < 0.01


def test_medial_values_zero_where_the_data_already_hold(x64):
    model, X, z, axis = _medial_case()
    inside = np.concatenate([X, axis]), np.concatenate([z, -np.ones(3)])
    axis2 = axis + np.array([0.0, 0.001])
    v = S.medial_values(model, *inside, axis2, level=-0.05)
    np.testing.assert_array_equal(v, np.zeros(3))


def test_medial_values_validation():
    model, X, z, axis = _medial_case()
    with pytest.raises(ValueError, match="level"):
        S.medial_values(model, X, z, axis, level=0.0)
    with pytest.raises(ValueError, match="axis"):
        S.medial_values(model, X, z, axis[:1], level=-0.1)
    with pytest.raises(ValueError, match="z"):
        S.medial_values(model, X, z[:2], axis, level=-0.1)
    with pytest.raises(ValueError, match="ridge"):
        S.medial_values(model, X, z, axis, level=-0.1, ridge=0.0)
    with pytest.raises(ValueError, match="model"):
        S.medial_values("thin", X, z, axis, level=-0.1)
