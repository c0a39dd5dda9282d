"""What ``python -m experiments`` tells its user: where results go, one-line errors for names
with no config (with "did you mean"), the ``list`` header, ``show``, the versions in
``run.json``, a sweep's table and ``--help`` without markup. The commands run in this process
on the toy experiment (``tests/experiments/toy_experiment.py``) with one or two chunks of four
draws; the expected lines are written out by hand."""

from __future__ import annotations

import dataclasses
import importlib.metadata
import inspect
import json
import re
from pathlib import Path
from typing import Literal

import flax
import jax
import jaxlib
import numpy as np
import optax
import pytest
import scipy

import safejax
from experiments.framework import rundir, runner, show
from experiments.framework.cli import main
from experiments.framework.config import config_keys

REPO = Path(__file__).resolve().parents[2]
TOY = Path(__file__).resolve().parent / "configs" / "toy.yaml"
TOY_MODULE = "tests.experiments.toy_experiment"
SMALL = ["--set", "num_samples=4", "--set", "chunks=1", "--no-progress", "--allow-module"]
HINT = "set SAFEJAX_CONFIGS=<clone>/configs or pass a path to a YAML file"


def lines(text: str) -> list[str]:
    return [line for line in text.splitlines() if line.strip()]


@pytest.fixture
def configs(tmp_path, monkeypatch):
    """``$SAFEJAX_CONFIGS`` with one config, ``toy.yaml``; results and docs in ``tmp_path``."""
    root = tmp_path / "configs"
    root.mkdir()
    (root / "toy.yaml").write_text(f"experiment: {TOY_MODULE}\nnum_samples: 4\nchunks: 1\n")
    monkeypatch.setenv("SAFEJAX_CONFIGS", str(root))
    monkeypatch.setenv("SAFEJAX_RESULTS", str(tmp_path / "results"))
    monkeypatch.setenv("SAFEJAX_DOCS", str(tmp_path / "docs"))
    return root


# --- 1. results under the working directory ----------------------------------------------------


def test_results_default_to_the_working_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("SAFEJAX_RESULTS", raising=False)
    monkeypatch.chdir(tmp_path)
    in_repo = REPO / "results" / "toy"
    before = set(in_repo.iterdir()) if in_repo.is_dir() else set()
    assert main(["run", str(TOY), *SMALL]) == 0
    (run_dir,) = (tmp_path / "results" / "toy").iterdir()  # was: <repo>/results/toy/<run-id>
    assert lines(capsys.readouterr().out)[-1] == str(run_dir)
    assert rundir.is_complete(run_dir)
    assert (set(in_repo.iterdir()) if in_repo.is_dir() else set()) == before

    assert main(["run", str(TOY), *SMALL, "--resume"]) == 0  # finds it under ./results
    assert lines(capsys.readouterr().out)[-1] == str(run_dir)

    monkeypatch.setenv("SAFEJAX_RESULTS", str(tmp_path / "elsewhere"))  # still overrides
    assert main(["run", str(TOY), *SMALL]) == 0
    (other,) = (tmp_path / "elsewhere" / "toy").iterdir()
    assert lines(capsys.readouterr().out)[-1] == str(other)


# --- 2. and 8. nothing found: exit 2, one line, a hint ---------------------------------------


