"""The probability bounds of Theorems 4.3.2 and 4.3.3 and their side conditions (spec ch4 §3).

With event (4.8) holding with probability at least ``1 - |X_p| |U_p| e^{-gamma^2 / 2}``
(Lemma 4.4.1: a Gaussian tail per grid pair and a union bound),

* Theorem 4.3.2 (one iteration): safe with probability ``>= 1 - |V| |X_p| |U_p| e^{-gamma^2/2}``;
* Theorem 4.3.3 (all time): ``>= 1 - k~ |V| |X_p| |U_p| e^{-gamma^2 / 2}``, provided
  ``4 gamma sigma_bar eps <= h`` and ``xi <= h / max_j m^j`` at the finest level.

The thesis's sigma_bar there reads ``||kappa||``; as the spec notes it must be the prior standard
deviation ``sqrt(sup kappa) = sigma_f`` (an upper bound of every posterior sigma_k).
"""

from __future__ import annotations

import math
from typing import NamedTuple

__all__ = ["Bounds", "theorem_bounds"]


class Bounds(NamedTuple):
    """Ch. 4, Thm. 4.3.2, 4.3.3: the one-iteration and all-time safety bounds and their conditions.

    Attributes:
    one_iteration: Theorem 4.3.2's lower bound (may be negative: vacuous).
    all_time: Theorem 4.3.3's lower bound.
    gamma_needed: the least gamma for which ``all_time >= level``.
    sigma_condition: ``4 gamma sigma_bar eps <= h`` (scaled units).
    xi_condition: ``xi <= h / m`` (scaled units).
    """

    one_iteration: float
    all_time: float
    gamma_needed: float
    sigma_condition: bool
    xi_condition: bool


def theorem_bounds(
    *, n_robots, cells, controls, gamma, k_tilde, h, eps, xi, m_q, sigma_f, level=0.95
) -> Bounds:
    """Evaluate the bounds for ``cells = |X_p|``, ``controls = |U_p|`` (floats, scaled units
    for ``h``, ``m_q`` and ``sigma_f``, seconds for ``eps``, ``xi``)."""
    for name, val in (("n_robots", n_robots), ("cells", cells), ("controls", controls)):
        if not val >= 1:
            raise ValueError(f"{name}: expected >= 1, got {val}")
    if not 0 < level < 1:
        raise ValueError(f"level: expected a probability in (0, 1), got {level}")
    pairs = cells * controls
    tail = math.exp(-(gamma**2) / 2)
    one = 1 - n_robots * pairs * tail
    every = 1 - k_tilde * n_robots * pairs * tail
    need = math.sqrt(2 * math.log(k_tilde * n_robots * pairs / (1 - level)))
    return Bounds(one, every, need, 4 * gamma * sigma_f * eps <= h, xi <= h / m_q)
