"""``python -m experiments compare``: runs and sweeps side by side, numbers from metrics.json."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import pytest

from experiments.framework import compare, runner
from experiments.framework.cli import main
from experiments.framework.config import ConfigError

TOY = Path(__file__).resolve().parent / "configs" / "toy.yaml"


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("compare")
    kw = dict(progress=False, allow_module=True, overrides={"num_samples": 4, "chunks": 1})
    a = runner.run_experiment(TOY, out=root / "a", **kw)
    b = runner.run_experiment(TOY, out=root / "b", seed=3, **kw)
    s = runner.run_experiment(TOY, out=root / "s", sweep="scale=0.5,3", **kw)
    return root, a, b, s


def test_table_has_each_runs_numbers_and_differing_rows_first(folders, capsys, tmp_path):
    root, a, b, s = folders
    csv_path, png = tmp_path / "t.csv", tmp_path / "t.png"
    args = ["compare", str(a.out), str(b.out), str(s.out), "--csv", str(csv_path)]
    assert main([*args, "--plot", str(png)]) == 0
    out = capsys.readouterr().out.splitlines()
    out = out[out.index("") + 1 :]  # after the config differences
    assert out[0] == "| metric | a | b | s/scale=0.5 | s/scale=3.0 |"
    rows = {r[0]: r[1:] for r in csv.reader(csv_path.read_text().splitlines())}
    sweep = json.loads((s.out / "sweep.json").read_text())["rows"]
    assert rows["n"] == ["4", "4", "4", "4"]
    want = [a.results.metrics["mean"], b.results.metrics["mean"]]
    want += [r["metrics"]["mean"] for r in sweep]
    assert [float(v) for v in rows["mean"]] == pytest.approx(want, rel=1e-12)
    assert rows["sweep_value"] == ["", "", "0.5", "3.0"]  # None for the plain runs
    keys = [line.split(" | ")[0].lstrip("| ") for line in out[2:]]
    assert keys.index("mean") < keys.index("n")  # differing values before equal ones
    assert png.stat().st_size > 1000


def test_config_differences_come_before_the_metrics(folders, capsys, tmp_path):
    root, a, b, s = folders
    assert main(["compare", str(a.out), str(b.out), str(s.out)]) == 0
    out = capsys.readouterr().out.splitlines()
    # by hand: toy.yaml's scale 2.0, seed 0 unless --seed 3 (b), the sweep's scale per value;
    # num_samples 4 and chunks 1 everywhere, so not shown
    assert out[: out.index("")] == [
        "| config | a | b | s/scale=0.5 | s/scale=3.0 |",
        "|---|---|---|---|---|",
        "| seed | 0 | 3 | 0 | 0 |",
        "| scale | 2.0 | 2.0 | 0.5 | 3.0 |",
    ]
    assert out[out.index("") + 1].startswith("| metric | a | b |")

    assert main(["compare", str(a.out), str(a.out)]) == 0
    assert capsys.readouterr().out.splitlines()[:2] == ["config: the same in every run", ""]

    bare = tmp_path / "bare"  # metrics without config.yaml: "?" in every key's row
    bare.mkdir()
    (bare / "metrics.json").write_text((a.out / "metrics.json").read_text())
    assert main(["compare", str(a.out), str(bare)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "| config | a | bare (incomplete) |"
    assert "| num_samples | 4 | ? |" in out[: out.index("")]
    assert "| probes | [0.0, 1.0] | ? |" in out[: out.index("")]

    configs = compare.load_configs([a.out, s.out])
    assert [label for label, _ in configs] == ["a", "s/scale=0.5", "s/scale=3.0"]
    assert [c["scale"] for _, c in configs] == [2.0, 0.5, 3.0]  # from each sub-run's folder


def test_keys_filter_and_errors(folders, tmp_path):
    _, a, b, _ = folders
    runs = compare.load_runs([a.out, b.out])
    assert [k for k, _ in compare.table_rows(runs, ["std_*"])] == ["std_error"]
    with pytest.raises(ConfigError, match="holds neither metrics.json nor sweep.json"):
        compare.load_runs([tmp_path])
    assert main(["compare", str(a.out), "--keys", "nothing*"]) == 2


def _folder(root: Path, name: str, file: str, value) -> Path:
    folder = root / name
    folder.mkdir()
    (folder / file).write_text(json.dumps(value))
    return folder


@pytest.mark.parametrize(
    "file, value, expected",
    [
        ("metrics.json", [1, 2, 3], "a JSON object of metrics, got a list"),
        ("metrics.json", 3.5, "a JSON object of metrics, got a number"),
        ("sweep.json", [], "a JSON object with 'key' and 'rows', got a list"),
        ("sweep.json", {"rows": []}, "a JSON object with 'key' and 'rows', got keys: rows"),
        ("sweep.json", {"key": "k", "rows": {}}, "'rows' to be a list, got an object"),
        ("sweep.json", {"key": "k", "rows": [3]}, "rows[0] to be an object, got a number"),
        (
            "sweep.json",
            {"key": "k", "rows": [{"value": 1}]},
            "rows[0] to hold 'value' and 'metrics', got keys: value",
        ),
        (
            "sweep.json",
            {"key": "k", "rows": [{"value": 1, "metrics": [1]}]},
            "rows[0].metrics to be an object, got a list",
        ),
    ],
)
def test_valid_json_of_the_wrong_shape_exits_2_with_one_line(
    tmp_path, capsys, file, value, expected
):
    folder = _folder(tmp_path, "run", file, value)
    rc = main(["compare", str(folder)])  # was: an AttributeError / TypeError traceback, exit 1
    err = capsys.readouterr().err.splitlines()
    assert rc == 2 and len(err) == 1
    assert err[0] == f"error: compare: {folder / file}: expected {expected}"
    with pytest.raises(ConfigError, match=re.escape(f"compare: {folder / file}: expected")):
        compare.load_runs([folder])


def test_a_good_folder_beside_a_bad_one_still_fails_naming_the_bad_file(folders, tmp_path, capsys):
    _, a, _, _ = folders
    bad = _folder(tmp_path, "bad", "metrics.json", ["not", "metrics"])
    assert main(["compare", str(a.out), str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert (
        err
        == f"error: compare: {bad / 'metrics.json'}: expected a JSON object of metrics, got a list"
    )
