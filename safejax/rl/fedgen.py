"""FedGen: federated policy search with a Cloud argmin (Algorithm 10, Chapter 5).

Every learner i runs stochastic gradient descent on its own fresh samples and stops when the
gradient estimate is small; the Cloud keeps the running argmin of the (T1) upper bound
``y + b`` over all learners and all past iterates; a stopped learner adopts the Cloud's
parameter when it is better by the margin of line 20. There is no averaging. One iteration
``k`` (lines 4-28, with ``theta``, ``y``, ``z`` of learner i at iteration k-1 on entry):

    (y, z)    <- ORACLE(theta, key(i, k))                if not Stop_{k-1}      (lines 5-7)
    move      =  ||z|| >= q  and not Stop_{k-1}                                 (line 9)
    theta_hat =  theta - (r / k^rho) z  if move else theta;  Stop_k = not move  (lines 10-14)
    Cloud     <- lexmin over {Cloud} u {(y_i + b_i, k-1, i, theta_i)}           (line 17)
    adopt     =  owner != i  and  y_c + b_c < min(y - b, zeta)  and  Stop_{k-1} (line 20)
    theta, sigma, zeta, Stop <- Cloud theta, Cloud sigma, y_c, False  if adopt  (lines 21-23)
    theta     <- theta_hat                                       otherwise      (line 25)

The lexicographic order (score, iteration, owner) is the thesis's "strict <, earliest iterate
first, then the lowest learner index". All learners are vmapped: a stopped learner computes
but its outputs are masked, which equals the no-compute semantics. Learner keys are
``fold_in(fold_in(root, learner_id), k)``, so a learner's stream does not depend on |V|.

Topologies: ``"star"`` (the Cloud), ``"isolated"`` (no fusion; the Cloud is only tracked for
logging) and ``"graph"`` (P2P: each learner keeps its own view of the best entry, merges its
own candidate and runs diam(G) rounds of min-consensus over a static adjacency; on a connected
graph every view then equals the star Cloud). The Cloud, its order and its merge are
``rl.fedgen_cloud``'s.

A non-finite oracle output (``finite`` False) leaves the learner unchanged for the iteration
(no step, no candidate, no stop); it is flagged in the log (``nonfinite``), never propagated.

Index conventions (spec 2.2): logs are indexed by the loop index k = 1..K (row k-1); ``y``
and ``theta_measured`` of row k-1 are y_{k-1} and the theta_{k-1} it was measured at (A21);
``k_fs`` and stop iterations are measurement indices (a stop detected in loop k has index
k-1); adoption iterations are loop indices (theta_k is the Cloud's parameter), so (5.9) reads
``k_fs + 1 <= k_1 < ... < k_* <= k_ls``.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from safejax import _checks, _progress
from safejax.consensus import graphs
from safejax.rl import es
from safejax.rl import fedgen_cloud as _cloud
from safejax.rl import generalization as _gen

__all__ = [
    "OracleOutput",
    "FedGenConfig",
    "FedState",
    "StepLog",
    "Derived",
    "check_config",
    "bias",
    "stop_threshold",
    "Q_C_CODE",
    "init",
    "step",
    "run",
    "derived",
]

_TOPOLOGIES = ("star", "isolated", "graph")


class OracleOutput(NamedTuple):
    """One learner's measurement at (theta, sigma) from fresh samples."""

    y: jax.Array  # () empirical mean of J in [0, 1] at theta
    z: jax.Array  # (n,) gradient estimate (of eta, or of the NES-smoothed surrogate)
    g_sigma: jax.Array  # (n,) gradient for the search std (zeros when unused)
    noise_var: jax.Array  # () estimate of E||z - grad eta||^2
    finite: jax.Array  # () bool, False when the measurement must be discarded


class FedGenConfig(NamedTuple):
    """Ch. 5, Alg. 10: FedGen's hyperparameters (hashable; static under jit)."""

    K: int = 220  # iterations (A16)
    gamma: float = 0.01  # confidence of the local bias
    n_env: int = 10  # n_E environments per iteration
    n_init: int = 1  # n_int|E initial states per environment
    r: float = 0.01  # initial step size: step = r / k^rho
    step_exponent: float = 0.75  # rho (A12); 0 gives a constant step
    r_sigma: float = 0.001  # step of the search std (NES)
    sigma_min: float = 1e-4  # floor of the search std
    q: float = 0.04  # gradient-norm stopping threshold (A11)
    bias_scale: float = 1.0  # b = bias_scale * b_gamma (A10)
    bias_schedule: tuple = ()  # ((k_start, scale), ...): scale from iteration k_start on
    fusion_uses_prev_stop: bool = True  # line 20 tests Stop_{k-1} (thesis) or Stop_k (A18)
    topology: str = "star"  # "star" | "isolated" | "graph"
    adjacency: tuple | None = None  # (V, V) tuple of tuples of bools, for "graph"
    q_schedule: tuple = ()  # ((k_start, q), ...): threshold q from iteration k_start on

    def check(self) -> FedGenConfig:
        """This config, validated (``ValueError`` naming the field): ``check_config(self)``."""
        return check_config(self)


