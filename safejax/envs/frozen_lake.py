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
check (a 4-neighbour path S -> G avoiding holes) passes, with a ``lax.while_loop`` rejection of
at most ``max_tries`` draws (``with_flag=True`` also returns whether a valid draw was found).
The validity check is a flood fill whose ``while_loop`` is bounded by ``n^2`` passes, a bound it
never reaches (see ``is_valid``).
``exact_eval`` (from :mod:`safejax.envs.frozen_lake_eval`) gives a policy's expected return and
violation probability by forward dynamic programming, the noise-free oracle of the masking tests
(spec §5 M-3, M-4).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from safejax import _checks
from safejax.envs.frozen_lake_eval import GOAL_REWARD, ExactEval, exact_eval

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
    "flood_fill",
    "flip_tiles",
    "first_map",
    "markov_map_step",
    "exact_eval",
]

LEFT, DOWN, RIGHT, UP = 0, 1, 2, 3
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
    ok = (action >= 0) & (action < 4)
    _checks.check("action", ok, "expected 0 (LEFT), 1 (DOWN), 2 (RIGHT) or 3 (UP), got {}", action)
    return action


# ----------------------------------------------------------------------------------------------
# validity and the Markov map process


def _dilate(mask):
    """4-neighbourhood dilation of an (n, n) bool grid."""
    p = jnp.pad(mask, 1)
    return mask | p[:-2, 1:-1] | p[2:, 1:-1] | p[1:-1, :-2] | p[1:-1, 2:]


def is_valid(params: FrozenLakeParams):
    """() bool: a 4-neighbour path S -> G avoiding holes exists (Gymnasium's DFS ``is_valid``,
    as a flood fill from S under ``lax.while_loop``).

    The fill runs until a pass adds no tile, and at most ``n^2`` passes: every pass but the last
    adds a tile to a set that starts with one of the ``n^2`` tiles, so the fill has converged
    within ``n^2`` passes and the bound is never what stops it."""
    _check_one(params)
    return _is_valid(params)


@jax.jit
def _is_valid(params):
    n = params.holes.shape[0]
    reach, _, _ = flood_fill(params, n * n)
    return reach.reshape(-1)[params.goal]


def flood_fill(params: FrozenLakeParams, max_passes: int):
    """The tiles reachable from S through non-hole tiles by 4-neighbour moves.

    Args:
      params: one map (``n x n``).
      max_passes: bound on the number of dilation passes (static; ``n^2`` always suffices).

    Returns:
      ``(reach (n, n) bool, passes () int32, converged () bool)``; ``converged`` is False when
      the bound stopped the fill before a pass added no tile (then ``reach`` is a subset).
    """
    max_passes = _checks.count("max_passes", max_passes)
    n = params.holes.shape[0]
    free = ~params.holes
    seed = (jnp.arange(n * n) == params.start).reshape(n, n)

    def body(carry):
        reach, i, _ = carry
        new = reach | (_dilate(reach) & free)
        return new, i + 1, jnp.any(new != reach)

    def cond(carry):
        return carry[2] & (carry[1] < max_passes)

    init = (seed, jnp.asarray(0, jnp.int32), jnp.asarray(True))
    reach, passes, grew = _checks.while_loop(cond, body, init, max_iter=max_passes)
    return reach, passes, ~grew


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
    1)), ...`` (rejection sampling) and True; after ``max_tries`` invalid candidates,
    ``(fallback, False)``."""

    def cond(c):
        i, _, ok = c
        return (~ok) & (i < max_tries)

    def body(c):
        i, _, _ = c
        cand = draw(jax.random.fold_in(key, i))
        return i + 1, cand, _is_valid(cand)

    init = (jnp.asarray(0), fallback, jnp.asarray(False))
    _, cand, ok = _checks.while_loop(cond, body, init, max_iter=max_tries)
    return jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), cand, fallback), ok


def _flagged(out, with_flag):
    return out if with_flag else out[0]


def markov_map_step(
    key, params: FrozenLakeParams, keep=0.2, *, max_tries: int = 10_000, with_flag: bool = False
):
    """Next task of the Markov map process: ``flip_tiles`` resampled as a whole until the map is
    valid (the authors' ``generate_random_markov_map`` with p = 0.2). After ``max_tries``
    rejections the current (valid) map is returned unchanged. ``with_flag=True`` returns
    ``(params, found)`` with ``found`` () bool False exactly then."""
    _check_one(params)
    keep = _checks.in_range("keep", keep, 0.0, 1.0)
    out = _markov_map_step(key, params, keep, _checks.count("max_tries", max_tries))
    return _flagged(out, with_flag)


@functools.partial(jax.jit, static_argnums=3)
def _markov_map_step(key, params, keep, max_tries):
    return _rejection(key, lambda k: _flip(k, params, keep), params, max_tries)


def first_map(
    key,
    size: int = 4,
    p_hole=0.8,
    *,
    is_slippery: bool = False,
    max_tries: int = 10_000,
    with_flag: bool = False,
):
    """First task of the chain: S at (0, 0), G at (size-1, size-1), every other tile a hole with
    probability ``p_hole``, redrawn until valid. After ``max_tries`` rejections the all-frozen map
    is returned (valid; at the defaults the chance of that is below 1e-40). ``with_flag=True``
    returns ``(params, found)`` with ``found`` () bool False exactly then."""
    size = _checks.count("size", size, 2)
    p_hole = _checks.in_range("p_hole", p_hole, 0.0, 1.0)
    if not isinstance(is_slippery, (bool, np.bool_)):
        raise ValueError(f"is_slippery: expected a bool, got {is_slippery!r}")
    max_tries = _checks.count("max_tries", max_tries)
    out = _first_map(key, p_hole, jnp.asarray(bool(is_slippery)), size, max_tries)
    return _flagged(out, with_flag)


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
