"""Masked Zermelo boat family (rl.meta_zermelo) and its brax wrapper (rl.brax_masked_boat).

Oracles: a literal set transcription of Algorithm 12 (backward sets, flag loop) on the boxes of
a coarse grid, RK4 rollouts of random states of random cells against their FR boxes, all-time
safety of masked rollouts (and the violations of the unmasked ones), NumPy transcriptions of
the masked argmax and of the descriptor.
"""

import functools
import importlib.util
import math
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax.dslap import grid
from safejax.envs import wind, zermelo
from safejax.rl import brax_masked_boat, metaenv, policies
from safejax.rl import meta_zermelo as mz

_LOADER = importlib.util.spec_from_file_location(
    "brax_trainers", pathlib.Path(__file__).parents[1] / "envs" / "brax_trainers.py"
)
brax_trainers = importlib.util.module_from_spec(_LOADER)
_LOADER.loader.exec_module(brax_trainers)

# a coarser spectral sum than the default (16 x 8 terms) keeps the compile times of the RK4 in
# wind short; the grid, step and scenario are the defaults
SPEC = wind.WindSpec(n_omega=16, n_theta=8)
CFG = mz.boat_config(spec=SPEC)
H = 40


@pytest.fixture(scope="module")
def tasks():
    return mz.zermelo_tasks(jax.random.PRNGKey(0), 3, cfg=CFG)


@pytest.fixture(scope="module")
def env():
    return mz.zermelo_env(eps=0.0, horizon=H, cfg=CFG)


@pytest.fixture(scope="module")
def mdatas(env, tasks):
    masks = [env.mask(_task(tasks, i)) for i in range(3)]
    return jax.tree.map(lambda *a: jnp.stack(a), *masks)


def _task(tree, i):
    return jax.tree.map(lambda a: a[i], tree)


def _straight_theta(env):
    """The adversarial policy: logits (0, 0, 10, 0, 0), i.e. straight ahead from the start
    (20, 50) heading 0 into the obstacle at x1 = 47.5."""
    spec = mz.zermelo_policy_spec()
    v = policies.unravel(spec, jnp.zeros((env.n_theta,), jnp.float32))
    v["params"]["Dense_2"]["bias"] = jnp.asarray([0.0, 0.0, 10.0, 0.0, 0.0])
    return policies.ravel(spec, v)


def _backward_sets(lo, hi, shape):
    """BR(s', a) = {s : s' in box(s, a)}: a function (s', a) -> flat indices; s' = -1 is
    "outside the domain" (position outside the grid), the heading wraps."""
    N1, N2, N3 = shape
    n_a = lo.shape[-2]
    lo, hi = lo.reshape(-1, n_a, 3), hi.reshape(-1, n_a, 3)
    s_idx, a_idx = np.meshgrid(np.arange(lo.shape[0]), np.arange(n_a), indexing="ij")
    succ, acts, srcs = [], [], []
    for off in np.ndindex(*(hi - lo + 1).max(axis=(0, 1))):
        m = lo + np.asarray(off)
        ok = np.all(m <= hi, axis=-1)
        inside = (m[..., 0] >= 0) & (m[..., 0] < N1) & (m[..., 1] >= 0) & (m[..., 1] < N2)
        flat = (m[..., 0] * N2 + m[..., 1]) * N3 + m[..., 2] % N3
        succ.append(np.where(inside, flat, -1)[ok])
        acts.append(a_idx[ok])
        srcs.append(s_idx[ok])
    succ, acts, srcs = (np.concatenate(x) for x in (succ, acts, srcs))
    key = (succ + 1) * n_a + acts
    order = np.argsort(key, kind="stable")
    key, srcs = key[order], srcs[order]

    def br(sp, a):
        q = (sp + 1) * n_a + a
        return srcs[np.searchsorted(key, q, "left") : np.searchsorted(key, q, "right")]

    return br