class FedState(NamedTuple):
    """Learner states (leading axis V) and the Cloud."""

    theta: jax.Array  # (V, n) theta_k
    sigma: jax.Array  # (V, n) search std carried with theta
    y: jax.Array  # (V,) last measurement at theta (kept while stopped)
    z: jax.Array  # (V, n)
    stop: jax.Array  # (V,) bool Stop_k
    zeta: jax.Array  # (V,) last adopted Cloud value (init 1)
    k_fs: jax.Array  # (V,) int32 first-stop measurement index (-1: not yet)
    theta_fs: jax.Array  # (V, n) theta_{k_fs}, the "Local" policy
    sigma_fs: jax.Array  # (V, n)
    n_adopt: jax.Array  # (V,) int32 number of adoptions
    cloud: _cloud.Cloud  # the Cloud (``rl.fedgen_cloud``)


class StepLog(NamedTuple):
    """Per-iteration log (stacked to (K, ...) by ``run``)."""

    y: jax.Array  # (V,) y_{k-1} (nan where nonfinite)
    theta_measured: jax.Array  # (V, n) theta_{k-1}, where y was measured
    z_norm: jax.Array  # (V,) ||z_{k-1}||
    stop: jax.Array  # (V,) bool Stop_k (after fusion)
    adopt: jax.Array  # (V,) bool adoption in this iteration
    zeta: jax.Array  # (V,) zeta_k (after fusion)
    b: jax.Array  # (V,) local bias used in this iteration
    cloud_score: jax.Array  # () star/isolated, (V,) graph
    cloud_owner: jax.Array  # () star/isolated, (V,) graph
    nonfinite: jax.Array  # (V,) bool oracle failed (learner unchanged)
    measured: jax.Array  # (V,) bool a fresh, finite measurement was taken
    newly_stopped: jax.Array  # (V,) bool ||z_{k-1}|| < q on a fresh measurement


# ----------------------------------------------------------------------------------------------
# validation


def _adjacency(cfg: FedGenConfig, n_learners: int | None = None) -> np.ndarray:
    """The adjacency as a (V, V) bool array with self-loops."""
    try:
        adj = np.asarray(cfg.adjacency, dtype=bool)
    except (TypeError, ValueError) as err:
        raise ValueError("adjacency: expected a tuple of tuples of bools") from err
    if adj.ndim != 2 or adj.shape[0] != adj.shape[1] or adj.shape[0] == 0:
        raise ValueError(f"adjacency: expected a square (V, V) table, got shape {adj.shape}")
    if n_learners is not None and adj.shape[0] != n_learners:
        raise ValueError(
            f"adjacency: expected ({n_learners}, {n_learners}) for {n_learners} learners, "
            f"got shape {adj.shape}"
        )
    return adj | np.eye(adj.shape[0], dtype=bool)


def _check_schedule(name: str, schedule) -> None:
    if not isinstance(schedule, tuple):
        raise ValueError(f"{name}: expected a tuple, got {type(schedule).__name__}")
    for entry in schedule:
        ok = isinstance(entry, tuple) and len(entry) == 2
        if ok:
            ks, val = entry
            ok = isinstance(ks, (int, np.integer)) and not isinstance(ks, bool) and ks >= 0
            ok = ok and isinstance(val, (int, float)) and np.isfinite(val) and val >= 0
        if not ok:
            raise ValueError(
                f"{name}: expected (k_start >= 0 int, value >= 0) pairs, got {entry!r}"
            )


