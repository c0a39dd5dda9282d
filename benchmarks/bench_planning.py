"""Path safety / GP-PRM benchmark (seed 2, Sec. 7.2 setting: the "fig2b" scenario).

Problem: the implicit-surface GP of ``scenarios.fig2_scenarios()[0]`` (A.4.1 hyper-parameters:
sigma_g^2 0.5, l 0.08, noise std 0.1), a 100-vertex farthest-point roadmap with k_NN = 5
(about 280 distinct edges), Algorithm 1 with eps = 0.01, N = 3000 and 64 candidates per edge.

Ours: ``prm.evaluate_paths`` on all edges at once (float64): the screen of
``planning.screen`` (an exact marginal certificate with a local variance bound), then one
triangular solve for the posteriors of the remaining edges and the adaptive loop per edge.

Peers, both NumPy float64 and run edge by edge (the paper's own setup was NumPy on a laptop):
(a) ``numpy_path_safety.adaptive``: the same estimator and the same loop (sequential exact
conditioning, the marginal certificate on the exact variances, but no local screen), checked to
give the same probabilities as ours on the same normals before timing; (b)
``numpy_path_safety.direct``: Algorithm 1 read literally, fresh joint samples of all candidates in
every iteration.

Row (iv), edges per second at equal standard error: every contender evaluates every edge with
the samples it needs for a standard error of at most ``TARGET_SE`` there. The literal NumPy
Algorithm 1 (indicator, binomial error) needs ``p (1 - p) / TARGET_SE^2`` samples (p of the
paper estimator on that edge); ours (``BEST``: Genz's truncated draws with randomized Sobol
normals) doubles each edge's N, from ``N_MIN`` in powers of 2, until its own reported standard
error is below the target, and is then timed warm on the edges grouped by N (one call per N; the
screen only in the ``N_MIN`` call, whose certified edges never need more).

Row (iii) times roadmap creation plus waypoint planning (Algorithm 3) from start to goal
against the paper's Table A.1 (7.8 s + 51 s for Fig. 2b on an i7-6500U laptop): a ratio of
absolute times on different machines, shown for scale only.

Table A.1's own ratios (equidistant over adaptive), both evaluators in NumPy as in the paper:
creation over the roadmap's edges, edge by edge, and planning over Algorithm 3's candidate
paths (``prm_graph.waypoint_candidates``), path by path.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from benchmarks import median_time, row
from benchmarks import numpy_path_safety as ref
from safejax.planning import prm, prm_graph, scenarios, surface
from safejax.planning.options import EstimatorOptions

OPTS = EstimatorOptions(eps=0.01, n_samples=3000, num_candidates=64, max_points=64)
TARGET_SE = 0.002  # row (iv): the standard error every contender reaches on every edge
BEST = dict(estimator="genz", qmc=True, replicas=8)  # our lowest-variance option
N_MIN, N_MAX = 64, 2**16
PAPER_FIG2B_S = 7.8 + 51.0  # Table A.1, adaptive creation + planning


def _problem(n_vertices=100, k_nn=5, seed=0):
    sc = scenarios.fig2_scenarios()[0]
    X, z = scenarios.scenario_data(sc, seed)
    post = surface.fit_surface(sc.model, X, z)
    pool = np.random.default_rng(seed).uniform(0, 1, (4000, 2))
    pool = pool[np.asarray(surface.posterior_mean(post, pool)) > 0]
    V = pool[prm.farthest_point_sampling(pool, n_vertices)]
    pairs = prm_graph.knn_pairs(V, k_nn)
    segs = np.stack([V[pairs[:, 0]], V[pairs[:, 1]]], axis=1)
    k = sc.model.kernel
    model = ref.NumpyGP(X, z, k.variance, k.lengthscale, sc.model.noise_var)
    return sc, post, pool, segs, pairs[:, 0] * n_vertices + pairs[:, 1], model


def _normals(key, edge_id, K, N):
    """The normals ours draws for an edge: the end points from their own key (adaptive_orthant)."""
    k_init, k_rest = jax.random.split(jax.random.fold_in(key, edge_id))
    E = np.asarray(jax.random.normal(k_rest, (N, K), jnp.float32), np.float64)
    ends = np.asarray(jax.random.normal(k_init, (N, 2), jnp.float32), np.float64)
    return E, ends


def run(quick: bool = False) -> list[dict]:
    with jax.enable_x64(True):
        return _run(quick)


def _run(quick: bool) -> list[dict]:
    sc, post, pool, segs, ids, model = _problem()
    key = jax.random.PRNGKey(0)
    K, N, eps = OPTS.num_candidates, OPTS.n_samples, OPTS.eps
    ours = prm.evaluate_paths(key, post, segs, ids=ids, options=OPTS)
    p_ours = np.asarray(ours.prob)
    # parity on the same normals (a few edges, including some that run the loop)
    risky = np.flatnonzero(np.asarray(ours.n_points) > 2)[:4].tolist()
    for e in risky + [0, 1, 2]:
        E, ends = _normals(key, int(ids[e]), K, N)
        p, order, _ = ref.edge_safety(model, segs[e, 0], segs[e, 1], E, eps, E_ends=ends)
        if abs(p - p_ours[e]) > 1e-9 or len(order) != int(ours.n_points[e]):
            raise AssertionError(f"edge {e}: numpy reference {p} ({len(order)} points) != ours")

    n_edges = len(segs)
    reps = 2 if quick else 5
    t_ours = median_time(
        lambda: prm.evaluate_paths(key, post, segs, ids=ids, options=OPTS).prob, reps
    )
    sub = n_edges if not quick else min(n_edges, 80)  # the NumPy loops on a subset when quick

    def numpy_seq():  # timed with NumPy's own generator (the parity check above used ours)
        rng = np.random.default_rng(0)
        for e in range(sub):
            ref.edge_safety_rng(model, segs[e, 0], segs[e, 1], rng, K, N, eps)

    def numpy_direct():
        rng = np.random.default_rng(0)
        for e in range(sub):
            mean, cov = model.joint(ref.edge_points(segs[e, 0], segs[e, 1], K))
            ref.direct(mean, cov, rng, N, eps)

    def numpy_equidistant():  # the Table A.1 baseline, edge by edge
        rng = np.random.default_rng(0)
        for e in range(sub):
            ref.until_indefinite(model, segs[e, 0], segs[e, 1], rng, N)

    t_seq = median_time(numpy_seq, 1 if quick else 2) * n_edges / sub
    t_dir = median_time(numpy_direct, 1) * n_edges / sub
    t_equi = median_time(numpy_equidistant, 1) * n_edges / sub
    case = f"{n_edges} edges, K={K}, N={N}"
    rows = [
        row("edge_safety", case, t_ours, "numpy same algorithm (edge by edge)", t_seq),
        row("edge_safety", case, t_ours, "numpy literal Alg. 1 (edge by edge)", t_dir),
        # Table A.1's creation ratio in the paper's own setting: both evaluators in NumPy
        row(
            "creation_equidistant_vs_adaptive_numpy",
            f"{n_edges} roadmap edges, N={N}, both NumPy edge by edge",
            t_seq,
            "numpy equidistant until indefinite (Table A.1 baseline)",
            t_equi,
        ),
    ]

    rows.append(_equal_se_row(key, post, segs, ids, model, p_ours, sub, quick))

    def creation_and_planning():
        rm = prm.build(key, post, pool, n_vertices=100, k_nn=5, p_min=0.7, options=OPTS)
        plan_opts = EstimatorOptions(eps=eps, n_samples=N)
        plan = prm.plan_waypoint(key, post, rm, sc.start, sc.goal, options=plan_opts)
        return plan.p

    creation_and_planning()
    t_total = median_time(creation_and_planning, reps)
    rows.append(
        row("gp_prm_fig2b", "create + plan, n_V=100", t_total, "paper Table A.1", PAPER_FIG2B_S)
    )
    rows.append(_planning_numpy_row(key, post, pool, sc, model, quick))
    return rows


def _planning_numpy_row(key, post, pool, sc, model, quick):
    """Table A.1's planning ratio in the paper's own setting: Algorithm 3's candidate paths on
    the roadmap, each scored in NumPy by Algorithm 1 (``prm.PATH_CANDIDATES`` candidates) and by
    the equidistant baseline until indefinite, path by path."""
    rm = prm.build(key, post, pool, n_vertices=100, k_nn=5, p_min=0.7, options=OPTS)
    cands = prm_graph.waypoint_candidates(rm, sc.start, sc.goal)
    polys = [np.asarray(rm.vertices)[c] for c in cands]
    sub = polys if not quick else polys[:8]
    K, N, eps = prm.PATH_CANDIDATES, OPTS.n_samples, OPTS.eps

    def adaptive():
        rng = np.random.default_rng(0)
        for P in sub:
            ref.path_safety_rng(model, P, rng, K, N, eps)

    def equidistant():
        rng = np.random.default_rng(0)
        for P in sub:
            ref.path_until_indefinite(model, P, rng, N)

    scale = len(polys) / len(sub)
    t_ad = median_time(adaptive, 1) * scale
    t_eq = median_time(equidistant, 1) * scale
    return row(
        "planning_equidistant_vs_adaptive_numpy",
        f"{len(polys)} Algorithm 3 candidate paths, K={K}, N={N}, both NumPy path by path",
        t_ad,
        "numpy equidistant until indefinite (Table A.1 baseline)",
        t_eq,
    )


def _equal_se_row(key, post, segs, ids, model, p_paper, sub, quick):
    """Row (iv) (module doc): edges per second when both reach ``TARGET_SE`` on every edge."""
    n_edges = len(segs)
    opts = OPTS._replace(**BEST)
    n_ours = np.full(n_edges, N_MIN)

    def groups():
        return {int(n): np.flatnonzero(n_ours == n) for n in np.unique(n_ours)}

    def evaluate():
        out = np.zeros(n_edges)
        for n, idx in groups().items():
            # an edge that needs more than N_MIN samples is one the screen does not certify
            kw = opts._replace(n_samples=n, screen=bool(n == N_MIN))
            out[idx] = np.asarray(
                prm.evaluate_paths(key, post, segs[idx], ids=ids[idx], options=kw).stderr
            )
        return out

    se = evaluate()
    while np.any((se > TARGET_SE) & (n_ours < N_MAX)):
        n_ours = np.where(se > TARGET_SE, np.minimum(2 * n_ours, N_MAX), n_ours)
        se = evaluate()
    t_ours = median_time(evaluate, 2 if quick else 5)
    var = np.clip(p_paper * (1.0 - p_paper), 0.0, None)
    n_lit = np.clip(np.ceil(var / TARGET_SE**2), N_MIN, N_MAX).astype(int)

    def numpy_direct():
        rng = np.random.default_rng(0)
        for e in range(sub):
            mean, cov = model.joint(ref.edge_points(segs[e, 0], segs[e, 1], OPTS.num_candidates))
            ref.direct(mean, cov, rng, int(n_lit[e]), OPTS.eps)

    t_dir = median_time(numpy_direct, 1) * n_edges / sub
    case = (
        f"{n_edges} edges at SE <= {TARGET_SE}: ours Genz + RQMC, median N {int(np.median(n_ours))}"
        f" (max {int(n_ours.max())}, worst SE {se.max():.2g}); literal N median "
        f"{int(np.median(n_lit))} (max {int(n_lit.max())})"
    )
    return row("edges_per_s_equal_se", case, t_ours, "numpy literal Alg. 1 at its own N", t_dir)