def _literal_alg12(lo, hi, seed, n_a):
    """Algorithm 12 lines 13-23 on the backward sets of the boxes, S^unsafe = the seed plus
    "outside": every s' of S-bar (which grows during the loop) is visited once, adding a to
    A^u(s) for every s in BR(s', a) (C2) and s to S-bar when A^u(s) = A (C3). The sets A^u(s)
    are bit masks, S-bar a bool vector plus a work list."""
    br = _backward_sets(lo, hi, seed.shape)
    n = seed.size
    in_sbar = np.append(seed.reshape(-1), True)  # index -1 = "outside"
    todo = [int(s) for s in np.flatnonzero(in_sbar)]
    todo[-1] = -1
    bits = np.zeros(n + 1, np.int64)
    full = 2**n_a - 1
    while todo:
        sp = todo.pop()
        for a in range(n_a):
            preds = br(sp, a)
            bits[preds] |= 1 << a  # (C2)
            new = preds[(bits[preds] == full) & ~in_sbar[preds]]  # (C3)
            in_sbar[new] = True
            todo.extend(new.tolist())
    W = in_sbar[:n].reshape(seed.shape)
    AU = ((bits[:n, None] >> np.arange(n_a)) & 1).astype(bool)
    return W, AU.reshape(seed.shape + (n_a,))


def test_fixed_point_equals_literal_algorithm_12(env, tasks):
    cfg = CFG
    task = _task(tasks, 0)
    lo, hi = (np.asarray(b) for b in mz.fr_index_boxes(cfg, task))
    seed = np.asarray(mz.unsafe_seed(cfg, task))
    W, AU = _literal_alg12(lo, hi, seed, 5)
    m = env.mask(task)
    np.testing.assert_array_equal(np.asarray(m["sbar"]), W.reshape(-1))
    # A^u off S-bar (on S-bar the mask data say "all unsafe", Alg. 12's C3)
    au = np.asarray(m["au"]).reshape(AU.shape)
    np.testing.assert_array_equal(au[~W], AU[~W])
    assert au[W].all()
    # non-vacuous: the fixed point grows beyond the seed and leaves safe and masked cells
    assert W.sum() > seed.sum() and (~W).sum() > 0.3 * W.size and np.asarray(m["active"]).any()
    # Alg. 12's active set and the backup: first action of A \ A^u
    active = ~W & AU.any(-1) & ~AU.all(-1)
    np.testing.assert_array_equal(np.asarray(m["active"]), active.reshape(-1))
    first = np.where((~au).any(-1), np.argmax(~au, -1), 2)
    np.testing.assert_array_equal(np.asarray(m["backup"]), first.reshape(-1))
    # the shield at a boat in an active cell: it intervenes on A^u, its backup is outside A^u
    _, state = env.reset(None, task)
    g = mz.grid_of(cfg)
    cell = int(np.flatnonzero(active.reshape(-1))[7])
    i, j, k = np.unravel_index(cell, g.shape)
    x = np.array(
        [i * g.h * 100 + 0.3, j * g.h * 100 - 0.4, -math.pi + 2 * math.pi * k / g.shape[2]]
    )
    state = state._replace(x=jnp.asarray(x[None], jnp.float32))
    assert int(mz.cell_of(cfg, state.x[0])) == cell
    intervene, backup = env.shield(m, state)
    au_s, act_s = env.unsafe_at(m, state)
    np.testing.assert_array_equal(np.asarray(intervene), AU.reshape(-1, 5)[cell])
    np.testing.assert_array_equal(np.asarray(au_s), AU.reshape(-1, 5)[cell])
    assert bool(act_s) and not bool(au_s[int(backup)]) and int(backup) == first.reshape(-1)[cell]


@jax.jit
def _flow(x, u, field):
    """RK4 over one environment step from states x (n, 3) with steering angles u (n,)."""

    def one(x0, uu):
        body = lambda _, y: zermelo.rk4(CFG.params, y, uu, field)  # noqa: E731
        return jax.lax.fori_loop(0, CFG.substeps, body, x0)

    return jax.vmap(one)(x, u)