@pytest.mark.parametrize(
    "case, argv, expected",
    [
        (
            "reproduce-empty",
            ["reproduce"],
            "reproduce: no configs (NAME.yaml) in {empty}; set SAFEJAX_CONFIGS=<clone>/configs "
            "(the configs of a source tree)",
        ),
        (
            "reproduce-missing",
            ["reproduce"],
            "reproduce: no configs directory {missing}; set SAFEJAX_CONFIGS=<clone>/configs "
            "(the configs of a source tree)",
        ),
        (
            "reproduce-only-nothing",
            ["reproduce", "--only", "zzz"],
            "only: expected names among the configs of {root} (toy), got zzz; set "
            "SAFEJAX_CONFIGS=<clone>/configs for another configs directory",
        ),
        (
            "reproduce-only-misspelt",
            ["reproduce", "--only", "tyo"],
            "only: expected names among the configs of {root} (toy), got tyo; did you mean 'toy'?",
        ),
        (
            "reproduce-quick-without-variants",
            ["reproduce", "--quick"],
            "--quick: no toy_quick.yaml in {root} for toy; run without --quick",
        ),
        (
            "run-empty",
            ["run", "toy"],
            f"config: no configs in {{empty}} (looked for toy.yaml); {HINT}",
        ),
        (
            "run-quick-without-variant",
            ["run", "toy", "--quick"],
            "config: no config file {root}/toy_quick.yaml (toy has no toy_quick.yaml; run it "
            "without --quick)",
        ),
        (
            "run-misspelt",
            ["run", "tyo"],
            "config: unknown experiment 'tyo'; did you mean 'toy'? (no config file "
            "{root}/tyo.yaml)",
        ),
        (
            "run-unknown",
            ["run", "zzz"],
            "config: unknown experiment 'zzz': no config file {root}/zzz.yaml ('python -m "
            f"experiments list' shows the names); {HINT}",
        ),
    ],
)
def test_nothing_to_run_exits_2_with_one_line(
    configs, tmp_path, monkeypatch, capsys, case, argv, expected
):
    empty, missing = tmp_path / "empty", tmp_path / "missing"
    empty.mkdir()
    if case.endswith("-empty"):
        monkeypatch.setenv("SAFEJAX_CONFIGS", str(empty))
    elif case.endswith("-missing"):
        monkeypatch.setenv("SAFEJAX_CONFIGS", str(missing))
    rc = main([*argv, "--allow-module"] + (["--no-progress"] if argv[0] == "reproduce" else []))
    out, err = capsys.readouterr()
    assert rc == 2 and out == ""  # reproduce with no configs / no quick variant: was 0
    assert lines(err) == ["error: " + expected.format(root=configs, empty=empty, missing=missing)]
    assert not (tmp_path / "results").exists() and not (tmp_path / "docs").exists()


def test_did_you_mean_over_the_repository_configs(monkeypatch, capsys):
    monkeypatch.delenv("SAFEJAX_CONFIGS", raising=False)
    assert main(["run", "ch3_lidgp", "--no-progress"]) == 2  # was: "no config file ..." only
    (err,) = lines(capsys.readouterr().err)
    # (the configs of today's tree give exactly one close name; a new one could join it)
    assert err.startswith(
        "error: config: unknown experiment 'ch3_lidgp'; did you mean 'ch3_lidgpr'"
    )
    assert err.endswith(f"? (no config file {REPO / 'configs' / 'ch3_lidgp.yaml'})")
    # show: over config names and experiment names, the closest first (ratio 20/21 for
    # 'ch6_acrobot', 20/28 for 'ch6_acrobot_sigma0' / '_eps005')
    assert main(["show", "ch6_acrobt"]) == 2
    (err,) = lines(capsys.readouterr().err)
    assert err.startswith(
        "error: config: unknown experiment 'ch6_acrobt'; did you mean 'ch6_acrobot'"
    )


def test_did_you_mean_lists_close_names_best_first(configs, capsys):
    (configs / "toy2.yaml").write_text(f"experiment: {TOY_MODULE}\n")
    # difflib ratios: 'toyy'~'toy' 2*3/7 = 0.86, 'toyy'~'toy2' 2*3/8 = 0.75 (cutoff 0.6)
    assert main(["run", "toyy", "--allow-module"]) == 2
    err = lines(capsys.readouterr().err)
    assert err == [
        f"error: config: unknown experiment 'toyy'; did you mean 'toy' or 'toy2'? (no config "
        f"file {configs / 'toyy.yaml'})"
    ]


# --- 3. list -----------------------------------------------------------------------------------


def test_list_names_the_configs_directory_and_why_a_config_is_missing(
    configs, tmp_path, monkeypatch, capsys
):
    assert main(["list", "--allow-module"]) == 0
    out = lines(capsys.readouterr().out)
    assert out[0] == f"configs: {configs}"
    (toy,) = [line for line in out if line.startswith("toy ")]
    assert "[full]" in toy and toy.endswith(f"({TOY_MODULE})")
    (ch3,) = [line for line in out if line.startswith("ch3_lidgpr ")]
    assert "[no config]" in ch3 and ch3.endswith(f"(ch3_lidgpr): no ch3_lidgpr.yaml in {configs}")
    assert not any("[none]" in line for line in out)  # was: a bare [none]

    missing = tmp_path / "missing"
    monkeypatch.setenv("SAFEJAX_CONFIGS", str(missing))
    assert main(["list"]) == 0
    first = lines(capsys.readouterr().out)[0]
    assert first == f"configs: {missing} (no such directory; set SAFEJAX_CONFIGS=<clone>/configs)"


