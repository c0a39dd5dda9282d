"""dSLAP benchmark: one robot-iteration (SL + Discrete + OCA + ICA + AL), dissertation Sec. 4.5.3.

Problem: the 8-robot base layout of spec ch4 §4.7 (antipodal swaps on the ring [20, 80]^2, the
obstacle [47.5, 52.5] x [45, 55] m) in a wind field ``envs.wind.sample(key, 0.2)``, the default
``dslap.config.Config()`` at level p = 5 (33 x 33 x 64 cells, 5 controls), iteration k = 3 after one
SL batch per robot: 20 points along the first 2 s of each robot's start (10 Hz, straight
ahead), labelled with the wind plus N(0, 0.01^2) noise.

Ours: ``dslap.loop.plan_team`` with the SL update in front, jitted (compilation excluded) and
run in float64 for the whole team; the time per robot-iteration is the team's time / 8 (median
of a few runs). Reference: ``numpy_dslap.plan_one`` (NumPy for SL, Discrete and AL, Algorithms
6-8 literally on Python sets with the backward sets as a dict of sets, the structure of the
paper's code), for robot 1 (quick) or robots 1 and 8 (ICA with no / seven higher-priority
robots). Before anything is timed, its safe set, control sets and policy table must equal ours
for those robots exactly. (With every robot at its start, the seven broadcast boxes of half
width beta_1 ~ 21 m leave robot 8 a strip about 18 m wide around the obstacle, and its safe set
comes out empty in both implementations; robot 1 keeps 89% of the grid.)

Rows: (i) per robot-iteration, ours vs the NumPy / Python reference (its per-phase times are
in the row's ``peer_phases``); (ii) the same against the mean total of the paper's Table 4.1
(5.74 s, Python on a Xeon Silver 4112): a ratio of absolute times on different machines, for
scale only; (iii) SL + the disturbance provider of one robot after 100 batches against after
1 batch: the recursive GP keeps a constant cost per batch, so the ratio must stay near 1.
"""

from __future__ import annotations

import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks import median_time, row
from benchmarks import numpy_dslap as ref
from benchmarks import numpy_dslap_loop as ref_loop
from safejax import dslap
from safejax.envs import wind, zermelo

STARTS, GOALS = zermelo.swap_layout()
PAPER_TABLE_4_1_S = (5.71, 5.93, 5.69, 5.18, 5.90, 5.66, 5.94, 5.94)  # totals of robots 1-8
P, K, BATCH = 5, 3, 20


def _labels(field, q, rng):
    """Wind at positions q (..., 2) (m) plus N(0, noise_std^2) noise."""
    nu = np.asarray(wind.speed(field, jnp.asarray(q)))
    return nu + dslap.config.Config().noise_std * rng.standard_normal(nu.shape)


def _start_data(params, field, rng):
    """One CollectData batch per robot: ``Z`` (n, 20, 2) scaled, ``y`` (n, 20) m/s."""
    t = params.speed * np.arange(BATCH) * 0.1  # distance covered in the first 2 s
    q = (
        STARTS[:, None, :2]
        + t[:, None] * np.stack([np.cos(STARTS[:, 2]), np.sin(STARTS[:, 2])], -1)[:, None, :]
    )
    return q / params.domain, _labels(field, q, rng)


def run(quick: bool = False) -> list[dict]:
    with jax.enable_x64(True):
        return _run(quick)