def check_config(cfg: FedGenConfig) -> FedGenConfig:
    """Validate a ``FedGenConfig``; raise ``ValueError`` naming the bad field."""
    if not isinstance(cfg, FedGenConfig):
        raise ValueError(f"cfg: expected a FedGenConfig, got {type(cfg).__name__}")
    _checks.count("K", cfg.K)
    if not (isinstance(cfg.gamma, (int, float)) and 0.0 < cfg.gamma < 1.0):
        raise ValueError(f"gamma: expected a value in (0, 1), got {cfg.gamma!r}")
    _checks.count("n_env", cfg.n_env)
    _checks.count("n_init", cfg.n_init)
    _checks.host_positive("r", cfg.r)
    rho = _checks.host_positive("step_exponent", cfg.step_exponent, allow_zero=True)
    if rho >= 1.0:
        raise ValueError(f"step_exponent: expected a value in [0, 1), got {cfg.step_exponent!r}")
    _checks.host_positive("r_sigma", cfg.r_sigma, allow_zero=True)
    _checks.host_positive("sigma_min", cfg.sigma_min, allow_zero=True)
    _checks.host_positive("q", cfg.q, allow_zero=True)
    _checks.host_positive("bias_scale", cfg.bias_scale, allow_zero=True)
    _check_schedule("bias_schedule", cfg.bias_schedule)
    _check_schedule("q_schedule", cfg.q_schedule)
    if not isinstance(cfg.fusion_uses_prev_stop, bool):
        raise ValueError(
            f"fusion_uses_prev_stop: expected a bool, got {cfg.fusion_uses_prev_stop!r}"
        )
    if cfg.topology not in _TOPOLOGIES:
        raise ValueError(f"topology: expected one of {_TOPOLOGIES}, got {cfg.topology!r}")
    if cfg.topology == "graph":
        if cfg.adjacency is None:
            raise ValueError("adjacency: expected a (V, V) table for topology='graph', got None")
        graphs.diameter(_adjacency(cfg))
    elif cfg.adjacency is not None:
        raise ValueError(f"adjacency: expected None for topology={cfg.topology!r}")
    return cfg


# ----------------------------------------------------------------------------------------------
# pieces


def bias(cfg: FedGenConfig, k):
    """Local bias used at iteration k: ``scale(k) * thm531_bias(gamma, n_env * n_init)``.

    ``scale(k)`` is the scale of the ``bias_schedule`` entry with the largest ``k_start <= k``,
    or ``bias_scale`` when there is none. ``k`` may be traced.
    """
    b0 = _gen.thm531_bias(cfg.gamma, cfg.n_env * cfg.n_init)
    return scheduled(cfg.bias_scale, cfg.bias_schedule, k) * b0


Q_C_CODE = 0.1029  # the code's q_c = 2 b_gamma ell (ell = 0.1; spec ch5 §2.4)


def stop_threshold(n_theta: int, q_c: float = Q_C_CODE) -> float:
    """Ch. 5, Thm. 5.3.6: the code's stop threshold on ||z||, ``q = 2 sqrt(n_theta) q_c``
    (spec ch5 §2.4).

    ``||z||`` of a noise-dominated NES estimate grows like ``sqrt(n_theta)``, so a threshold
    that keeps the code's stop rate on another network scales with it (docs/choices.md D13).
    The code halves ``q_c`` (ell 0.1 -> 0.05) after iteration 100: pass ``q_c / 2`` for that.

    Args:
      n_theta: the number of policy parameters (>= 1).
      q_c: the per-sqrt-parameter threshold (> 0).

    Returns:
      q as a Python float (e.g. 7.592 for the thesis's 1361-parameter network, 4.322 for the
      code's 441).
    """
    _checks.count("n_theta", n_theta, 1)
    _checks.host_positive("q_c", q_c)
    return float(2.0 * np.sqrt(n_theta) * q_c)


def threshold(cfg: FedGenConfig, k):
    """Stop threshold q used at iteration k: ``q``, or the ``q_schedule`` entry with the largest
    ``k_start <= k`` (the code halves its threshold after iteration 100). ``k`` may be traced."""
    return scheduled(cfg.q, cfg.q_schedule, k)


def scheduled(value, schedule, k):
    """``value``, replaced by the value of the ``(k_start, value)`` entry of ``schedule`` with the
    largest ``k_start <= k``."""
    out = jnp.asarray(value, jnp.result_type(float))
    for k_start, v in sorted(schedule, key=lambda e: e[0]):
        out = jnp.where(k >= k_start, v, out)
    return out


# ----------------------------------------------------------------------------------------------
# public API


