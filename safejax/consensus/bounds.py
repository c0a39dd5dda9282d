"""Tracking-error bound of FODAC for slowly varying signals (Zhu & Martinez 2010).

With doubly stochastic weights, the disagreement ``e(t) = (I - J/n) X(t)`` of the FODAC update
``X(t) = A(t-1) X(t-1) + R(t) - R(t-1)`` obeys (``J = 1 1^T``)

    e(t) = M(t-1) e(t-1) + u(t),   M(tau) = A(tau) - J/n,   u(t) = (I - J/n) (R(t) - R(t-1)),

because ``(I - J/n) A = A - J/n = (A - J/n)(I - J/n)``. Every ``M(tau)`` has spectral norm
``<= 1`` (a doubly stochastic matrix has ``||A||_2 <= 1``), and for doubly stochastic
matrices ``M(t_k) ... M(t_1) = A(t_k) ... A(t_1) - J/n``, so any ``P`` consecutive factors of a
``P``-periodic sequence have norm at most

    sigma = max over the P phases k of || A(k+P-1) ... A(k) - J/n ||_2

(for ``P = 1``: ``sigma = ||W - J/n||_2``, the second largest singular value of ``W``).
Unrolling, ``||M(t-1) ... M(l)||_2 <= sigma^floor((t-l)/P)``, hence with
``||u(t)||_F <= delta`` for all ``t >= 1`` and ``t = qP + r`` (``0 <= r < P``)

    ||e(t)||_F <= sigma^q ||e(0)||_F + delta * (P (1 - sigma^q) / (1 - sigma) + r sigma^q)
              <= sigma^q ||e(0)||_F + delta * P / (1 - sigma).

For ``P = 1`` this is ``s^t ||e(0)|| + delta (1 - s^t) / (1 - s)``. The Frobenius norm is over
the agent axis and any trailing axes of the signals (the matrices act on the agent axis only).
"""

from __future__ import annotations

import numpy as np

from safejax._checks import positive
from safejax.consensus.graphs import _as_seq, check_weights


def disagreement_contraction(W_seq) -> float:
    """``sigma`` of the module docstring: the worst one-period contraction of the disagreement.

    Args:
      W_seq: ``(n, n)`` or ``(P, n, n)`` doubly stochastic weights (checked), concrete.

    Returns:
      ``sigma`` in ``[0, 1]``; exactly ``1.0`` when some period's product ``A`` does not contract
      the disagreement, else ``||A - J/n||_2 < 1`` (e.g. under Assumptions 3.2.1-3.2.3 with ``b``
      dividing ``P``).

    "No contraction" is decided structurally, not by comparing a computed norm with 1 (LAPACK
    returns ``1 - 1e-16`` for ``||I - J/n||_2`` on some machines): ``||A - J/n||_2 = 1`` iff the
    eigenvalue 1 of the symmetric doubly stochastic ``A^T A`` is repeated, i.e. iff the graph of
    ``A^T A``'s nonzero entries is disconnected. Those entries are sums of products of the
    weights, so they are exactly zero where the weights' support makes them zero, on any BLAS.
    """
    check_weights(W_seq, name="W_seq")
    W = _as_seq("W_seq", W_seq).astype(np.float64)
    P, n, _ = W.shape
    J = np.full((n, n), 1.0 / n)
    worst = 0.0
    for k in range(P):
        prod = np.eye(n)
        for j in range(P):
            prod = W[(k + j) % P] @ prod
        if not _connected(prod.T @ prod > 0.0):
            return 1.0
        worst = max(worst, float(np.linalg.norm(prod - J, ord=2)))
    return min(worst, 1.0)


def _connected(support: np.ndarray) -> bool:
    """Whether the undirected graph with boolean adjacency ``support`` (n, n) is connected."""
    reach = np.zeros(support.shape[0], bool)
    reach[0] = True
    for _ in range(support.shape[0]):
        nxt = reach | support[reach].any(axis=0)
        if np.array_equal(nxt, reach):
            break
        reach = nxt
    return bool(reach.all())


def tracking_error_bound(W_seq, max_increment, t=None, *, initial_error=0.0):
    """Bound on the FODAC disagreement ``||(I - J/n) X(t)||_F`` (see the module docstring).

    Args:
      W_seq: ``(n, n)`` constant or ``(P, n, n)`` periodic doubly stochastic weights.
      max_increment: ``delta >= sup_{t >= 1} ||(I - J/n)(R(t) - R(t-1))||_F``;
        ``sup ||R(t) - R(t-1)||_F`` is a valid (looser) choice.
      t: integer time(s) ``>= 0`` (array-like); None gives the asymptotic bound
        ``delta P / (1 - sigma)`` (``limsup_t ||e(t)||_F <= `` it).
      initial_error: ``||e(0)||_F = ||(I - J/n) X(0)||_F`` (``X(0) = R(0)`` for FODAC).

    Returns:
      The bound (float array shaped like ``t``, or a float for ``t=None``); ``inf`` if
      ``sigma = 1`` and ``t`` is None (no uniform bound).
    """
    delta = float(positive("max_increment", max_increment, allow_zero=True))
    e0 = float(positive("initial_error", initial_error, allow_zero=True))
    sigma = disagreement_contraction(W_seq)
    P = _as_seq("W_seq", W_seq).shape[0]
    if t is None:
        return delta * P / (1.0 - sigma) if sigma < 1.0 else float("inf")
    t = np.asarray(t)
    if not np.issubdtype(t.dtype, np.integer) or np.any(t < 0):
        raise ValueError(f"t: expected nonnegative integer times, got {t!r}")
    q, r = np.divmod(t, P)
    sq = np.power(sigma, q.astype(np.float64))
    geom = P * (1.0 - sq) / (1.0 - sigma) if sigma < 1.0 else P * q.astype(np.float64)
    return sq * e0 + delta * (geom + r * sq)
