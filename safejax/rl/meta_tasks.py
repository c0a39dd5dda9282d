"""The two task families of Fig. 6.1 as :class:`~safejax.rl.metaenv.MetaEnv` (spec ch6 §4.2).

* :func:`frozen_lake_env`: 4x4 Frozen Lake maps from the Markov flip chain, tabular softmax
  logits ``theta (S*A,)`` (``theta-hat_1 = 0``), the mask of Algorithm 12 from the known model
  (``masking.mask_from_model``), and SAILR's backup: the min-risk policy of the known model by
  dynamic programming, with its exact cost advantage ``A^c_mu(s, a) = Q^c_mu(s, a) - V^c_mu(s)``.
* :func:`acrobot_env`: Gymnasium's Acrobot with task-dependent masses and centres of mass, the
  6-64-64-3 MLP policy, the direction-0 velocity-torque rule as ``A^u(s)`` (``S-bar = ∅``,
  spec §3.4 option 1), SAILR's backup zero torque (it never violates the rule, so
  ``A^c_mu(s, a) = 1`` exactly for the rule's unsafe actions).

Task sequences: :func:`frozen_lake_chain` (training chain, then a test chain continuing from the
last training map with another key, each test task with its predecessor) and
:func:`acrobot_tasks` (i.i.d.).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from safejax import _checks
from safejax.envs import acrobot, frozen_lake
from safejax.rl import masking, policies
from safejax.rl.metaenv import MetaEnv

__all__ = [
    "frozen_lake_env",
    "frozen_lake_chain",
    "min_risk_backup",
    "acrobot_env",
    "acrobot_policy_spec",
    "acrobot_tasks",
]

_SHIELD_TOL = 1e-6  # cost-advantage comparisons in float32


def _check_eps_horizon(eps, horizon):
    if not isinstance(horizon, (int, np.integer)) or horizon < 1:
        raise ValueError(f"horizon: expected an int >= 1, got {horizon!r}")
    if not 0.0 <= float(eps) < 1.0:
        raise ValueError(f"eps: expected a value in [0, 1), got {eps!r}")


# ----------------------------------------------------------------------------------------------
# Frozen Lake


def min_risk_backup(T, holes, goal, H: int):
    """SAILR's fixed backup on a known model (spec §4.4): the policy minimising the probability
    of entering a hole within ``H`` steps, and its cost advantage.

    Args:
      T: (S, A, S) transitions; holes: (S,) bool; goal: () int; H: horizon (static).

    Returns:
      ``(mu (S,) int32, adv (S, A))`` with ``adv = Q^c_mu - V^c_mu`` (>= 0), ties of ``mu`` to
      the lowest action index.
    """
    term = holes | (jnp.arange(holes.shape[0]) == goal)
    h = holes.astype(T.dtype)

    def q_of(v):
        return jnp.einsum("sat,t->sa", T, h + (1.0 - term) * v) * (~term)[:, None]

    def body(v, _):
        return jnp.min(q_of(v), axis=1), None

    v, _ = jax.lax.scan(body, jnp.zeros(holes.shape, T.dtype), None, length=H - 1)
    q = q_of(v)
    mu = jnp.argmin(q, axis=1).astype(jnp.int32)
    return mu, q - jnp.min(q, axis=1, keepdims=True)


def _fl_mask(eps, H, task):
    T = frozen_lake.transition_matrix(task)
    holes = task.holes.reshape(-1)
    m = masking.mask_from_model(T, holes, eps, H)
    mu, adv = min_risk_backup(T, holes, task.goal, H)
    return {"au": m.au, "active": m.active, "sbar": m.sbar, "mu": mu, "adv": adv}


def _fl_unsafe_at(mdata, state):
    return mdata["au"][state.pos], mdata["active"][state.pos]


def _fl_shield(eta, mdata, state):
    return mdata["adv"][state.pos] > eta + _SHIELD_TOL, mdata["mu"][state.pos]


def _fl_logits(n_states, theta, obs):
    return theta.reshape(n_states, 4)[obs]


def _fl_reset(key, task):
    return frozen_lake.reset(key, task)


def _fl_step(key, state, action, task):
    return frozen_lake.step(key, state, action, task)


def _fl_descriptor(task):
    return task.holes.reshape(-1).astype(jnp.float32)


def _zeros(n, key):
    del key
    return jnp.zeros((n,), jnp.float32)


def frozen_lake_env(
    size: int = 4, *, eps: float = 0.0, horizon: int = 100, gamma: float = 0.9, theta_max=5.0
) -> MetaEnv:
    """Frozen Lake task family (spec §4.2, §4.6): ``theta`` = (S*A,) logits, descriptor = the
    (S,) hole indicator. ``eps`` in [0, 1), ``horizon >= 1``."""
    _check_eps_horizon(eps, horizon)
    size = _checks.count("size", size, 2)
    n_states = size**2
    env = MetaEnv(
        name=f"frozen_lake_{size}x{size}",
        horizon=int(horizon),
        n_actions=4,
        n_theta=n_states * 4,
        gamma=float(gamma),
        eps=float(eps),
        theta_max=float(theta_max),
        reset=_fl_reset,
        step=_fl_step,
        logits=functools.partial(_fl_logits, n_states),
        mask=functools.partial(_fl_mask, float(eps), int(horizon)),
        unsafe_at=_fl_unsafe_at,
        shield=functools.partial(_fl_shield, float(eps) / (2.0 * int(horizon))),
        descriptor=_fl_descriptor,
        init_theta=functools.partial(_zeros, n_states * 4),
        discounted_metric=False,
    )
    return env


@functools.partial(jax.jit, static_argnums=(1, 2, 3, 4))
def _fl_chain(key, n_train, n_test, size, slippery, keep):
    k_first, k_train, k_test = jax.random.split(key, 3)
    first = frozen_lake.first_map(k_first, size, 0.8, is_slippery=slippery)

    def step(params, k):
        nxt = frozen_lake.markov_map_step(k, params, keep)
        return nxt, nxt

    last, rest = jax.lax.scan(step, first, jax.random.split(k_train, n_train - 1))
    train = jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), first, rest)
    _, test = jax.lax.scan(step, last, jax.random.split(k_test, n_test))
    test_prev = jax.tree.map(lambda a, b: jnp.concatenate([a[None], b[:-1]]), last, test)
    return train, test, test_prev


def frozen_lake_chain(
    key, n_train: int, n_test: int, *, size: int = 4, is_slippery: bool = False, keep=0.2
):
    """Training and test maps of the Markov map process (spec §4.2, A17).

    Args:
      key: PRNG key.
      n_train, n_test: numbers of training and test maps (ints >= 1).
      size: map side (int >= 2).
      is_slippery: Gymnasium's flag (a Python bool).
      keep: probability in [0, 1] that a tile keeps its type (``frozen_lake.markov_map_step``;
        each step draws until the map is valid, at most 10 000 times, and otherwise keeps the
        previous map).

    Returns:
      ``(train, test, test_prev)``: batched ``FrozenLakeParams`` with leading axes ``n_train``,
      ``n_test``, ``n_test``; the test chain continues from the last training map with an
      independent key, and ``test_prev[j]`` is the map before ``test[j]`` (the task FTLPP's meta
      policy is conditioned on).
    """
    n_train = _checks.count("n_train", n_train)
    n_test = _checks.count("n_test", n_test)
    size = _checks.count("size", size, 2)
    if not isinstance(is_slippery, bool):
        raise ValueError(f"is_slippery: expected a bool, got {is_slippery!r}")
    keep = _checks.in_range("keep", _checks.as_array("keep", keep, ndim=0), 0.0, 1.0)
    return _fl_chain(key, n_train, n_test, size, is_slippery, keep.astype(jnp.float32))


# ----------------------------------------------------------------------------------------------
# Acrobot


def acrobot_policy_spec() -> policies.PolicySpec:
    """The 6-64-64-3 softmax MLP (n_theta = 4803), output layer U(-0.1, 0.1) (spec §2.5: a
    standard random init, not all zeros)."""
    return policies.PolicySpec(obs_size=6, hidden=(64, 64), out=3, init_scale=0.1)


def _ac_unsafe_at(mdata, state):
    del mdata
    m = masking.rule_mask(acrobot.unsafe_actions(state))
    return m.au, m.active


def _ac_shield(mdata, state):
    del mdata
    return acrobot.unsafe_actions(state), jnp.asarray(1, jnp.int32)


def _ac_mask(task):
    del task
    return {}


def _ac_logits(spec, theta, obs):
    return policies.apply(spec, theta, obs)


def _ac_init(spec, key):
    return policies.init(spec, key)


def acrobot_env(
    *, eps: float = 0.5, horizon: int = 200, gamma: float = 0.9, theta_max=3.0
) -> MetaEnv:
    """Acrobot task family (spec §4.2, §4.6): tasks are ``AcrobotParams``; the mask is the
    direction-0 rule (``A^u(s) = {0}`` while either joint turns positively)."""
    _check_eps_horizon(eps, horizon)
    spec = acrobot_policy_spec()
    return MetaEnv(
        name="acrobot",
        horizon=int(horizon),
        n_actions=3,
        n_theta=policies.n_params(spec),
        gamma=float(gamma),
        eps=float(eps),
        theta_max=float(theta_max),
        reset=acrobot.reset,
        step=acrobot.step,
        logits=functools.partial(_ac_logits, spec),
        mask=_ac_mask,
        unsafe_at=_ac_unsafe_at,
        shield=_ac_shield,
        descriptor=acrobot.descriptor,
        init_theta=functools.partial(_ac_init, spec),
        discounted_metric=True,
    )


def acrobot_tasks(key, n: int, scale=0.2):
    """``n`` i.i.d. tasks (``acrobot.sample_task``), batched ``AcrobotParams``."""
    n = _checks.count("n", n)
    return jax.vmap(lambda k: acrobot.sample_task(k, scale=scale))(jax.random.split(key, n))
