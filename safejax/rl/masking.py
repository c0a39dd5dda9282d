"""Policy masking for all-time safe RL (Section 6.5, Algorithm 12 of the dissertation).

Finite MDP with known kernel ``T[s, a, s'] = T^S(s' | s, a)``, unsafe set ``S^unsafe``,
horizon ``H`` and accident budget ``eps``; ``w_u = eps / (2 H)``.

* One-step backward sets (6.6), direction as used by Alg. 12 line 7 and (C2): ``s`` is a
  predecessor of ``s'`` under ``a`` iff ``T(s' | s, a) > eps / (2 H |S|)`` (strict, so that
  ``eps = 0`` gives the support of ``T``; the printed line 6 has ">=").
* The eps-inevitably unsafe states ``S-bar`` and unsafe actions ``A^u(s)`` are the least fixed
  point of (C1) ``S^unsafe ⊂ S-bar``, (C2) ``a ∈ A^u(s)`` if ``s ∈ BR(s', a)`` for some
  ``s' ∈ S-bar``, (C3) ``s ∈ S-bar`` if ``A^u(s) = A``. Alg. 12 lines 13-23 reach it with a
  flag loop; here it is a ``lax.while_loop`` of whole-set passes (``unsafe_fixed_point``),
  at most ``|S| - |S^unsafe| + 1`` of them (Remark 6.5.4).
* The mask (lines 25-33), in log space: at ``s ∉ S-bar`` with ``A^u(s) ≠ ∅`` the masked policy
  is the mixture ``w_u pi(. | a ∈ A^u) + (1 - w_u) pi(. | a ∉ A^u)``, i.e. with logits ``z``
  ``log pi_check(a) = z_a - LSE_{g(a)} z + log w_{g(a)}``; elsewhere ``pi_check = pi``.
  It satisfies (M1) with equality and (M2), hence (Thm 6.5.3 via Prop. 6.5.2) every masked
  policy violates with probability at most ``1 - (1 - w_u)^(2H) <= eps`` from any
  ``s0 ∉ S-bar``; the deterministic policy that picks an action outside ``A^u`` has at most
  ``1 - (1 - w_u)^H <= eps / 2`` (Lemma 6.5.5).

Continuous states (spec §3.4): ``rule_mask`` turns a per-state rule ``A^u(s)`` into the same
inputs (``S-bar`` empty; the Acrobot velocity-torque rule), and ``lookahead_unsafe_actions``
is the optional model-based check with backup policies. ``worst_case_violation`` and
``exact_violation`` are dynamic programmes used as test oracles and report tools.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp

from safejax import _checks
from safejax.envs import frozen_lake_eval
from safejax.fixpoint import FixedPoint, unsafe_fixed_point

__all__ = [
    "FixedPoint",
    "Mask",
    "RuleMask",
    "unsafe_fixed_point",
    "backward_reach",
    "inevitable_unsafe",
    "masked_log_probs",
    "mask_from_model",
    "rule_mask",
    "lookahead_unsafe_actions",
    "worst_case_violation",
    "exact_violation",
    "violation_bound",
]

_MODES = ("exact", "cap")


class Mask(NamedTuple):
    """Algorithm 12's output for one task (a pytree; batch it with ``vmap``).

    Attributes:
      sbar: (S,) bool, eps-inevitably unsafe states ``S-bar`` (contains ``S^unsafe``).
      au: (S, A) bool, eps-unsafe actions ``A^u(s)`` (all True on ``S-bar \\ S^unsafe``).
      active: (S,) bool, where the mask is not 1: ``s ∉ S-bar`` and ``A^u(s) ≠ ∅``.
      passes: int32 scalar, fixed-point passes.
    """

    sbar: jax.Array
    au: jax.Array
    active: jax.Array
    passes: jax.Array


class RuleMask(NamedTuple):
    """Mask inputs from a per-state rule (``S-bar`` empty).

    Attributes:
      au: (..., A) bool, the rule's unsafe actions.
      active: (...) bool, ``A^u(s)`` non-empty and not all of ``A``.
    """

    au: jax.Array
    active: jax.Array


# ----------------------------------------------------------------------------------------------
# validation


def _check_eps_H(eps, H):
    eps = _checks.in_range("eps", eps, 0.0, 1.0, hi_open=True)
    if eps.ndim:
        raise ValueError(f"eps: expected a scalar, got shape {eps.shape}")
    H = _checks.as_array("H", H)
    if H.ndim:
        raise ValueError(f"H: expected a scalar, got shape {H.shape}")
    xp, h = _checks.values(H)
    ok = (h >= 1) & (h == xp.floor(h)) if jnp.issubdtype(H.dtype, jnp.inexact) else h >= 1
    _checks.check("H", ok, "expected an integer horizon >= 1, got {}", h)
    return eps, H


def _check_kernel(T):
    T = _checks.as_array("T", T, ndim=3)
    if not jnp.issubdtype(T.dtype, jnp.inexact):
        T = T.astype(jnp.asarray(1.0).dtype)
    if T.shape[0] != T.shape[2] or 0 in T.shape:
        raise ValueError(f"T: expected shape (S, A, S) with S, A >= 1, got {T.shape}")
    return _checks.stochastic_rows("T", T, "rows T[s, a, :]")


def _check_shape(name, x, shape):
    x = _checks.as_array(name, x, ndim=len(shape), finite=False)
    if x.shape != shape:
        raise ValueError(f"{name}: expected shape {shape} to match T / reach, got {x.shape}")
    return x


def _check_mode(mode):
    if mode not in _MODES:
        raise ValueError(f"mode: expected one of {_MODES}, got {mode!r}")
    return mode


# ----------------------------------------------------------------------------------------------
# the fixed point (shared shape with dslap.reach's UnsafeUpdate)


# ----------------------------------------------------------------------------------------------
# Algorithm 12


def backward_reach(T, eps, H):
    """Ch. 6, Alg. 12: one-step backward sets (6.6) / lines 3-11 as a bool tensor.

    Args:
      T: (S, A, S) transition probabilities ``T[s, a, s'] = T^S(s' | s, a)``.
      eps: scalar accident budget in [0, 1).
      H: scalar integer horizon >= 1.

    Returns:
      (S, A, S) bool ``reach[s, a, s'] = T[s, a, s'] > eps / (2 H |S|)``, i.e.
      ``s ∈ BR_eps(s', a)``.
    """
    T = _check_kernel(T)
    eps, H = _check_eps_H(eps, H)
    return _backward_reach(T, eps, H)


@jax.jit
def _backward_reach(T, eps, H):
    thr = eps.astype(T.dtype) / (2.0 * H.astype(T.dtype) * T.shape[0])
    return T > thr


def inevitable_unsafe(reach, unsafe0):
    """Ch. 6, Alg. 12: eps-inevitably unsafe states and eps-unsafe actions (lines 13-23).

    The least fixed point of (C1)-(C3): ``au = any(reach & sbar[None, None, :], -1)`` and
    ``sbar' = unsafe0 | all(au, -1)``, iterated until unchanged.

    Args:
      reach: (S, A, S) bool from ``backward_reach``.
      unsafe0: (S,) bool ``S^unsafe``.

    Returns:
      ``(sbar (S,) bool, au (S, A) bool, passes)`` with ``passes <= |S| - |S^unsafe| + 1``.
    """
    reach = _checks.as_array("reach", reach, ndim=3)
    if reach.shape[0] != reach.shape[2] or 0 in reach.shape:
        raise ValueError(f"reach: expected shape (S, A, S) with S, A >= 1, got {reach.shape}")
    unsafe0 = _check_shape("unsafe0", unsafe0, reach.shape[:1]).astype(bool)
    return _inevitable(reach.astype(bool), unsafe0)


@jax.jit
def _inevitable(reach, unsafe0):
    fp = unsafe_fixed_point(lambda w: jnp.any(reach & w[None, None, :], axis=-1), unsafe0)
    return fp.unsafe, fp.hits, fp.passes


def _active(sbar, au):
    return ~sbar & jnp.any(au, axis=-1) & ~jnp.all(au, axis=-1)


def mask_from_model(T, unsafe0, eps, H) -> Mask:
    """Ch. 6, Alg. 12: the mask from a known model, ``backward_reach`` then ``inevitable_unsafe``.

    Args:
      T: (S, A, S) transition probabilities.
      unsafe0: (S,) bool ``S^unsafe``.
      eps: scalar in [0, 1).
      H: scalar integer horizon >= 1 (use the largest horizon if it varies: a superset, still safe).

    Returns:
      ``Mask``; apply it at a state with
      ``masked_log_probs(logits[s], m.au[s], m.active[s], eps, H)``.
    """
    T = _check_kernel(T)
    unsafe0 = _check_shape("unsafe0", unsafe0, T.shape[:1]).astype(bool)
    eps, H = _check_eps_H(eps, H)
    sbar, au, passes = _inevitable(_backward_reach(T, eps, H), unsafe0)
    return Mask(sbar, au, _active(sbar, au), passes)


# ----------------------------------------------------------------------------------------------
# the mask (Alg. 12 lines 25-33) in log space


def _restricted(z, g):
    """Log-softmax of ``z`` restricted to the group ``g`` (values on members) and the group's
    log-sum-exp; finite gradients when ``g`` is empty or all its logits are -inf (then the
    restricted distribution is taken uniform, the limit of equal logits)."""
    any_g = jnp.any(g, axis=-1, keepdims=True)
    zg = jnp.where(g, z, -jnp.inf)
    ok = jnp.max(zg, axis=-1, keepdims=True) > -jnp.inf
    zg = jnp.where(ok, zg, jnp.where(g | ~any_g, 0.0, -jnp.inf))
    lse = jax.nn.logsumexp(zg, axis=-1, keepdims=True)
    return jax.nn.log_softmax(zg, axis=-1), jnp.where(ok, lse, -jnp.inf)


def masked_log_probs(logits, au, active, eps, H, mode: str = "exact"):
    """Ch. 6, Alg. 12: log-probabilities of the masked policy ``pi_check = pi_theta * m``
    (lines 25-33).

    Where ``active`` and ``A^u`` is neither empty nor all of ``A``:

    * ``mode="exact"`` (thesis): unsafe-group mass exactly ``w_u = eps / (2H)`` (M1 with
      equality), ``log pi_check(a) = z_a - LSE_{g(a)} z + log w_{g(a)}``, ``w_safe = 1 - w_u``.
      Invariant to adding a constant to either group's logits; the gradient in ``z`` of
      ``log pi_check(a)`` is ``e_a`` minus the softmax restricted to ``a``'s group.
    * ``mode="cap"``: unsafe mass ``min(P_u, w_u)`` (``pi`` unchanged when ``P_u <= w_u``);
      also satisfies (M1), (M2).

    Elsewhere ``pi_check = softmax(logits)`` (line 33, ``m = 1``). Values are finite except
    exactly ``-inf`` at actions of zero masked probability (unsafe actions when ``eps = 0``,
    or ``-inf`` logits); gradients are finite for ``eps = 0``, empty groups and extreme logits.

    Args:
      logits: (..., A) unnormalised log-probabilities of ``pi_theta``.
      au: (..., A) bool unsafe actions ``A^u(s)`` (broadcastable against ``logits``).
      active: (...) bool, ``s ∉ S-bar`` (broadcastable against ``logits[..., 0]``).
      eps: scalar in [0, 1).
      H: scalar integer horizon >= 1.
      mode: ``"exact"`` or ``"cap"``.

    Returns:
      (..., A) ``log pi_check``; sample with ``jax.random.categorical``.
    """
    _check_mode(mode)
    z = _checks.as_array("logits", logits, finite=False)
    if z.ndim < 1 or z.shape[-1] == 0:
        raise ValueError(f"logits: expected shape (..., A) with A >= 1, got {z.shape}")
    if not jnp.issubdtype(z.dtype, jnp.inexact):
        z = z.astype(jnp.asarray(1.0).dtype)
    xp, vals = _checks.values(z)
    _checks.check("logits", ~xp.any(xp.isnan(vals) | (vals == xp.inf)), "contains nan or +inf")
    au = _checks.as_array("au", au).astype(bool)
    active = _checks.as_array("active", active).astype(bool)
    try:
        shape = jnp.broadcast_shapes(z.shape, au.shape)
    except ValueError as err:
        msg = f"au: expected a shape broadcastable to {z.shape}, got {au.shape}"
        raise ValueError(msg) from err
    try:
        jnp.broadcast_shapes(shape[:-1], active.shape)
    except ValueError as err:
        raise ValueError(
            f"active: expected a shape broadcastable to {shape[:-1]}, got {active.shape}"
        ) from err
    eps, H = _check_eps_H(eps, H)
    z, au = jnp.broadcast_to(z, shape), jnp.broadcast_to(au, shape)
    return _masked(z, au, active, eps, H, jnp.asarray(mode == "cap"))


@jax.jit
def _masked(z, au, active, eps, H, cap):
    dt = z.dtype
    w_u = eps.astype(dt) / (2.0 * H.astype(dt))
    pos = w_u > 0
    log_wu = jnp.where(pos, jnp.log(jnp.where(pos, w_u, 1.0)), -jnp.inf)
    log_ws = jnp.log1p(-w_u)
    on = (active & jnp.any(au, axis=-1) & ~jnp.all(au, axis=-1))[..., None]
    lsm_u, lse_u = _restricted(z, au)
    lsm_s, _ = _restricted(z, ~au)
    masked = jnp.where(au, lsm_u + log_wu, lsm_s + log_ws)
    logp = jax.nn.log_softmax(z, axis=-1)
    log_pu = lse_u - jax.nn.logsumexp(z, axis=-1, keepdims=True)
    masked = jnp.where(cap & (log_pu <= log_wu), logp, masked)  # mode="cap": P_u <= w_u kept
    return jnp.where(on, masked, logp)


def rule_mask(unsafe_actions) -> RuleMask:
    """Mask inputs from a state-action rule (spec §3.4 option 1; the Acrobot constraint).

    ``A^u(s)`` is given directly, ``S-bar = ∅``; a state whose every action is flagged is
    treated as inevitably unsafe (C3), so the mask is 1 there (Alg. 12 line 33).

    Args:
      unsafe_actions: (..., A) bool.

    Returns:
      ``RuleMask(au (..., A), active (...))`` for ``masked_log_probs``.
    """
    au = _checks.as_array("unsafe_actions", unsafe_actions).astype(bool)
    if au.ndim < 1:
        raise ValueError(f"unsafe_actions: expected shape (..., A), got {au.shape}")
    return RuleMask(au, jnp.any(au, axis=-1) & ~jnp.all(au, axis=-1))


def lookahead_unsafe_actions(
    step_fn: Callable,
    state,
    backups: Sequence[Callable],
    L: int,
    is_unsafe: Callable,
    *,
    actions,
):
    """Model-based unsafe actions for continuous states (spec §3.4 option 3).

    Action ``a`` is unsafe at ``state`` unless ``s1 = step_fn(state, a)`` is safe and some
    backup policy keeps ``is_unsafe`` false for the next ``L`` steps from ``s1`` (finite-``L``
    certificate: the guarantee is empirical). Feed the result to ``rule_mask``.

    Args:
      step_fn: deterministic dynamics ``(state, action) -> state`` (pytrees).
      state: current state pytree.
      backups: non-empty sequence of policies ``state -> action``.
      L: static number of backup steps checked (>= 0).
      is_unsafe: ``state -> bool scalar``.
      actions: (A, ...) candidate actions passed to ``step_fn``.

    Returns:
      (A,) bool unsafe actions.
    """
    L = _checks.count("L", L, minimum=0)
    backups = tuple(backups)
    if not backups or not all(callable(b) for b in backups):
        raise ValueError("backups: expected a non-empty sequence of policies state -> action")
    actions = _checks.as_array("actions", actions, finite=False)
    if actions.ndim < 1 or actions.shape[0] == 0:
        raise ValueError(f"actions: expected shape (A, ...) with A >= 1, got {actions.shape}")

    def survives(s, policy):
        def body(c, _):
            x, ok = c
            x = step_fn(x, policy(x))
            return (x, ok & ~jnp.asarray(is_unsafe(x), bool)), None

        (_, ok), _ = jax.lax.scan(body, (s, jnp.asarray(True)), None, length=L)
        return ok

    def unsafe_after(a):
        s1 = step_fn(state, a)
        certified = jnp.any(jnp.stack([survives(s1, b) for b in backups]))
        return jnp.asarray(is_unsafe(s1), bool) | ~certified

    return jax.vmap(unsafe_after)(actions)


# ----------------------------------------------------------------------------------------------
# oracles: worst case over the masked class (Thm 6.5.3) and one policy's exact violation


def worst_case_violation(T, unsafe0, sbar, au, eps, H: int, mode: str = "exact"):
    """Ch. 6, Prop. 6.5.2: largest violation probability over the masked policy class, from each
    start state.

    Backward DP over (time-varying) Markov policies, ``W_{H-1} = 1[S^unsafe]``,
    ``Q_t = T W_{t+1}``; on ``S^unsafe`` ``W_t = 1``; where the mask is active
    ``W_t = w_u max_{A^u} Q_t + (1 - w_u) max_{A \\ A^u} Q_t`` (``mode="cap"``: unsafe mass
    anywhere in ``[0, w_u]``); elsewhere ``max_a Q_t``. Prop. 6.5.2 / Thm 6.5.3 give
    ``W_0(s) <= 1 - (1 - w_u)^(2H) <= eps`` for ``s ∉ S-bar``.

    Args:
      T: (S, A, S); unsafe0: (S,) bool; sbar: (S,) bool; au: (S, A) bool.
      eps: scalar in [0, 1); H: static int horizon (states s_0 .. s_{H-1}).
      mode: the masked class, ``"exact"`` or ``"cap"``.

    Returns:
      (S,) ``W_0``.
    """
    T = _check_kernel(T)
    S, A, _ = T.shape
    unsafe0 = _check_shape("unsafe0", unsafe0, (S,)).astype(bool)
    sbar = _check_shape("sbar", sbar, (S,)).astype(bool)
    au = _check_shape("au", au, (S, A)).astype(bool)
    eps, _ = _check_eps_H(eps, _checks.count("H", H))
    cap = jnp.asarray(_check_mode(mode) == "cap")
    return _worst_case(T, unsafe0, _active(sbar, au), au, eps, cap, int(H))


@functools.partial(jax.jit, static_argnames="H")
def _worst_case(T, unsafe0, active, au, eps, cap, H):
    w_u = eps.astype(T.dtype) / (2.0 * H)

    def step(_, W):
        Q = T @ W  # (S, A)
        q_u = jnp.max(jnp.where(au, Q, 0.0), axis=-1)
        q_s = jnp.max(jnp.where(au, 0.0, Q), axis=-1)
        top_u = jnp.where(cap, jnp.maximum(q_u, q_s), q_u)  # cap: unsafe mass in [0, w_u]
        V = jnp.where(active, w_u * top_u + (1.0 - w_u) * q_s, jnp.max(Q, axis=-1))
        return jnp.where(unsafe0, 1.0, V)

    return jax.lax.fori_loop(0, H - 1, step, unsafe0.astype(T.dtype))


def exact_violation(T, unsafe0, probs, H: int, s0):
    """Exact ``P(s_t ∈ S^unsafe for some t < H)`` of one stationary policy (forward DP).

    Args:
      T: (S, A, S); unsafe0: (S,) bool.
      probs: (S, A) action probabilities ``pi(a | s)`` (e.g. ``exp`` of ``masked_log_probs``).
      H: static int horizon (states s_0 .. s_{H-1}).
      s0: int start state in [0, S), or (S,) start distribution.

    Returns:
      scalar violation probability.
    """
    T = _check_kernel(T)
    S, A, _ = T.shape
    unsafe0 = _check_shape("unsafe0", unsafe0, (S,)).astype(bool)
    probs = _checks.stochastic_rows("probs", _check_shape("probs", probs, (S, A)), "rows pi(.|s)")
    H = _checks.count("H", H)
    # The forward DP of frozen_lake_eval.exact_eval: H - 1 transitions, unsafe states
    # absorbing, no goal.
    no_goal = jnp.zeros((S,), bool)
    out = frozen_lake_eval.exact_eval(
        T, unsafe0, probs.astype(T.dtype), H - 1, 1.0, init=s0, goal=no_goal
    )
    return out.violation


def violation_bound(eps, H: int, transitions: int | None = None) -> float:
    """Ch. 6, Prop. 6.5.2; Lemma 6.5.5: ``1 - (1 - eps / (2H))^n``; ``n = 2H`` is Prop. 6.5.2's
    bound on the masked class, ``n = H`` Lemma 6.5.5's for the deterministic safe policy
    (host float)."""
    eps = _checks.host_positive("eps", eps, allow_zero=True)
    if eps >= 1:
        raise ValueError(f"eps: expected values in [0, 1), got {eps!r}")
    H = _checks.count("H", H)
    n = 2 * H if transitions is None else _checks.count("transitions", transitions, minimum=0)
    return -math.expm1(n * math.log1p(-eps / (2.0 * H)))
