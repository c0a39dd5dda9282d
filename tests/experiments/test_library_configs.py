"""The library configs the reproductions build from their quick configs: written out here by
hand from the flat keys the configs had before they nested the library configs (``K: 60``,
``ftlpp_sigma0: 1e-3``, ...), so a run builds exactly the programs it built then."""

from __future__ import annotations

import pytest

from experiments.framework.config import ConfigError, build_config, config_to_dict, configs_dir
from experiments.framework.registry import prepare
from safejax.dslap.config import Config as PlannerConfig
from safejax.lidgpr import LiDGPRConfig
from safejax.planning.options import EstimatorOptions
from safejax.rl.adapt import AdaptConfig
from safejax.rl.fedgen import FedGenConfig
from safejax.rl.ftlpp import FTLPPConfig, Revisit
from safejax.rl.meta_baselines.ftml import FTMLConfig
from safejax.rl.meta_baselines.meta_srl import MetaSRLConfig
from safejax.rl.meta_zermelo import boat_config


def _quick(name: str):
    return prepare(name, quick=True).config


def _ftlpp(adapt, n_eval, capacity, **kw):
    """Alg. 11's settings as the copy method built them: every field written out."""
    values = dict(
        hidden=(128, 128),
        q_hidden=(128, 128, 128),
        lr_v=1e-3,
        lr_q=1e-3,
        lr_zeta=1e-3,
        nu=0.01,
        gamma_meta=0.8,
        n_grad=5,
        n_samples=4,
        alpha0=3e-3,
        sigma0=0.3,
        n_eval=n_eval,
        capacity=capacity,
        adapt=adapt,
        adapt_steps=1,
        execution="masked",
        revisit=None,
    )
    return FTLPPConfig(**{**values, **kw})


def test_ch6_frozen_lake_quick():
    """``train_seeds: 2, K: 100, n_test: 20``: every method's settings at the old defaults."""
    from experiments._ch6.protocol import runs

    config = _quick("ch6_frozen_lake")
    adapt = AdaptConfig(rule="tabular", episodes=5, lr=0.03, critic_lr=0.3, cost_limit=0.3)
    assert config.adapt == adapt
    assert config.ftlpp == _ftlpp(adapt, 5, 100)
    ftml = FTMLConfig(adapt, 1, 5, n_meta=5, meta_batch=5, n_in=5, n_out=5, meta_lr=1e-2)
    assert config.ftml == ftml._replace(capacity=100)
    assert config.meta_srl == MetaSRLConfig(adapt, 1, 5, "visitation")
    assert config.revisit == Revisit(tasks=50, epochs=5)
    names = ["masked_ftlpp", "meta_srl", "masked_ftml", "sailr_ftlpp", "ftlpp_revisits"]
    assert list(runs(config)) == names
    assert [spec.masked for spec in runs(config).values()] == [True, False, True, False, True]


def test_ch6_acrobot_quick():
    """``K: 40`` over the Acrobot defaults (``adapt_rule: pg``, ``adapt_episodes: 10``,
    ``adapt_lr: 0.1``, ``adapt_cost_limit: 0.5``, ``n_eval: 10``, ``ftlpp_sigma0: 1e-3``,
    ``ftlpp_alpha0: 1e-4``, ``ftlpp_q_hidden: [256, 128, 128]``, ``ftml_n_in/n_out: 10``,
    ``ftml_meta_lr: 1e-3``, ``meta_srl_update: average``, ``revisit_tasks: 10``,
    ``revisit_epochs: 6``)."""
    config = _quick("ch6_acrobot")
    adapt = AdaptConfig(rule="pg", episodes=10, lr=0.1, critic_lr=0.3, cost_limit=0.5)
    want = _ftlpp(adapt, 10, 40, sigma0=1e-3, alpha0=1e-4, q_hidden=(256, 128, 128))
    assert config.ftlpp == want
    assert config.ftml == FTMLConfig(adapt, 1, 10, 5, 5, 10, 10, 1e-3, capacity=40)
    assert config.meta_srl == MetaSRLConfig(adapt, 1, 10, "average")
    assert config.revisit == Revisit(10, 6)


def test_ch6_zermelo_quick():
    config = _quick("ch6_zermelo")
    adapt = AdaptConfig(rule="pg", episodes=10, lr=0.05, critic_lr=0.3, cost_limit=0.05)
    assert config.ftlpp == _ftlpp(adapt, 10, 20, sigma0=1e-3, alpha0=1e-4)
    assert config.meta_srl == MetaSRLConfig(adapt, 1, 10, "last")
    assert config.boat == boat_config(p=5, n_headings=32, substeps=40)  # grid_p: 5, ...


