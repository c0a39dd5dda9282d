"""FedGen benchmark (Ch. 5): policy rollouts with the 20-beam depth sensor, and one iteration.

Rollouts: the thesis preset (Von Karman disturbance, 15-30 obstacles), the 1361-parameter MLP
policy as training starts it (``policies.init``: it drives straight), 150-step episodes on 1,
64 and 4096 courses. Ours: ``jit(vmap(obstacle_course.rollout))`` (compilation excluded,
median of a few calls): finished robots are frozen and the batch stops, in chunks of 10 steps,
once its last robot has arrived or collided.
Reference: ``numpy_course.rollout_numpy``, which steps one robot at a time and stops an
episode at its end, as the PyBullet original does, casting each beam against each shape in a
Python loop (the literal transcription) or as one NumPy array expression per step (as
PyBullet's batched ray test does in C++). It runs ``n_ref`` episodes of the same courses with
the same disturbances (its outcomes are checked against ours first); its time for n episodes
is n times its mean per episode. The ratio is the episode throughput.

Iteration: one ``fedgen.step`` (Algorithm 10) for 8 learners x 30 antithetic pairs x 10
courses (8 x 61 x 10 = 4880 rollouts of up to 150 steps), against the issue's budget of 2 s.
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks import median_time, row
from benchmarks import numpy_course as ref
from safejax.rl import fedgen, nav, policies

BUDGET_ITERATION_S = 2.0


def _layers(cfg, theta):
    """The policy as NumPy (W, b) layers, the observation scaling folded into the first."""
    params = policies.unravel(cfg.policy, theta)["params"]
    names = sorted(params, key=lambda s: int(s.split("_")[1]))
    layers = [
        (np.asarray(params[n]["kernel"], float), np.asarray(params[n]["bias"], float))
        for n in names
    ]
    W0, b0 = layers[0]
    layers[0] = (W0 / np.asarray(nav.obs_scale(cfg.course))[:, None], b0)
    return layers


def _rollout_rows(quick: bool) -> list[dict]:
    cfg = nav.nav_config("thesis")
    spec, ccfg = cfg.policy, cfg.course
    theta = policies.init(spec, jax.random.PRNGKey(0))
    layers = _layers(cfg, theta)

    @jax.jit
    def ours(courses, keys):
        return nav.rollouts(theta, courses, keys, cfg, record=True)

    rows = []
    n_ref = 4 if quick else 16
    courses, keys = nav.sample_batch(jax.random.PRNGKey(1), 4096, 1, ccfg)
    full = ours(courses, keys)
    centers, radii, mask = (
        np.asarray(a, float) for a in (courses.centers, courses.radii, courses.mask)
    )
    dist, arrived, n_steps = (
        np.asarray(a) for a in (full.disturbances, full.arrived, full.n_steps)
    )
    per_episode = {}
    for vectorized in (False, True):
        t0 = time.perf_counter()
        for e in range(n_ref):
            m = int(mask[e].sum())
            got = ref.rollout_numpy(
                layers, centers[e, :m], radii[e, :m], ccfg, dist[e], vectorized=vectorized
            )
            if got["arrived"] != arrived[e] or got["n_steps"] != n_steps[e]:
                raise AssertionError(f"episode {e}: the NumPy reference and ours disagree")
        per_episode[vectorized] = (time.perf_counter() - t0) / n_ref
    plain = jax.jit(lambda c, k: nav.rollouts(theta, c, k, cfg).J)
    peers = {
        False: f"numpy, Python loops over beams x shapes ({n_ref} episodes measured)",
        True: f"numpy, beams x shapes as arrays ({n_ref} episodes measured)",
    }
    for n in (1, 64, 4096):
        sub = jax.tree.map(lambda a, n=n: a[:n], (courses, keys))
        t = median_time(lambda sub=sub: plain(*sub), 3 if quick else 5, warmup=True)
        steps = int(np.sum(n_steps[:n]))
        case = f"{n} courses, episodes of <= {ccfg.horizon} steps ({steps / t:.3g} robot-steps/s)"
        case += f", reference episodes {np.mean(n_steps[:n_ref]):.0f} steps on average"
        for vectorized, peer in peers.items():
            rows.append(row("fedgen_rollouts", case, t, peer, n * per_episode[vectorized]))
    return rows


def _iteration_row(quick: bool) -> dict:
    ncfg = nav.nav_config("thesis")
    fcfg = fedgen.FedGenConfig(K=1)
    theta0, sigma0 = nav.init_learners(jax.random.PRNGKey(2), 8, ncfg)
    state = fedgen.init(theta0, sigma0, fcfg)
    oracle = nav.oracle(ncfg)
    ids = jnp.arange(8)
    step = jax.jit(lambda s, k: fedgen.step(s, k, jax.random.PRNGKey(3), oracle, fcfg, ids)[0])
    t = median_time(lambda: step(state, jnp.asarray(1)), 2 if quick else 3, warmup=True)
    return row(
        "fedgen_iteration",
        "8 learners x 30 pairs x 10 courses (4880 rollouts)",
        t,
        "the 2 s budget",
        BUDGET_ITERATION_S,
    )


def run(quick: bool = False) -> list[dict]:
    return _rollout_rows(quick) + [_iteration_row(quick)]