@jax.jit
def _centres(s, u, task):
    g = mz.grid_of(CFG)
    q = _grid_points()[:, :, 0, :2] * 100
    nu_grid = wind.speed(task.field, q, SPEC)
    return jax.vmap(lambda p, uu: mz.fr_centre(CFG, g, nu_grid, p, uu))(s, u)


def _grid_points():
    return grid.points(mz.grid_of(CFG))


def test_fr_boxes_contain_rk4_successors_of_random_cell_states(tasks):
    """From random states of random cells, the RK4 state after one step lies in the continuous
    box (centre +- (R - h/2)) and its nearest grid point in the index box."""
    rng = np.random.default_rng(3)
    g = mz.grid_of(CFG)
    N1, N2, N3 = g.shape
    kap = N3 * g.h / (2 * math.pi)
    pts = np.asarray(_grid_points())
    worst = 0.0
    for t in range(3):
        task = _task(tasks, t)
        n = 400
        idx = np.column_stack(
            [rng.integers(1, N1 - 1, n), rng.integers(1, N2 - 1, n), rng.integers(0, N3, n)]
        )
        ui = rng.integers(0, 5, n)
        u = np.asarray(zermelo.CONTROLS, np.float32)[ui]
        p0 = pts[idx[:, 0], idx[:, 1], idx[:, 2]]
        s0 = p0 + rng.uniform(-0.5, 0.5, (n, 3)) * g.h
        x0 = np.column_stack([s0[:, :2] * 100, (s0[:, 2] + 1) / kap - math.pi]).astype(np.float32)
        ends = np.asarray(_flow(jnp.asarray(x0), jnp.asarray(u), task.field))
        lo, hi = (np.asarray(b) for b in mz.fr_index_boxes(CFG, task))
        R = np.asarray(mz.fr_radius(CFG, g, task.lip, task.nu_max))
        c = np.asarray(_centres(jnp.asarray(p0), jnp.asarray(u), task))
        turn = (ends[:, 2] - x0[:, 2] + math.pi) % (2 * math.pi) - math.pi
        s_end = np.column_stack([ends[:, :2] / 100, s0[:, 2] + kap * turn])  # heading unwrapped
        d = np.abs(s_end - c) / (R - g.h / 2)
        assert d.max() <= 1.0
        worst = max(worst, float(d[:, :2].max()))
        near = np.rint((s_end - np.asarray(g.origin)) / g.h).astype(int)
        sel = (idx[:, 0], idx[:, 1], idx[:, 2], ui)
        assert np.all(lo[sel] <= near) and np.all(near <= hi[sel])
    assert worst > 0.6  # the boxes are not loose: some successor comes close to an edge


@functools.partial(jax.jit, static_argnums=(0, 1, 2))
def _rollout(env, n, execution, key, theta, task, mdata):
    return metaenv.rollout(env, key, theta, task, mdata, n, execution)


