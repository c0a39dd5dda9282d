"""Communication graphs and weight matrices for consensus (dissertation Sec. 3.2 and 3.5).

Conventions (Sec. 3.2):

* ``(i, j)`` is an edge at time ``t`` iff agent ``i`` *receives* from agent ``j``, and
  ``a_ij(t) != 0`` exactly on the edges; row ``i`` of ``A(t)`` holds the weights agent ``i``
  puts on what it receives. Consensus steps are ``X <- A X`` over the agent axis.
* A time-varying P-periodic sequence is a stacked array ``W_seq`` of shape ``(P, n, n)``
  holding ``A(1), ..., A(P)``: ``A(t) = W_seq[(t - 1) % P]`` for every integer ``t`` (so
  ``A(0) = A(P)``). A single ``(n, n)`` matrix is the constant sequence (``P = 1``).
  :func:`weights_at` implements the indexing and works with a traced ``t``.

Assumptions of Chapter 3, as checks on concrete matrices:

* 3.2.1 periodic strong connectivity -- :func:`is_periodically_strongly_connected`,
  :func:`connectivity_period`;
* 3.2.2 balanced (doubly stochastic) weights -- :func:`is_doubly_stochastic`,
  :func:`check_weights`;
* 3.2.3 non-degeneracy with constant ``alpha`` -- :func:`nondegeneracy_alpha`,
  ``check_weights(W, alpha=...)``;
* 3.3.6 constant state-transition product -- :func:`has_product_invariance`,
  :func:`check_product_invariance`.

The predicates (``is_*``, ``nondegeneracy_alpha``, ...) run in NumPy on concrete arrays and
return Python values; :func:`check_weights` and :func:`metropolis_hastings` check their values
through ``safejax._checks`` (eagerly, and under ``jit`` in checked mode, ``safejax.checked``).
The constructors return jax arrays.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from safejax import _checks
from safejax._checks import as_array, in_range, is_concrete

# ----------------------------------------------------------------------------------------------
# Constructors
# ----------------------------------------------------------------------------------------------

_A1 = np.array(
    [[0.5, 0.0, 0.5, 0.0], [0.0, 0.5, 0.0, 0.5], [0.5, 0.0, 0.5, 0.0], [0.0, 0.5, 0.0, 0.5]]
)
_A2 = np.array(
    [[0.5, 0.25, 0.0, 0.25], [0.25, 0.5, 0.25, 0.0], [0.0, 0.25, 0.5, 0.25], [0.25, 0.0, 0.25, 0.5]]
)


def _int_arg(name: str, value, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ValueError(f"{name}: expected an integer >= {lo}, got {value!r}")
    return int(value)


def lidgpr_pair_matrix(dtype=None) -> jax.Array:
    """``A_1`` of Sec. 3.5: the two pairs {1, 3} and {2, 4}, weights 1/2 (used at odd ``t``).

    Returns:
      ``(4, 4)`` symmetric doubly stochastic matrix.
    """
    return jnp.asarray(_A1, dtype=dtype)


def lidgpr_ring_matrix(dtype=None) -> jax.Array:
    """``A_2`` of Sec. 3.5: the ring 1-2-3-4-1, self weight 1/2, neighbours 1/4 (even ``t``).

    Returns:
      ``(4, 4)`` symmetric doubly stochastic matrix (equal to ``ring(4, self_weight=0.5)``).
    """
    return jnp.asarray(_A2, dtype=dtype)


def lidgpr_sequence(dtype=None) -> jax.Array:
    """The Sec. 3.5 graph as a periodic sequence ``(2, 4, 4) = [A(1), A(2)] = [A_1, A_2]``.

    ``A(t) = (1 - (-1)^t)/2 A_1 + (1 + (-1)^t)/2 A_2``, i.e. ``A_1`` at odd and ``A_2`` at even
    ``t``; with the indexing of :func:`weights_at`, ``W_seq[(t - 1) % 2]`` is exactly that.
    """
    return jnp.asarray(np.stack([_A1, _A2]), dtype=dtype)


def lidgpr_alternating(t, dtype=None) -> jax.Array:
    """``A(t)`` of Sec. 3.5 for an integer (possibly traced) time ``t``; ``(4, 4)``."""
    return weights_at(lidgpr_sequence(dtype), t)


def ring(n: int, self_weight=0.5, dtype=None) -> jax.Array:
    """Undirected ring ``1 - 2 - ... - n - 1`` with uniform weights.

    Args:
      n: number of agents (>= 1).
      self_weight: ``a_ii`` in ``[0, 1]``; each of the two neighbours gets ``(1 - a_ii)/2``
        (for ``n = 2`` the single neighbour gets ``1 - a_ii``, for ``n = 1`` ``A = [[1]]``).
      dtype: output dtype (default: jax's default float).

    Returns:
      ``(n, n)`` symmetric doubly stochastic (circulant) matrix.
    """
    n = _int_arg("n", n, 1)
    s = float(in_range("self_weight", self_weight, 0.0, 1.0))
    shift = np.roll(np.eye(n), 1, axis=1)
    w = s * np.eye(n) + 0.5 * (1.0 - s) * (shift + shift.T)
    return jnp.asarray(w, dtype=dtype)


def complete(n: int, dtype=None) -> jax.Array:
    """Complete graph with ``a_ij = 1/n`` (the example of Assumption 3.3.6); ``(n, n)``."""
    n = _int_arg("n", n, 1)
    return jnp.full((n, n), 1.0 / n, dtype=dtype)


def metropolis_hastings(adjacency, dtype=None) -> jax.Array:
    """Metropolis-Hastings weights of an undirected graph.

    ``a_ij = 1 / (1 + max(d_i, d_j))`` on the edges ``i != j``, ``a_ii = 1 - sum_{j != i} a_ij``,
    where ``d_i`` is the degree of ``i``. The result is symmetric and doubly stochastic with
    ``a_ii > 0``.

    Args:
      adjacency: ``(n, n)`` symmetric; nonzero off-diagonal entries are the edges (the diagonal
        is ignored).
      dtype: output dtype (default: jax's default float).

    Returns:
      ``(n, n)`` weight matrix.
    """
    adj = _square("adjacency", adjacency, finite=True)
    xp, a = _checks.values(adj)
    a = a != 0
    symmetric = xp.all(a == a.T)
    _checks.check("adjacency", symmetric, "expected a symmetric (undirected) adjacency matrix")
    dtype = jnp.result_type(float) if dtype is None else jnp.dtype(dtype)
    return _mh_weights(adj, dtype)


@partial(jax.jit, static_argnums=1)
def _mh_weights(adj, dtype):
    edges = (adj != 0) & ~jnp.eye(adj.shape[0], dtype=bool)
    deg = edges.sum(axis=1)
    w = jnp.where(edges, 1.0 / (1.0 + jnp.maximum(deg[:, None], deg[None, :])), 0.0)
    w = w.astype(dtype)
    return w + jnp.diag(1.0 - w.sum(axis=1))


def periodic(matrices: Sequence) -> jax.Array:
    """Stack ``[A(1), ..., A(P)]`` into a periodic sequence ``(P, n, n)`` (see ``weights_at``)."""
    mats = [_square(f"matrices[{k}]", m, finite=False) for k, m in enumerate(matrices)]
    if not mats:
        raise ValueError("matrices: expected at least one (n, n) matrix")
    shapes = {m.shape for m in mats}
    if len(shapes) != 1:
        raise ValueError(f"matrices: expected equal shapes, got {sorted(shapes)}")
    return jnp.stack(mats)


def weights_at(W_seq, t) -> jax.Array:
    """``A(t) = W_seq[(t - 1) % P]`` for a ``(P, n, n)`` periodic sequence; ``W_seq`` if ``(n, n)``.

    Args:
      W_seq: ``(P, n, n)`` holding ``A(1), ..., A(P)``, or one ``(n, n)`` matrix.
      t: integer time, Python int or a traced scalar (inside ``jit`` / ``scan``).

    Returns:
      ``(n, n)`` the weight matrix at time ``t``.
    """
    W_seq = jnp.asarray(W_seq)
    if W_seq.ndim == 2:
        return W_seq
    if W_seq.ndim != 3:
        raise ValueError(f"W_seq: expected shape (P, n, n) or (n, n), got {W_seq.shape}")
    return W_seq[jnp.mod(jnp.asarray(t) - 1, W_seq.shape[0])]


# ----------------------------------------------------------------------------------------------
# Checks (concrete arrays, NumPy)
# ----------------------------------------------------------------------------------------------


def _square(name: str, W, *, finite: bool = True):
    W = as_array(name, W, ndim=2, finite=finite)
    if W.shape[0] != W.shape[1]:
        raise ValueError(f"{name}: expected a square (n, n) matrix, got shape {W.shape}")
    return W


def _as_seq(name: str, W_seq) -> np.ndarray:
    """Concrete ``(P, n, n)`` float array (a single matrix becomes ``P = 1``)."""
    W = as_array(name, W_seq, ndim=(2, 3))
    if not is_concrete(W):
        raise ValueError(f"{name}: expected concrete values, got a traced array")
    if W.shape[-1] != W.shape[-2]:
        raise ValueError(f"{name}: expected square (n, n) matrices, got shape {W.shape}")
    if W.shape[-1] == 0 or (W.ndim == 3 and W.shape[0] == 0):
        raise ValueError(f"{name}: expected at least one non-empty matrix, got shape {W.shape}")
    arr = np.asarray(W)
    if not np.issubdtype(arr.dtype, np.inexact):
        arr = arr.astype(np.float64)
    return arr[None] if arr.ndim == 2 else arr


def default_atol(dtype, n: int) -> float:
    """Tolerance on sums of ``n`` weights: ``10 n eps(dtype)`` (float64 for integer dtypes)."""
    dt = dtype if jnp.issubdtype(dtype, jnp.inexact) else jnp.float64
    return 10.0 * n * float(jnp.finfo(dt).eps)


def _tol(W: np.ndarray, atol) -> float:
    return default_atol(W.dtype, W.shape[-1]) if atol is None else float(atol)


def _stochastic_stats(W, columns: bool = True):
    """``(min entry, max |row sum - 1|, max |column sum - 1|)`` of ``W`` (..., n, n), NumPy for
    concrete and jnp for traced ``W`` (no column statistic when ``columns`` is False)."""
    xp, W = _checks.values(W)
    rows = xp.abs(W.sum(axis=-1) - 1.0).max()
    cols = xp.abs(W.sum(axis=-2) - 1.0).max() if columns else None
    return W.min(), rows, cols


def _doubly_stochastic_error(W: np.ndarray, atol: float) -> str | None:
    """Why ``W`` (P, n, n) is not doubly stochastic, or None."""
    low, rows, cols = _stochastic_stats(W)
    if low < -atol:
        return f"expected nonnegative entries, got min {low!r}"
    if rows > atol:
        return f"expected rows summing to 1 (A 1 = 1), max deviation {rows:.3g} > {atol:.3g}"
    if cols > atol:
        return f"expected columns summing to 1 (1^T A = 1^T), max deviation {cols:.3g} > {atol:.3g}"
    return None


def check_stochastic(W, *, columns: bool = True, atol=None, name: str = "W"):
    """Value check of Assumption 3.2.2 through ``safejax._checks`` (works under ``jit``).

    Nonnegative entries and rows summing to 1 (``A 1 = 1``) and, with ``columns``, columns
    summing to 1 (``1^T A = 1^T``), to ``atol`` (default :func:`default_atol`). A block of rows
    of a weight matrix (inside ``shard_map``) is checked with ``columns=False``.

    Args:
      W: ``(..., n_rows, n)`` jax array (shapes are the caller's).
      columns: also check the column sums (``n_rows == n``).
      atol: tolerance.
      name: argument name used in error messages.
    """
    tol = default_atol(W.dtype, W.shape[-1]) if atol is None else float(atol)
    low, rows, cols = _stochastic_stats(W, columns)
    head = "not doubly stochastic (Assumption 3.2.2): " if columns else "not stochastic: "
    _checks.check(name, low >= -tol, head + "expected nonnegative entries, got min {}", low)
    _checks.check(
        name,
        rows <= tol,
        head + f"expected rows summing to 1 (A 1 = 1), max deviation {{:.3g}} > {tol:.3g}",
        rows,
    )
    if columns:
        _checks.check(
            name,
            cols <= tol,
            head
            + f"expected columns summing to 1 (1^T A = 1^T), max deviation {{:.3g}} > {tol:.3g}",
            cols,
        )
    return W


def is_doubly_stochastic(W_seq, *, atol=None) -> bool:
    """Assumption 3.2.2: every matrix is nonnegative with rows and columns summing to 1.

    Args:
      W_seq: ``(n, n)`` or ``(P, n, n)``, concrete.
      atol: tolerance (default :func:`default_atol` of the dtype).
    """
    W = _as_seq("W_seq", W_seq)
    return _doubly_stochastic_error(W, _tol(W, atol)) is None


def _off_diagonal(W: np.ndarray) -> np.ndarray:
    return W[:, ~np.eye(W.shape[-1], dtype=bool)]


def nondegeneracy_alpha(W_seq, *, atol=None) -> float:
    """The largest ``alpha`` of Assumption 3.2.3 for the sequence.

    ``alpha = min( min_i a_ii(t), min {a_ij(t) : i != j, a_ij(t) != 0} )`` over all ``t``;
    entries with ``|a_ij| <= atol`` count as absent edges. Returns 0.0 if some ``a_ii = 0``
    (the assumption fails).

    Args:
      W_seq: ``(n, n)`` or ``(P, n, n)``, concrete and nonnegative.
      atol: tolerance for "zero" (default :func:`default_atol`).
    """
    W = _as_seq("W_seq", W_seq)
    tol = _tol(W, atol)
    diag = np.diagonal(W, axis1=-2, axis2=-1)
    off = _off_diagonal(W)
    off = off[np.abs(off) > tol]
    alpha = float(diag.min()) if off.size == 0 else float(min(diag.min(), off.min()))
    return max(alpha, 0.0) if alpha > tol else 0.0


def check_weights(W, *, alpha=None, atol=None, name: str = "W"):
    """Validate weight matrices against Assumptions 3.2.2 and (with ``alpha``) 3.2.3.

    Shapes are always checked; values through ``safejax._checks`` (eagerly, and under ``jit``
    in checked mode, ``safejax.checked``; otherwise a traced ``W`` gets the shape check only).

    Args:
      W: ``(n, n)`` or ``(P, n, n)`` weight matrices.
      alpha: if given, also require ``a_ii >= alpha`` and ``a_ij in {0} U [alpha, 1]``.
      atol: tolerance (default :func:`default_atol` of the dtype).
      name: argument name used in error messages.

    Returns:
      ``W`` as a jax array.

    Raises:
      ValueError: naming ``name``, if ``W`` is not square, not doubly stochastic, negative, or
        degenerate for ``alpha``.
    """
    arr = as_array(name, W, ndim=(2, 3))
    if arr.shape[-1] != arr.shape[-2]:
        raise ValueError(f"{name}: expected square (n, n) matrices, got shape {arr.shape}")
    if arr.shape[-1] == 0 or (arr.ndim == 3 and arr.shape[0] == 0):
        raise ValueError(f"{name}: expected at least one non-empty matrix, got shape {arr.shape}")
    tol = default_atol(arr.dtype, arr.shape[-1]) if atol is None else float(atol)
    check_stochastic(arr, atol=tol, name=name)
    if alpha is not None:
        a = float(in_range("alpha", alpha, 0.0, 1.0, lo_open=True))
        xp, Wv = _checks.values(arr.reshape((-1,) + arr.shape[-2:]))
        eye = np.eye(arr.shape[-1], dtype=bool)
        diag_min = xp.where(eye, Wv, xp.inf).min()
        edge = ~eye & (xp.abs(Wv) > tol)
        bad_off = xp.any(edge & ((Wv < a - tol) | (Wv > 1.0 + tol)))
        largest = xp.minimum(diag_min, xp.where(edge, Wv, xp.inf).min())
        largest = xp.where(largest > tol, largest, 0.0)
        _checks.check(
            name,
            (diag_min >= a - tol) & ~bad_off,
            f"violates non-degeneracy (Assumption 3.2.3) with alpha={a}: "
            "largest valid alpha is {}",
            largest,
        )
    return arr


def edge_sets(W_seq, *, atol=None) -> np.ndarray:
    """Boolean edge sets ``E(t)``: ``(P, n, n)`` with ``[t, i, j] = (i != j and |a_ij| > atol)``."""
    W = _as_seq("W_seq", W_seq)
    return (np.abs(W) > _tol(W, atol)) & ~np.eye(W.shape[-1], dtype=bool)


def is_strongly_connected(adjacency) -> bool:
    """Whether a directed graph (``(n, n)``, nonzero = edge) is strongly connected.

    Boolean reachability by repeated squaring of ``I + A`` (``ceil(log2 n)`` products).
    """
    a = _as_seq("adjacency", adjacency)[0] != 0
    n = a.shape[0]
    reach = a | np.eye(n, dtype=bool)
    for _ in range(max(1, int(np.ceil(np.log2(n))))):
        reach = (reach.astype(np.int64) @ reach.astype(np.int64)) > 0
    return bool(reach.all())


def is_periodically_strongly_connected(W_seq, b: int, *, atol=None) -> bool:
    """Assumption 3.2.1 for a periodic sequence: every window of ``b`` consecutive steps is joint
    strongly connected.

    For each start ``t`` (all ``P`` phases, cyclically) the union ``E(t) U ... U E(t + b - 1)``
    must be strongly connected.

    Args:
      W_seq: ``(n, n)`` or ``(P, n, n)``, concrete.
      b: window length (>= 1).
      atol: entries with ``|a_ij| <= atol`` are not edges.
    """
    b = _int_arg("b", b, 1)
    E = edge_sets(W_seq, atol=atol)
    P = E.shape[0]
    for start in range(P):
        union = np.any(E[(start + np.arange(b)) % P], axis=0)
        if not is_strongly_connected(union):
            return False
    return True


def connectivity_period(W_seq, *, atol=None) -> int | None:
    """The smallest ``b`` for which :func:`is_periodically_strongly_connected` holds.

    For a ``P``-periodic sequence a window longer than ``P`` adds no edges, so the answer is in
    ``1..P`` or None (the union over one period is not strongly connected).
    """
    P = _as_seq("W_seq", W_seq).shape[0]
    for b in range(1, P + 1):
        if is_periodically_strongly_connected(W_seq, b, atol=atol):
            return b
    return None


def transition_products(W_seq, t_max: int) -> np.ndarray:
    """Ch. 3, eq. 3.18: ``Phi(t + 1, 1) = A(t) A(t-1) ... A(1)`` for ``t = 1..t_max``;
    ``(t_max, n, n)`` float64.

    The state-transition matrices of ``X(t + 1) = A(t) X(t)`` (eq. (3.18) uses
    ``Phi(t, l) = prod_{tau=l}^{t-1} A(tau)``, later factors on the left).
    """
    t_max = _int_arg("t_max", t_max, 1)
    W = _as_seq("W_seq", W_seq).astype(np.float64)
    P = W.shape[0]
    out = np.empty((t_max,) + W.shape[1:])
    prod = np.eye(W.shape[-1])
    for t in range(1, t_max + 1):
        prod = W[(t - 1) % P] @ prod
        out[t - 1] = prod
    return out


def has_product_invariance(W_seq, *, atol=None) -> bool:
    """Assumption 3.3.6: ``prod_{tau=1}^t A(tau) = prod_{tau=1}^t' A(tau)`` for all ``t, t' > 1``.

    For a ``P``-periodic sequence it suffices to compare the products for ``t = 2..P+2``: if
    ``A(k) Q = Q`` with ``Q = A(2) A(1)`` for ``k = 3..P+2`` (every phase), it holds for all ``k``.

    Args:
      W_seq: ``(n, n)`` or ``(P, n, n)``, concrete.
      atol: tolerance on the entries of the products (default :func:`default_atol`).
    """
    W = _as_seq("W_seq", W_seq)
    tol = _tol(W, atol)
    prods = transition_products(W, W.shape[0] + 2)[1:]
    return bool(np.abs(prods - prods[0]).max() <= tol)


def check_product_invariance(W_seq, *, atol=None, name: str = "W_seq"):
    """Raise a ValueError naming ``name`` unless :func:`has_product_invariance` holds.

    Returns:
      ``W_seq`` as a jax array.
    """
    arr = as_array(name, W_seq, ndim=(2, 3))
    if not has_product_invariance(_as_seq(name, arr), atol=atol):
        raise ValueError(
            f"{name}: the products A(t)...A(1) differ between t > 1 (Assumption 3.3.6 fails)"
        )
    return arr


def diameter(adj) -> int:
    """Diameter (in hops) of a strongly connected graph: the rounds a flooding procedure
    (``max_consensus``, ``lexmin.min_consensus``) needs on it.

    Args:
      adj: ``(V, V)`` bool adjacency with self-loops (host array).

    Raises:
      ValueError: the graph is not strongly connected.
    """
    adj = np.asarray(adj)
    if adj.ndim != 2 or adj.shape[0] != adj.shape[1]:
        raise ValueError(f"adjacency: expected a square (V, V) matrix, got shape {adj.shape}")
    v = adj.shape[0]
    adj = adj.astype(bool) | np.eye(v, dtype=bool)
    reach = np.eye(v, dtype=bool)  # reachable within d hops
    for d in range(v):
        if reach.all():
            return d
        reach = (reach.astype(np.int64) @ adj.astype(np.int64)) > 0
    raise ValueError("adjacency: expected a connected graph, got a disconnected one")
