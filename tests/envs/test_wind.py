"""Von Karman wind fields (dissertation Sec. 4.5; spec ch4 §4.5 and C16)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate, special

from safejax.envs import wind

SMALL = wind.WindSpec(n_omega=16, n_theta=8, lattice=41)


def test_von_karman_psd_integrates_to_the_variance():
    # u = 1.339 L Omega: int_0^inf (1 + u^2)^(-5/6) du = sqrt(pi) Gamma(1/3) / (2 Gamma(5/6)),
    # so the one-sided PSD integrates to sigma^2 (up to the rounding of 1.339)
    shape = math.sqrt(math.pi) * special.gamma(1 / 3) / (2 * special.gamma(5 / 6))
    for L, sigma in ((5.0, 1.0), (30.0, 1.3), (300.0, 0.4)):
        total = float(wind.von_karman_psd(0.0, L, sigma)) / (1.339 * L) * shape
        assert total == pytest.approx(sigma**2, rel=1e-3)
        psd = lambda w, L=L, s=sigma: float(wind.von_karman_psd(w, L, s))  # noqa: E731
        part, _ = integrate.quad(psd, 0, 1)
        assert 0 < part < total
    assert float(wind.von_karman_psd(0.0, 30.0)) == pytest.approx(60 / math.pi)


def test_amplitudes_carry_the_spectrum_in_the_band(x64):
    # each cosine with a random phase has variance A^2 / 2 and D integrates to one over theta, so
    # sum A^2 / 2 is the midpoint rule for the band integral of the PSD: it converges to it
    errors = []
    for n in (64, 512):
        spec = wind.WindSpec(n_omega=n)
        _, _, amp = wind.spectral_grid(spec)
        band, _ = integrate.quad(
            lambda w, s=spec: float(wind.von_karman_psd(w, s.length_scale)),
            spec.omega_min,
            spec.omega_max,
        )
        errors.append(abs(float(jnp.sum(amp**2) / 2) / band - 1))
    assert errors[0] < 0.02 and errors[1] < errors[0] / 20  # second order in the bin width


def test_domain_mean_and_std_are_exact_c16(x64):
    for r_w in (0.1, 0.2, 1.0):
        field = wind.sample(jax.random.PRNGKey(0), r_w)
        g = np.linspace(0, 100, 101)
        x = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
        nu = np.asarray(wind.speed(field, x))
        assert abs(nu.mean() - r_w * 0.5) < 1e-9 and abs(nu.std() - 0.01) < 1e-9


def test_600_distinct_fields_in_one_batch(x64):
    base = jax.random.PRNGKey(1)
    r_idx, f_idx = jnp.meshgrid(jnp.arange(10), jnp.arange(60), indexing="ij")
    keys = jax.vmap(lambda r, f: jax.random.fold_in(jax.random.fold_in(base, r), f))(
        r_idx.ravel(), f_idx.ravel()
    )
    r_w = 0.1 * (r_idx.ravel() + 1.0)
    fields = jax.vmap(lambda k, r: wind.sample(k, r, spec=SMALL))(keys, r_w)
    assert fields.phases.shape == (600, 16, 8)
    assert len({np.asarray(p).tobytes() for p in fields.phases}) == 600
    g = np.linspace(0, 100, 41)
    x = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
    nu = np.asarray(jax.vmap(lambda f: wind.speed(f, x, SMALL))(fields))
    np.testing.assert_allclose(nu.mean(1), np.asarray(r_w) * 0.5, atol=1e-9)
    np.testing.assert_allclose(nu.std(1), 0.01, atol=1e-9)
    one = wind.sample(keys[123], r_w[123], spec=SMALL)  # batched == one at a time
    np.testing.assert_allclose(np.asarray(fields.phases[123]), np.asarray(one.phases), atol=0)


def test_gradient_matches_finite_differences_and_bounds_the_slope(x64):
    field = wind.sample(jax.random.PRNGKey(2), 0.5, spec=SMALL)
    x = np.array([[10.0, 20.0], [55.5, 70.2], [99.0, 1.0]])
    g = np.asarray(wind.gradient(field, x, SMALL))
    h = 1e-5
    for d in range(2):
        e = np.zeros(2)
        e[d] = h
        fd = (
            np.asarray(wind.speed(field, x + e, SMALL))
            - np.asarray(wind.speed(field, x - e, SMALL))
        ) / (2 * h)
        np.testing.assert_allclose(g[:, d], fd, rtol=1e-6, atol=1e-10)
    lip = float(wind.lipschitz(field, SMALL))
    rng = np.random.default_rng(0)
    a, b = rng.uniform(0, 100, (200, 2)), rng.uniform(0, 100, (200, 2))
    diff = np.abs(np.asarray(wind.speed(field, a, SMALL)) - np.asarray(wind.speed(field, b, SMALL)))
    # the lattice maximum is an estimate of the Lipschitz constant: allow 10% for off-lattice peaks
    assert np.all(diff <= 1.1 * lip * np.linalg.norm(a - b, axis=1) + 1e-12)


def test_isotropic_spreading_and_bad_input(x64):
    iso = wind.WindSpec(n_omega=8, n_theta=8, lattice=21, spreading="isotropic")
    field = wind.sample(jax.random.PRNGKey(3), 0.3, spec=iso)
    g = np.linspace(0, 100, 21)
    nu = np.asarray(wind.speed(field, np.stack(np.meshgrid(g, g), -1).reshape(-1, 2), iso))
    assert abs(nu.mean() - 0.15) < 1e-9
    for bad in (0.0, -0.2):
        with pytest.raises(ValueError, match="^r_w"):
            wind.sample(jax.random.PRNGKey(0), bad)
    with pytest.raises(ValueError, match="^spreading"):
        wind.sample(jax.random.PRNGKey(0), 0.2, spec=wind.WindSpec(spreading="gaussian"))


def test_field_equals_the_literal_spectral_sum(x64):
    # nu~(x) = sum_ij A_ij cos(Omega_i (x_1 cos theta_j + x_2 sin theta_j) + phi_ij), term by term
    field = wind.sample(jax.random.PRNGKey(4), 0.3, spec=SMALL)
    omega, theta, amp = (np.asarray(a) for a in wind.spectral_grid(SMALL))
    x = np.random.default_rng(0).uniform(0, 100, (50, 2))
    proj = x[:, 0, None] * np.cos(theta) + x[:, 1, None] * np.sin(theta)
    arg = omega[:, None] * proj[:, None, :] + np.asarray(field.phases)
    raw = np.sum(amp * np.cos(arg), axis=(1, 2))
    want = 0.15 + 0.01 * (raw - float(field.raw_mean)) / float(field.raw_std)
    np.testing.assert_allclose(np.asarray(wind.speed(field, x, SMALL)), want, rtol=0, atol=1e-13)
