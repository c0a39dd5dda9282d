"""The example scripts and the README's environment snippets run in seconds and produce the
numbers they claim."""

import importlib.util
import re
import sys
from pathlib import Path

import jax
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"


def _load(name):
    spec = importlib.util.spec_from_file_location(f"examples.{name}", EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses (flax modules) look their module up there
    spec.loader.exec_module(mod)
    return mod


def test_gp_fit_recovers_sine_and_noise(tmp_path):
    out = _load("gp_fit").main(tmp_path / "fit.png")
    assert out["rmse"] < 0.15  # noise std is 0.2
    assert out["inside_2sigma"] > 0.9
    assert 0.02 < out["noise_var"] < 0.08  # true noise variance 0.04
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


def test_ppo_on_the_gymnax_acrobot_learns():
    mod = _load("ppo_acrobot")
    out = mod.main(mod.Config(num_updates=30))
    # a random policy soon takes the unsafe torque near the bottom (return < 1); PPO learns to
    # avoid it and to swing (reward y + 2 grows with the tip height)
    assert out["first"] < 2.0 and out["last"] > 5.0 and out["last"] > 4 * out["first"]


def _readme_blocks(section):
    text = (ROOT / "README.md").read_text()
    body = text.split(f"## {section}\n", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```python\n(.*?)```", body, flags=re.S)


def test_readme_environment_snippets_run_as_written():
    gymnax_block, brax_block = _readme_blocks("Environments")
    ns = {}
    exec(compile(gymnax_block, "README gymnax snippet", "exec"), ns)
    assert ns["obs"].shape == (64, 6) and ns["reward"].shape == (64,)
    assert np.all(np.asarray(ns["info"]["cost"]) >= 0) and ns["info"]["cost"].shape == (64,)
    assert len(set(np.asarray(ns["tasks"].m1).round(4).tolist())) == 64  # 64 distinct tasks
    ns = {}
    exec(compile(brax_block, "README brax snippet", "exec"), ns)
    reward = np.asarray(ns["state"].reward)
    assert reward.shape == (256,) and np.all(np.abs(reward) <= 0.76 + 10)  # 1 s at <= 0.76 m/s
    assert np.isfinite(float(ns["metrics"]["eval/episode_reward"]))