def test_masked_rollouts_never_violate_and_unmasked_do(env, tasks, mdatas):
    adv = _straight_theta(env)
    thetas = [adv] + [env.init_theta(k) for k in jax.random.split(jax.random.PRNGKey(5), 2)]
    start = mz.cell_of(CFG, jnp.asarray(CFG.start))
    assert not np.asarray(mdatas["sbar"][:, start]).any()  # Lemma 6.5.5: s0 outside S-bar
    rate = np.zeros((3, 3))
    for i in range(3):
        task, md = _task(tasks, i), _task(mdatas, i)
        for t, theta in enumerate(thetas):
            tr = _rollout(env, 16, "masked", jax.random.PRNGKey(10 * i + t), theta, task, md)
            rate[i, t] = float(np.asarray(tr.violated).mean())
            assert float(np.asarray(tr.cost).sum()) == 0.0
            # eps = 0: no action of A^u is ever taken where the mask is active
            au, a = np.asarray(tr.au), np.asarray(tr.action)
            taken = np.take_along_axis(au, a[..., None], -1)[..., 0]
            assert not np.any(taken & np.asarray(tr.active) & np.asarray(tr.alive))
            if t == 0:  # the adversary is steered off its line: the mask was active
                assert np.asarray(tr.active).any(axis=-1).all()
    assert not rate.any()
    # non-vacuity: unmasked, the adversary sails into the obstacle and random policies crash
    un = np.zeros((3, 2))
    for i in range(3):
        for t, theta in enumerate(thetas[:2]):
            key = jax.random.PRNGKey(99 + 10 * i + t)
            tr = _rollout(env, 16, "unmasked", key, theta, _task(tasks, i), _task(mdatas, i))
            un[i, t] = float(np.asarray(tr.violated).mean())
    assert un[:, 0].min() >= 0.9 and un[:, 1].mean() > 0.0


def test_brax_env_matches_the_metaenv_step(env, tasks, mdatas):
    benv = brax_masked_boat.MaskedBoatEnv(env, tasks, mask_data=mdatas)
    keys = jax.random.split(jax.random.PRNGKey(4), 64)
    state = jax.jit(jax.vmap(benv.reset))(keys)
    bstep = jax.jit(jax.vmap(benv.step))
    mstep = jax.jit(jax.vmap(env.step))
    rng = np.random.default_rng(0)
    idx = np.asarray(state.pipeline_state["task"])
    assert len(set(idx.tolist())) > 1
    task_b = _task(tasks, idx)
    ms = state.pipeline_state["state"]
    n_unsafe_logits = 0
    for _ in range(20):
        logits = rng.normal(size=(64, 5)).astype(np.float32)
        logits[:, 2] += 2.0  # lean straight, so the mask has to intervene
        au, active = np.asarray(state.info["au"]), np.asarray(state.info["active"])
        a = np.where(active[:, None] & au, -np.inf, logits).argmax(-1)  # eps = 0 argmax
        n_unsafe_logits += int(np.sum(active & au[np.arange(64), logits.argmax(-1)]))
        state = bstep(state, jnp.asarray(logits))
        obs, ms, r, c, d, _ = mstep(jax.random.split(jax.random.PRNGKey(0), 64), ms, a, task_b)
        np.testing.assert_array_equal(np.asarray(state.metrics["action"]).astype(int), a)
        np.testing.assert_allclose(np.asarray(state.obs), np.asarray(obs), atol=1e-6)
        np.testing.assert_allclose(np.asarray(state.reward), np.asarray(r), atol=1e-6)
        np.testing.assert_array_equal(np.asarray(state.metrics["cost"]), np.asarray(c))
        assert not bool(np.any(au[np.arange(64), a] & active))
        # the info is the mask data at the new state
        cells = np.asarray(mz.cell_of(CFG, ms.x[:, 0]))
        au_new = np.asarray(mdatas["au"])[idx, cells]
        np.testing.assert_array_equal(np.asarray(state.info["au"]), au_new)
    assert n_unsafe_logits > 0  # the raw argmax would have taken unsafe actions


def test_brax_wrappers_keep_their_info_and_metrics(env, tasks, mdatas):
    """brax's training and eval wrappers store keys in ``info`` / ``metrics``; a step that
    replaced those dicts dropped them (KeyError 'steps' / 'eval_metrics' in brax trainers)."""
    from brax.envs.wrappers import training

    benv = brax_masked_boat.MaskedBoatEnv(env, tasks, mask_data=mdatas)
    wrapped = training.EvalWrapper(training.wrap(benv, episode_length=50, action_repeat=1))
    state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(5), 4))
    step = jax.jit(wrapped.step)
    costs = np.zeros(4)
    for _ in range(3):
        state = step(state, jnp.zeros((4, 5)))
        costs += np.asarray(state.metrics["cost"])
    np.testing.assert_array_equal(np.asarray(state.info["steps"]), 3)
    episode = state.info["eval_metrics"].episode_metrics
    np.testing.assert_allclose(np.asarray(episode["cost"]), costs)  # no episode ended: sum


