"""The Sec. 7.1 thin-obstacle reproduction (seed 2), reduced: the synthetic dip of spec §5 C.14,
the method ordering on the GP crossing (against a NumPy transcription of the GP mean) and a small
GP-PRM (n_V 30, N 500) whose wall-crossing edges are recounted with a brute-force slab test."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from experiments.framework.config import build_config
from experiments.seed2_thin_obstacle import problem as exp
from experiments.seed2_thin_obstacle import report as rep
from experiments.seed2_thin_obstacle.run import mean_minimum, synthetic_row
from safejax.planning import path_safety as ps
from safejax.planning import prm, prm_graph
from safejax.planning.options import EstimatorOptions

SMALL = exp.Config(
    n_vertices=30,
    options=EstimatorOptions(eps=0.01, n_samples=500, max_points=32),
    pool_size=1000,
    edge_candidates=64,
    path_candidates=256,
    edge_capacity=96,
    path_capacity=256,
    n_offsets=4,
    synthetic_candidates=301,
)


@pytest.fixture(scope="module")
def model():
    with jax.enable_x64(True):
        yield exp.problem(SMALL)


def _numpy_mean(X, z, P):
    """Posterior mean of the THIN_OBSTACLE GP, transcribed: k(P, X) (K + s^2 I)^-1 z."""
    sq = lambda A, B: np.sum((A[:, None] - B[None]) ** 2, axis=-1)  # noqa: E731
    K = 0.5 * np.exp(-sq(X, X) / (2 * 0.05**2)) + 0.01**2 * np.eye(len(X))
    return 0.5 * np.exp(-sq(P, X) / (2 * 0.05**2)) @ np.linalg.solve(K, z)


def test_synthetic_dip(x64):
    # hand-worked: coarse points are >= 0.006 from the dip centre, so their means are
    # >= 0.3 - 0.4 exp(-2) = 0.246, 12 sd above 0: the grid misses the dip and xi = 1
    t, mean, _ = exp.synthetic_equidistant(SMALL, SMALL.coarse_spacing)
    assert t.shape == (51,) and float(jnp.min(mean)) >= 0.3 - 0.4 * np.exp(-2.0) - 1e-12
    key = jax.random.PRNGKey(0)
    rows = {m: synthetic_row(SMALL, key, m) for m in exp.METHODS}
    assert rows["coarse"][0] > 0.9 and rows["coarse"][1] == 51
    assert rows["fine"][0] < 0.05 and rows["fine"][1] == 101
    p, m, s = rows["adaptive"]
    assert p < 0.05 and m <= 5
    assert np.nanmin(np.abs(s - exp.SYNTHETIC["centre"])) < exp.SYNTHETIC["width"]


def test_crossing_ordering_and_numpy_mean(model, x64):
    sc, X, z, post, _ = model
    a, b = sc.crossing
    L = float(np.linalg.norm(b - a))
    # the coarse grid's own points all have a positive mean; a dense probe finds the dip
    m = int(np.ceil(L / SMALL.coarse_spacing - 1e-9)) + 1
    coarse_pts = a + np.linspace(0, 1, m)[:, None] * (b - a)
    dense = a + np.linspace(0, 1, 4001)[:, None] * (b - a)
    assert np.min(_numpy_mean(X, z, coarse_pts)) > 0
    assert np.min(_numpy_mean(X, z, dense)) < 0
    res = {
        meth: ps.path_safety(
            jax.random.PRNGKey(1), post, jnp.asarray(sc.crossing),
            exp.options(SMALL, meth, "crossing"),
        )
        for meth in exp.METHODS
    }  # fmt: skip
    assert int(res["coarse"].n_points) == m
    assert float(res["coarse"].prob) > SMALL.p_min > float(res["fine"].prob)
    assert float(res["adaptive"].prob) < SMALL.p_min
    assert int(res["adaptive"].n_points) < int(res["fine"].n_points)


def _slab_hits(lo, hi, A, B):
    """Brute force: does segment A->B meet the closed box [lo, hi]? (Liang-Barsky on t in [0,1])."""
    out = []
    for a, b in zip(A, B, strict=True):
        t0, t1, d = 0.0, 1.0, b - a
        for k in (0, 1):
            if abs(d[k]) < 1e-15:
                if not lo[k] <= a[k] <= hi[k]:
                    t0, t1 = 1.0, 0.0
                continue
            u, v = sorted(((lo[k] - a[k]) / d[k], (hi[k] - a[k]) / d[k]))
            t0, t1 = max(t0, u), min(t1, v)
        out.append(t0 <= t1)
    return np.asarray(out)


def test_small_roadmap_coarse_keeps_visible_wall_edges_adaptive_none(model, x64):
    sc, X, z, post, pool = model
    key = jax.random.PRNGKey(2)
    V = pool[prm.farthest_point_sampling(pool, SMALL.n_vertices)]
    pairs = prm_graph.knn_pairs(V, SMALL.k_nn)
    A, B = V[pairs[:, 0]], V[pairs[:, 1]]
    lo, hi = np.asarray(sc.obstacles.lo), np.asarray(sc.obstacles.hi)
    collides = np.any([_slab_hits(lo[i], hi[i], A, B) for i in range(len(lo))], axis=0)
    mean_min = mean_minimum(post, np.stack([A, B], axis=1))
    probe = np.linspace(0, 1, 801)
    for e in np.flatnonzero(collides)[:5]:  # the dense probe agrees with the NumPy GP mean
        P = A[e] + probe[:, None] * (B[e] - A[e])
        assert mean_min[e] == pytest.approx(np.min(_numpy_mean(X, z, P)), abs=0.02)
    counts = {}
    for meth in ("coarse", "adaptive"):
        rm = prm.build(
            key, post, pool, n_vertices=SMALL.n_vertices, k_nn=SMALL.k_nn, p_min=SMALL.p_min,
            options=exp.options(SMALL, meth, "edge"),
        )  # fmt: skip
        np.testing.assert_array_equal(rm.evaluated["pairs"], pairs)
        counts[meth] = rep.wall_crossing_counts(
            {"p": rm.evaluated["p"], "collides": collides, "mean_min": mean_min}, SMALL.p_min
        )
        if meth == "adaptive":
            n_pts = rm.evaluated["n_points"]
    # the GP wall has no gap: every pair through the true wall sees a negative mean on it
    assert collides.sum() >= 3 and np.all(mean_min[collides] < 0)
    assert counts["coarse"][1] >= 1  # coarse keeps an edge through the GP-visible wall
    assert counts["adaptive"][0] == 0  # adaptive keeps no wall-crossing edge at all
    # Algorithm 1 needs more than its two end points only near the wall
    assert np.all(n_pts[~collides & (mean_min > 0.3)] == 2)


def test_wall_crossing_counts_hand_worked():
    rm = {
        "p": np.array([0.9, 0.9, 0.5, 0.95, 0.8]),
        "collides": np.array([True, True, True, False, True]),
        "mean_min": np.array([-0.1, 0.05, -0.2, 0.4, 0.0]),
    }
    # kept (p > 0.7): 0, 1, 3, 4; crossing: 0, 1, 4; GP mean < 0: only 0
    assert rep.wall_crossing_counts(rm, 0.7) == (3, 1, 2)


def test_offset_family_geometry():
    fam = exp.offset_family(SMALL, np.array([[0.4, 0.45], [0.6, 0.45]]))
    assert fam.shape == (4, 2, 2)
    np.testing.assert_allclose(fam[:, 0, 1], [0.3, 0.4166666666666667, 0.5333333333333333, 0.65])
    np.testing.assert_allclose(fam[:, 0, 0], 0.4 + 0.012 * np.arange(4) / 4)
    np.testing.assert_allclose(fam[:, 1, 0] - fam[:, 0, 0], 0.2)


@pytest.mark.parametrize(
    "bad",
    [
        {"fine_spacing": 0.02},
        {"options.eps": 0.0},
        {"n_vertices": 5, "k_nn": 10},
        {"options.max_points": 1},
        {"options.spacing": 0.01},
    ],
)
def test_config_range_checks(bad):
    key = next(k for k in bad if k != "k_nn")
    with pytest.raises(ValueError, match=f"^{key}:"):
        build_config(exp.Config, bad)


def test_fits_capacity_hand_worked():
    """The planned path's capacity check (``fits_capacity``, run on every equidistant chunk): fine
    holds ``path_capacity`` points at ``fine_spacing``; coarse ``ceil(path_capacity * fine /
    coarse)`` (at least 4) at ``coarse_spacing``; adaptive always fits."""
    fine = (SMALL.path_capacity - 1) * SMALL.fine_spacing
    n_coarse = max(4, int(np.ceil(SMALL.path_capacity * SMALL.fine_spacing / SMALL.coarse_spacing)))
    coarse = (n_coarse - 1) * SMALL.coarse_spacing
    for method, limit in (("fine", fine), ("coarse", coarse)):
        assert exp.fits_capacity(SMALL, method, 0.999 * limit)
        assert not exp.fits_capacity(SMALL, method, 1.001 * limit)
    assert exp.fits_capacity(SMALL, "adaptive", 1e6)