# --- 4. run.json versions ----------------------------------------------------------------------


def test_run_json_records_safejax_and_dependency_versions(tmp_path, monkeypatch, capsys):
    real = importlib.metadata.version

    def version(name):
        if name == "gymnax":  # as if it were not installed
            raise importlib.metadata.PackageNotFoundError(name)
        return real(name)

    monkeypatch.setattr(importlib.metadata, "version", version)
    out = tmp_path / "run"
    assert main(["run", str(TOY), *SMALL, "--out", str(out)]) == 0
    versions = json.loads((out / "run.json").read_text())["versions"]
    assert list(versions) == ["safejax", *runner.DEPENDENCIES]
    assert set(runner.DEPENDENCIES) == {
        "jax", "jaxlib", "flax", "optax", "brax", "gymnax", "numpy", "scipy"
    }  # fmt: skip
    # the modules' own version attributes, an independent source
    expected = {
        "safejax": safejax.__version__,
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "flax": flax.__version__,
        "optax": optax.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
    }
    assert {k: versions[k] for k in expected} == expected
    assert versions["gymnax"] is None  # missing: null
    assert versions["brax"] == real("brax")


# --- 5. show -----------------------------------------------------------------------------------


def _rows(text: str) -> dict[str, list[str]]:
    """``show``'s table: key -> its cells (columns are separated by two or more spaces)."""
    body = lines(text)[3:]
    body = body[: next(i for i, line in enumerate(body) if line.startswith("reserved keys:"))]
    return {r[0]: r[1:] for r in (re.split(r"\s{2,}", line) for line in body)}


def test_show_prints_type_default_and_config_value(capsys):
    assert main(["show", str(TOY), "--allow-module"]) == 0  # was: argparse's exit 2
    text = capsys.readouterr().out
    out = lines(text)
    assert out[0] == (
        f"{TOY_MODULE}: Monte Carlo estimate of a Gaussian mean (test experiment for the runner)"
    )
    assert out[1] == f"config: {TOY}"
    assert re.split(r"\s{2,}", out[2]) == ["key", "type", "default", "config", "help"]
    assert out[-1] == "traced (one vmapped call per --sweep): scale"
    # the toy's Config (no field docs): type, default, the value toy.yaml sets, no help
    assert _rows(text) == {
        "mean": ["float", "1.0", "1.0"],
        "scale": ["float", "2.0", "2.0"],
        "num_samples": ["int", "32", "32"],
        "chunks": ["int", "3", "3"],
        "method": ["Literal['plain', 'antithetic']", "plain"],
        "probes": ["tuple[float, ...]", "[0.0, 1.0]"],
        "plot": ["bool", "false"],
    }


def test_show_reads_the_attributes_of_an_experiment_and_its_base(configs, capsys):
    from experiments.ch6_acrobot.problem import Config

    assert main(["show", "ch6_acrobot"]) == 0  # an experiment without a config here
    text = capsys.readouterr().out
    assert lines(text)[1] == "config: none (the defaults)"
    rows = _rows(text)
    assert list(rows) == config_keys(Config)  # the library configs' fields dotted
    # a library NamedTuple's field: the subclass's default, the trailing comment as help
    assert rows["ftlpp.sigma0"] == ["float", "0.001", "initial std of zeta's pre-tanh Gaussian"]
    assert rows["revisit.tasks"][:2] == ["int", "10"]
    assert "ftlpp.capacity" not in rows and "ftml.adapt.lr" not in rows  # set by the protocol
    own = inspect.getdoc(Config)  # the subclass's own Attributes entry
    assert "task_scale: standard deviation of the task noise n." in own
    assert rows["task_scale"] == ["float", "0.2", "standard deviation of the task noise n."]
    assert rows["horizon"][:2] == ["int", "200"]  # the subclass's default
    base = inspect.getdoc(Config.__mro__[1])
    assert "eps, horizon, gamma: mask level, horizon H, discount." in base
    assert rows["horizon"][2] == rows["gamma"][2] == "mask level, horizon H, discount."


@dataclasses.dataclass(frozen=True)
class _Inner:
    """Attributes:
    sigma0: initial exploration scale.
    """

    sigma0: float = 1e-3
    hidden: tuple[int, ...] = (8, 8)