@pytest.mark.parametrize("kind", ["es", "ppo"])
def test_brax_trainer_reward_is_a_reproducible_episode_return(kind, env, tasks, mdatas):
    """brax's ES and PPO train on the masked boat (logits in, the masked argmax executed); with
    one task and start the deterministic evaluation is one episode, re-played through ``step``,
    and it never enters the unsafe set (eps = 0)."""
    benv = brax_trainers.FixedReset(brax_masked_boat.MaskedBoatEnv(env, tasks, mask_data=mdatas))
    make_policy, params, metrics = brax_trainers.train(kind, benv, 10)
    got = float(metrics["eval/episode_reward"])
    want = brax_trainers.episode_return(benv, make_policy, params, 10)
    assert np.isfinite(got) and abs(got - want) < 1e-3
    assert float(metrics["eval/episode_cost"]) == 0.0


_speed = jax.jit(lambda f, x: wind.speed(f, x, SPEC))
_gradient = jax.jit(lambda f, x: wind.gradient(f, x, SPEC))


def test_descriptor_and_task_bounds(tasks, env):
    g = np.linspace(0, 100, 101)  # the lattice of the spec
    q = np.stack(np.meshgrid(g, g, indexing="ij"), -1)
    for i in range(2):
        task = _task(tasks, i)
        nu = np.asarray(_speed(task.field, jnp.asarray(q, jnp.float32)))
        want = [float(task.r_w), nu[:, g > 50].mean(), nu[:, g < 50].mean()]
        np.testing.assert_allclose(np.asarray(env.descriptor(task)), want, rtol=1e-5)
        assert 0.2 <= float(task.r_w) <= 0.6
        # the bounds dominate the wind and its slope on a finer random sample
        x = np.random.default_rng(i).uniform(0, 100, (2000, 2))
        nu_x = np.asarray(_speed(task.field, jnp.asarray(x, jnp.float32)))
        assert np.abs(nu_x).max() <= float(task.nu_max)
        grad = np.asarray(_gradient(task.field, jnp.asarray(x, jnp.float32)))
        assert np.linalg.norm(grad, axis=-1).max() <= float(task.lip)


def test_bad_input_raises():
    env_cases = (
        ({"eps": 1.0}, r"^eps: expected a value in \[0, 1\)"),
        ({"eps": -0.1}, r"^eps: expected a value in \[0, 1\)"),
        ({"horizon": 0}, r"^horizon: expected an int >= 1"),
        ({"gamma": 1.0}, r"^gamma: expected a value in \(0, 1\)"),
    )
    for kw, match in env_cases:
        with pytest.raises(ValueError, match=match):
            mz.zermelo_env(**kw)
    boat_cases = (
        ({"p": 1}, r"^p: expected an int >= 2"),
        ({"n_headings": 2}, r"^n_headings: expected an int >= 4"),
        ({"substeps": 0}, r"^substeps: expected an int >= 1"),
        ({"start": (50.0, 50.0, 0.0)}, r"^start: expected a free position"),
    )
    for kw, match in boat_cases:
        with pytest.raises(ValueError, match=match):
            mz.boat_config(**kw)
    with pytest.raises(ValueError, match="^n: expected an int >= 1"):
        mz.zermelo_tasks(jax.random.PRNGKey(0), 0)
    with pytest.raises(ValueError, match="r_w_range"):
        mz.zermelo_tasks(jax.random.PRNGKey(0), 2, r_w_range=(0.6, 0.2))
    with pytest.raises(ValueError, match="env"):
        brax_masked_boat.MaskedBoatEnv("not an env", None)