def init(theta0, sigma0, cfg: FedGenConfig) -> FedState:
    """Initial state (line 2): Stop_0 = False, zeta_0 = 1, empty Cloud.

    Args:
      theta0: (V, n) initial parameters, one row per learner.
      sigma0: (V, n) initial search std (NES; any positive values when unused).
      cfg: ``FedGenConfig``.
    """
    check_config(cfg)
    theta0 = _checks.as_array("theta0", theta0, ndim=2)
    if not jnp.issubdtype(theta0.dtype, jnp.inexact):
        theta0 = theta0.astype(jnp.result_type(float))
    sigma0 = _checks.as_array("sigma0", sigma0, ndim=2)
    if sigma0.shape != theta0.shape:
        raise ValueError(f"sigma0: expected shape {theta0.shape} as theta0, got {sigma0.shape}")
    _checks.positive("sigma0", sigma0)
    _checks.nonempty("theta0", theta0)
    v, n = theta0.shape
    if cfg.topology == "graph":
        _adjacency(cfg, v)
    dt = theta0.dtype
    sigma0 = sigma0.astype(dt)
    return FedState(
        theta=theta0,
        sigma=sigma0,
        y=jnp.ones((v,), dt),
        z=jnp.zeros((v, n), dt),
        stop=jnp.zeros((v,), bool),
        zeta=jnp.ones((v,), dt),
        k_fs=jnp.full((v,), -1, jnp.int32),
        theta_fs=theta0,
        sigma_fs=sigma0,
        n_adopt=jnp.zeros((v,), jnp.int32),
        cloud=_cloud.empty(v, n, dt, cfg.topology == "graph"),
    )


def _check_oracle(oracle) -> None:
    if not callable(oracle):
        raise ValueError(
            "oracle: expected a callable (theta, sigma, key) -> OracleOutput, "
            f"got {type(oracle).__name__}"
        )


def step(state: FedState, k, root_key, oracle, cfg: FedGenConfig, learner_ids):
    """Ch. 5, Alg. 10: one FedGen iteration k >= 1 (lines 4-28). Pure; k may be traced.

    Args:
      state: ``FedState`` holding iteration k-1.
      k: loop index (int scalar).
      root_key: PRNG key; learner l's key is ``fold_in(fold_in(root_key, l), k)``.
      oracle: ``(theta (n,), sigma (n,), key) -> OracleOutput``.
      cfg: ``FedGenConfig`` (static).
      learner_ids: (V,) int learner ids used for the keys.

    Returns:
      ``(state, StepLog)``.
    """
    _check_oracle(oracle)
    v = state.theta.shape[0]
    dt = state.theta.dtype
    ids = jnp.asarray(learner_ids)
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.fold_in(root_key, i), k))(ids)
    out = jax.vmap(oracle)(state.theta, state.sigma, keys)
    # learner-based update (lines 4-16)
    stop_prev = state.stop
    fresh = ~stop_prev
    ok = fresh & out.finite
    nonfinite = fresh & ~out.finite
    y = jnp.where(ok, out.y.astype(dt), state.y)
    z = jnp.where(ok[:, None], out.z.astype(dt), state.z)
    z_norm = jnp.linalg.norm(z, axis=1)
    q = threshold(cfg, k)
    move = ok & (z_norm >= q)
    newly = ok & (z_norm < q)
    # line 10: theta - (r / k^rho) z, optax's schedule driven by the global k (spec §7.7)
    step_ = es.scheduled_update(es.optimizer(cfg.r, cfg.step_exponent), z, k)
    theta_hat = jnp.where(move[:, None], state.theta + step_, state.theta)
    sigma_step = jnp.maximum(state.sigma - cfg.r_sigma * out.g_sigma.astype(dt), cfg.sigma_min)
    sigma_hat = jnp.where(move[:, None], sigma_step, state.sigma)
    stop = stop_prev | newly
    # Cloud update (lines 17-18): candidates (theta_{k-1}, y_{k-1}) of every learner
    b = jnp.full((v,), bias(cfg, k), dt)
    valid = ~nonfinite
    cand = _cloud.Cloud(
        jnp.where(valid, y + b, jnp.inf),
        state.theta,
        state.sigma,
        y,
        b,
        jnp.arange(v, dtype=jnp.int32),
        jnp.full((v,), k - 1, jnp.int32),
    )
    adj = _adjacency(cfg, v) if cfg.topology == "graph" else None
    cloud = _cloud.merge(state.cloud, cand, adj)
    # learner-based fusion (lines 19-28)
    if cfg.topology == "graph":
        rows = cloud
    else:
        rows = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (v,) + a.shape), cloud)
    flag = stop_prev if cfg.fusion_uses_prev_stop else stop
    adopt = (
        (rows.owner != jnp.arange(v)) & (rows.y + rows.b < jnp.minimum(y - b, state.zeta)) & flag
    )
    if cfg.topology == "isolated":
        adopt = jnp.zeros_like(adopt)
    theta = jnp.where(adopt[:, None], rows.theta, theta_hat)
    sigma = jnp.where(adopt[:, None], rows.sigma, sigma_hat)
    zeta = jnp.where(adopt, rows.y, state.zeta)
    stop = jnp.where(adopt, False, stop)
    # bookkeeping
    first = newly & (state.k_fs < 0)
    new_state = FedState(
        theta=theta,
        sigma=sigma,
        y=y,
        z=z,
        stop=stop,
        zeta=zeta,
        k_fs=jnp.where(first, jnp.asarray(k - 1, jnp.int32), state.k_fs),
        theta_fs=jnp.where(first[:, None], state.theta, state.theta_fs),
        sigma_fs=jnp.where(first[:, None], state.sigma, state.sigma_fs),
        n_adopt=state.n_adopt + adopt.astype(jnp.int32),
        cloud=cloud,
    )
    log = StepLog(
        y=jnp.where(nonfinite, jnp.nan, y),
        theta_measured=state.theta,
        z_norm=z_norm,
        stop=stop,
        adopt=adopt,
        zeta=zeta,
        b=b,
        cloud_score=cloud.score,
        cloud_owner=cloud.owner,
        nonfinite=nonfinite,
        measured=ok,
        newly_stopped=newly,
    )
    return new_state, log


