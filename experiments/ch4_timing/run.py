"""simulate of ``ch4_timing`` (Tables 4.1-4.2): the closed loop of Algorithm 5 driven robot by
robot, every phase of the computation module timed on its own.

The robots are configuration 0 of ``ch4_maneuver`` (:mod:`experiments.ch4_maneuver.problem`).
"""

from __future__ import annotations

import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from experiments.ch4_maneuver.problem import SLOTS, configuration
from experiments.ch4_timing.problem import PHASES, Config
from safejax import dslap
from safejax.envs import wind, zermelo


def _timed(fn, *args):
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return out, time.perf_counter() - t0


@functools.cache
def _phases(cfg: dslap.config.Config, params: zermelo.Params, lev: dslap.config.Level):
    """The four phases of one robot, each its own jitted function."""

    @jax.jit
    def sl(gp, Z, y, mask):
        gp = dslap.plan.sl_update(cfg, gp, Z, y, mask)
        return gp, dslap.plan.disturbance(cfg, params, lev.grid, gp, None)

    @jax.jit
    def d_oca(mu, sbar, m_q):
        return dslap.plan.discrete_oca(cfg, params, lev, mu, sbar, m_q)

    @jax.jit
    def ica(oca, centres, radii, mask):
        return dslap.plan.ica(
            cfg, params, lev, oca.lo, oca.hi, oca.seed, oca.W, centres, radii, mask, oca.index
        )

    @jax.jit
    def al(ok, sigma, oca, goal, k):
        return dslap.plan.active_learning(cfg, params, lev, ok, sigma, oca, goal, k)

    @jax.jit
    def assemble(dist, W, S, policy, true_wind):
        return dslap.plan.assemble_plan(cfg, params, lev, dist, W, S, policy, true_wind)

    return sl, d_oca, ica, al, assemble


def _plan_robots(cfg, params, lev, gps, data, truth, belief, state, k, times):
    """Plan every active robot phase by phase, appending (robot, phase, seconds) to ``times``."""
    sl, d_oca, ica, al, assemble = _phases(cfg, params, lev)
    n = state.x.shape[0]
    active = np.asarray(state.status) == zermelo.ACTIVE
    centres = state.x[:, :2] / params.domain
    m_q = belief.m_q
    b1 = dslap.config.beta_1(cfg, params, lev.grid.h, m_q)
    plans, new_gps = [], []
    for i in range(n):
        gp_i = jax.tree_util.tree_map(lambda a, i=i: a[i], gps)
        (gp_i, (mu, sigma, sbar)), t_sl = _timed(sl, gp_i, *(d[i] for d in data))
        oca, t_oca = _timed(d_oca, mu, sbar, m_q)
        mask = jnp.asarray((np.arange(n) < i) & active)
        radii = jnp.full((n,), b1) + dslap.config.beta_2(cfg, params, sbar)
        S, t_ica = _timed(ica, oca, centres, radii, mask)
        policy, t_al = _timed(al, S.ok, sigma, oca, state.goals[i], k)
        plans.append(assemble((mu, sigma, sbar), oca[3], S, policy, truth.field))
        new_gps.append(gp_i)
        if active[i]:
            times.append((i, (t_sl, t_oca, t_ica, t_al)))
    stack = lambda *xs: jnp.stack(xs)  # noqa: E731
    return jax.tree_util.tree_map(stack, *new_gps), jax.tree_util.tree_map(stack, *plans)


def run_team(config: Config, n: int, key):
    """Drive the closed loop for a team of n; returns [(iteration, robot, phase times)]."""
    params = zermelo.Params()
    cfg = dslap.config.Config(method="dslap")
    rows = SLOTS[configuration(0)[:n]]
    truth = dslap.knowledge.Truth(wind.sample(jax.random.PRNGKey(config.field_seed), config.r_w))
    belief = dslap.knowledge.belief(cfg, params, truth)
    state = zermelo.reset(params, rows[:, :3], rows[:, 3:])
    gp1 = dslap.plan.sl_init(cfg, belief)
    gps = jax.tree_util.tree_map(
        lambda a: jnp.broadcast_to(jnp.asarray(a), (n,) + jnp.shape(a)), gp1
    )
    tau = cfg.tau_bar
    data = (jnp.zeros((n, tau, 2)), jnp.zeros((n, tau)), jnp.zeros((n, tau), bool))
    out, prev = [], None
    for k in range(config.iterations):
        lev = dslap.config.level(cfg, params, dslap.config.p_schedule(cfg, k), belief.kernel)
        if k == 2:  # warm up the p = 5 programs once, untimed
            _plan_robots(cfg, params, lev, gps, data, truth, belief, state, k, [])
        times = []
        gps, plans = _plan_robots(cfg, params, lev, gps, data, truth, belief, state, k, times)
        out += [(k, i, t) for i, t in times]
        run_plan, run_lev = (plans, lev) if k == 0 else prev
        state, data, _ = dslap.loop.execute(
            cfg, params, run_lev, run_plan, state, truth, jax.random.fold_in(key, k)
        )
        prev = (plans, lev)
        if not np.any(np.asarray(state.status) == zermelo.ACTIVE):
            break
    return out


def simulate(config: Config, key, chunk, traced):
    n = chunk.value["team_size"]
    rows = run_team(config, n, key)
    times = np.full((config.iterations, 8, len(PHASES)), np.nan)
    for k, i, t in rows:
        times[k, i] = t
    return {"times": times}
