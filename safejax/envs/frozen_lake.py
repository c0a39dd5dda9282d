"""Frozen Lake with costs and Markov-chain maps (dissertation Sec. 6.7, spec ch6 §4.2, §7.1).

Gymnasium's ``FrozenLakeEnv`` as pure functions of a params pytree, so that a batch of tasks
(maps) is a batch of params and everything vmaps. States are Gymnasium's row-major indices
``s = row * n + col`` of an ``n x n`` map; actions are LEFT 0, DOWN 1, RIGHT 2, UP 3. A move
against a wall keeps the agent in place. Slippery maps move in the intended direction and in
each of the two perpendicular directions with probability 1/3 (never backwards), as Gymnasium.

Holes and the goal are absorbing: their rows of the transition matrix are self-loops, and a step
from them gives reward 0, cost 0 and ``done`` (Gymnasium's ``P``). Entering the goal pays
reward 2 (twice Gymnasium's, as in the thesis); entering a hole costs 1, the entry into the
unsafe set of problem (6.1b), and ends the episode. The horizon ``H`` (100 in the experiments)
is the caller's: roll ``step`` for ``H`` steps under ``lax.scan`` with a ``done`` mask.

Tasks follow the Markov map process of the authors' code (spec §4.2): ``first_map`` draws every
tile other than S and G as a hole with probability 0.8, ``markov_map_step`` keeps every such tile
with probability 0.2 and flips it (F <-> H) otherwise; both resample until Gymnasium's validity
check (a 4-neighbour path S -> G avoiding holes) passes, with a ``lax.while_loop`` rejection.
``exact_eval`` gives a policy's expected return and violation probability by forward dynamic
programming, the noise-free oracle of the masking tests (spec §5 M-3, M-4).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from safejax import _checks

__all__ = [
    "LEFT",
    "DOWN",
    "RIGHT",
    "UP",
    "GOAL_REWARD",
    "FrozenLakeParams",
    "FrozenLakeState",
    "ExactEval",
    "make_params",
    "to_desc",
    "stack_params",
    "unsafe_states",
    "transition_matrix",
    "reset",
    "observe",
    "step",
    "is_valid",
    "flip_tiles",
    "first_map",
    "markov_map_step",
    "exact_eval",
]

LEFT, DOWN, RIGHT, UP = 0, 1, 2, 3
GOAL_REWARD = 2.0
_DROW = np.array([0, 1, 0, -1])  # row change of LEFT, DOWN, RIGHT, UP
_DCOL = np.array([-1, 0, 1, 0])


class FrozenLakeParams(NamedTuple):
    """One map (a pytree; stack the leaves for a batch of tasks, see ``stack_params``).

    Attributes:
      holes: (n, n) bool, True on H tiles (S and G are never holes).
      start: () int32 row-major index of the S tile.
      goal: () int32 row-major index of the G tile.
      slippery: () bool, Gymnasium's ``is_slippery`` (a traced flag, so maps of both kinds
        can share one batch).
    """

    holes: jax.Array
    start: jax.Array
    goal: jax.Array
    slippery: jax.Array


class FrozenLakeState(NamedTuple):
    """Agent position ``pos`` () int32, a row-major state index."""

    pos: jax.Array


class ExactEval(NamedTuple):
    """Exact episode statistics of a stationary policy (``exact_eval``)."""

    ret: jax.Array  # () expected discounted return sum_t gamma^t r_t
    violation: jax.Array  # () probability that the episode enters a hole


# ----------------------------------------------------------------------------------------------
# construction and validation


def make_params(desc: Sequence[str], is_slippery: bool, *, check: bool = True):
    """Params of a Gymnasium-style map.

    Args:
      desc: the map as ``n`` strings of ``n`` characters from S (start), F (frozen), H (hole),
        G (goal), exactly one S and one G, e.g. ``["SFFF", "FHFH", "FFFH", "HFFG"]``.
      is_slippery: Gymnasium's flag (a Python bool).
      check: if True, a map without a 4-neighbour path S -> G avoiding holes raises.

    Returns:
      ``FrozenLakeParams``.

    Raises:
      ValueError: naming ``desc`` (not a list of strings, ragged, not square, unknown tile, no or
        several S / G, no safe path) or ``is_slippery`` (not a bool).
    """
    if isinstance(desc, str) or not isinstance(desc, Sequence) or len(desc) == 0:
        raise ValueError(f"desc: expected a non-empty list of strings, got {desc!r}")
    rows = []
    for row in desc:
        if isinstance(row, bytes):
            row = row.decode()
        if not isinstance(row, str):
            raise ValueError(f"desc: expected rows of type str, got {type(row).__name__}")
        rows.append(row)
    lengths = {len(r) for r in rows}
    if len(lengths) != 1:
        raise ValueError(
            f"desc: expected rows of equal length (a square map), got {sorted(lengths)}"
        )
    n = len(rows)
    if lengths != {n}:
        raise ValueError(f"desc: expected a square map, got {n} rows of length {lengths.pop()}")
    grid = np.array([list(r) for r in rows])
    unknown = sorted(set(grid.ravel()) - set("SFHG"))
    if unknown:
        raise ValueError(f"desc: unknown tiles {unknown} (expected S, F, H, G)")
    for tile, name in (("S", "start"), ("G", "goal")):
        k = int(np.sum(grid == tile))
        if k != 1:
            raise ValueError(f"desc: expected exactly one '{tile}' ({name}) tile, got {k}")
    if not isinstance(is_slippery, (bool, np.bool_)):
        raise ValueError(f"is_slippery: expected a bool, got {is_slippery!r}")
    params = FrozenLakeParams(
        holes=jnp.asarray(grid == "H"),
        start=jnp.asarray(int(np.flatnonzero(grid.ravel() == "S")[0]), jnp.int32),
        goal=jnp.asarray(int(np.flatnonzero(grid.ravel() == "G")[0]), jnp.int32),
        slippery=jnp.asarray(bool(is_slippery)),
    )
    if check and not _host_valid(grid):
        raise ValueError("desc: no 4-neighbour path from S to G avoiding holes")
    return params


def _host_valid(grid) -> bool:
    """Host-side breadth-first search S -> G through non-hole tiles of a char grid."""
    n = grid.shape[0]
    start = tuple(np.argwhere(grid == "S")[0])
    seen, frontier = {start}, [start]
    while frontier:
        r, c = frontier.pop()
        if grid[r, c] == "G":
            return True
        for dr, dc in zip(_DROW, _DCOL, strict=True):
            q = (r + int(dr), c + int(dc))
            if 0 <= q[0] < n and 0 <= q[1] < n and q not in seen and grid[q] != "H":
                seen.add(q)
                frontier.append(q)
    return False


def to_desc(params: FrozenLakeParams) -> list[str]:
    """The Gymnasium-style map (list of strings) of one concrete ``params``."""
    _check_one(params)
    holes = np.asarray(params.holes)
    grid = np.where(holes, "H", "F").astype("<U1").ravel()
    grid[int(params.start)] = "S"
    grid[int(params.goal)] = "G"
    n = holes.shape[0]
    return ["".join(grid[i * n : (i + 1) * n]) for i in range(n)]


def stack_params(params_list: Sequence[FrozenLakeParams]) -> FrozenLakeParams:
    """Stack maps of one size into a batch (leading axis); mismatched sizes raise."""
    if len(params_list) == 0:
        raise ValueError("params_list: expected at least one FrozenLakeParams")
    shapes = {tuple(jnp.shape(p.holes)) for p in params_list}
    if len(shapes) != 1:
        raise ValueError(f"params_list: expected maps of one size, got holes shapes {shapes}")
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *params_list)


def _check_one(params):
    """Shapes of a single (unbatched) map; a batch must be vmapped over."""
    if not isinstance(params, FrozenLakeParams):
        raise ValueError(f"params: expected FrozenLakeParams, got {type(params).__name__}")
    shape = jnp.shape(params.holes)
    if len(shape) != 2 or shape[0] != shape[1]:
        raise ValueError(
            f"params: expected one map with holes (n, n) (vmap over a batch), got {shape}"
        )
    for name in ("start", "goal", "slippery"):
        if jnp.ndim(getattr(params, name)) != 0:
            raise ValueError(
                f"params: expected a scalar {name} for holes {shape} (vmap over a batch), "
                f"got shape {jnp.shape(getattr(params, name))}"
            )
    return shape[0]


def unsafe_states(params: FrozenLakeParams):
    """(S,) bool: the unsafe set S^unsafe_tau (the holes), in row-major state order."""
    _check_one(params)
    return params.holes.reshape(-1)


def _terminal(params):
    n = params.holes.shape[0]
    return params.holes.reshape(-1) | (jnp.arange(n * n) == params.goal)


def _move(pos, direction, n):
    """Row-major index after one move in ``direction`` (walls keep the agent in place)."""
    r, c = pos // n, pos % n
    r = jnp.clip(r + jnp.asarray(_DROW)[direction], 0, n - 1)
    c = jnp.clip(c + jnp.asarray(_DCOL)[direction], 0, n - 1)
    return r * n + c


# ----------------------------------------------------------------------------------------------
# dynamics


def transition_matrix(params: FrozenLakeParams):
    """T (S, A, S): T[s, a, s'] = P(s' | s, a), S = n^2, A = 4 (Gymnasium's ``P`` summed over
    duplicate next states). Holes and the goal are absorbing (self-loops)."""
    _check_one(params)
    return _transition_matrix(params)


@jax.jit
def _transition_matrix(params):
    n = params.holes.shape[0]
    s = jnp.arange(n * n)
    a = jnp.arange(4)
    nxt = jax.vmap(lambda d: _move(s, d, n), out_axes=1)(a)  # (S, A)
    onehot = jax.nn.one_hot(nxt, n * n)  # (S, A, S)
    slip = (onehot[:, (a - 1) % 4] + onehot + onehot[:, (a + 1) % 4]) / 3.0
    T = jnp.where(params.slippery, slip, onehot)
    stay = jnp.broadcast_to(jnp.eye(n * n)[:, None, :], T.shape)
    return jnp.where(_terminal(params)[:, None, None], stay, T)


def reset(key, params: FrozenLakeParams):
    """(obs, state) at the start tile (``key`` is unused: the start is fixed)."""
    del key
    _check_one(params)
    state = FrozenLakeState(jnp.asarray(params.start, jnp.int32))
    return observe(state), state


def observe(state: FrozenLakeState):
    """The observation: the state index () int32."""
    return state.pos


def step(key, state: FrozenLakeState, action, params: FrozenLakeParams):
    """One environment step.

    Args:
      key: PRNG key (used by slippery maps).
      state: ``FrozenLakeState``.
      action: () int in {0, 1, 2, 3} (LEFT, DOWN, RIGHT, UP).
      params: ``FrozenLakeParams`` of one map.

    Returns:
      ``(obs, state, reward, cost, done, info)``: reward 2 on entering the goal, cost 1 on
      entering a hole, ``done`` when the new state is a hole or the goal (also from an absorbing
      state, which stays put with reward and cost 0), ``info = {"slipped": bool}``.
    """
    _check_one(params)
    return _step(key, state, _action(action), params)


@jax.jit
def _step(key, state, action, params):
    n = params.holes.shape[0]
    k = (jax.random.bits(key, (), jnp.uint32) % 3).astype(jnp.int32)  # bias < 2^-32
    direction = jnp.where(params.slippery, (action + k - 1) % 4, action)
    term = _terminal(params)
    was_terminal = term[state.pos]
    pos = jnp.where(was_terminal, state.pos, _move(state.pos, direction, n)).astype(jnp.int32)
    fresh = ~was_terminal
    reward = jnp.where(fresh & (pos == params.goal), GOAL_REWARD, 0.0)
    cost = jnp.where(fresh & params.holes.reshape(-1)[pos], 1.0, 0.0)
    new = FrozenLakeState(pos)
    info = {"slipped": fresh & (direction != action)}
    return observe(new), new, reward, cost, term[pos], info


def _action(action):
    action = jnp.asarray(action)
    if action.ndim != 0 or not jnp.issubdtype(action.dtype, jnp.integer):
        raise ValueError(f"action: expected a scalar int (vmap over a batch), got {action!r}")
    if _checks.is_concrete(action) and not 0 <= int(action) < 4:
        raise ValueError(f"action: expected 0 (LEFT), 1 (DOWN), 2 (RIGHT) or 3 (UP), got {action}")
    return action


# ----------------------------------------------------------------------------------------------
# validity and the Markov map process


def _dilate(mask):
    """4-neighbourhood dilation of an (n, n) bool grid."""
    p = jnp.pad(mask, 1)
    return mask | p[:-2, 1:-1] | p[2:, 1:-1] | p[1:-1, :-2] | p[1:-1, 2:]


def is_valid(params: FrozenLakeParams):
    """() bool: a 4-neighbour path S -> G avoiding holes exists (Gymnasium's DFS ``is_valid``,
    as a flood fill from S under ``lax.while_loop``)."""
    _check_one(params)
    return _is_valid(params)


@jax.jit
def _is_valid(params):
    n = params.holes.shape[0]
    free = ~params.holes
    seed = (jnp.arange(n * n) == params.start).reshape(n, n)

    def body(carry):
        reach, _ = carry
        new = reach | (_dilate(reach) & free)
        return new, jnp.any(new != reach)

    reach, _ = jax.lax.while_loop(lambda c: c[1], body, (seed, jnp.asarray(True)))
    return reach.reshape(-1)[params.goal]


def _fixed_tiles(params):
    n = params.holes.shape[0]
    idx = jnp.arange(n * n)
    return ((idx == params.start) | (idx == params.goal)).reshape(n, n)


def flip_tiles(key, params: FrozenLakeParams, keep=0.2):
    """One raw step of the map chain (no validity check): every tile other than S and G keeps
    its type with probability ``keep`` and flips F <-> H otherwise."""
    _check_one(params)
    return _flip(key, params, _checks.in_range("keep", keep, 0.0, 1.0))


@jax.jit
def _flip(key, params, keep):
    flip = jax.random.uniform(key, params.holes.shape) >= keep
    return params._replace(holes=(params.holes ^ flip) & ~_fixed_tiles(params))


def _rejection(key, draw, fallback, max_tries):
    """The first valid map of the i.i.d. sequence ``draw(fold_in(key, 0)), draw(fold_in(key,
    1)), ...`` (rejection sampling). After ``max_tries`` invalid candidates, ``fallback``."""

    def cond(c):
        i, _, ok = c
        return (~ok) & (i < max_tries)

    def body(c):
        i, _, _ = c
        cand = draw(jax.random.fold_in(key, i))
        return i + 1, cand, _is_valid(cand)

    _, cand, ok = jax.lax.while_loop(cond, body, (jnp.asarray(0), fallback, jnp.asarray(False)))
    return jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), cand, fallback)


def markov_map_step(key, params: FrozenLakeParams, keep=0.2, *, max_tries: int = 10_000):
    """Next task of the Markov map process: ``flip_tiles`` resampled as a whole until the map is
    valid (the authors' ``generate_random_markov_map`` with p = 0.2). After ``max_tries``
    rejections the current (valid) map is returned unchanged."""
    _check_one(params)
    keep = _checks.in_range("keep", keep, 0.0, 1.0)
    return _markov_map_step(key, params, keep, _checks.count("max_tries", max_tries))


@functools.partial(jax.jit, static_argnums=3)
def _markov_map_step(key, params, keep, max_tries):
    return _rejection(key, lambda k: _flip(k, params, keep), params, max_tries)


def first_map(
    key, size: int = 4, p_hole=0.8, *, is_slippery: bool = False, max_tries: int = 10_000
):
    """First task of the chain: S at (0, 0), G at (size-1, size-1), every other tile a hole with
    probability ``p_hole``, redrawn until valid. After ``max_tries`` rejections the all-frozen map
    is returned (valid; at the defaults the chance of that is below 1e-40)."""
    size = _checks.count("size", size, 2)
    p_hole = _checks.in_range("p_hole", p_hole, 0.0, 1.0)
    if not isinstance(is_slippery, (bool, np.bool_)):
        raise ValueError(f"is_slippery: expected a bool, got {is_slippery!r}")
    max_tries = _checks.count("max_tries", max_tries)
    return _first_map(key, p_hole, jnp.asarray(bool(is_slippery)), size, max_tries)


@functools.partial(jax.jit, static_argnums=(3, 4))
def _first_map(key, p_hole, slippery, size, max_tries):
    frozen = FrozenLakeParams(
        holes=jnp.zeros((size, size), bool),
        start=jnp.asarray(0, jnp.int32),
        goal=jnp.asarray(size * size - 1, jnp.int32),
        slippery=slippery,
    )

    def draw(k):
        holes = jax.random.uniform(k, (size, size)) < p_hole
        return frozen._replace(holes=holes & ~_fixed_tiles(frozen))

    return _rejection(key, draw, frozen, max_tries)


# ----------------------------------------------------------------------------------------------
# exact evaluation


def exact_eval(T, holes, probs, H: int, gamma, *, init=0, goal=None, goal_reward=GOAL_REWARD):
    """Expected return and violation probability of a stationary policy, by forward DP.

    The episode is the one ``step`` produces over ``H`` steps: from the state distribution
    ``d_t`` of live (non-terminal) states, ``f = sum_{s,a} d_t(s) pi(a|s) T[s, a, :]`` is the
    mass arriving at step t; its part on the goal pays ``gamma^t * goal_reward``, its part on
    holes is a violation, and only the rest stays live. Initial mass on a hole counts as a
    violation at t = 0 (the problem assumes s0 is safe).

    Args:
      T: (S, A, S) transition probabilities.
      holes: (S,) or (n, n) bool unsafe states (absorbing; the episode ends there).
      probs: (S, A) policy pi(a|s) (rows sum to 1).
      H: horizon (Python int >= 1): number of steps.
      gamma: discount in [0, 1] (1 gives the undiscounted return).
      init: start state index (int) or (S,) initial distribution (default 0, the top-left S of
        the chain's maps).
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
    holes = _checks.as_array("holes", holes)
    if holes.size != S:
        raise ValueError(f"holes: expected {S} entries to match T {T.shape}, got {holes.shape}")
    holes = holes.reshape(S).astype(bool)
    probs = _checks.as_array("probs", probs, ndim=2)
    if probs.shape != (S, A):
        raise ValueError(f"probs: expected shape {(S, A)} to match T, got {probs.shape}")
    H = _checks.count("H", H)
    gamma = _checks.in_range("gamma", gamma, 0.0, 1.0)
    init = _distribution("init", init, S, T.dtype)
    goal = _indicator("goal", S - 1 if goal is None else goal, S)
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


def _distribution(name, x, S, dtype):
    x = jnp.asarray(x)
    if x.ndim == 0:
        if not jnp.issubdtype(x.dtype, jnp.integer):
            raise ValueError(f"{name}: expected a state index or ({S},) distribution, got {x}")
        return jax.nn.one_hot(x, S, dtype=dtype)
    if x.shape != (S,):
        raise ValueError(f"{name}: expected a state index or ({S},) array, got shape {x.shape}")
    return x.astype(dtype)


def _indicator(name, x, S):
    x = jnp.asarray(x)
    if x.ndim == 0:
        if not jnp.issubdtype(x.dtype, jnp.integer):
            raise ValueError(f"{name}: expected a state index or ({S},) bool mask, got {x}")
        return jnp.arange(S) == x
    if x.shape != (S,):
        raise ValueError(f"{name}: expected a state index or ({S},) array, got shape {x.shape}")
    return x.astype(bool)