@pytest.mark.parametrize("name", ["ch4_maneuver_quick", "ch4_maneuver_xi2"])
def test_ch4_maneuver(name):
    """``k_max: 60, eps: 2.0, gamma: 1.0`` (xi2: ``xi: 2.0, k_max: 243``) with p_init 5: the
    planner the copy method ``planner(method)`` built, per method."""
    config = prepare(name).config
    k_max, xi = (60, 8.0) if name.endswith("quick") else (243, 2.0)
    for method in config.methods:
        want = PlannerConfig(
            method=method, eps=2.0, xi=xi, gamma=1.0, baseline_m="own_model", k_max=k_max,
            p_init=5, p_max=5,
        )  # fmt: skip
        assert config.planner._replace(method=method) == want


def test_ch4_safe_grid():
    assert _quick("ch4_safe_grid").planner == PlannerConfig(method="dslap", exit_rule="grid")
    position = prepare("ch4_safe_grid_position").config.planner
    assert position == PlannerConfig(method="dslap", exit_rule="position")


def test_ch5_fedgen():
    """Quick: ``K: 60`` and the study's defaults (r 0.02, rho 0, b = b_gamma / 7.5, 1/100 from
    101, q = 2 sqrt(441) q_c = 4.3218 halved from 101); thesis: its literal settings."""
    quick = _quick("ch5_fedgen").fedgen
    q = 2 * 21 * 0.1029
    assert quick._replace(q=0.0, q_schedule=()) == FedGenConfig(
        K=60, gamma=0.01, n_env=10, n_init=1, r=0.02, step_exponent=0.0, r_sigma=0.001,
        sigma_min=1e-4, q=0.0, bias_scale=1 / 7.5, bias_schedule=((101, 0.01),),
        fusion_uses_prev_stop=True, topology="star", adjacency=None, q_schedule=(),
    )  # fmt: skip
    assert quick.q == pytest.approx(q, rel=1e-12)
    assert quick.q_schedule == ((101, quick.q / 2),)
    thesis = prepare("ch5_fedgen_thesis").config.fedgen
    assert thesis == FedGenConfig(
        K=220, r=0.01, step_exponent=0.75, q=0.04, bias_scale=1.0, bias_schedule=(),
        fusion_uses_prev_stop=True, q_schedule=(),
    )  # fmt: skip


def test_seed2_estimator_options():
    from experiments.seed2_runtime.run import _options
    from experiments.seed2_thin_obstacle.problem import options

    toy = _quick("seed2_toy").options  # eps 1e-3, N 3000, 1025 candidates, capacity 64
    assert toy == EstimatorOptions(
        method="adaptive", eps=1e-3, n_samples=3000, num_candidates=1025, max_points=64,
        stop_rule="point", selection="greedy", estimator="indicator",
    )  # fmt: skip
    rt = _quick("seed2_runtime")
    assert _options(rt, "adaptive") == EstimatorOptions(
        method="adaptive", eps=0.01, n_samples=3000, num_candidates=64
    )
    assert _options(rt, "equidistant") == EstimatorOptions(
        method="until_indefinite", n_samples=3000, max_level=10
    )
    ex = _quick("seed2_exploration").options
    assert ex == EstimatorOptions(eps=0.02, n_samples=1000, num_candidates=64, max_points=64)
    thin = _quick("seed2_thin_obstacle")  # eps 0.01, N 2000, max_points 64, capacities 128 / 384
    common = EstimatorOptions(eps=0.01, n_samples=2000)
    assert options(thin, "adaptive", "edge") == common._replace(num_candidates=128, max_points=64)
    assert options(thin, "adaptive", "path") == common._replace(num_candidates=512, max_points=64)
    assert options(thin, "fine", "path") == common._replace(
        method="equidistant", spacing=0.006, max_points=384
    )
    assert options(thin, "coarse", "edge") == common._replace(
        method="equidistant", spacing=0.012, max_points=64
    )


def test_ch3_lidgpr():
    """``fodac_delay: 0``; the fusion weight, the local part and the capacity are each run's."""
    config = _quick("ch3_lidgpr")
    assert config.lidgpr == LiDGPRConfig(fusion_weight="theory", fodac_delay=0, local="nn")
    with pytest.raises(ConfigError, match="^lidgpr.fodac_delay: expected 0 or 1, got 2$"):
        prepare("ch3_lidgpr", quick=True, overrides={"lidgpr.fodac_delay": 2})
    with pytest.raises(ConfigError, match="^lidgpr.local: not a config key of ch3_lidgpr"):
        prepare("ch3_lidgpr", quick=True, overrides={"lidgpr": {"local": "full"}})
    with pytest.raises(ConfigError, match="^fodac_delay: unknown .*'lidgpr.fodac_delay'"):
        prepare("ch3_lidgpr", quick=True, overrides={"fodac_delay": 1})


@pytest.mark.parametrize("path", sorted(configs_dir().glob("*.yaml")), ids=lambda p: p.stem)
def test_every_config_round_trips_through_its_written_values(path):
    """config.yaml's values (nested mappings, without the FIXED keys) rebuild an equal config:
    the library configs inside included, with the keys the experiment sets set again."""
    spec = prepare(path)
    values = config_to_dict(spec.config)
    again = build_config(type(spec.config), values, spec.module)
    assert again == spec.config and config_to_dict(again) == values