def _run(quick: bool) -> list[dict]:
    cfg, params = dslap.config.Config(), zermelo.Params()
    field = wind.sample(jax.random.PRNGKey(0), 0.2)
    truth = dslap.knowledge.Truth(field)
    belief = dslap.knowledge.belief(cfg, params, truth)
    lev = dslap.config.level(cfg, params, P, belief.kernel)
    rng = np.random.default_rng(0)
    Z, y = _start_data(params, field, rng)
    n = len(STARTS)
    mask = np.ones((n, BATCH), bool)
    state = zermelo.reset(params, jnp.asarray(STARTS), jnp.asarray(GOALS, float))
    gp0 = dslap.plan.sl_init(cfg, belief)
    gp = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (n,) + jnp.shape(a)), gp0)

    @jax.jit
    def team(gp, Z, y, mask, truth, belief, state):
        gp = jax.vmap(lambda g, z, yy, m: dslap.plan.sl_update(cfg, g, z, yy, m))(gp, Z, y, mask)
        return dslap.loop.plan_team(cfg, params, lev, gp, truth, belief, state, K)

    args = (gp, jnp.asarray(Z), jnp.asarray(y), jnp.asarray(mask), truth, belief, state)
    plans = team(*args)

    # parity of the reference with ours (before anything is timed)
    # the peer computes its own m and beta_1 (tests/benchmarks: equal to the library's)
    m_q = ref_loop.rate_bound(params, field)
    b1 = np.full(n, ref.ica_radius(cfg, params, float(lev.grid.h), m_q))
    centres = STARTS[:, :2] / params.domain
    robots = [0] if quick else [0, n - 1]

    def reference(i):
        higher = np.arange(n) < i
        return ref.plan_one(
            cfg,
            params,
            lev,
            ref.sl_init(cfg, belief),
            (Z[i], y[i]),
            GOALS[i],
            K,
            centres,
            b1,
            higher,
            m_q,
        )

    for i in robots:
        out = reference(i)
        for name in ("safe", "ok", "policy"):
            ours = np.asarray(getattr(plans, name)[i])
            if not np.array_equal(getattr(out, name), ours):
                bad = int(np.sum(getattr(out, name) != ours))
                raise AssertionError(f"robot {i + 1}: numpy reference {name} != ours ({bad} cells)")

    t_team = median_time(lambda: team(*args).policy, 3 if quick else 5, warmup=True)
    t_ours = t_team / n
    phases = {}
    for i in robots:
        for name, t in reference(i).times.items():
            phases[name] = phases.get(name, 0.0) + t / len(robots)
    t_ref = sum(phases.values())
    case = f"per robot-iteration (SL+Discrete+OCA+ICA+AL), p={P}, {n} robots"
    main = row("dslap_iteration", case, t_ours, "numpy/python literal (dict of sets)", t_ref)
    main["peer_phases"] = phases
    paper = statistics.fmean(PAPER_TABLE_4_1_S)
    rows = [
        main,
        row("dslap_iteration", case, t_ours, "paper Table 4.1, Python on a Xeon", paper),
    ]
    rows.append(_sl_row(cfg, params, lev, field, belief, rng, quick))
    return rows


def _sl_row(cfg, params, lev, field, belief, rng, quick):
    """SL + provider of one robot after 1 and after 100 batches (constant cost per batch)."""

    @jax.jit
    def sl(g, Z, y, m):
        g = dslap.plan.sl_update(cfg, g, Z, y, m)
        return dslap.plan.disturbance(cfg, params, lev.grid, g, None)

    def batch():
        Z = rng.uniform(0, 1, (BATCH, 2))
        y = _labels(field, Z * params.domain, rng)
        return jnp.asarray(Z), jnp.asarray(y), jnp.ones(BATCH, bool)

    g = dslap.plan.sl_init(cfg, belief)
    after = {}
    for t in range(1, 101):
        g = dslap.plan.sl_update(cfg, g, *batch())
        if t in (1, 100):
            after[t] = g
    data = batch()
    jax.block_until_ready((sl(after[1], *data), sl(after[100], *data)))  # compilation
    times = {1: [], 100: []}
    for _ in range(30 if quick else 100):  # interleaved: both see the same machine load
        for t in times:
            t0 = time.perf_counter()
            jax.block_until_ready(sl(after[t], *data))
            times[t].append(time.perf_counter() - t0)
    t1, t100 = (statistics.median(times[t]) for t in (1, 100))
    return row("dslap_sl", "SL after 100 batches", t100, "after 1 batch", t1)
