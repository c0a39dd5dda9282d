"""The Fig. 4.3 reproduction (ch. 4 safe grid vs safe region), reduced: p = 4, an 8 x 8 region
lattice and a 10 s horizon through the runner; hand checks of the nearest-cell table, the heading
cells and the rollout mechanics."""

import dataclasses
import json
import math

import jax.numpy as jnp
import numpy as np
import pytest

from experiments.ch4_safe_grid import problem as sg
from experiments.ch4_safe_grid.run import frozen_plan, nearest_table, run_rollouts
from experiments.framework.config import build_config
from safejax.dslap import al
from safejax.dslap import grid as _grid
from safejax.envs import zermelo
from tests.experiments._run import reduced_run, saved_arrays

SMALL = {"p": 4, "n_region": 8, "t_roll": 10, "batch": 512}


run = reduced_run("ch4_safe_grid", SMALL)
arrays = saved_arrays()


def _safe_label(status):
    # hand transcription: 2 = obstacle, 4 = left the domain; everything else is safe
    return (status != 2) & (status != 4)


def test_metrics_match_the_arrays(run, arrays):
    met = json.loads((run.out / "metrics.json").read_text())
    for key in ("grid_in_region_fraction", "region_coverage", "safe_grid_cells"):
        assert key in met
    assert set(met["per_heading"]) == {"0", "pi/2", "-pi/2", "pi"}
    gs, gst, rst = arrays["grid_safe"], arrays["grid_status"], arrays["region_status"]
    assert gs.shape == (4, 17, 17) and rst.shape == (4, 8, 8)
    # C13: every safe grid state's rollout neither hits the obstacle nor leaves the domain
    assert met["grid_in_region_fraction"] == 1.0
    assert np.all(_safe_label(gst)[gs])
    assert met["safe_grid_cells"] == int(gs.sum()) > 0
    assert met["safe_region_cells"] == int(_safe_label(rst).sum())
    cov = (gs.sum() / gs.size) / (_safe_label(rst).sum() / rst.size)
    assert met["region_coverage"] == pytest.approx(cov)
    # C20: the grid is conservative (an area ratio of two lattices, so not a subset relation)
    assert 0 < met["region_coverage"] <= 1
    for c, h in enumerate(("0", "pi/2", "-pi/2", "pi")):
        ph = met["per_heading"][h]
        assert ph["safe_grid_cells"] == int(gs[c].sum())
        assert ph["safe_region_cells"] == int(_safe_label(rst[c]).sum())
    # grid positions inside the closed obstacle [47.5, 52.5] x [45, 55] (spacing 6.25 m: the
    # cell (8, 8) at (50, 50)) start as collisions and are never safe
    assert np.all(gst[:, 8, 8] == 2) and not gs[:, 8, 8].any()
    assert met["arrival_time_s"]["region"]["n"] == int(np.sum(rst == 1))
    assert (run.out / "safe_grid_vs_region.png").exists()
    report = (run.out / "report.md").read_text()
    n = met["safe_grid_cells"]
    row = f"| safe grid strictly inside the safe region | yes (Fig. 4.3) | 1 ({n} / {n} safe grid"
    assert row in report


def test_heading_cells(arrays):
    # p = 4: 32 heading cells of pi / 16 from -pi; theta = pi is the cell of -pi
    assert list(arrays["heading_index"]) == [16, 24, 8, 0]


def _brute_nearest(shape, safe, q):
    """Python transcription: integer Chebyshev distance with heading wrap, first flat index."""
    best, arg = None, -1
    for flat, c in enumerate(np.ndindex(*shape)):
        if not safe[c]:
            continue
        dk = abs(c[2] - q[2])
        d = max(abs(c[0] - q[0]), abs(c[1] - q[1]), min(dk, shape[2] - dk))
        if best is None or d < best:
            best, arg = d, flat
    return arg


