"""The Ch. 5 obstacle course: hand-worked geometry, the straight run, cost identities, a NumPy
transcription (benchmarks/numpy_course.py) and the Table 5.2 calibration (spec ch5 §5.1, §5.3)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from benchmarks import numpy_course as npc
from safejax.envs import courses as cs
from safejax.envs import obstacle_course as oc

CFG = cs.course_config("thesis", disturbance="none")
EMPTY = cs.make_course(np.zeros((0, 2)), np.zeros(0), CFG)
ONE = cs.make_course([[2.0, 5.0]], [0.2], CFG)


def _sample(keys, cfg):
    return jax.jit(jax.vmap(lambda k: cs.sample_course(k, cfg)))(keys)


@pytest.fixture(scope="module")
def bank():
    """2048 courses of the thesis preset (von Karman disturbance), sampled once."""
    return _sample(jax.random.split(jax.random.PRNGKey(1), 2048), cs.course_config("thesis"))


def _head(courses, n):
    return jax.tree.map(lambda a: a[:n], courses)


def straight(obs):
    return jnp.zeros(1, obs.dtype)


def _run(mode, f, *args):
    """f(*args) under jit, or under jit(vmap) over three copies (all must agree)."""
    if mode == "jit":
        return jax.jit(f)(*args)
    batched = jax.tree.map(lambda a: jnp.stack([jnp.asarray(a)] * 3), args)
    out = jax.jit(jax.vmap(f))(*batched)
    np.testing.assert_array_equal(np.asarray(out[0]), np.asarray(out[2]))
    return out[0]


def _cases(mode, f, cases):
    """The values of f on each case's args: one jit call per case, or one jit(vmap) call over
    all the cases stacked (so each batch element must get its own answer)."""
    if mode == "jit":
        return np.array([np.asarray(jax.jit(f)(*args)) for args, _ in cases])
    stacked = jax.tree.map(
        lambda *a: jnp.stack([jnp.asarray(v) for v in a]), *[c for c, _ in cases]
    )
    return np.asarray(jax.jit(jax.vmap(f))(*stacked))


MODES = ["jit", "vmap"]


@pytest.mark.parametrize("mode", MODES)
def test_beam_hits_obstacle_wall_or_nothing(mode):
    beam = jnp.array([[1.0, 0.0]])  # along +x1

    def f(p, course):
        return cs.beam_depths(p, beam, course, CFG)[0]

    p = jnp.array([0.0, 5.0])
    masked = ONE._replace(mask=jnp.zeros_like(ONE.mask))
    cases = [
        ((p, ONE), 1.8),  # 2 - 0.2
        ((p, EMPTY), 4.9),  # the right wall's inner face
        ((p, masked), 4.9),  # a masked obstacle never registers
        ((jnp.array([0.0, 9.0]), ONE), 4.9),  # passes above the obstacle
    ]
    np.testing.assert_allclose(_cases(mode, f, cases), [w for _, w in cases], atol=1e-5)
    # facing the open end: the nearest wall along every beam is more than 5 away
    h = _run(mode, lambda p, c: cs.depth(p, math.pi / 2, c, CFG), p, EMPTY)
    np.testing.assert_array_equal(np.asarray(h), np.full(20, 5.0, np.float32))


@pytest.mark.parametrize("layout", ["symmetric", "literal"])
@pytest.mark.parametrize("mode", MODES)
def test_beam_layouts_order_the_readings(layout, mode):
    cfg = CFG._replace(beam_layout=layout)
    # first beam: heading + pi/3 (symmetric, leftmost) or heading - pi/3 (literal)
    a = math.pi / 2 + (math.pi / 3 if layout == "symmetric" else -math.pi / 3)
    c = np.array([2 * math.cos(a), 5 + 2 * math.sin(a)])
    course = cs.make_course(c[None], [0.2], cfg)
    h = np.asarray(
        _run(mode, lambda p, k: cs.depth(p, math.pi / 2, k, cfg), jnp.array([0, 5.0]), course)
    )
    assert abs(h[0] - 1.8) < 1e-5
    # beams >= 6.3 degrees (symmetric) / 15 degrees (literal) away pass the obstacle by > 0.2
    np.testing.assert_array_equal(h[1 if layout == "symmetric" else 5 :], 5.0)


@pytest.mark.parametrize("mode", MODES)
def test_disk_collisions_with_walls_and_obstacles(mode):
    def f(p, course):
        return cs.collides(p, course, CFG)

    one = cs.make_course([[0.0, 5.0]], [0.2], CFG)
    masked = one._replace(mask=jnp.zeros_like(one.mask))
    u = np.array([0.6, 0.8])  # a unit direction
    cases = [
        ((jnp.array([0.0, 0.36]), EMPTY), True),  # 0.36 - 0.1 < 0.27
        ((jnp.array([0.0, 0.38]), EMPTY), False),
        ((jnp.array([-4.65, 5.0]), EMPTY), True),  # 0.25 from the left wall
        ((jnp.array([4.6, 5.0]), EMPTY), False),  # 0.3 from the right wall
        ((jnp.asarray((0.0, 5.0) + (0.47 - 1e-3) * u), one), True),  # ||p - c|| < 0.27 + R
        ((jnp.asarray((0.0, 5.0) + (0.47 + 1e-3) * u), one), False),
        ((jnp.array([0.0, 5.0]), masked), False),
    ]
    np.testing.assert_array_equal(_cases(mode, f, cases), [w for _, w in cases])


@pytest.mark.parametrize(
    "offset,updates", [(-1, 72), (0, 73)], ids=["code_offset", "thesis_offset"]
)
@pytest.mark.parametrize("dynamics", ["thesis", "diffdrive_code"])
def test_straight_run_arrives_after_73_updates(offset, updates, dynamics):
    cfg = CFG._replace(arrival_index_offset=offset, dynamics=dynamics)
    r = oc.rollout(straight, EMPTY, jax.random.PRNGKey(0), cfg, record=True)
    assert bool(r.arrived) and not bool(r.collided)
    assert int(r.n_steps) == updates
    # 73 steps of 2.5 * 0.05 from x2 = 1: 10.125 > 10.1, while 72 give 10.0
    assert abs(float(r.x_end[1]) - 10.125) < 1e-4
    assert abs(float(r.J) - (1 - math.exp(-0.1 * 0.05 * updates))) < 1e-6
    assert abs(float(r.J) - (0.30232 if offset == -1 else 0.30580)) < 1e-5
    assert float(r.rho) == 0.0 and float(r.cost_code) == 0.0
    np.testing.assert_array_equal(np.asarray(r.traj[74:]), np.asarray(r.traj[73:-1]))  # frozen


def test_pure_step_by_hand():
    """reset / step on the one obstacle at (2, 5): a straight step of v dt = 0.125, then a
    collision (cost 1, reward progress - 10, done), then a frozen state (reward and cost 0)."""
    params = oc.course_params(ONE, None, CFG)
    assert params.disturbances.shape == (150,) and not np.any(np.asarray(params.disturbances))
    obs, s = oc.reset(None, params)
    np.testing.assert_allclose(
        np.asarray(obs), np.asarray(oc.observe(jnp.asarray(CFG.x0), ONE, CFG))
    )
    step = jax.jit(oc.step)
    obs, s1, reward, cost, done, info = step(None, s, jnp.zeros(1), params)
    np.testing.assert_allclose(np.asarray(s1.x), [0.0, 1.125, math.pi / 2], atol=1e-6)
    assert abs(float(reward) - 0.125) < 1e-6 and float(cost) == 0.0 and not bool(done)
    assert (int(s1.t), int(s1.n_live), bool(info["arrived"]), bool(info["collided"])) == (
        1,
        1,
        False,
        False,
    )
    # facing +x1 from (1.45, 5): the step ends at x1 = 1.575, 0.425 from the centre, less than
    # r_robot + R = 0.47, so the robot disk overlaps the obstacle
    here = s1._replace(x=jnp.array([1.45, 5.0, 0.0]))
    _, s2, reward, cost, done, info = step(None, here, jnp.zeros(1), params)
    assert bool(done) and bool(info["collided"]) and float(cost) == 1.0
    assert abs(float(reward) - (0.0 - 10.0)) < 1e-6  # no progress in x2, minus the penalty
    _, s3, reward, cost, done, info = step(None, s2, jnp.ones(1), params)
    assert float(reward) == 0.0 and float(cost) == 0.0 and bool(done) and not bool(info["collided"])
    np.testing.assert_array_equal(np.asarray(s3.x), np.asarray(s2.x))
    assert (int(s3.t), int(s3.n_live)) == (3, 2)  # the clock runs on, the updates stop


def test_pure_step_rejects_bad_params_and_actions():
    params = oc.course_params(ONE, None, CFG)
    _, s = oc.reset(None, params)
    with pytest.raises(ValueError, match="params: expected CourseParams, got Course"):
        oc.step(None, s, jnp.zeros(1), ONE)
    with pytest.raises(ValueError, match=r"action: expected shape \(1,\), got \(2,\)"):
        oc.step(None, s, jnp.zeros(2), params)
    with pytest.raises(ValueError, match="params.disturbances: expected the"):
        oc.reset(None, params.replace(disturbances=None))  # "none" needs its zero sequence
    with pytest.raises(ValueError, match=r"params.disturbances: expected shape \(150,\)"):
        oc.step(None, s, jnp.zeros(1), params.replace(disturbances=jnp.zeros(3)))


def _mlp_layers(seed, scale=1.0, bias=0.1, sizes=(24, 20, 20, 20, 1)):
    rng = np.random.default_rng(seed)
    return [
        (scale * rng.normal(size=(a, b)) / math.sqrt(a), bias * rng.normal(size=b))
        for a, b in zip(sizes[:-1], sizes[1:])
    ]


def _mlp(layers, x):
    for w, b in layers[:-1]:
        x = jax.nn.relu(x @ w + b)
    w, b = layers[-1]
    return x @ w + b


def _check_costs(r):
    """Spec §5.1 items 1-2 on a batch of rollouts."""
    J, rho, arr = np.asarray(r.J), np.asarray(r.rho), np.asarray(r.arrived)
    assert np.all((J >= 0) & (J <= 1))
    np.testing.assert_array_equal(J == 1, ~arr)
    assert np.all(rho >= 0) and np.all(rho[arr] == 0) and np.all(rho[~arr] > 0)
    np.testing.assert_allclose(np.asarray(r.J_hat), 0.1 * rho + J, rtol=1e-6)
    assert not np.any(arr & np.asarray(r.collided))
    assert arr.mean() >= 1 - J.mean()  # J <= 1, so fraction(J < 1) >= 1 - mean J


@pytest.mark.parametrize(
    "preset,overrides",
    [("thesis", {"disturbance": "iid_uniform"}), ("thesis", {}), ("paper_code", {})],
    ids=["thesis_iid", "thesis_vonkarman", "paper_code"],
)
def test_matches_numpy_transcription(x64, preset, overrides, bank):
    cfg = cs.course_config(preset, **overrides)
    n = 4
    keys = jax.random.split(jax.random.PRNGKey(3), n)
    # thesis-generator courses (and their fields) in float64; the other presets ignore the field
    courses = jax.tree.map(
        lambda a: a.astype(jnp.float64) if a.dtype == jnp.float32 else a, _head(bank, n)
    )
    layers = _mlp_layers(4, 1.0)
    jlayers = [(jnp.asarray(w), jnp.asarray(b)) for w, b in layers]

    @jax.jit
    @jax.vmap
    def run(c, k):
        r = oc.rollout(lambda o: _mlp(jlayers, o), c, k, cfg, record=True)
        return r, jax.vmap(lambda x: oc.observe(x, c, cfg))(r.traj)

    r, obs = run(courses, keys)
    _check_costs(r)
    turned = 0
    for i in range(n):
        m = np.asarray(courses.mask[i])
        ref = npc.rollout_numpy(
            layers,
            np.asarray(courses.centers[i])[m],
            np.asarray(courses.radii[i])[m],
            cfg,
            np.asarray(r.disturbances[i]),
        )
        np.testing.assert_allclose(np.asarray(r.traj[i]), ref["traj"], atol=1e-9)
        steps = ref["obs"].shape[0]
        np.testing.assert_allclose(np.asarray(obs[i, :steps]), ref["obs"], atol=1e-9)
        for name in ("arrived", "collided", "n_steps"):
            assert getattr(r, name)[i] == ref[name], name
        for name in ("J", "rho", "J_hat", "cost_code"):
            assert abs(float(getattr(r, name)[i]) - ref[name]) < 1e-9, name
        turned += np.ptp(ref["traj"][:, 2]) > 0.5
    assert turned >= 1  # the random network steers, so the beams sweep the course


def test_paper_code_calibration_reproduces_table_5_2_init_rows():
    cfg = cs.course_config("paper_code")
    keys = jax.random.split(jax.random.PRNGKey(5), 10_000)
    r = jax.jit(
        jax.vmap(
            lambda k: oc.rollout(straight, cs.sample_course(k, cfg), jax.random.fold_in(k, 1), cfg)
        )
    )(keys)
    _check_costs(r)
    assert abs(float(r.arrived.mean()) - 0.178) < 0.01
    assert abs(float(r.J.mean()) - 0.874) < 0.01
    assert abs(float(r.cost_code.mean()) - 0.52) < 0.01


def _straight_line_safe(centers, radii, r_robot=0.27):
    """Arrival of the undisturbed straight driver, which visits x1 = 0, x2 = 1 + 0.125 k for
    k = 1..73: it hits (c, R) iff the visited point nearest to c is within r_robot + R."""
    k = np.clip(np.round((centers[..., 1] - 1.0) / 0.125), 1, 73)
    gap = centers[..., 0] ** 2 + (1.0 + 0.125 * k - centers[..., 1]) ** 2
    return ~np.any(gap < (r_robot + radii) ** 2, axis=-1)


def test_thesis_generator_safe_rate_matches_an_independent_monte_carlo(bank):
    n = 10_000
    cfg = cs.course_config("thesis", disturbance="none")

    def run(k):
        course = cs.sample_course(k, cfg)
        return course.centers, course.radii, oc.rollout(straight, course, k, cfg).arrived

    c, rad, arr = map(
        np.asarray, jax.jit(jax.vmap(run))(jax.random.split(jax.random.PRNGKey(6), n))
    )
    # per course: the same obstacles through the exact straight-line test
    np.testing.assert_array_equal(arr, _straight_line_safe(c.astype(float), rad.astype(float)))
    # independent courses from NumPy's generator (15..30 obstacles, R in [0.1, 0.25])
    rng = np.random.default_rng(0)
    m = 20_000
    k = rng.integers(15, 31, m)
    cc = np.stack([rng.uniform(-5, 5, (m, 30)), rng.uniform(2, 10, (m, 30))], -1)
    rr = np.where(np.arange(30) < k[:, None], rng.uniform(0.1, 0.25, (m, 30)), 0.0)
    cc[np.arange(30) >= k[:, None]] = (0.0, -100.0)
    p_np = _straight_line_safe(cc, rr).mean()
    se = math.sqrt(p_np * (1 - p_np) * (1 / n + 1 / m))
    assert abs(arr.mean() - p_np) < 4 * se
    # the von Karman disturbance only jitters the path: the rate stays close (spec: ~0.136)
    cfg_vk = cs.course_config("thesis")
    keys = jax.random.split(jax.random.PRNGKey(7), 2048)
    arr_vk = jax.jit(jax.vmap(lambda c, k: oc.rollout(straight, c, k, cfg_vk).arrived))(bank, keys)
    assert abs(float(arr_vk.mean()) - p_np) < 0.035  # 4.5 standard errors at n = 2048


def test_von_karman_disturbance_statistics(bank):
    cfg = cs.course_config("thesis")  # sigma_d = 0.1
    courses = _head(bank, 200)
    # the standardisation lattice (0.5 m over [-5.5, 5.5] x [-0.5, 10.5]), then arena points
    g1, g2 = np.meshgrid(np.linspace(-5.5, 5.5, 23), np.linspace(-0.5, 10.5, 23), indexing="ij")
    pts = np.random.default_rng(8).uniform((-5.0, 0.0), (5.0, 10.0), (500, 2))
    pts = jnp.asarray(np.concatenate([np.stack([g1.ravel(), g2.ravel()], -1), pts]), jnp.float32)
    d = jax.jit(
        jax.vmap(lambda c, p: jax.vmap(lambda q: cs.field_disturbance(q, c, cfg))(p), (0, None))
    )(courses, pts)
    d, e = np.asarray(d[:, :529]), np.asarray(d[:, 529:])
    np.testing.assert_allclose(d.mean(1), 0.0, atol=1e-5)  # exact on the lattice
    np.testing.assert_allclose(d.std(1), 0.1, rtol=1e-3)
    assert abs(e.mean()) < 0.01 and abs(e.std() - 0.1) < 0.015  # pooled over courses
    assert np.min(np.abs(e[1:] - e[:-1]).max(axis=1)) > 0.02  # courses differ

    # the rollout applies the field at the current position of every step
    @jax.jit
    def run(course):
        r = oc.rollout(straight, course, jax.random.PRNGKey(0), cfg, record=True)
        return r, jax.vmap(lambda x: cs.field_disturbance(x[:2], course, cfg))(r.traj[:-1])

    r, want = run(jax.tree.map(lambda a: a[0], courses))
    n = int(r.n_steps)
    np.testing.assert_allclose(np.asarray(r.disturbances[:n]), np.asarray(want[:n]), atol=1e-6)
    assert float(jnp.abs(r.x_end[0])) > 1e-3  # it pushed the robot sideways


@pytest.mark.parametrize("horizon", [150, 47], ids=["chunks", "chunks+remainder"])
def test_early_exit_rollout_equals_the_full_scan(horizon, bank):
    """Without ``record`` a vmapped batch stops once its last episode ended; its outcomes are
    the fixed-horizon scan's (record=True) for every episode: arrivals, collisions, timeouts."""
    cfg = cs.course_config("thesis", horizon=horizon)
    steer = jnp.tile(jnp.asarray([0.0, 0.3, 1.0]), 86)[:256]  # full steer circles to a timeout

    def one(course, key, a, rec):
        return oc.rollout(lambda obs: jnp.full((1,), a, obs.dtype), course, key, cfg, rec)

    courses, keys = _head(bank, 256), jax.random.split(jax.random.PRNGKey(5), 256)
    runs = {
        rec: jax.jit(jax.vmap(lambda c, k, a, rec=rec: one(c, k, a, rec)))(courses, keys, steer)
        for rec in (False, True)
    }
    ended = np.asarray(runs[False].arrived | runs[False].collided)
    assert 0 < ended.mean() < 1  # both ended and timed-out episodes in the batch
    for field in ("J", "rho", "cost_code", "arrived", "collided", "n_steps", "x_end"):
        np.testing.assert_array_equal(
            np.asarray(getattr(runs[False], field)), np.asarray(getattr(runs[True], field))
        )


