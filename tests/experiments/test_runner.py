"""Tests of the experiment runner with the toy Gaussian-mean experiment.

The oracle for every number is a transcription of the toy outside the runner: the chunk keys
``fold_in(PRNGKey(seed), c)`` (per seed ``fold_in(split(PRNGKey(seed), N)[i], c)``), normal
draws from them, and the sums / means recomputed in float64 numpy.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import PIL.Image
import pytest
import yaml

from experiments.framework import io, progress, runner
from experiments.framework.checkpoint import ChunkStore
from experiments.framework.cli import main
from experiments.framework.config import ConfigError, build_config, resolve_config_path
from experiments.framework.registry import load_experiment
from experiments.framework.report import build_reproduction_doc, paper_vs_ours_table

REPO = Path(__file__).resolve().parents[2]
CONFIGS = Path(__file__).resolve().parent / "configs"
TOY = CONFIGS / "toy.yaml"  # mean 1, scale 2, 32 samples, 3 chunks
TOY_MODULE = "tests.experiments.toy_experiment"
ALLOW = {"allow_module": True}  # the toy experiments live outside the experiments package


def oracle(key, mean=1.0, scale=2.0, num_samples=32, chunks=3, probes=(0.0, 1.0)):
    """Per-chunk sums, first draws and probe counts of the toy, recomputed in float64."""
    sums, firsts, below = [], [], []
    for c in range(chunks):
        z = np.asarray(jax.random.normal(jax.random.fold_in(key, c), (num_samples,)), np.float64)
        x = mean + scale * z
        sums.append(x.sum())
        firsts.append(x[:4])
        below.append([(x <= p).sum() for p in probes])
    n = num_samples * chunks
    return {
        "sum": np.array(sums),
        "first": np.array(firsts),
        "mean": np.sum(sums) / n,
        "fraction_below": np.sum(below, axis=0) / n,
    }


def run(tmp_path, sub, **kw):
    return runner.run_experiment(TOY, out=tmp_path / sub, progress=False, allow_module=True, **kw)


# --- configs and the command line ------------------------------------------------------------


@pytest.mark.parametrize(
    "args, key",
    [
        (["--set", "bogus=1"], "bogus"),  # unknown key
        (["--set", "num_samples=abc"], "num_samples"),  # wrong type
        (["--set", "num_samples=2.5"], "num_samples"),  # float for int
        (["--set", "plot=1"], "plot"),  # int for bool
        (["--set", "method=fancy"], "method"),  # not a Literal choice
        (["--set", "probes=[0, x]"], "probes"),  # tuple of floats
        (["--set", "scale=-1"], "scale"),  # out of range (__post_init__)
        (["--sweep", "scale=1,-1"], "scale"),  # out-of-range sweep value
        (["--sweep", "nokey=1,2"], "nokey"),  # unknown sweep key
        (["--seeds", "0"], "seeds"),
    ],
)
def test_cli_rejects_bad_config_with_one_line_naming_the_key(tmp_path, capsys, args, key):
    out = tmp_path / "out"
    rc = main(["run", str(TOY), "--out", str(out), "--no-progress", "--allow-module", *args])
    err = capsys.readouterr().err.strip()
    assert rc == 2
    assert len(err.splitlines()) == 1
    assert err.startswith(f"error: {key}:")
    assert not out.exists()  # rejected before anything ran or was written


def test_config_types_are_coerced_and_hashable():
    cls = load_experiment(TOY_MODULE, allow_module=True).config_cls
    cfg = build_config(cls, {"scale": 3, "probes": [1, 2], "method": "antithetic", "mean": "1e-3"})
    assert cfg.scale == 3.0 and isinstance(cfg.scale, float)  # int accepted for float
    assert cfg.probes == (1.0, 2.0) and isinstance(cfg.probes, tuple)
    assert cfg.mean == 1e-3  # YAML 1.1 reads 1e-3 as a string
    assert hash(cfg) == hash(
        build_config(
            cls, {"scale": 3.0, "probes": (1.0, 2.0), "method": "antithetic", "mean": 0.001}
        )
    )
    with pytest.raises(ConfigError, match="^num_samples: expected int"):
        build_config(cls, {"num_samples": True})


def test_name_quick_and_path_resolution(tmp_path, monkeypatch):
    configs = tmp_path / "configs"
    configs.mkdir()
    (configs / "toy.yaml").write_text(f"experiment: {TOY_MODULE}\nnum_samples: 16\n")
    (configs / "toy_quick.yaml").write_text(f"experiment: {TOY_MODULE}\nnum_samples: 4\nseed: 5\n")
    monkeypatch.setenv("SAFEJAX_CONFIGS", str(configs))
    assert resolve_config_path("toy") == (configs / "toy.yaml", "toy", False)
    assert resolve_config_path("toy", quick=True) == (configs / "toy_quick.yaml", "toy", True)
    assert resolve_config_path(str(TOY)) == (TOY, "toy", False)
    assert resolve_config_path(configs / "toy_quick.yaml")[1:] == ("toy", True)
    full = runner.prepare("toy", allow_module=True)
    quick = runner.prepare("toy", quick=True, allow_module=True)
    assert (full.config.num_samples, full.seed) == (16, 0)
    assert (quick.config.num_samples, quick.seed) == (4, 5)
    assert runner.prepare("toy", quick=True, seed=9, allow_module=True).seed == 9  # --seed wins
    with pytest.raises(ConfigError, match="no config file"):
        resolve_config_path("missing")
    # an installed wheel has no configs directory: one line saying how to point at configs
    with pytest.raises(ConfigError, match="no configs directory .*SAFEJAX_CONFIGS"):
        resolve_config_path("toy", directory=tmp_path / "site-packages" / "configs")


# --- runs, numbers, files ---------------------------------------------------------------------


def test_run_writes_complete_files_with_the_oracle_numbers(tmp_path):
    first = run(tmp_path, "a", overrides={"plot": True})
    out = first.out
    expected = {
        "config.yaml",
        "run.json",
        "metrics.json",
        "arrays.npz",
        "chunk_means.png",
        "report.md",
        "checkpoints",
    }
    assert {p.name for p in out.iterdir()} == expected
    assert io.leftover_temp_files(tmp_path) == []
    assert (out / "chunk_means.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    ref = oracle(jax.random.PRNGKey(0))
    metrics = json.loads((out / "metrics.json").read_text())
    np.testing.assert_allclose(metrics["mean"], ref["mean"], rtol=1e-6)
    np.testing.assert_allclose(metrics["fraction_below"], ref["fraction_below"], rtol=0, atol=0)
    arrays = np.load(out / "arrays.npz")
    np.testing.assert_allclose(arrays["sum"], ref["sum"], rtol=1e-5)
    np.testing.assert_allclose(arrays["first"], ref["first"], rtol=1e-6)
    np.testing.assert_array_equal(arrays["chunk"], [0, 1, 2])  # traced chunk index
    np.testing.assert_array_equal(arrays["sum"], first.results.arrays["sum"])

    report = (out / "report.md").read_text()
    for text in (
        first.run_id,
        TOY_MODULE,
        "tests/experiments/configs/toy.yaml",
        "| quick | no |",
        "| Quantity | Paper | Ours | Note |",
    ):
        assert text in report

    # The written config.yaml is re-runnable and gives the same numbers (determinism).
    saved = yaml.safe_load((out / "config.yaml").read_text())
    assert saved["experiment"] == TOY_MODULE and saved["seed"] == 0 and saved["plot"] is True
    again = runner.run_experiment(
        out / "config.yaml", out=tmp_path / "b", progress=False, allow_module=True
    )
    for name, value in first.results.arrays.items():
        np.testing.assert_array_equal(again.results.arrays[name], value)
    assert again.results.metrics == first.results.metrics
    other = run(tmp_path, "c", seed=1)
    assert other.results.metrics["mean"] != first.results.metrics["mean"]


class Interrupt(Exception):
    pass


def test_progress_inside_chunks(tmp_path, capsys):
    """The chunk bar and, under it, what each chunk reports (``experiments.framework.progress``)."""
    runner.run_experiment(TOY, out=tmp_path / "p", progress=True, allow_module=True)
    err = capsys.readouterr().err
    for c in range(3):
        assert f"chunk {c} draws" in err
    assert "32/32" in err and "3/3" in err
    assert progress.reporter("draws") is None  # no bar after the run: nothing compiled in


def test_resume_after_interruption_equals_an_uninterrupted_run(tmp_path):
    reference = run(tmp_path, "ref")
    root = tmp_path / "results"

    def stop_after_chunk_1(c):
        if c == 1:
            raise Interrupt

    with pytest.raises(Interrupt):
        runner.run_experiment(
            TOY, results_root=root, on_chunk=stop_after_chunk_1, progress=False, allow_module=True
        )
    (run_dir,) = (root / "toy").iterdir()
    assert ChunkStore(run_dir / "checkpoints", "").completed() == [0, 1]
    assert not (run_dir / "metrics.json").exists() and not (run_dir / "report.md").exists()

    computed = []
    resumed = runner.run_experiment(
        TOY,
        results_root=root,
        resume=True,
        on_chunk=computed.append,
        progress=False,
        allow_module=True,
    )
    assert resumed.out == run_dir  # found by the config hash in the run id
    assert computed == [2]  # chunks 0 and 1 came from the checkpoints
    for name, value in reference.results.arrays.items():
        np.testing.assert_array_equal(resumed.results.arrays[name], value)
    assert resumed.results.metrics == reference.results.metrics

    with pytest.raises(ConfigError, match="^resume: checkpoints"):
        runner.run_experiment(
            TOY, out=run_dir, resume=True, overrides={"mean": 5.0}, progress=False, **ALLOW
        )


def test_vmapped_seeds_equal_separate_runs_with_the_split_keys(tmp_path):
    batch = run(tmp_path, "seeds", seeds=3, seed=7)
    assert batch.results.arrays["sum"].shape == (3, 3)  # [seed, chunk]
    assert batch.results.metrics["seed_axis"] is True
    experiment = load_experiment(TOY_MODULE, allow_module=True)
    config = runner.prepare(TOY, allow_module=True).config
    keys = jax.random.split(jax.random.PRNGKey(7), 3)
    for i in range(3):
        single = runner.compute_outputs(experiment, config, keys[i])
        np.testing.assert_allclose(batch.results.arrays["sum"][i], single["sum"], rtol=1e-6)
        np.testing.assert_allclose(batch.results.arrays["first"][i], single["first"], rtol=1e-6)
        np.testing.assert_allclose(
            batch.results.metrics["mean"][i], oracle(keys[i])["mean"], rtol=1e-6
        )
    assert len(set(batch.results.metrics["mean"])) == 3


def test_traced_sweep_is_vmapped_and_equals_separate_runs(tmp_path):
    sweep = run(tmp_path, "sweep", sweep="scale=0.5,3")
    table = json.loads((sweep.out / "sweep.json").read_text())
    assert table["mode"] == "vmap" and [r["value"] for r in table["rows"]] == [0.5, 3.0]
    assert "| scale | mean |" in (sweep.out / "sweep.md").read_text()
    for (value, results), row in zip(sweep.sweep, table["rows"], strict=True):
        single = run(tmp_path, f"single-{value}", overrides={"scale": value})
        for name in ("sum", "first"):
            np.testing.assert_allclose(
                results.arrays[name], single.results.arrays[name], rtol=1e-6, atol=1e-6
            )
        ref = oracle(jax.random.PRNGKey(0), scale=value)
        np.testing.assert_allclose(results.metrics["mean"], ref["mean"], rtol=1e-6)
        assert row["metrics"]["mean"] == results.metrics["mean"]
        sub = sweep.out / row["folder"]
        assert json.loads((sub / "metrics.json").read_text())["sweep_value"] == value
        assert yaml.safe_load((sub / "config.yaml").read_text())["scale"] == value
    # Common random numbers: every value sees the same standard-normal draws.
    (_, a), (_, b) = sweep.sweep
    np.testing.assert_allclose(
        (a.arrays["first"] - 1) / 0.5, (b.arrays["first"] - 1) / 3, rtol=1e-5, atol=1e-6
    )


def test_untraced_sweep_loops_over_configs(tmp_path):
    sweep = run(tmp_path, "loop", sweep={"num_samples": [4, 8]})
    table = json.loads((sweep.out / "sweep.json").read_text())
    assert table["mode"] == "loop"
    for value, results in sweep.sweep:
        single = run(tmp_path, f"n{value}", overrides={"num_samples": value})
        np.testing.assert_array_equal(results.arrays["sum"], single.results.arrays["sum"])
        ref = oracle(jax.random.PRNGKey(0), num_samples=value)
        np.testing.assert_allclose(results.metrics["mean"], ref["mean"], rtol=1e-6)
        assert results.metrics["n"] == 3 * value
    assert all((sweep.out / r["folder"] / "checkpoints").is_dir() for r in table["rows"])


def test_atomic_write_failure_keeps_the_old_file_and_no_temp(tmp_path):
    path = tmp_path / "metrics.json"
    io.write_json(path, {"a": np.float32(1.5), "b": np.arange(2), "c": float("nan")})
    assert json.loads(path.read_text()) == {"a": 1.5, "b": [0, 1], "c": "nan"}

    def half_then_crash(f):
        f.write(b'{"a": ')
        raise Interrupt

    with pytest.raises(Interrupt):
        io.atomic_write(path, half_then_crash)
    assert json.loads(path.read_text())["a"] == 1.5
    assert io.leftover_temp_files(tmp_path) == []


# --- reports and reproduce --------------------------------------------------------------------


def test_paper_vs_ours_table():
    text = paper_vs_ours_table([("RMSE", 0.123456, 0.1, "a|b"), ("n", None, 3)])
    assert text == (
        "| Quantity | Paper | Ours | Note |\n|---|---|---|---|\n"
        "| RMSE | 0.1235 | 0.1 | a\\|b |\n| n | — | 3 |  |\n"
    )


def test_reproduce_collects_the_latest_run_of_each_experiment(tmp_path, capsys, monkeypatch):
    configs, results, doc = tmp_path / "configs", tmp_path / "results", tmp_path / "docs" / "r.md"
    configs.mkdir()
    (configs / "toy.yaml").write_text(f"experiment: {TOY_MODULE}\nnum_samples: 8\n")
    (configs / "toy_quick.yaml").write_text(
        f"experiment: {TOY_MODULE}\nnum_samples: 4\nplot: true\nseed: 3\n"
    )
    (configs / "other.yaml").write_text(f"experiment: {TOY_MODULE}\nchunks: 1\n")
    kw = dict(
        configs_dir=configs, results_root=results, doc_path=doc, progress=False, allow_module=True
    )

    outcome = dict(runner.reproduce(quick=True, **kw))
    assert outcome["other"] is None  # no other_quick.yaml
    quick_run = outcome["toy"]
    text = doc.read_text()
    assert quick_run.name in text and "(quick)" in text
    assert "### Gaussian mean" in text  # report body nested under the experiment's section
    image = text.split("![chunk means](")[1].split(")")[0]
    assert image == "figures/toy/chunk_means.png"  # a copy beside the doc, not results/
    copy, original = doc.parent / image, quick_run / "chunk_means.png"
    assert copy.stat().st_size < original.stat().st_size  # a compact palette PNG
    a = np.asarray(PIL.Image.open(copy).convert("RGB"), float)
    b = np.asarray(PIL.Image.open(original).convert("RGB"), float)
    assert a.shape == b.shape and np.abs(a - b).mean() < 2.0  # visually the same
    assert "results/toy/" + quick_run.name + "/" not in text  # no link into the ignored folder
    metrics = json.loads((quick_run / "metrics.json").read_text())
    np.testing.assert_allclose(
        metrics["mean"], oracle(jax.random.PRNGKey(3), num_samples=4)["mean"], rtol=1e-6
    )

    outcome = dict(runner.reproduce(quick=False, **kw))
    text = build_reproduction_doc(results, doc).read_text()
    assert outcome["toy"].name in text and quick_run.name not in text  # most recent run only
    assert "## other" in text and "## toy" in text and "(full)" in text

    # --only: the other experiments keep their rows and sections (here: toy's run)
    toy_run, other_run = outcome["toy"].name, outcome["other"].name
    again = dict(runner.reproduce(quick=False, only=["other"], **kw))
    assert set(again) == {"other"} and again["other"].name != other_run
    updated = doc.read_text()
    assert f"`{toy_run}`" in updated and f"`{again['other'].name}`" in updated
    assert f"`{other_run}`" not in updated  # (a rerun in the same second is named <id>-2)
    assert updated.count('<a id="toy"></a>') == 1 and updated.count("| [toy](#toy) |") == 1
    toy_section = text.split('<a id="toy"></a>')[1]
    assert updated.split('<a id="toy"></a>')[1].strip() == toy_section.strip()
    with pytest.raises(ConfigError, match="^only: expected names among the configs"):
        runner.reproduce(quick=False, only=["nope"], **kw)

    capsys.readouterr()
    monkeypatch.setenv("SAFEJAX_CONFIGS", str(configs))
    assert main(["list", "--allow-module"]) == 0
    listed = capsys.readouterr().out
    assert "toy" in listed and "[full+quick]" in listed and "Gaussian mean" in listed


def test_cli_subprocess_run_and_empty_reproduce(tmp_path):
    env = {
        **os.environ,
        "SAFEJAX_CONFIGS": str(tmp_path / "empty"),
        "SAFEJAX_RESULTS": str(tmp_path / "results"),
    }
    (tmp_path / "empty").mkdir()
    out = tmp_path / "cli"
    cmd = [
        sys.executable,
        "-m",
        "experiments",
        "run",
        str(TOY),
        "--out",
        str(out),
        "--seeds",
        "2",
        "--set",
        "num_samples=8",
        "--no-progress",
        "--allow-module",
    ]
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip().splitlines()[-1] == str(out)
    means = json.loads((out / "metrics.json").read_text())["mean"]
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    np.testing.assert_allclose(means, [oracle(k, num_samples=8)["mean"] for k in keys], rtol=1e-6)

    proc = subprocess.run(
        [sys.executable, "-m", "experiments", "reproduce"],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr  # nothing to run is an error (was: exit 0)
    assert proc.stdout == "" and proc.stderr.splitlines() == [
        f"error: reproduce: no configs (NAME.yaml) in {tmp_path / 'empty'}; set "
        "SAFEJAX_CONFIGS=<clone>/configs (the configs of a source tree)"
    ]
    assert not (tmp_path / "results").exists()


def test_resume_of_a_host_side_experiment(tmp_path):
    root = tmp_path / "results"
    kw = dict(configs_dir=CONFIGS, results_root=root, progress=False, allow_module=True)
    reference = runner.run_experiment("host", **kw)

    def stop_after_chunk_1(c):
        if c == 1:
            raise Interrupt

    root2 = tmp_path / "results2"
    with pytest.raises(Interrupt):
        runner.run_experiment("host", **{**kw, "results_root": root2}, on_chunk=stop_after_chunk_1)
    computed = []
    resumed = runner.run_experiment(
        "host", **{**kw, "results_root": root2}, resume=True, on_chunk=computed.append
    )
    assert computed == [2]
    np.testing.assert_array_equal(resumed.results.arrays["x"], reference.results.arrays["x"])
    np.testing.assert_array_equal(resumed.results.arrays["n"], [0, 10, 20])


def test_chunk_store_with_a_relative_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # `--out results/...` is relative
    store = ChunkStore("run/checkpoints", "abc")
    store.create()
    store.save(0, {"a": np.arange(3)})
    assert store.completed() == [0]
    np.testing.assert_array_equal(store.restore(0)["a"], np.arange(3))


def test_chunk_store_keeps_zero_size_leaves(tmp_path):
    """A sweep over no values gives (0, ...) outputs: orbax cannot store them, so only their
    structure is saved and they come back with their shape and dtype (found when a config with
    an empty ``q_sweep`` lost its chunk)."""
    store = ChunkStore(tmp_path / "checkpoints", "abc")
    store.create()
    tree = {
        "a": np.arange(3.0),
        "empty": np.zeros((0, 8), np.int32),
        "t": (np.ones(2), np.zeros(0)),
    }
    store.save(0, tree)
    back = store.restore(0)
    np.testing.assert_array_equal(back["a"], tree["a"])
    assert back["empty"].shape == (0, 8) and back["empty"].dtype == np.int32
    assert back["t"][0].shape == (2,) and back["t"][1].shape == (0,)
    store.save(1, {"only": np.zeros((0, 3))})  # nothing but empty leaves
    assert store.restore(1)["only"].shape == (0, 3)
    assert store.completed() == [0, 1]
