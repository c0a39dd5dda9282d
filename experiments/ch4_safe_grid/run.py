"""simulate of ``ch4_safe_grid`` (Fig. 4.3): the frozen plan X_safe,1, its nearest-safe-cell
table and the Execute rollouts from the grid states and the region lattice of one heading.
"""

from __future__ import annotations

import functools
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from experiments.ch4_safe_grid.problem import (
    GOAL,
    SEGMENTS_PER_CALL,
    START,
    Config,
    field_of,
    in_obstacle,
    initial_states,
)
from safejax import dslap
from safejax.dslap import grid as _grid
from safejax.envs import zermelo

_plan_team = jax.jit(dslap.loop.plan_team, static_argnums=(0, 1, 2))


def nearest_table(g: _grid.Grid, safe, chunk: int | None = None):
    """``Nearest`` of Execute for every cell's own state: flat index of the safe cell of least
    infinity-norm distance (heading wrapped, lowest flat index on ties), by brute force.

    All axes have the spacing h in scaled units, so the distances are integer Chebyshev
    distances of the indices (exactly the multiples of h that ``al.nearest_safe`` computes).
    A safe cell is its own nearest safe cell; only the unsafe cells are searched, ``chunk`` at
    a time.

    Args:
      g: grid level; safe: (N1, N2, N3) bool X_safe.
      chunk: query cells per pass (default: about 2^23 distances per pass).

    Returns:
      (N1 N2 N3,) int32 flat indices; -1 everywhere when no cell is safe.
    """
    safe = np.asarray(safe, bool).reshape(-1)
    if safe.shape[0] != math.prod(g.shape):
        raise ValueError(f"safe: expected {g.shape} cells, got {safe.shape[0]}")
    M = safe.shape[0]
    chunk = max(8, 2**23 // M) if chunk is None else chunk
    table = np.arange(M, dtype=np.int32)
    if not safe.any():
        return np.full(M, -1, np.int32)
    queries = np.flatnonzero(~safe).astype(np.int32)
    if queries.size:
        n_pad = -queries.size % chunk
        padded = np.concatenate([queries, np.zeros(n_pad, np.int32)]).reshape(-1, chunk)
        found = np.asarray(_nearest_chunks(g, jnp.asarray(safe), jnp.asarray(padded)))
        table[queries] = found.reshape(-1)[: queries.size]
    return table


@functools.partial(jax.jit, static_argnums=0)
def _nearest_chunks(g: _grid.Grid, safe, queries):
    N1, N2, N3 = g.shape
    cells = jnp.arange(N1 * N2 * N3, dtype=jnp.int32)
    ci, cj, ck = jnp.unravel_index(cells, g.shape)
    big = jnp.int32(N1 + N2 + N3)

    def one(q):  # (chunk,) flat query indices
        qi, qj, qk = jnp.unravel_index(q, g.shape)
        di = jnp.abs(ci[None] - qi[:, None])
        dj = jnp.abs(cj[None] - qj[:, None])
        dk = jnp.abs(ck[None] - qk[:, None])
        d = jnp.maximum(jnp.maximum(di, dj), jnp.minimum(dk, N3 - dk))
        return jnp.argmin(jnp.where(safe[None], d, big), axis=1).astype(jnp.int32)

    return jax.lax.map(one, queries)


@functools.lru_cache(maxsize=4)
def frozen_plan(config: Config) -> dict:
    """Step 1: the plan X_safe,1 at level ``config.p`` and its Execute tables (NumPy).

    Returns:
      dict with ``safe`` (N1, N2, N3) bool, ``policy`` (N1, N2, N3) int32 control indices (-1 off
      X_safe), ``nearest`` (N,) flat nearest-safe-cell table, ``hold`` (N1, N2, N3) the control held
      from each cell's state (rad), ``sigma_bar`` (m/s) of the plan, ``x1`` the robot's state after
      iteration 0, ``data`` the number of samples of the SL batch, ``layers`` of OCA / ICA and
      ``plan_s`` (s).
    """
    t0 = time.perf_counter()
    with jax.enable_x64(config.x64):
        params, cfg = zermelo.Params(), config.planner
        dslap.config.check_config(cfg, params)
        truth = dslap.knowledge.Truth(field_of(config))
        belief = dslap.knowledge.belief(cfg, params, truth)
        dtype = jnp.result_type(float)
        state = zermelo.reset(params, jnp.asarray([START], dtype), jnp.asarray([GOAL], dtype))
        gp0 = dslap.plan.sl_init(cfg, belief, dtype)
        gp = jax.tree_util.tree_map(lambda a: jnp.asarray(a)[None], gp0)
        lev0 = dslap.config.level(cfg, params, cfg.p_init, belief.kernel)
        plan0 = _plan_team(cfg, params, lev0, gp, truth, belief, state, 0)
        key = jax.random.fold_in(jax.random.PRNGKey(config.wind_seed), 1)
        state1, (Z, y, mask), _ = dslap.loop.execute(cfg, params, lev0, plan0, state, truth, key)
        gp = jax.vmap(lambda g, z, t, m: dslap.plan.sl_update(cfg, g, z, t, m))(gp, Z, y, mask)
        lev = dslap.config.level(cfg, params, config.p, belief.kernel)
        plan = _plan_team(cfg, params, lev, gp, truth, belief, state1, 1)
        safe = np.asarray(plan.safe[0])
        policy = np.asarray(plan.policy[0])
        nearest = nearest_table(lev.grid, safe)
        u = np.asarray(cfg.controls, np.asarray(state.x).dtype)
        pol = np.where(nearest >= 0, policy.reshape(-1)[np.maximum(nearest, 0)], -1)
        hold = np.where(pol >= 0, u[np.clip(pol, 0, len(u) - 1)], 0.0).reshape(safe.shape)
        return {
            "safe": safe,
            "policy": policy,
            "nearest": nearest,
            "hold": hold,
            "sigma_bar": float(plan.sigma_bar[0]),
            "x1": np.asarray(state1.x[0]),
            "data": int(np.sum(np.asarray(mask))),
            "layers": np.asarray(plan.layers[0]),
            "plan_s": time.perf_counter() - t0,
        }


@functools.partial(jax.jit, static_argnums=(0, 1, 2, 4))
def advance(
    params: zermelo.Params,
    g: _grid.Grid,
    sub: int,
    n_seg: int,
    k_seg: int,
    hold,
    safe,
    field,
    slots,
):
    """Up to ``k_seg`` Execute steps of a batch of rollouts with the frozen plan (one robot each).

    A slot is live while its status is ``zermelo.ACTIVE`` and it has run fewer than ``n_seg``
    Execute steps; the loop stops early when no slot is live.

    Args:
      params: boat constants; g: the plan's grid level (static).
      sub: RK4 steps per Execute step eps (static); n_seg: Execute steps of the horizon;
        k_seg: Execute steps of this call (static).
      hold: (N1, N2, N3) control held from each cell's state; safe: (N1, N2, N3) bool X_safe.
      field: the true wind.
      slots: ``(state, seg, approx, decided)``: a ``zermelo.State`` with a leading batch axis
        (B, 1, ...) and (B,) int32 counters of Execute steps run, of decisions whose rounded cell
        was unsafe (the nearest-cell table's approximate branch) and of all decisions.

    Returns:
      ``(slots, steps)``: the advanced slots and the number of Execute steps the batch ran.
    """
    N = g.shape
    st0, seg0, approx0, decided0 = slots
    origin = jnp.asarray(g.origin, st0.x.dtype)

    def live(st, seg):
        return (st.status[:, 0] == zermelo.ACTIVE) & (seg < n_seg)

    def segment(st):
        i = jnp.round((dslap.loop.scaled(params, st.x[0]) - origin) / g.h).astype(jnp.int32)
        c = (jnp.clip(i[0], 0, N[0] - 1), jnp.clip(i[1], 0, N[1] - 1), jnp.mod(i[2], N[2]))
        return zermelo.hold(params, st, hold[c][None], field, sub), ~safe[c]

    def body(carry):
        st, seg, approx, decided, n = carry
        a = live(st, seg)
        st2, off = jax.vmap(segment)(st)
        st2 = jax.tree_util.tree_map(
            lambda new, old: jnp.where(a.reshape((-1,) + (1,) * (new.ndim - 1)), new, old), st2, st
        )
        return st2, seg + a, approx + (off & a), decided + a, n + 1

    def cond(carry):
        return (carry[4] < k_seg) & jnp.any(live(carry[0], carry[1]))

    st, seg, approx, decided, n = jax.lax.while_loop(
        cond, body, (st0, seg0, approx0, decided0, jnp.int32(0))
    )
    return (st, seg, approx, decided), n


def run_rollouts(config: Config, plan: dict, x0) -> dict:
    """Roll out Execute from initial states x0 (M, 3) (m, rad) on ``config.batch`` slots.

    The rollouts are queued longest first (by distance to the goal) and a slot whose rollout has
    ended is refilled from the queue after every ``SEGMENTS_PER_CALL`` Execute steps, so the
    batch stays busy (longest-first keeps the final, partly empty calls short). Starts inside
    the obstacle are decided without a rollout.

    Returns:
      dict of (M,) ``status``, ``time``, ``approx``, ``decisions`` (see ``advance``) and the
      scalar ``steps`` (RK4 steps of the batch, idle slots included).
    """
    params, cfg = zermelo.Params(), config.planner
    g = _grid.make_grid(config.p)
    sub = int(round(cfg.eps / params.dt))
    n_seg = int(round(config.t_roll / cfg.eps))
    dtype = np.dtype(jnp.result_type(float))
    x0 = np.asarray(x0, dtype)
    M = x0.shape[0]
    inside = in_obstacle(params, x0[:, :2])
    res = {
        "status": np.where(inside, zermelo.OBSTACLE, zermelo.ACTIVE).astype(np.int32),
        "time": np.zeros(M, dtype),
        "approx": np.zeros(M, np.int32),
        "decisions": np.zeros(M, np.int32),
    }
    dist = np.linalg.norm(x0[:, :2] - np.asarray(GOAL), axis=1)
    queue = [int(i) for i in np.argsort(-dist, kind="stable") if not inside[i]]
    B = max(1, min(config.batch, len(queue)))
    x = np.zeros((B, 1, 3), dtype)
    goals = np.broadcast_to(np.asarray(GOAL, dtype), (B, 1, 2))
    status = np.full((B, 1), zermelo.OBSTACLE, np.int32)
    time_, clock = np.zeros((B, 1), dtype), np.zeros(B, dtype)
    seg, approx, decided = (np.zeros(B, np.int32) for _ in range(3))
    owner = np.full(B, -1)
    field = field_of(config)
    hold, safe = jnp.asarray(plan["hold"], dtype), jnp.asarray(plan["safe"])
    pos, steps = 0, 0
    while True:
        free = np.flatnonzero(owner < 0)[: len(queue) - pos]
        if free.size:
            ids = queue[pos : pos + free.size]
            pos += free.size
            x[free, 0], status[free], owner[free] = x0[ids], zermelo.ACTIVE, ids
            time_[free], clock[free], seg[free], approx[free], decided[free] = 0, 0, 0, 0, 0
        if not np.any(owner >= 0):
            break
        state = zermelo.State(x, goals, status, time_, clock)
        slots, n = advance(
            params,
            g,
            sub,
            n_seg,
            SEGMENTS_PER_CALL,
            hold,
            safe,
            field,
            (state, seg, approx, decided),
        )
        (st, seg, approx, decided), n = jax.tree_util.tree_map(np.array, (slots, n))
        x, status, time_, clock = st.x, st.status, st.time, st.t
        steps += int(n) * sub * B
        done = np.flatnonzero((owner >= 0) & ((status[:, 0] != zermelo.ACTIVE) | (seg >= n_seg)))
        ids = owner[done]
        res["status"][ids], res["time"][ids] = status[done, 0], time_[done, 0]
        res["approx"][ids], res["decisions"][ids] = approx[done], decided[done]
        owner[done] = -1
    res["steps"] = steps
    return res


def simulate(config: Config, key, chunk, traced):
    """One heading (chunk), host-side: the plan is cached, the rollouts jit themselves."""
    plan = frozen_plan(config)
    grid_x, region_x, k = initial_states(config, chunk.at["heading"])
    shape, n = plan["safe"].shape[:2], config.n_region
    t0 = time.perf_counter()
    res = run_rollouts(config, plan, np.concatenate([grid_x, region_x]))
    seconds = time.perf_counter() - t0
    G = grid_x.shape[0]
    out = {"grid_safe": plan["safe"][:, :, k], "heading_index": np.int32(k)}
    for name in ("status", "time", "approx", "decisions"):
        out[f"grid_{name}"] = res[name][:G].reshape(shape)
        out[f"region_{name}"] = res[name][G:].reshape(n, n)
    out.update(
        safe_cells_all=np.int64(plan["safe"].sum()),
        sigma_bar=np.float64(plan["sigma_bar"]),
        x1=plan["x1"],
        sl_samples=np.int64(plan["data"]),
        layers=plan["layers"],
        plan_s=np.float64(plan["plan_s"]),
        rollout_s=np.float64(seconds),
        rollout_steps=np.int64(res["steps"]),
    )
    return out
