"""Exact evaluation of a stationary policy on a known Frozen Lake model (dissertation Sec. 6.7,
spec ch6 §5 M-3, M-4): expected return and violation probability by forward dynamic programming,
the noise-free oracle of the masking tests.

The episode is the one ``safejax.envs.frozen_lake.step`` produces: holes and the goal are
absorbing and end the episode; entering the goal pays ``GOAL_REWARD``, entering a hole is a
violation. Re-exported by :mod:`safejax.envs.frozen_lake`.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from safejax import _checks

__all__ = ["GOAL_REWARD", "ExactEval", "exact_eval"]

GOAL_REWARD = 2.0  # reward for entering the goal: twice Gymnasium's, as in the thesis


class ExactEval(NamedTuple):
    """Exact episode statistics of a stationary policy (``exact_eval``)."""

    ret: jax.Array  # () expected discounted return sum_t gamma^t r_t
    violation: jax.Array  # () probability that the episode enters a hole


def exact_eval(T, holes, probs, H: int, gamma, *, init=0, goal=None, goal_reward=GOAL_REWARD):
    """Expected return and violation probability of a stationary policy, by forward DP.

    The library's one forward evaluator of a tabular MDP ``T[s, a, s']`` (Frozen Lake's
    oracle, and ``rl.masking.exact_violation`` with no goal).

    The episode is the one ``frozen_lake.step`` produces over ``H`` steps: from the state
    distribution ``d_t`` of live (non-terminal) states, ``f = sum_{s,a} d_t(s) pi(a|s)
    T[s, a, :]`` is the mass arriving at step t; its part on the goal pays
    ``gamma^t * goal_reward``, its part on
    holes is a violation, and only the rest stays live. Initial mass on a hole counts as a
    violation at t = 0 (the problem assumes s0 is safe).

    Args:
      T: (S, A, S) transition probabilities.
      holes: (S,) or (n, n) bool unsafe states (absorbing; the episode ends there).
      probs: (S, A) policy pi(a|s) (rows of probabilities summing to 1).
      H: horizon (Python int >= 0): number of steps (0: only the initial mass counts).
      gamma: discount in [0, 1] (1 gives the undiscounted return).
      init: start state index (int in [0, S)) or (S,) initial distribution (default 0, the
        top-left S of the chain's maps).
      goal: goal state index (int) or (S,) bool goal set (absorbing; default S - 1, the
        bottom-right G of the chain's maps). Pass ``params.start`` / ``params.goal`` otherwise.
      goal_reward: reward for entering the goal.

    Returns:
      ``ExactEval(ret, violation)``.
    """
    T = _checks.as_array("T", T, ndim=3)
    S, A = T.shape[0], T.shape[1]
    if T.shape[2] != S:
        raise ValueError(f"T: expected shape (S, A, S), got {T.shape}")
    _checks.stochastic_rows("T", T, "rows T[s, a, :]")
    holes = _checks.as_array("holes", holes)
    if holes.size != S:
        raise ValueError(f"holes: expected {S} entries to match T {T.shape}, got {holes.shape}")
    holes = holes.reshape(S).astype(bool)
    probs = _checks.as_array("probs", probs, ndim=2)
    if probs.shape != (S, A):
        raise ValueError(f"probs: expected shape {(S, A)} to match T, got {probs.shape}")
    _checks.stochastic_rows("probs", probs, "rows pi(.|s)")
    H = _checks.count("H", H, minimum=0)
    gamma = _checks.in_range("gamma", gamma, 0.0, 1.0)
    init = _checks.index_or_distribution("init", init, S, T.dtype)
    goal = _indicator("goal", S - 1 if goal is None else goal, S)
    goal_reward = _checks.as_array("goal_reward", goal_reward, ndim=0)
    return _exact_eval(T, holes, probs, gamma, init, goal, goal_reward, H)


@functools.partial(jax.jit, static_argnums=7)
def _exact_eval(T, holes, probs, gamma, init, goal, goal_reward, H):
    live = ~(holes | goal)
    d0 = jnp.where(live, init, 0.0)
    flow_sa = (probs[:, :, None] * T).astype(T.dtype)  # (S, A, S)

    def body(carry, t):
        d, ret, viol = carry
        f = jnp.einsum("s,sap->p", d, flow_sa)
        ret = ret + gamma**t * goal_reward * jnp.sum(jnp.where(goal, f, 0.0))
        viol = viol + jnp.sum(jnp.where(holes, f, 0.0))
        return (jnp.where(live, f, 0.0), ret, viol), None

    viol0 = jnp.sum(jnp.where(holes, init, 0.0)).astype(T.dtype)
    ts = jnp.arange(H, dtype=T.dtype)
    (_, ret, viol), _ = jax.lax.scan(body, (d0, jnp.zeros((), T.dtype), viol0), ts)
    return ExactEval(ret, viol)


def _state_index(name, x, S):
    ok = (x >= 0) & (x < S)
    _checks.check(name, ok, f"expected a state index in [0, {S}), got {{}}", x)
    return x


def _indicator(name, x, S):
    x = jnp.asarray(x)
    if x.ndim == 0:
        if not jnp.issubdtype(x.dtype, jnp.integer):
            raise ValueError(f"{name}: expected a state index or ({S},) bool mask, got {x}")
        return jnp.arange(S) == _state_index(name, x, S)
    if x.shape != (S,):
        raise ValueError(f"{name}: expected a state index or ({S},) array, got shape {x.shape}")
    return x.astype(bool)