def test_nearest_table_hand_case(x64):
    g = _grid.make_grid(2)  # 5 x 5 x 8
    safe = np.zeros(g.shape, bool)
    safe[0, 0, 7] = True  # reached from heading 0 through the wrap
    safe[4, 4, 3] = True
    safe[2, 0, 0] = True
    table = nearest_table(g, safe, chunk=7)
    # hand values: (0, 0, 0) is one wrap step from (0, 0, 7); (4, 4, 4) one step from (4, 4, 3);
    # (1, 0, 0) is at distance 1 from both (0, 0, 7) and (2, 0, 0): the lower flat index wins
    flat = np.ravel_multi_index
    assert table[flat((0, 0, 0), g.shape)] == flat((0, 0, 7), g.shape)
    assert table[flat((4, 4, 4), g.shape)] == flat((4, 4, 3), g.shape)
    assert table[flat((1, 0, 0), g.shape)] == flat((0, 0, 7), g.shape)
    for q in np.ndindex(*g.shape):
        assert table[flat(q, g.shape)] == _brute_nearest(g.shape, safe, q)
    assert np.all(nearest_table(g, np.zeros(g.shape, bool)) == -1)


def test_nearest_table_equals_al_nearest_safe_on_grid_states(run, x64):
    config = sg.Config(**SMALL)
    plan = frozen_plan(config)
    g = _grid.make_grid(config.p)
    safe = plan["safe"]
    pts = np.asarray(_grid.points(g)).reshape(-1, 3)
    rng = np.random.default_rng(0)
    cells = np.concatenate(
        [rng.choice(np.flatnonzero(~safe.ravel()), 12), rng.choice(np.flatnonzero(safe), 4)]
    )
    u = np.asarray(config.planner.controls)
    for cell in cells:
        idx, _ = al.nearest_safe(g, jnp.asarray(safe), jnp.asarray(pts[cell]))
        want = int(np.ravel_multi_index(tuple(np.asarray(idx)), g.shape))
        assert plan["nearest"][cell] == want
        assert plan["hold"].ravel()[cell] == u[plan["policy"].ravel()[want]]


def test_rollouts_by_hand(x64):
    # a plan that holds "straight ahead" everywhere, on refilled slots (batch 2 for 4 rollouts)
    config = sg.Config(p=3, t_roll=4.0, batch=2)
    g = _grid.make_grid(3)
    plan = {"hold": np.zeros(g.shape), "safe": np.ones(g.shape, bool)}
    x0 = [
        (80.0, 30.0, -math.pi / 2),  # south towards the goal disk (80, 20), r_G = 6
        (95.0, 50.0, 0.0),  # east towards the border x = 100
        (30.0, 50.0, math.pi / 2),  # nothing within 4 s: still under way at the horizon
        (50.0, 50.0, 0.0),  # inside the obstacle: decided at once
    ]
    long = run_rollouts(dataclasses.replace(config, t_roll=12.0), plan, np.asarray(x0[:2]))
    short = run_rollouts(config, plan, np.asarray(x0))
    v, w = 0.5, 0.1  # boat speed, mean wind r_w v (the field varies by 0.01 m/s around it)
    # (w t)^2 + (10 - v t)^2 = 6^2 -> 0.26 t^2 - 10 t + 64 = 0
    t_goal = (10 - math.sqrt(100 - 4 * 0.26 * 64)) / (2 * 0.26)
    assert list(long["status"]) == [zermelo.ARRIVED, zermelo.EXIT]
    assert long["time"][0] == pytest.approx(t_goal, abs=0.4)
    assert long["time"][1] == pytest.approx(5.0 / (v + w), abs=0.6)
    # decisions every eps = 2 s up to the event (t = 0, 2, 4, 6, 8); the plan is all safe
    assert list(long["decisions"]) == [5, 5] and not long["approx"].any()
    assert list(short["status"]) == [0, 0, 0, zermelo.OBSTACLE]
    assert list(short["decisions"]) == [2, 2, 2, 0]


def test_bad_config_values():
    bads = ({"planner.method": "nope"}, {"planner.exit_rule": "box"}, {"t_roll": 3.0}, {"p": 2})
    for bad in bads + ({"n_region": 1}, {"r_w": 0.0}):
        with pytest.raises(ValueError, match=f"^{next(iter(bad))}"):
            build_config(sg.Config, bad)
