"""Reproduction of Tables 4.1 and 4.2 of the dissertation: dSLAP's computation time.

The 8-robot configuration of Fig. 4.4b (configuration 0 of ``ch4_maneuver``) in one r_w = 0.2
field. The closed loop of Algorithm 5 is driven robot by robot so that each phase of the
computation module can be timed on its own (jitted, warmed up, ``block_until_ready``):

* SL: the recursive-GP update with the previous iteration's batch and the provider's
  (mu, sigma, sigma_bar) on the grid;
* Discrete + OCA: the FR boxes and the obstacle fixed point;
* ICA: the seeds of the higher-priority robots' broadcasts and the continued fixed point;
* AL: the MPC (4.3) policy table.

Table 4.1 = per robot, the mean +- std over the iterations at p = 5 (k >= 2) of each phase;
Table 4.2 = the total per robot and iteration for teams of n = 1, 2, 4, 6, 8 (one chunk each).
Retired robots are not timed. The paper ran Python on a Xeon Silver 4112; only the shares and
the trends (D + OCA largest, ICA growing with the priority index, flat in n) compare.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from experiments import ch4_maneuver, ch4_timing_report
from experiments.config import check_at_least
from safejax.envs import wind, zermelo
from safejax.planning import dslap, dslap_loop

DESCRIPTION = "Ch.4 Tables 4.1-4.2: per-robot, per-iteration time of SL, Discrete+OCA, ICA, AL"
TRACED = ()
# [mean, std] is nan for a robot / team size with no timed iteration
NAN_METRICS = ("phase_seconds.*", "total_seconds_by_n.*", "phase_share.*")
JIT_SIMULATE = False
PHASES = ("SL", "Discrete+OCA", "ICA", "AL")


@dataclasses.dataclass(frozen=True)
class Config:
    """Attributes:
    team_sizes: teams for Table 4.2 (the largest one gives Table 4.1).
    iterations: iterations per team (stops earlier when every robot is done).
    r_w: mean wind ratio; field_seed: which field.
    x64: float64.
    """

    team_sizes: tuple[int, ...] = (1, 2, 4, 6, 8)
    iterations: int = 40
    r_w: float = 0.2
    field_seed: int = 0
    x64: bool = True

    def __post_init__(self):
        if not self.team_sizes or any(not 1 <= n <= 8 for n in self.team_sizes):
            raise ValueError(f"team_sizes: expected sizes in 1..8, got {self.team_sizes}")
        check_at_least(self, ("iterations",), 3)
        if not self.r_w > 0:
            raise ValueError(f"r_w: expected > 0, got {self.r_w}")


def num_chunks(config: Config) -> int:
    return len(config.team_sizes)


def _timed(fn, *args):
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return out, time.perf_counter() - t0


@functools.cache
def _phases(cfg: dslap.Config, params: zermelo.Params, lev: dslap.Level):
    """The four phases of one robot, each its own jitted function."""

    @jax.jit
    def sl(gp, Z, y, mask, field):
        gp = dslap.sl_update(cfg, gp, Z, y, mask)
        return gp, dslap.disturbance(cfg, params, lev.grid, gp, field)

    @jax.jit
    def d_oca(mu, sbar, m_q):
        return dslap.discrete_oca(cfg, params, lev, mu, sbar, m_q)

    @jax.jit
    def ica(oca, centres, radii, mask):
        return dslap.ica(
            cfg, params, lev, oca.lo, oca.hi, oca.seed, oca.W, centres, radii, mask, oca.index
        )

    @jax.jit
    def al(ok, sigma, oca, goal, k):
        return dslap.active_learning(cfg, params, lev, ok, sigma, oca, goal, k)

    @jax.jit
    def assemble(dist, W, S, policy, field):
        return dslap.assemble_plan(cfg, params, lev, dist, W, S, policy, field)

    return sl, d_oca, ica, al, assemble


def _plan_robots(cfg, params, lev, gps, data, field, state, k, times):
    """Plan every active robot phase by phase, appending (robot, phase, seconds) to ``times``."""
    sl, d_oca, ica, al, assemble = _phases(cfg, params, lev)
    n = state.x.shape[0]
    active = np.asarray(state.status) == zermelo.ACTIVE
    centres = state.x[:, :2] / params.domain
    m_q = dslap_loop.rate_bound(params, field)
    b1 = dslap.beta_1(cfg, params, lev.grid.h, m_q)
    plans, new_gps = [], []
    for i in range(n):
        gp_i = jax.tree_util.tree_map(lambda a, i=i: a[i], gps)
        (gp_i, (mu, sigma, sbar)), t_sl = _timed(sl, gp_i, *(d[i] for d in data), field)
        oca, t_oca = _timed(d_oca, mu, sbar, m_q)
        mask = jnp.asarray((np.arange(n) < i) & active)
        radii = jnp.full((n,), b1) + dslap.beta_2(cfg, params, sbar)
        S, t_ica = _timed(ica, oca, centres, radii, mask)
        policy, t_al = _timed(al, S.ok, sigma, oca, state.goals[i], k)
        plans.append(assemble((mu, sigma, sbar), oca[3], S, policy, field))
        new_gps.append(gp_i)
        if active[i]:
            times.append((i, (t_sl, t_oca, t_ica, t_al)))
    stack = lambda *xs: jnp.stack(xs)  # noqa: E731
    return jax.tree_util.tree_map(stack, *new_gps), jax.tree_util.tree_map(stack, *plans)


def run_team(config: Config, n: int, key):
    """Drive the closed loop for a team of n; returns [(iteration, robot, phase times)]."""
    params = zermelo.Params()
    cfg = dslap.Config(method="dslap")
    rows = ch4_maneuver.SLOTS[ch4_maneuver.configuration(0)[:n]]
    field = wind.sample(jax.random.PRNGKey(config.field_seed), config.r_w)
    state = zermelo.reset(params, rows[:, :3], rows[:, 3:])
    gp1 = dslap.sl_init(cfg)
    gps = jax.tree_util.tree_map(
        lambda a: jnp.broadcast_to(jnp.asarray(a), (n,) + jnp.shape(a)), gp1
    )
    tau = cfg.tau_bar
    data = (jnp.zeros((n, tau, 2)), jnp.zeros((n, tau)), jnp.zeros((n, tau), bool))
    out, prev = [], None
    for k in range(config.iterations):
        lev = dslap.level(cfg, params, dslap.p_schedule(cfg, k))
        if k == 2:  # warm up the p = 5 programs once, untimed
            _plan_robots(cfg, params, lev, gps, data, field, state, k, [])
        times = []
        gps, plans = _plan_robots(cfg, params, lev, gps, data, field, state, k, times)
        out += [(k, i, t) for i, t in times]
        run_plan, run_lev = (plans, lev) if k == 0 else prev
        state, data, _ = dslap_loop.execute(
            cfg, params, run_lev, run_plan, state, field, jax.random.fold_in(key, k)
        )
        prev = (plans, lev)
        if not np.any(np.asarray(state.status) == zermelo.ACTIVE):
            break
    return out


def simulate(config: Config, key, chunk, traced):
    n = config.team_sizes[int(chunk)]
    rows = run_team(config, n, key)
    times = np.full((config.iterations, 8, len(PHASES)), np.nan)
    for k, i, t in rows:
        times[k, i] = t
    return {"times": times}


def summarize(config: Config, outputs, extras):
    return ch4_timing_report.summarize(config, outputs, extras)
