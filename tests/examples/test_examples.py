"""The example scripts run in seconds and produce the numbers they claim."""

import importlib.util
from pathlib import Path

import jax
import numpy as np

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_gp_fit_recovers_sine_and_noise(tmp_path):
    out = _load("gp_fit").main(tmp_path / "fit.png")
    assert out["rmse"] < 0.15  # noise std is 0.2
    assert out["inside_2sigma"] > 0.9
    assert 0.02 < out["noise"] < 0.08  # true noise variance 0.04
    assert (tmp_path / "fit.png").stat().st_size > 1000


def test_lidgpr_16_agents_fusion_helps():
    out = _load("lidgpr_16_agents").main(num_agents=16, T=30)
    assert out["mse_lidgpr_nn"] < out["mse_agent_nn"]


def test_seed_sweep_vmap_equals_loop():
    mod = _load("seed_sweep")
    out = mod.main(num_seeds=4)
    keys = jax.random.split(jax.random.key(0), 4)
    for i in range(4):
        fused, agent = mod.run(keys[i])
        np.testing.assert_allclose(out["mse_fused"][i], fused, rtol=1e-5)
        np.testing.assert_allclose(out["mse_agent"][i], agent, rtol=1e-5)
    # fusion never makes the printed-weight variance larger; the error moves little
    assert np.all(np.asarray(out["mse_fused"]) <= np.asarray(out["mse_agent"]) + 1e-3)


def test_gp_prm_plans_around_the_discs():
    out = _load("gp_prm").main(n_vertices=40)
    assert out["edges"] > 20
    assert out["plan_p"] > 0.7 and not out["plan_collides"]
    assert out["straight_p"] < 0.05 and out["straight_points"] >= 3  # the line hits a disc