def run(theta0, sigma0, root_key, oracle, cfg: FedGenConfig, learner_ids=None, progress=None):
    """K FedGen iterations with ``lax.scan`` over k = 1..K (traceable: jit/vmap it freely).

    Args:
      theta0, sigma0: (V, n) initial parameters and search std.
      root_key: PRNG key.
      oracle: ``(theta (n,), sigma (n,), key) -> OracleOutput``.
      cfg: ``FedGenConfig``.
      learner_ids: (V,) ids for the key streams; default ``arange(V)``. A run on the subset
        {i} passes ``(i,)`` so that its stream is learner i's.
      progress: optional ``(k, K) -> None`` called on the host after iteration k
        (``safejax._progress``; nothing is compiled in when None).

    Returns:
      ``(FedState after K iterations, StepLog with leading axis K)``.
    """
    _check_oracle(oracle)
    progress = _progress.check(progress)
    state = init(theta0, sigma0, cfg)
    v = state.theta.shape[0]
    ids = jnp.arange(v, dtype=jnp.int32) if learner_ids is None else jnp.asarray(learner_ids)
    if ids.shape != (v,) or not jnp.issubdtype(ids.dtype, jnp.integer):
        raise ValueError(f"learner_ids: expected {v} integer ids, got {learner_ids!r}")

    def body(s, k):
        out = step(s, k, root_key, oracle, cfg, ids)
        _progress.tick(progress, k, cfg.K)
        return out

    return jax.lax.scan(body, state, jnp.arange(1, cfg.K + 1, dtype=jnp.int32))


# ----------------------------------------------------------------------------------------------
# derived quantities (NumPy, outside jit)


class Derived(NamedTuple):
    """Per-learner event lists of one run (dicts keyed by learner id)."""

    adoptions: dict  # {id: [loop indices k with an adoption]}
    stop_iterations: dict  # {id: [measurement indices k with ||z_k|| < q on a fresh z_k]}
    k_fs: dict  # {id: first stop index, or None}
    k_star: dict  # {id: last adoption (0 if none)}
    k_ls: dict  # {id: min stop index >= k_star, or None}


def derived(logs: StepLog, learner_ids=None) -> Derived:
    """Adoption and stop iterations of one (un-batched) run from its logs (K, V)."""
    adopt = np.asarray(logs.adopt)
    newly = np.asarray(logs.newly_stopped)
    if adopt.ndim != 2:
        raise ValueError(f"logs: expected the logs of one run (K, V), got adopt {adopt.shape}")
    v = adopt.shape[1]
    ids = list(range(v)) if learner_ids is None else [int(i) for i in learner_ids]
    if len(ids) != v:
        raise ValueError(f"learner_ids: expected {v} ids, got {learner_ids!r}")
    adoptions, stops, k_fs, k_star, k_ls = {}, {}, {}, {}, {}
    for col, lid in enumerate(ids):
        ad = [int(k) + 1 for k in np.flatnonzero(adopt[:, col])]
        st = [int(k) for k in np.flatnonzero(newly[:, col])]  # row k-1 -> index k-1
        adoptions[lid], stops[lid] = ad, st
        k_fs[lid] = st[0] if st else None
        k_star[lid] = ad[-1] if ad else 0
        later = [s for s in st if s >= k_star[lid]]
        k_ls[lid] = later[0] if later else None
    return Derived(adoptions, stops, k_fs, k_star, k_ls)
