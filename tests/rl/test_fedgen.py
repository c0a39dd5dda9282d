"""FedGen state machine (Algorithm 10): a literal Python reference, the deterministic
invariants of spec 5.1 items 5-7, topologies, non-finite oracle outputs and validation."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from safejax.consensus import graphs
from safejax.rl import fedgen as fg
from safejax.rl import generalization as gen
from safejax.rl import synthetic as syn

PROBLEM = syn.two_wells(1)
N_Y = 200  # Bernoulli samples behind y: b = 0.1151 at gamma 0.01, small enough to adopt
ORACLE = syn.make_oracle(PROBLEM, N_Y, 0.025)
CFG = fg.FedGenConfig(K=60, n_env=N_Y, r=0.2, step_exponent=0.7, q=0.15)


def _jit_run(f, *args):
    """jit, compile and call ``f``; the programs are small and their compilation dominates the
    test time, so the expensive LLVM passes are skipped."""
    opts = {"xla_llvm_disable_expensive_passes": True}
    return jax.jit(f).lower(*args).compile(compiler_options=opts)(*args)


def _theta0(key, v):
    return jax.random.uniform(key, (v, 1), minval=-4.5, maxval=4.5)


@functools.partial(jax.jit, static_argnums=2)
def _key_grid(root_key, ids, n_iter):
    """keys[i, k - 1] = fold_in(fold_in(root, ids[i]), k) for k = 1..K."""
    fold = lambda i, k: jax.random.fold_in(jax.random.fold_in(root_key, i), k)
    return jax.vmap(lambda i: jax.vmap(lambda k: fold(i, k))(jnp.arange(1, n_iter + 1)))(ids)


@functools.cache
def _all_learners(oracle):
    """The oracle evaluated for every learner at once (one dispatch per iteration)."""
    f = jax.jit(jax.vmap(oracle))
    return lambda th, sg, keys: jax.tree_util.tree_map(np.asarray, f(th, sg, keys))


# ----------------------------------------------------------------------------------------------
# literal Python transcription of Algorithm 10 (spec 2.2), loops over learners and dicts


def reference(theta0, sigma0, root_key, oracle, cfg, ids, adjacency=None):
    oracle_all = _all_learners(oracle)
    keys = _key_grid(root_key, jnp.asarray(ids), cfg.K)
    v = len(theta0)
    ls = [
        dict(
            theta=np.array(theta0[i]),
            sigma=np.array(sigma0[i]),
            y=1.0,
            z=np.zeros(len(theta0[i])),
            stop=False,
            zeta=1.0,
            adopt=[],
            k_fs=None,
        )
        for i in range(v)
    ]
    empty = dict(score=math.inf, theta=None, sigma=None, y=math.inf, b=0.0, owner=-1, it=-1)
    cloud = dict(empty)
    views = [dict(empty) for _ in range(v)]
    b0 = math.sqrt(math.log(2 / cfg.gamma) / (2 * cfg.n_env * cfg.n_init))
    trace = []
    for k in range(1, cfg.K + 1):
        scale = cfg.bias_scale
        for k_start, s in sorted(cfg.bias_schedule):
            if k >= k_start:
                scale = s
        b = scale * b0
        stop_prev, valid, theta_hat, sigma_hat, sent = {}, {}, {}, {}, {}
        # ORACLE_i(theta_i, key(i, k)) for all i; only the non-stopped learners use theirs
        outs = oracle_all(
            np.stack([s["theta"] for s in ls]), np.stack([s["sigma"] for s in ls]), keys[:, k - 1]
        )
        for i in range(v):  # learner-based update
            st = ls[i]
            stop_prev[i] = st["stop"]
            valid[i] = True
            gs = None
            if not st["stop"]:
                out = jax.tree_util.tree_map(lambda a, i=i: a[i], outs)
                if bool(out.finite):
                    st["y"], st["z"], gs = float(out.y), np.array(out.z), np.array(out.g_sigma)
                else:
                    valid[i] = False
            sent[i] = (st["theta"].copy(), st["sigma"].copy(), st["y"])
            if valid[i] and not stop_prev[i] and np.linalg.norm(st["z"]) >= cfg.q:
                lr = cfg.r / k**cfg.step_exponent
                theta_hat[i] = st["theta"] - lr * st["z"]
                sigma_hat[i] = np.maximum(st["sigma"] - cfg.r_sigma * gs, cfg.sigma_min)
            else:
                theta_hat[i], sigma_hat[i] = st["theta"], st["sigma"]
                if valid[i]:
                    if not st["stop"] and st["k_fs"] is None:
                        st["k_fs"] = k - 1
                    st["stop"] = True
        cands = [
            dict(
                score=sent[i][2] + b,
                theta=sent[i][0],
                sigma=sent[i][1],
                y=sent[i][2],
                b=b,
                owner=i,
                it=k - 1,
            )
            for i in range(v)
            if valid[i]
        ]
        lex = lambda e: (e["score"], e["it"], e["owner"])
        if adjacency is None:  # Cloud update: ascending i, strict <
            for c in cands:
                if c["score"] < cloud["score"]:
                    cloud = c
            seen = [cloud] * v
        else:  # P2P: merge own candidate, then diam rounds of min over neighbours
            for c in cands:
                if c["score"] < views[c["owner"]]["score"]:
                    views[c["owner"]] = c
            adj = np.asarray(adjacency) | np.eye(v, dtype=bool)
            for _ in range(v):  # v - 1 >= diam rounds suffice and change nothing afterwards
                views = [min((views[j] for j in range(v) if adj[i, j]), key=lex) for i in range(v)]
            seen = views
        for i in range(v):  # learner-based fusion
            st, c = ls[i], seen[i]
            flag = stop_prev[i] if cfg.fusion_uses_prev_stop else st["stop"]
            ok = c["owner"] != i and c["y"] + c["b"] < min(st["y"] - b, st["zeta"]) and flag
            if ok and cfg.topology != "isolated":
                st["theta"], st["sigma"], st["zeta"], st["stop"] = (
                    c["theta"],
                    c["sigma"],
                    c["y"],
                    False,
                )
                st["adopt"].append(k)
            else:
                st["theta"], st["sigma"] = theta_hat[i], sigma_hat[i]
        trace.append(
            dict(
                theta=[s["theta"].copy() for s in ls],
                stop=[s["stop"] for s in ls],
                zeta=[s["zeta"] for s in ls],
                y=[s["y"] for s in ls],
                owner=[c["owner"] for c in seen],
                score=[c["score"] for c in seen],
            )
        )
    return ls, trace


BAD = syn.make_oracle(PROBLEM, N_Y, 0.025, fail_prob=0.1)  # 10% of the calls fail
RING = tuple(tuple((j - i) % 8 in (1, 7) for j in range(8)) for i in range(8))  # diam 4
CONFIGS = {
    "star": (CFG, ORACLE),
    "same_iter": (CFG._replace(fusion_uses_prev_stop=False), ORACLE),
    "ring": (CFG._replace(topology="graph", adjacency=RING), ORACLE),
    # b >= 0.5 at every k (a schedule 0.575 -> 0.506), and 10% of the oracle calls fail
    "big_bias": (CFG._replace(bias_schedule=((0, 5.0), (20, 4.4))), BAD),
}
N_SEEDS = 64


def _inputs(seed, v=8):
    k0, k1 = jax.random.split(jax.random.fold_in(jax.random.key(0), seed))
    return _theta0(k0, v), k1


@functools.cache
def _batch(name):
    """V = 8 runs on N_SEEDS seeds (one compilation per configuration)."""
    cfg, oracle = CONFIGS[name]

    def one(th0, root):
        return fg.run(th0, jnp.full((8, 1), 0.5), root, oracle, cfg)

    th0, roots = zip(*(_inputs(s) for s in range(N_SEEDS)))
    out = _jit_run(lambda *a: jax.lax.map(lambda b: one(*b), a), jnp.stack(th0), jnp.stack(roots))
    return jax.tree_util.tree_map(np.asarray, out)


@functools.cache
def _singles(name):
    """V = {i} runs (learner_ids = (i,)) for every i and seed: independent learners."""
    cfg, oracle = CONFIGS[name]

    def one(th, root, i):
        return fg.run(th[None], jnp.full((1, 1), 0.5), root, oracle, cfg, learner_ids=i[None])

    th0, roots = zip(*(_inputs(s) for s in range(N_SEEDS)))
    th = jnp.stack(th0).reshape(N_SEEDS * 8, 1)  # rows (seed, i)
    rt = jnp.repeat(jnp.stack(roots), 8, axis=0)
    ii = jnp.tile(jnp.arange(8), N_SEEDS)
    out = _jit_run(lambda *a: jax.lax.map(lambda b: one(*b), a), th, rt, ii)
    return jax.tree_util.tree_map(lambda a: np.asarray(a).reshape(N_SEEDS, 8, *a.shape[1:]), out)


def _row(tree, s):
    return jax.tree_util.tree_map(lambda a: a[s], tree)


def _compare(name, seed, ref_cfg=None):
    """The jitted run equals the Python reference (run with ``ref_cfg``) on one seed."""
    cfg, oracle = CONFIGS[name]
    cfg = cfg if ref_cfg is None else ref_cfg
    state, logs = _row(_batch(name), seed)
    th0, root = _inputs(seed)
    sg0 = np.full((8, 1), 0.5)
    ref, trace = reference(np.asarray(th0), sg0, root, oracle, cfg, tuple(range(8)), cfg.adjacency)
    theta_seq = np.concatenate([logs.theta_measured[1:], state.theta[None]])
    np.testing.assert_allclose(theta_seq, [t["theta"] for t in trace], rtol=1e-12, atol=1e-14)
    np.testing.assert_array_equal(logs.stop, [t["stop"] for t in trace])
    np.testing.assert_allclose(logs.zeta, [t["zeta"] for t in trace], rtol=1e-14)
    if cfg.topology == "graph":
        np.testing.assert_array_equal(logs.cloud_owner, [t["owner"] for t in trace])
    else:
        np.testing.assert_array_equal(logs.cloud_owner, [t["owner"][0] for t in trace])
        np.testing.assert_allclose(logs.cloud_score, [t["score"][0] for t in trace], rtol=1e-14)
    ref_y = np.array([t["y"] for t in trace])
    np.testing.assert_allclose(np.where(logs.nonfinite, ref_y, logs.y), ref_y, rtol=1e-14)
    np.testing.assert_allclose(state.y, [s["y"] for s in ref], rtol=1e-14)
    want_kfs = [-1 if s["k_fs"] is None else s["k_fs"] for s in ref]
    np.testing.assert_array_equal(state.k_fs, want_kfs)
    assert fg.derived(logs).adoptions == {i: ref[i]["adopt"] for i in range(8)}
    return sum(len(s["adopt"]) for s in ref)


@pytest.mark.parametrize("name", ["star", "same_iter", "ring"])
def test_run_matches_python_reference(x64, name):
    assert _compare(name, 0) >= 2  # the comparison covers the fusion branch


# ----------------------------------------------------------------------------------------------
# spec 5.1 item 5: invariants on many seeds


@pytest.mark.parametrize("name", ["star", "same_iter"])
def test_invariants_many_seeds(x64, name):
    cfg, _ = CONFIGS[name]
    state, logs = _batch(name)
    b_min = gen.hoeffding_bias(cfg.gamma, cfg.n_env)
    assert np.all(np.diff(logs.cloud_score, axis=1) <= 0)  # Cloud score non-increasing
    assert logs.adopt.sum() > 50
    theta_seq = np.concatenate([logs.theta_measured, state.theta[:, None]], axis=1)  # theta_0..K
    for s in range(N_SEEDS):
        stop_prev = np.concatenate([np.zeros((1, 8), bool), logs.stop[s, :-1]])
        zeta_prev = np.concatenate([np.ones((1, 8)), logs.zeta[s, :-1]])
        ks, ii = np.nonzero(logs.adopt[s])
        assert np.all(logs.zeta[s, ks, ii] < zeta_prev[ks, ii] - b_min)
        assert np.all(logs.cloud_owner[s, ks] != ii)
        if cfg.fusion_uses_prev_stop:
            assert np.all(stop_prev[ks, ii])
        # stopped learners keep theta, y, z until an adoption
        kk, jj = np.nonzero(stop_prev & ~logs.adopt[s])
        np.testing.assert_array_equal(theta_seq[s, kk + 1, jj], theta_seq[s, kk, jj])
        kk, jj = np.nonzero(stop_prev[1:])
        np.testing.assert_array_equal(logs.y[s, kk + 1, jj], logs.y[s, kk, jj])
        np.testing.assert_array_equal(logs.z_norm[s, kk + 1, jj], logs.z_norm[s, kk, jj])
        d = fg.derived(_row(logs, s))
        for i in range(8):
            ad = d.adoptions[i]
            assert len(ad) == state.n_adopt[s, i] <= gen.max_adoptions(b_min)  # Lemma 5.4.5
            if ad:  # (5.9): k_fs + 1 <= k_1 < ... < k_* <= k_ls
                assert d.k_fs[i] + 1 <= ad[0] and ad == sorted(set(ad))
                assert d.k_ls[i] is None or d.k_star[i] <= d.k_ls[i]
                if cfg.fusion_uses_prev_stop:  # Stop_{k-1}: the earliest adoption is k_fs + 2
                    assert ad[0] >= d.k_fs[i] + 2
            if d.k_fs[i] is not None:
                assert state.k_fs[s, i] == d.k_fs[i]
                np.testing.assert_array_equal(state.theta_fs[s, i], theta_seq[s, d.k_fs[i], i])


# ----------------------------------------------------------------------------------------------
# spec 5.1 items 6 and 7


def test_isolation_identity(x64):
    state8, logs8 = _batch("star")
    state1, logs1 = _singles("star")  # leading (seed, i), then V = 1
    assert state1.n_adopt.sum() == 0 and state8.n_adopt.sum() > 0
    n_checked = 0
    for s in range(N_SEEDS):
        for i in range(8):
            k_fs = state8.k_fs[s, i]
            assert k_fs == state1.k_fs[s, i, 0]
            upto = CFG.K if k_fs < 0 else min(k_fs + 2, CFG.K)  # theta_0 .. theta_{k_fs + 1}
            np.testing.assert_array_equal(
                logs8.theta_measured[s, :upto, i], logs1.theta_measured[s, i, :upto, 0]
            )
            if k_fs >= 0:  # V = {i}: theta_inf = theta_{k_fs}
                n_checked += state8.n_adopt[s, i] > 0
                np.testing.assert_array_equal(state1.theta[s, i], state1.theta_fs[s, i])
    assert n_checked >= 20  # learners that later adopted in the V = 8 run


def test_large_bias_means_independent_runs(x64):
    cfg, _ = CONFIGS["big_bias"]
    assert min(float(fg.bias(cfg, k)) for k in (1, 19, 20, cfg.K)) >= 0.5
    state, logs = _batch("big_bias")
    assert logs.adopt.sum() == 0 and logs.stop.sum() > 0
    assert logs.nonfinite[:2].sum() >= 5  # the failure branch is covered below
    # FedGen equals independent learners: the reference without fusion, learner by learner
    for seed in (0, 1):
        assert _compare("big_bias", seed, cfg._replace(topology="isolated")) == 0


def test_connected_ring_equals_star(x64):
    state, logs = _batch("star")
    state_g, logs_g = _batch("ring")
    np.testing.assert_array_equal(logs_g.theta_measured, logs.theta_measured)
    np.testing.assert_array_equal(logs_g.cloud_owner, np.repeat(logs.cloud_owner[..., None], 8, -1))
    np.testing.assert_array_equal(state_g.cloud.theta, np.repeat(state.cloud.theta[:, None], 8, 1))


def test_nonfinite_oracle_keeps_theta(x64):
    state, logs = _batch("big_bias")
    nf = logs.nonfinite
    assert nf.sum() > 100 and np.all(np.isfinite(state.theta))
    assert np.all(np.isnan(logs.y[nf])) and not np.any(logs.measured[nf])
    theta_seq = np.concatenate([logs.theta_measured, state.theta[:, None]], axis=1)
    ss, kk, ii = np.nonzero(nf)
    np.testing.assert_array_equal(theta_seq[ss, kk + 1, ii], theta_seq[ss, kk, ii])
    assert not np.any(logs.stop[nf])  # a failed call never stops the learner


def test_bias_schedule():
    cfg = fg.FedGenConfig(bias_scale=0.5, bias_schedule=((100, 0.01), (0, 1 / 7.5)))
    b0 = gen.hoeffding_bias(0.01, 10)
    np.testing.assert_allclose(float(fg.bias(cfg, 1)), b0 / 7.5, rtol=1e-6)
    np.testing.assert_allclose(float(fg.bias(cfg, 99)), b0 / 7.5, rtol=1e-6)
    np.testing.assert_allclose(float(fg.bias(cfg, 100)), b0 / 100, rtol=1e-6)
    np.testing.assert_allclose(float(fg.bias(cfg._replace(bias_schedule=()), 5)), b0 / 2, rtol=1e-6)


def test_stop_threshold_is_the_codes_formula():
    # q = 2 sqrt(n_theta) q_c; the code's 4.219 is 2 sqrt(420) 0.1029 (spec ch5 §2.4)
    assert fg.stop_threshold(420) == pytest.approx(4.219, abs=2e-3)
    assert fg.stop_threshold(1361) == pytest.approx(2 * math.sqrt(1361) * 0.1029)
    assert fg.stop_threshold(441, q_c=0.05) == pytest.approx(2 * 21 * 0.05)
    with pytest.raises(ValueError, match="n_theta"):
        fg.stop_threshold(0)
    with pytest.raises(ValueError, match="q_c"):
        fg.stop_threshold(10, q_c=-1.0)


def _noise_oracle(scale):
    """A noise-dominated gradient oracle: z ~ N(0, scale^2 I), as the NES estimate at theta_0."""

    def oracle(theta, sigma, key):
        z = scale * jax.random.normal(key, theta.shape, theta.dtype)
        one = jnp.ones((), theta.dtype)
        return fg.OracleOutput(one, z, jnp.zeros_like(z), one, jnp.ones((), bool))

    return oracle


@pytest.mark.parametrize("scaled", [True, False], ids=["sqrt-scaled q", "fixed q"])
def test_sqrt_scaled_threshold_makes_the_stop_rate_independent_of_n_theta(scaled):
    # 2000 learners, one iteration: the share that stops at its first measurement is
    # P(||z|| < q) = P(chi2(n_theta) < q^2 / scale^2); with per-coordinate noise scale = 2 q_c
    # the sqrt-scaled q puts q^2 / scale^2 = n_theta at the chi2 median for every n_theta
    scale, v = 2 * fg.Q_C_CODE, 2000
    rates = {}
    for n in (441, 1361):
        q = fg.stop_threshold(n) if scaled else fg.stop_threshold(441)
        cfg = fg.FedGenConfig(K=1, q=q, topology="isolated")
        theta0 = jnp.zeros((v, n))
        state, logs = jax.jit(fg.run, static_argnames=("oracle", "cfg"))(
            theta0, jnp.ones((v, n)), jax.random.PRNGKey(0), oracle=_noise_oracle(scale), cfg=cfg
        )
        rates[n] = float(np.mean(np.asarray(logs.newly_stopped[0])))
        if n == 441 or scaled:  # the chi2 median is ~n: about half stop when q^2 ~ n scale^2
            assert 0.4 < rates[n] < 0.6, rates
    if scaled:  # the binomial standard error of each rate is ~0.011
        assert abs(rates[441] - rates[1361]) < 0.06, rates
    else:  # the code's 441-parameter threshold on a 1361-parameter network: nobody stops
        assert rates[1361] < 0.01, rates


@pytest.mark.parametrize(
    "field,value",
    [
        ("gamma", 0.0),
        ("gamma", 1.0),
        ("gamma", 1.5),
        ("r", 0.0),
        ("step_exponent", 1.0),
        ("step_exponent", -0.1),
        ("K", 0),
        ("n_env", 0),
        ("q", -1.0),
        ("bias_schedule", ((1,),)),
        ("topology", "ring"),
        ("adjacency", ((True,),)),
    ],
)
def test_check_config_rejects(field, value):
    with pytest.raises(ValueError, match=field):
        fg.check_config(fg.FedGenConfig(**{field: value}))


def test_validation_errors():
    with pytest.raises(ValueError, match="sigma0"):
        fg.init(jnp.zeros((3, 2)), jnp.ones((3, 1)), CFG)
    with pytest.raises(ValueError, match="theta0"):
        fg.init(jnp.zeros(3), jnp.ones(3), CFG)
    with pytest.raises(ValueError, match="^sigma0: expected values > 0"):
        fg.init(jnp.zeros((3, 2)), jnp.full((3, 2), -0.3), CFG)
    disconnected = ((False, False), (False, False))
    with pytest.raises(ValueError, match="connected"):
        fg.check_config(CFG._replace(topology="graph", adjacency=disconnected))
    with pytest.raises(ValueError, match="adjacency"):
        fg.check_config(CFG._replace(topology="graph"))
    line = ((False, True), (True, False))
    with pytest.raises(ValueError, match="adjacency"):
        fg.init(jnp.zeros((3, 1)), jnp.ones((3, 1)), CFG._replace(topology="graph", adjacency=line))
    with pytest.raises(ValueError, match="learner_ids"):
        fg.run(jnp.zeros((3, 1)), jnp.ones((3, 1)), jax.random.key(0), ORACLE, CFG, (0, 1))


def test_diameter_matches_networkx():
    nx = pytest.importorskip("networkx")
    rng = np.random.default_rng(0)
    n_conn = 0
    for v in (1, 2, 3, 5, 8):
        for _ in range(20):
            a = rng.random((v, v)) < 0.4
            a = a | a.T | np.eye(v, dtype=bool)
            g = nx.from_numpy_array(a.astype(int))
            if nx.is_connected(g):
                n_conn += 1
                assert graphs.diameter(a) == nx.diameter(g)
            else:
                with pytest.raises(ValueError, match="connected"):
                    graphs.diameter(a)
    assert n_conn > 20


@pytest.mark.parametrize("topology", ["star", "graph"])
def test_a_nan_measurement_never_wins_the_cloud(topology):
    """An oracle that calls a NaN y finite: the NaN entry ranks last in the Cloud comparison
    (lexmin's rule), so the Cloud holds the best finite entry, never the NaN one (which used to
    win the star merge as an all-zero entry)."""

    def oracle(theta, sigma, key):
        one = jnp.ones((), theta.dtype)
        y = jnp.where(theta[0] == 0.0, jnp.nan, 0.1 * theta[0])  # learner 0: NaN
        return fg.OracleOutput(y, jnp.zeros_like(theta), jnp.zeros_like(theta), one, one > 0)

    theta0 = jnp.array([[0.0, 1.0], [5.0, 1.0], [3.0, 1.0]])
    cfg = fg.FedGenConfig(K=1, n_env=10, topology=topology)
    if topology == "graph":
        cfg = cfg._replace(adjacency=tuple(tuple(True for _ in range(3)) for _ in range(3)))
    state, _ = fg.run(theta0, jnp.ones_like(theta0), jax.random.PRNGKey(0), oracle, cfg)
    owner, y = np.asarray(state.cloud.owner), np.asarray(state.cloud.y)
    assert np.all(owner == 2) and np.allclose(y, 0.3)  # the smaller finite y (0.3 < 0.5)
