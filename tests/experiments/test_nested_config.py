"""Nested configs in the config builder: a YAML mapping or a dotted key (``--set``, ``--sweep``,
traced) overrides one field of a nested library-style config, errors name the dotted key,
config.yaml round-trips, ``show`` and ``compare`` list dotted keys. The experiment is
``tests/experiments/nested_experiment.py`` (two chunks of a few Gaussian draws)."""

from __future__ import annotations

import json
import re

import jax
import numpy as np
import pytest

from experiments.framework import compare, runner, show
from experiments.framework.cli import main
from experiments.framework.config import (
    ConfigError,
    build_config,
    config_keys,
    config_to_dict,
    fingerprint,
    load_yaml,
    merge,
    nest,
    replace_config,
)
from experiments.framework.registry import prepare
from tests.experiments.nested_experiment import Config, Draw, Plan

MODULE = "tests.experiments.nested_experiment"
QUIET = ["--no-progress", "--allow-module"]


@pytest.fixture
def yaml_file(tmp_path):
    """A config that sets one key of the nested ``draw`` (the others keep the field default)."""
    path = tmp_path / "nested.yaml"
    path.write_text(f"experiment: {MODULE}\nmean: 1.0\ndraw:\n  num_samples: 4\n")
    return path


def _z(chunk: int, n: int) -> np.ndarray:
    """The standard-normal draws of chunk ``chunk`` at seed 0, in float64."""
    key = jax.random.fold_in(jax.random.PRNGKey(0), chunk)
    return np.asarray(jax.random.normal(key, (n,)), float)


def test_a_partial_mapping_overrides_the_field_default(yaml_file):
    spec = prepare(yaml_file, allow_module=True)
    # num_samples from the file; scale is the experiment's default (2.0), not Draw's (1.0);
    # offset is set by the experiment from mean
    assert spec.config.draw == Draw(scale=2.0, num_samples=4, offset=1.0)
    assert spec.config.plan == Plan(chunks=2)
    assert config_to_dict(spec.config) == {
        "mean": 1.0,
        "draw": {"scale": 2.0, "num_samples": 4},  # no offset: not a config key
        "plan": {"chunks": 2},
    }
    assert config_keys(Config) == ["mean", "draw.scale", "draw.num_samples", "plan.chunks"]


def test_dotted_keys_and_mappings_merge_key_by_key():
    assert nest({"a": {"x": 1}, "a.y": 2, "b.c.d": 3}) == {
        "a": {"x": 1, "y": 2},
        "b": {"c": {"d": 3}},
    }
    assert merge({"a": {"x": 1, "y": 2}}, {"a.y": 5, "a": {"z": 6}}) == {
        "a": {"x": 1, "y": 5, "z": 6}
    }
    with pytest.raises(ConfigError, match=r"^a\.x: a is given a value, not a mapping of keys$"):
        nest({"a": 1, "a.x": 2})
    cfg = build_config(Config, {"draw": {"scale": 3}, "draw.num_samples": 5, "plan.chunks": 1})
    assert cfg.draw == Draw(3.0, 5, 0.0) and cfg.plan.chunks == 1
    assert isinstance(cfg.draw.scale, float)  # an int in a float field is a float


def test_dotted_set_on_the_command_line(yaml_file, tmp_path, capsys):
    out = tmp_path / "run"
    args = ["run", str(yaml_file), "--set", "draw.scale=0.5", "--out", str(out), *QUIET]
    assert main(args) == 0
    capsys.readouterr()
    written = load_yaml(out / "config.yaml")
    assert written["draw"] == {"scale": 0.5, "num_samples": 4}
    meta = json.loads((out / "run.json").read_text())
    assert meta["overrides"] == {"draw.scale": 0.5}
    # hand-worked: mean + 0.5 z over the two chunks' 4 draws
    z = np.concatenate([_z(0, 4), _z(1, 4)])
    got = json.loads((out / "metrics.json").read_text())["mean"]
    np.testing.assert_allclose(got, 1.0 + 0.5 * z.mean(), rtol=1e-5)


def test_config_yaml_round_trips_to_an_equal_config_and_hash(yaml_file, tmp_path):
    out = tmp_path / "run"
    run = runner.run_experiment(
        yaml_file, overrides={"draw.scale": 0.25, "plan": {"chunks": 1}}, out=out,
        progress=False, allow_module=True,
    )  # fmt: skip
    values = load_yaml(out / "config.yaml")
    assert values.pop("experiment") == MODULE and values.pop("seed") == 0
    again = build_config(Config, values)
    spec = prepare(yaml_file, overrides={"draw.scale": 0.25, "plan.chunks": 1}, allow_module=True)
    assert again == spec.config and hash(again) == hash(spec.config)
    assert again.draw == Draw(0.25, 4, 1.0)
    digest = fingerprint(spec.resolved())
    assert run.run_id.endswith(digest)  # the folder's hash is the resolved config's
    shuffled = dict(reversed(list(spec.resolved().items())))
    assert fingerprint(shuffled) == digest  # same mapping, any key order: same hash
    assert fingerprint(spec.resolved(replace_config(spec.config, "draw.scale", 0.3))) != digest