def test_bad_inputs_raise():
    with pytest.raises(ValueError, match="centers"):
        cs.make_course(np.zeros((31, 2)), np.full(31, 0.1), CFG)
    with pytest.raises(ValueError, match="centers: expected shape"):
        cs.make_course(np.zeros((2, 3)), np.full(2, 0.1), CFG)
    with pytest.raises(ValueError, match="radii"):
        cs.make_course(np.zeros((2, 2)), np.full(3, 0.1), CFG)
    with pytest.raises(ValueError, match="policy: expected an action of shape"):
        oc.rollout(lambda o: jnp.zeros(2), EMPTY, jax.random.PRNGKey(0), CFG)
    with pytest.raises(ValueError, match="disturbances"):
        oc.rollout(straight, EMPTY, jax.random.PRNGKey(0), CFG, disturbances=jnp.zeros(3))
    for kwargs, field in [
        ({"preset": "nope"}, "preset"),
        ({"n_obs_max": 31}, "n_obs_max"),
        ({"n_obs_min": 20, "n_obs_max": 18}, "n_obs_min"),
        ({"radius_min": 0.3}, "radius_min"),
        ({"dt": 0.0}, "dt"),
        ({"dynamics": "car"}, "dynamics"),
        ({"beam_layout": "fan"}, "beam_layout"),
        ({"disturbance": "gust"}, "disturbance"),
        ({"horizon": 0}, "horizon"),
        ({"x0": (0.0, 1.0)}, "x0"),
        ({"speed": 1.0}, "speed"),
    ]:
        with pytest.raises(ValueError, match=field):
            cs.course_config(**kwargs)
    p = cs.course_config("paper_code", radius_max=0.3)
    assert (p.n_obs_max, p.radius_max, p.dynamics, p.arrival_index_offset) == (
        25,
        0.3,
        "diffdrive_code",
        -1,
    )
    assert p.disturbance == "iid_uniform" and cs.course_config() == cs.CourseConfig()
