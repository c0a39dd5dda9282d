"""``python -m experiments compare``: runs and sweeps side by side, numbers from metrics.json."""

from __future__ import annotations

import csv
import json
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


def test_keys_filter_and_errors(folders, tmp_path):
    _, a, b, _ = folders
    runs = compare.load_runs([a.out, b.out])
    assert [k for k, _ in compare.table_rows(runs, ["std_*"])] == ["std_error"]
    with pytest.raises(ConfigError, match="holds neither metrics.json nor sweep.json"):
        compare.load_runs([tmp_path])
    assert main(["compare", str(a.out), "--keys", "nothing*"]) == 2