@pytest.mark.parametrize(
    "key,values,mode", [("draw.scale", "0.5,3", "vmap"), ("draw.num_samples", "2,6", "loop")]
)
def test_dotted_sweep(yaml_file, tmp_path, key, values, mode):
    spec = prepare(yaml_file, sweep=f"{key}={values}", allow_module=True)
    assert spec.sweep_mode == mode
    out = tmp_path / "sweep"
    run = runner.run_experiment(
        yaml_file, sweep=f"{key}={values}", out=out, progress=False, allow_module=True
    )
    rows = json.loads((out / "sweep.json").read_text())
    assert rows["key"] == key
    for (value, results), cfg in zip(run.sweep, spec.sweep_configs, strict=True):
        n = cfg.draw.num_samples
        z = np.concatenate([_z(0, n), _z(1, n)])
        want = 1.0 + cfg.draw.scale * z.mean()  # hand-worked: the same keys for every value
        np.testing.assert_allclose(results.metrics["mean"], want, rtol=1e-5)
        assert results.metrics["sweep_value"] == value
    sub = sorted(p for p in out.iterdir() if p.is_dir() and p.name != "checkpoints")
    assert [load_yaml(p / "config.yaml")["draw"][key.split(".")[1]] for p in sub] == [
        float(v) if mode == "vmap" else int(v) for v in values.split(",")
    ]


@pytest.mark.parametrize(
    "override,message",
    [
        ({"draw.scale": "x"}, "draw.scale: expected float, got 'x' (str)"),
        ({"draw": {"num_samples": 1.5}}, "draw.num_samples: expected int, got 1.5 (float)"),
        (
            {"draw.scael": 1.0},
            f"draw.scael: unknown key of draw for {MODULE}; did you mean 'draw.scale' or "
            "'draw.num_samples'? (known keys: scale, num_samples)",
        ),
        (
            {"draw_scale": 1.0},  # a flat key of an older layout finds the nested one
            f"draw_scale: unknown config key for {MODULE}; did you mean 'draw.scale' or "
            "'draw.num_samples'? (known keys: mean, draw, plan)",
        ),
        ({"draw.offset": 1.0}, f"draw.offset: not a config key of {MODULE} (set from mean)"),
        ({"draw": 3}, "draw: expected a mapping of Draw keys, got 3 (int)"),
        ({"plan.chunks": 0}, "plan.chunks: expected an integer >= 1, got 0"),
        ({"draw.scale": -1.0}, "draw.scale: expected > 0, got -1.0"),
        ({"draw.scale": float("inf")}, "draw.scale: expected finite numbers, got inf"),
    ],
)
def test_nested_errors_name_the_dotted_key(yaml_file, override, message):
    with pytest.raises(ConfigError) as err:
        prepare(yaml_file, overrides=override, allow_module=True)
    assert str(err.value) == message


def test_a_bad_dotted_set_exits_2_with_one_line(yaml_file, capsys):
    assert main(["run", str(yaml_file), "--set", "draw.scale=x", *QUIET]) == 2
    assert capsys.readouterr().err == "error: draw.scale: expected float, got 'x' (str)\n"


def test_unknown_sweep_key_and_replace_config(yaml_file):
    with pytest.raises(ConfigError, match=r"^draw\.sacle: unknown config key .*'draw\.scale'"):
        prepare(yaml_file, sweep="draw.sacle=1,2", allow_module=True)
    base = prepare(yaml_file, allow_module=True).config
    swapped = replace_config(base, "draw.num_samples", 6)
    assert swapped.draw == Draw(2.0, 6, 1.0) and swapped.mean == base.mean
    assert replace_config(swapped, "mean", 3).draw.offset == 3.0  # FIXED keys set again
    with pytest.raises(ConfigError, match=r"^draw\.offset: not a config key"):
        replace_config(base, "draw.offset", 2.0)


def test_show_and_compare_use_dotted_keys(yaml_file, tmp_path):
    keys = {k.key: (k.type, k.default, k.help) for k in show.config_keys(Config)}
    assert keys == {
        "mean": ("float", "0.0", "the draws' mean."),
        "draw.scale": ("float", "2.0", "standard deviation of the draws"),  # outer default
        "draw.num_samples": ("int", "8", ""),
        "plan.chunks": ("int", "2", "number of chunks."),
    }
    _, experiment, path, values = show.resolve(str(yaml_file), allow_module=True)
    text = show.render(MODULE, experiment, path, values)
    row = next(line for line in text.splitlines() if line.startswith("draw.num_samples"))
    assert re.split(r"\s{2,}", row) == ["draw.num_samples", "int", "8", "4"]
    kw = dict(progress=False, allow_module=True)
    a = runner.run_experiment(yaml_file, out=tmp_path / "a", **kw)
    b = runner.run_experiment(yaml_file, out=tmp_path / "b", overrides={"draw.scale": 3}, **kw)
    diff = compare.config_differences(compare.load_configs([a.out, b.out]))
    assert diff == [("draw.scale", ["2.0", "3.0"])]