@dataclasses.dataclass(frozen=True)
class _Base:
    """Base settings.

    Attributes:
      K, n_test: training rounds
        and test tasks.
      adapt_*: the ``U`` settings; gamma: discount.  eps: the base's mask level.
      eval_every / eval_steps: the evaluation spacing.
    """

    K: int = 100
    n_test: int = 50
    adapt_lr: float = 0.1
    adapt_rule: Literal["tabular", "pg"] = "pg"
    gamma: float = 0.9
    eps: float = 0.0
    eval_every: int = 5
    eval_steps: int = 1


@dataclasses.dataclass(frozen=True)
class _Documented(_Base):
    """Attributes:
      eps: the subclass's reading (before the base's).
    Returns:
      nothing: a later section, not a field.
    """

    eps: float = 0.5
    lr: float = dataclasses.field(default=0.01, metadata={"help": "step size (:func:`optax.sgd`)"})
    steps: int = 3  # steps per round
    name: str | None = None
    """an attribute docstring"""
    inner: _Inner = _Inner(sigma0=0.01)
    plain: bool = False


def test_help_from_every_kind_of_field_doc_and_dotted_nested_keys():
    keys = {k.key: (k.type, k.default, k.help) for k in show.config_keys(_Documented)}
    assert keys == {
        "K": ("int", "100", "training rounds and test tasks."),  # continuation line joined
        "n_test": ("int", "50", "training rounds and test tasks."),  # "a, b:" entry
        "adapt_lr": ("float", "0.1", "the 'U' settings"),  # pattern, split at "; "
        "adapt_rule": ("Literal['tabular', 'pg']", "pg", "the 'U' settings"),
        "gamma": ("float", "0.9", "discount."),  # split at ".  "
        "eps": ("float", "0.5", "the subclass's reading (before the base's)."),
        "eval_every": ("int", "5", "the evaluation spacing."),  # "a / b:" entry
        "eval_steps": ("int", "1", "the evaluation spacing."),
        "lr": ("float", "0.01", "step size (optax.sgd)"),  # metadata help, markup removed
        "steps": ("int", "3", "steps per round"),  # trailing comment
        "name": ("str | None", "null", "an attribute docstring"),
        "inner.sigma0": ("float", "0.01", "initial exploration scale."),  # the outer default
        "inner.hidden": ("tuple[int, ...]", "[8, 8]", ""),
        "plain": ("bool", "false", ""),
    }
    assert "nothing" not in show.field_help(_Documented)


# --- 7. a sweep's table ------------------------------------------------------------------------


def test_sweep_prints_its_scalar_metrics_per_value(tmp_path, capsys):
    out = tmp_path / "sweep"
    assert main(["run", str(TOY), *SMALL, "--out", str(out), "--sweep", "scale=0.5,3"]) == 0
    printed = lines(capsys.readouterr().out)  # was: the folder only
    assert printed[-1] == str(out)
    table = printed[-8:-1]
    assert table[:2] == ["| metric | scale=0.5 | scale=3.0 |", "|---|---|---|"]
    cells = {r.split(" | ")[0].lstrip("| "): r.strip("| ").split(" | ")[1:] for r in table[2:]}
    assert list(cells) == ["mean", "std_error", "n", "sweep_value", "seed_axis"]
    # oracle: the 4 standard-normal draws of chunk 0, x = 1 + scale z, in float64
    z = np.asarray(jax.random.normal(jax.random.fold_in(jax.random.PRNGKey(0), 0), (4,)), float)
    for cell, scale in zip(cells["mean"], (0.5, 3.0), strict=True):
        np.testing.assert_allclose(float(cell), 1 + scale * z.mean(), rtol=1e-3)  # 4 digits
    for cell, scale in zip(cells["std_error"], (0.5, 3.0), strict=True):
        np.testing.assert_allclose(float(cell), scale * z.std() / 2, rtol=1e-3)  # sqrt(var/4)
    assert cells["n"] == ["4", "4"] and cells["sweep_value"] == ["0.5", "3"]
    assert cells["seed_axis"] == ["False", "False"]


# --- 9. --help ---------------------------------------------------------------------------------


@pytest.mark.parametrize("command", [[], ["run"], ["reproduce"], ["compare"], ["list"], ["show"]])
def test_help_has_no_markup(capsys, command):
    with pytest.raises(SystemExit) as exit_:
        main([*command, "--help"])
    assert exit_.value.code == 0
    text = capsys.readouterr().out
    assert text.startswith("usage: python -m experiments") and "`" not in text
    if not command:  # was: ``python -m experiments {run,...}`` in the description
        assert "Command line: 'python -m experiments {run,reproduce,compare,list,show}'." in text
