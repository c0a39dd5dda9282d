"""Algorithm 5's closed loop for a team of boats: computation and control modules.

Iteration k covers ``[k xi, (k + 1) xi)``. The computation module updates every robot's GP with
the data of the previous iteration (SL), broadcasts ``x_q^i(k xi)`` and ``beta_1``, and plans
``pi_k`` at level ``p_k`` (``plan.plan``, mapped over robots). The control module executes
``pi_{k-1}`` (``policy_delay = 1``, the thesis; ``pi_0`` covers ``[0, 2 xi)``, spec §2.1) or
``pi_k`` (``policy_delay = 0``): every ``eps`` it takes the nearest safe cell of the robot's
state and holds that cell's control (Execute), integrating the boats with RK4
(``envs.zermelo``). The first ``tau_bar`` states at spacing ``delta`` become the next batch of
data, labelled with the residual ``dx_q1/dt - v cos x_r = nu(x_q)`` plus N(0, noise_std^2) noise.

The loop takes the world and the methods' knowledge apart (``knowledge``): the ``Truth`` (the
true wind) is read by Execute (motion, measurements) and by the event log only; the planners
read the ``Belief`` (the GP prior, the rate bound m, Known's wind) and their own data.

Theorem 4.3.2's deterministic core (spec §5 C14) is checked in every iteration: when every
active robot starts within ``offset * h`` of its executed safe grid (the ball condition) and
the confidence event (4.8) held for every executed plan, no robot may collide, leave X, or
enter the obstacle during the iteration. ``Result.violations`` counts the iterations where
that fails (it must be 0); ``premise`` counts the iterations where the premise held.

Everything runs over a batch of scenarios (teams padded to one size), optionally split over
the devices of a mesh; the host loop over iterations stops once no robot is active.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from safejax import _progress, distributed
from safejax.dslap import al as _al
from safejax.dslap import config, knowledge
from safejax.dslap import plan as _plan
from safejax.dslap.knowledge import Belief, Truth
from safejax.envs import wind as _wind
from safejax.envs import zermelo

__all__ = ["Result", "scaled", "TeamCache", "team_cache", "plan_team", "execute", "run"]


class Result(NamedTuple):
    """Outcome of a batch of closed-loop runs (NumPy arrays, leading axis = scenario).

    Attributes:
      status: (S, n) final ``zermelo`` status (1 arrived, 2 obstacle, 3 robot, 4 exit, 0 timeout).
      time: (S, n) time of the status change (s).
      violations: (S,) iterations violating Theorem 4.3.2's deterministic core.
      premise: (S,) iterations where the ball condition and the event held for all robots.
      ball: (S, K, n) ball condition of each robot at the start of each iteration.
      event: (S, K, n) confidence event of the executed plan.
      empty: (S, K, n) the executed plan's safe grid was empty (the robot holds u = 0).
      iterations: number of iterations run (K).
      path: (S, K, n_seg, n, 2) positions at the start of every Execute segment (m).
    """

    status: np.ndarray
    time: np.ndarray
    violations: np.ndarray
    premise: np.ndarray
    ball: np.ndarray
    event: np.ndarray
    empty: np.ndarray
    iterations: int
    path: np.ndarray


def scaled(params: zermelo.Params, x):
    """Scaled state ``(x_q1 / D, x_q2 / D, x_r / pi)`` of raw states (..., 3)."""
    return jnp.concatenate([x[..., :2] / params.domain, x[..., 2:] / math.pi], axis=-1)


def _active(state: zermelo.State):
    return state.status == zermelo.ACTIVE


class TeamCache(NamedTuple):
    """What does not change between the iterations of one scenario at one grid level.

    Attributes:
      wind: ``plan.GridWind``, the true wind on the grid positions (the event (4.8)).
      dist: the provider's ``(mu, sigma, sigma_bar)`` when it is the same for every robot and
        every iteration (Robust, Known, Vanilla; None for dSLAP).
      fr: ``plan.Discrete``, its Discrete + OCA (None for dSLAP).
    """

    wind: _plan.GridWind
    dist: tuple | None
    fr: _plan.Discrete | None


def _slim(cfg, boxes):
    """The parts of a ``plan.Discrete`` that ICA and AL read (the index and corners, the box
    bounds only for the optimistic successor)."""
    if cfg.successor == "optimistic":
        return boxes._replace(centres=None)
    return boxes._replace(lo=None, hi=None, centres=None)


def team_cache(cfg, params, lev: config.Level, truth: Truth, belief: Belief) -> TeamCache:
    """The ``TeamCache`` of one scenario (``truth``, ``belief``: its ``Truth`` and the method's
    ``Belief``, ``m_q`` a scalar)."""
    wind = _plan.GridWind(_plan.grid_wind(params, lev.grid, truth.field))
    if cfg.method == "dslap":
        return TeamCache(wind, None, None)
    # the shared providers do not learn (no SL state is read); Known reads the wind it is given
    dist = _plan.disturbance(cfg, params, lev.grid, None, belief.wind)
    fr = _plan.discrete_oca(cfg, params, lev, dist[0], dist[2], belief.m_q)
    return TeamCache(wind, dist, _slim(cfg, fr))


def plan_team(
    cfg,
    params,
    lev: config.Level,
    gp,
    truth: Truth,
    belief: Belief,
    state: zermelo.State,
    k,
    cache=None,
):
    """Ch. 4, Alg. 5: broadcast and plan ``pi_k`` for each robot of a scenario (leading robot axis).

    ``gp``: per-robot SL states (already updated with SL). ``truth``: the scenario's ``Truth``
    (one field; the event log). ``belief``: the method's ``Belief`` (``m_q`` a scalar).
    ``cache``: the scenario's ``TeamCache`` at this level (computed here when not given). With
    a provider that is the same for every robot (Robust, Known, Vanilla) Discrete + OCA come
    from the cache. Robots are planned one after another (``lax.map``): the fixed points'
    gathers run faster unbatched on CPU than under ``vmap``.
    """
    if cache is None:
        cache = team_cache(cfg, params, lev, truth, belief)
    n = state.x.shape[0]
    active = _active(state)
    centres = state.x[:, :2] / params.domain
    m_q = belief.m_q
    b1 = jnp.full((n,), config.beta_1(cfg, params, lev.grid.h, m_q))
    higher = jnp.tril(jnp.ones((n, n), bool), k=-1) & active[None, :]
    goals = state.goals
    wind = cache.wind

    def rest(dist, oca, goal, mask):
        return _plan.plan_after_oca(cfg, params, lev, dist, oca, wind, goal, k, centres, b1, mask)

    if cfg.method == "dslap":

        def first(g):
            dist = _plan.disturbance(cfg, params, lev.grid, g, None)
            return dist, _slim(cfg, _plan.discrete(cfg, params, lev, dist[0], dist[2], m_q))

        def second(dist, boxes, goal, mask):
            return rest(dist, _plan.oca(cfg, lev, boxes), goal, mask)

        def one(g, goal, mask, act):
            # two branches: the boxes' index and corners cross a branch boundary, so XLA keeps
            # them in memory instead of recomputing them inside every fixed-point pass and
            # every reduction over the grid
            dist, boxes = _when(act, first, g)
            return _when(act, second, dist, boxes, goal, mask)

        return jax.lax.map(lambda a: one(*a), (gp, goals, higher, active))

    def each(a):
        return _when(a[2], rest, cache.dist, cache.fr, *a[:2])

    return jax.lax.map(each, (goals, higher, active))


def _when(pred, fn, *args):
    """``fn(*args)`` if ``pred`` else zeros of the same structure (a real branch: the callers
    run under ``lax.map``, not ``vmap``, so retired robots and finished runs cost nothing)."""
    shapes = jax.eval_shape(fn, *args)

    def zeros(*_):
        return jax.tree_util.tree_map(lambda t: jnp.zeros(t.shape, t.dtype), shapes)

    return jax.lax.cond(pred, fn, zeros, *args)


def _control(cfg, lev: config.Level, plans: _plan.Plan, s):
    """Execute's control for each robot: the policy at the nearest safe cell (straight ahead
    when no cell is safe); also the distance to that cell."""
    idx, dist = jax.vmap(lambda safe, si: _al.nearest_safe(lev.grid, safe, si))(plans.safe, s)
    table = jax.vmap(lambda pol, i: pol[i[0], i[1], i[2]])(plans.policy, idx)
    u = jnp.asarray(cfg.controls, s.dtype)[jnp.clip(table, 0, len(cfg.controls) - 1)]
    return jnp.where((table >= 0) & jnp.isfinite(dist), u, 0.0), dist


@functools.partial(jax.jit, static_argnums=(0, 1, 2))
def execute(
    cfg, params, lev: config.Level, plans: _plan.Plan, state: zermelo.State, truth: Truth, key
):
    """Ch. 4, Alg. 5: control module of one iteration for one scenario.

    The boats move in ``truth.field`` (RK4, ``envs.zermelo``) and measure it with noise of std
    ``cfg.noise_std``; no belief is read (the plans carry what the planners knew).

    Returns:
      ``(state, (Z (n, tau_bar, 2), y (n, tau_bar), mask (n, tau_bar)), log)`` with ``log`` a
      dict of the per-robot ball condition and event, the premise, the violation flag and the
      segment start positions.
    """
    n_seg = int(round(cfg.xi / cfg.eps))
    sub = int(round(cfg.eps / params.dt))
    every = int(round(cfg.delta / params.dt))
    active0 = _active(state)
    _, dist0 = _control(cfg, lev, plans, scaled(params, state.x))
    ball = dist0 <= cfg.offset * lev.grid.h * (1 + 1e-9)
    event = plans.event
    premise = jnp.any(active0) & jnp.all((ball & event) | ~active0)

    def segment(st, _):
        u, _ = _control(cfg, lev, plans, scaled(params, st.x))

        def substep(s, _):
            s2, ev = zermelo.step(params, s, u, truth.field)
            return s2, (s2.x, s2.status, ev.obstacle | ev.robot | ev.exit)

        st2, (xs, status, bad) = jax.lax.scan(substep, st, None, length=sub)
        return st2, (st.x[:, :2], xs, status, jnp.any(bad))

    state2, (starts, xs, status, bad) = jax.lax.scan(segment, state, None, length=n_seg)
    n = state.x.shape[0]
    traj = jnp.concatenate([state.x[None], xs.reshape(-1, n, 3)])
    stat = jnp.concatenate([state.status[None], status.reshape(-1, n)])
    take = jnp.arange(cfg.tau_bar) * every
    q = traj[take, :, :2]  # (tau_bar, n, 2)
    nu = _wind.speed(truth.field, q, params.wind_spec)
    y = nu + cfg.noise_std * jax.random.normal(key, nu.shape, nu.dtype)
    mask = stat[take] == zermelo.ACTIVE
    data = (jnp.swapaxes(q / params.domain, 0, 1), y.T, mask.T)
    empty = ~jnp.any(plans.safe.reshape(n, -1), axis=1)
    log = dict(ball=ball, event=event, premise=premise, violation=premise & jnp.any(bad))
    log["empty"] = empty
    log["path"] = starts
    return state2, data, log


def _cache_batch(cfg, params, lev, truths, beliefs):
    return jax.lax.map(lambda a: team_cache(cfg, params, lev, *a), (truths, beliefs))


def _plan_batch(cfg, params, lev, gp, data, truths, beliefs, states, k, caches):
    gp = jax.vmap(jax.vmap(lambda g, Z, y, m: _plan.sl_update(cfg, g, Z, y, m)))(gp, *data)
    plans = jax.lax.map(
        lambda a: plan_team(cfg, params, lev, a[0], a[1], a[2], a[3], k, a[4]),
        (gp, truths, beliefs, states, caches),
    )
    return gp, plans


def _execute_batch(cfg, params, lev, plans, states, truths, keys):
    return jax.vmap(lambda p, s, t, kk: execute(cfg, params, lev, p, s, t, kk))(
        plans, states, truths, keys
    )


def _execute_key(cfg: config.Config, lev: config.Level):
    """``(cfg, lev)`` with what Execute does not read reset (the method, its rate bound, the
    box padding and widths), so that every method shares one compiled control module."""
    d = config.Config()
    cfg = cfg._replace(method=d.method, baseline_m=d.baseline_m, r_w_hat=d.r_w_hat)
    return cfg, lev._replace(pad=(), widths=())


def _sharded(fn, mesh, in_axes):
    if mesh is None:
        return jax.jit(fn)
    shard = distributed.shard_agents(
        fn,
        mesh=mesh,
        axis_name=mesh.axis_names[0],
        in_axes=in_axes,
        pass_axis_name=False,
        check_vma=False,
    )
    return jax.jit(shard)


@functools.cache
def _plan_programs(cfg, params, lev, mesh):
    """The jitted plan and cache steps; with a mesh the scenario axis is split over its
    first axis."""
    plan = functools.partial(_plan_batch, cfg, params, lev)
    cache = functools.partial(_cache_batch, cfg, params, lev)
    return _sharded(plan, mesh, (0, 0, 0, 0, 0, None, 0)), _sharded(cache, mesh, 0)


@functools.cache
def _execute_program(cfg, params, lev, mesh):
    """The jitted control module of a batch (``_execute_key`` normalizes its key)."""
    return _sharded(functools.partial(_execute_batch, cfg, params, lev), mesh, 0)


def run(
    cfg: config.Config,
    params: zermelo.Params,
    starts,
    goals,
    truth: Truth,
    belief: Belief,
    key,
    team=None,
    mesh=None,
    progress=None,
) -> Result:
    """Ch. 4, Alg. 5: the closed loop for a batch of scenarios.

    Args:
      cfg: ``config.Config``; params: ``zermelo.Params``.
      starts: (S, n, 3) initial states (m, rad), priority = robot order.
      goals: (S, n, 2) goal centres (m).
      truth: ``knowledge.Truth`` of the S scenarios (``field``: a batch of S ``WindField`` s).
      belief: the method's ``knowledge.Belief`` (``m_q`` (S,), Known's ``wind`` a batch of S;
        one ``kernel`` and ``noise_var`` for all), e.g. ``knowledge.belief(cfg, params, truth)``.
      key: PRNG key of the measurement noise.
      team: optional (S, n) bool, the robots taking part (the others are ``zermelo.ABSENT``
        from the start: no motion, no broadcast, no collisions), so teams of several sizes
        share one compiled program.
      mesh: optional ``jax.sharding.Mesh`` (``safejax.distributed.mesh``): the scenarios are
        split over its first axis (S must be divisible by its size), each device running its
        block; the results equal the one-device run.
      progress: optional ``(k + 1, k_max + 1) -> None`` called after iteration k (the run may
        stop earlier, when no robot is active).

    Returns:
      ``Result``.
    """
    config.check_config(cfg, params)
    progress = _progress.check(progress)
    starts = jnp.asarray(starts)
    goals = jnp.asarray(goals)
    if starts.ndim != 3 or starts.shape[-1] != 3 or goals.shape != starts.shape[:2] + (2,):
        raise ValueError(
            f"starts/goals: expected (S, n, 3) and (S, n, 2), got {starts.shape}, {goals.shape}"
        )
    S, n = starts.shape[:2]
    knowledge.check(cfg, truth, belief, S)
    team = np.ones((S, n), bool) if team is None else np.asarray(team, bool)
    if team.shape != (S, n):
        raise ValueError(f"team: expected shape {(S, n)}, got {team.shape}")
    for s, g, t in zip(np.asarray(starts), np.asarray(goals), team):
        zermelo.reset(params, s[t], g[t])  # the ValueErrors on concrete input
    states = jax.vmap(lambda s, g: zermelo.reset(params, s, g))(starts, goals)
    absent = jnp.where(jnp.asarray(team), zermelo.ACTIVE, zermelo.ABSENT).astype(jnp.int32)
    states = states._replace(status=absent)
    gp1 = _plan.sl_init(cfg, belief, starts.dtype)
    gp = jax.tree_util.tree_map(
        lambda a: jnp.broadcast_to(jnp.asarray(a), (S, n) + jnp.shape(a)), gp1
    )
    # one belief per scenario (the programs map over the scenario axis; they read m_q and wind)
    shared = (belief.kernel, belief.noise_var)
    shared = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(jnp.asarray(a), (S,)), shared)
    beliefs = belief._replace(kernel=shared[0], noise_var=shared[1])
    tau = cfg.tau_bar
    data = (
        jnp.zeros((S, n, tau, 2), starts.dtype),
        jnp.zeros((S, n, tau), starts.dtype),
        jnp.zeros((S, n, tau), bool),
    )
    logs, prev, caches = [], None, {}
    for k in range(cfg.k_max + 1):
        lev = config.level(cfg, params, config.p_schedule(cfg, k), belief.kernel)
        plan_fn, cache_fn = _plan_programs(cfg, params, lev, mesh)
        if lev not in caches:  # once per level: the wind on the grid, the shared providers
            caches = {lev: cache_fn(truth, beliefs)}
        gp, plans = plan_fn(gp, data, truth, beliefs, states, jnp.asarray(k), caches[lev])
        run_plan, run_lev = (plans, lev) if (k == 0 or cfg.policy_delay == 0) else prev
        keys = jax.random.split(jax.random.fold_in(key, k), S)
        cfg_x, lev_x = _execute_key(cfg, run_lev)
        exec_fn = _execute_program(cfg_x, params, lev_x, mesh)
        states, data, log = exec_fn(run_plan, states, truth, keys)
        logs.append(jax.device_get(log))
        _progress.tick(progress, k + 1, cfg.k_max + 1)
        prev = (plans, lev)
        if not np.any(np.asarray(states.status) == zermelo.ACTIVE):
            break
    stack = {name: np.stack([lg[name] for lg in logs], axis=1) for name in logs[0]}
    return Result(
        status=np.asarray(states.status),
        time=np.asarray(states.time),
        violations=stack["violation"].sum(1),
        premise=stack["premise"].sum(1),
        ball=stack["ball"],
        event=stack["event"],
        empty=stack["empty"],
        iterations=len(logs),
        path=stack["path"],
    )
