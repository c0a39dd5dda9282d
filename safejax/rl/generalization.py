"""Zero-shot generalization bounds and stopping constants of FedGen (Chapter 5).

With ``N = n_E * n_int`` fresh rollouts behind ``y`` and ``J`` in [0, 1], Hoeffding's inequality
(Thm 5.4.1) gives the local bias (Theorem 5.3.1)

    b_gamma = sqrt(ln(2 / gamma) / (2 N))

and, for each fixed learner and iteration,

* (T1)  eta(theta) <= y + b_gamma                                   with prob. >= 1 - gamma
* (T2)  P(safe arrival) >= (1 - gamma) (1 - y - b_gamma)              (Markov on J >= 1)

The proof (5.7) gives the two-sided ``|y - eta(theta)| <= b_gamma``. Neither bound holds
uniformly over iterations nor for the Cloud's selected minimum (biased low by selection).

Also here: Lemma 5.4.5 (at most ``floor(1 / b_min)`` adoptions), the conditions of Theorem 5.3.6
(``r <= 1 / (2 L_grad)``, ``q >= 4 sigma``), the data-driven threshold ``q = 4 sigma_hat`` and the
global-convergence bound (5.5)-(5.6) of Theorem 5.3.7 as plain functions.

Scalar functions take and return Python floats; ``t1_upper`` and ``t2_lower`` are plain
arithmetic and work elementwise on NumPy or JAX arrays (also under ``jit``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from safejax import _checks

__all__ = [
    "thm531_bias",
    "hoeffding_bias",
    "t1_upper",
    "t2_lower",
    "samples_needed",
    "gamma_for",
    "max_adoptions",
    "q_auto",
    "StoppingCheck",
    "thm536_conditions",
    "Thm537Bound",
    "thm537_kappa",
    "thm537_bound",
    "riemann_zeta",
]


def _gamma(gamma) -> float:
    """Check a confidence parameter gamma in the open interval (0, 1)."""
    try:
        g = float(gamma)
    except (TypeError, ValueError) as err:
        raise ValueError(f"gamma: expected a number in (0, 1), got {gamma!r}") from err
    if not (0.0 < g < 1.0):
        raise ValueError(f"gamma: expected a value in (0, 1), got {gamma!r}")
    return g


def thm531_bias(gamma, n_samples) -> float:
    """Ch. 5, Thm. 5.3.1: local bias ``b_gamma = sqrt(ln(2/gamma) / (2 N))``.

    Args:
      gamma: confidence parameter in (0, 1).
      n_samples: ``N = n_E * n_int``, the number of fresh rollouts behind ``y`` (int >= 1).

    Returns:
      b_gamma as a float (e.g. 0.5147 for N = 10, gamma = 0.01).
    """
    g = _gamma(gamma)
    n = _checks.count("n_samples", n_samples)
    return math.sqrt(math.log(2.0 / g) / (2.0 * n))


hoeffding_bias = thm531_bias  # the same bound by its inequality's name (Hoeffding)


def t1_upper(y, b):
    """(T1) upper bound on the expected normalized arrival time: ``eta <= y + b``."""
    return y + b


def t2_lower(y, b, gamma):
    """(T2) lower bound on the safe-arrival probability: ``(1 - gamma)(1 - y - b)``.

    May be negative (vacuous) when ``y + b > 1``.
    """
    g = _gamma(gamma)
    return (1.0 - g) * (1.0 - y - b)


def samples_needed(b, gamma) -> int:
    """Smallest N with ``hoeffding_bias(gamma, N) <= b``: ``ceil(ln(2/gamma) / (2 b^2))``.

    E.g. b = 0.05, gamma = 0.01 -> 1060.
    """
    g = _gamma(gamma)
    bb = _checks.host_positive("b", b)
    return int(math.ceil(math.log(2.0 / g) / (2.0 * bb * bb)))


def gamma_for(n, b) -> float:
    """Confidence reached by N samples at radius b: ``min(1, 2 exp(-2 N b^2))``.

    The inverse of ``hoeffding_bias`` in gamma; a value of 1 means the bound is vacuous.
    """
    nn = _checks.count("n", n)
    bb = _checks.host_positive("b", b)
    return min(1.0, 2.0 * math.exp(-2.0 * nn * bb * bb))


def max_adoptions(b_min) -> int:
    """Ch. 5, Lemma 5.4.5: a learner adopts the Cloud's parameter at most ``floor(1/b_min)`` times.

    Each adoption lowers zeta (init 1, always >= 0) by more than ``b_min``.
    """
    bb = _checks.host_positive("b_min", b_min)
    return int(math.floor(1.0 / bb))


def q_auto(noise_var) -> float:
    """Ch. 5, Thm. 5.3.6: data-driven threshold ``q = 4 sigma_hat`` with ``sigma_hat^2`` the
    estimated ``E||z - grad eta||^2`` (the smallest q the theorem allows)."""
    v = _checks.host_positive("noise_var", noise_var, allow_zero=True)
    return 4.0 * math.sqrt(v)


class StoppingCheck(NamedTuple):
    """Ch. 5, Thm. 5.3.6: its conditions and those of Lemmas 5.4.6-5.4.7."""

    step_ok: bool  # r <= 1 / (2 L_grad)
    threshold_ok: bool  # q >= 4 sigma
    ok: bool  # both


def thm536_conditions(r, q, lipschitz_grad, noise_std) -> StoppingCheck:
    """Ch. 5, Thm. 5.3.6: check ``r <= 1/(2 L_grad)`` and ``q >= 4 sigma`` (``sigma = noise_std``).

    Args:
      r: initial step size (> 0).
      q: gradient-norm stopping threshold (>= 0).
      lipschitz_grad: Lipschitz constant of grad eta (Assumption 5.3.3, > 0).
      noise_std: the chapter's sigma, a standard deviation: ``E||z - grad eta||^2 <= sigma^2``
        (Assumption 5.3.4, >= 0).
    """
    rr = _checks.host_positive("r", r)
    qq = _checks.host_positive("q", q, allow_zero=True)
    lg = _checks.host_positive("lipschitz_grad", lipschitz_grad)
    ss = _checks.host_positive("noise_std", noise_std, allow_zero=True)
    step_ok = rr <= 1.0 / (2.0 * lg)
    threshold_ok = qq >= 4.0 * ss
    return StoppingCheck(step_ok, threshold_ok, step_ok and threshold_ok)


class Thm537Bound(NamedTuple):
    """Theorem 5.3.7: ``eta(theta_inf) - eta* <= gap`` with probability ``>= probability``."""

    gap: float  # right-hand side of (5.5)
    probability: float  # right-hand side of (5.6) (may be <= 0: vacuous)


def thm537_kappa(r_max, step_exponent, lipschitz, noise_std_max, eps0) -> float:
    """The term ``kappa(r_max)`` of (5.6) for one minimizer theta*.

    ``kappa = R Gamma / eps0`` with ``R = L_eta^2 + (1 + (4 eps0 + 2 sqrt(eps0))^2) sigma^2``
    (``sigma = noise_std_max``, the largest gradient-noise standard deviation) and
    ``Gamma = r sum_{k>=1} k^(-2 rho)`` (finite for rho > 1/2; summed to 1e-12 relative accuracy).
    Take the max over minimizers for several theta*.
    """
    r = _checks.host_positive("r_max", r_max)
    rho = _checks.host_positive("step_exponent", step_exponent)
    if rho <= 0.5:
        raise ValueError(f"step_exponent: expected a value > 1/2, got {step_exponent!r}")
    lip = _checks.host_positive("lipschitz", lipschitz, allow_zero=True)
    sig = _checks.host_positive("noise_std_max", noise_std_max, allow_zero=True)
    e0 = _checks.host_positive("eps0", eps0)
    big_r = lip**2 + (1.0 + (4.0 * e0 + 2.0 * math.sqrt(e0)) ** 2) * sig**2
    return big_r * r * riemann_zeta(2.0 * rho) / e0


def riemann_zeta(s: float) -> float:
    """Riemann zeta(s) for s > 1 by direct summation plus the Euler-Maclaurin tail."""
    m = 1000
    head = math.fsum(k ** (-s) for k in range(1, m))
    # tail sum_{k>=m} k^-s ~ m^(1-s)/(s-1) + m^-s/2 + s m^(-s-1)/12
    tail = m ** (1.0 - s) / (s - 1.0) + 0.5 * m ** (-s) + s * m ** (-s - 1.0) / 12.0
    return head + tail


def thm537_bound(
    lipschitz,
    alpha_sm,
    q_max,
    b_max,
    noise_std_max,
    beta_bar,
    n_learners,
    kappa,
    eps1,
    eps2,
    eps3,
) -> Thm537Bound:
    """Ch. 5, Thm. 5.3.7: global-convergence bound, equations (5.5)-(5.6).

        gap  = L_eta (q_max + eps1) / alpha + eps2 + 2 eps3 b_max                       (5.5)
        prob = 1 - sigma_max^2/eps1^2 - 2 exp(-2 eps2^2) - 1/eps3 - (1 - beta)^|V| - kappa (5.6)

    with the chapter's ``sigma_max = noise_std_max``.

    Args:
      lipschitz: L_eta (Assumption 5.3.2).
      alpha_sm: strong-monotonicity constant alpha of (5.4) (> 0).
      q_max, b_max, noise_std_max: the largest threshold, local bias and gradient-noise standard
        deviation (the chapter's sigma_max) over learners.
      beta_bar: probability in (0, 1] that one initialization lands in a good basin.
      n_learners: |V|.
      kappa: ``thm537_kappa(...)``.
      eps1, eps2, eps3: free positive constants.
    """
    lip = _checks.host_positive("lipschitz", lipschitz, allow_zero=True)
    alpha = _checks.host_positive("alpha_sm", alpha_sm)
    qm = _checks.host_positive("q_max", q_max, allow_zero=True)
    bm = _checks.host_positive("b_max", b_max, allow_zero=True)
    sm = _checks.host_positive("noise_std_max", noise_std_max, allow_zero=True)
    beta = _checks.host_positive("beta_bar", beta_bar)
    if beta > 1.0:
        raise ValueError(f"beta_bar: expected a value in (0, 1], got {beta_bar!r}")
    nv = _checks.count("n_learners", n_learners)
    kap = _checks.host_positive("kappa", kappa, allow_zero=True)
    e1 = _checks.host_positive("eps1", eps1)
    e2 = _checks.host_positive("eps2", eps2)
    e3 = _checks.host_positive("eps3", eps3)
    gap = lip * (qm + e1) / alpha + e2 + 2.0 * e3 * bm
    prob = 1.0 - sm**2 / e1**2 - 2.0 * math.exp(-2.0 * e2**2) - 1.0 / e3 - (1.0 - beta) ** nv - kap
    return Thm537Bound(gap, prob)
