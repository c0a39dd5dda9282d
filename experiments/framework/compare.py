"""``python -m experiments compare RUN_DIR...``: the scalar metrics of several runs side by side.

Each argument is a run folder (one holding ``metrics.json``) or a sweep folder (one holding
``sweep.json``), which stands for its sub-runs in sweep order. The metrics are flattened to
``a.b.c`` keys (:func:`experiments.framework.report.scalar_metrics`); the table has one row per
key and one column per run, a blank where a run lacks the key, and the rows whose values differ
between runs first. Before it, a table of the config keys whose values differ between the runs
(each run's ``config.yaml``; a blank where a run lacks the key, ``?`` where it has no
``config.yaml``). ``--keys`` keeps the keys matching shell patterns; ``--plot FILE.png`` draws
one small panel per numeric key (at most :data:`MAX_PANELS`), the runs along the x axis;
``--csv FILE`` writes the table as CSV.
"""

from __future__ import annotations

import csv
import fnmatch
import io as _io
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

from experiments.framework import io
from experiments.framework.config import ConfigError, dotted, read_yaml
from experiments.framework.report import scalar_metrics

MAX_PANELS = 24


def _entries(paths: Sequence[str | Path]) -> list[tuple[str, dict[str, Any], Path | None]]:
    """``[(label, flat scalar metrics, run folder or None), ...]`` (see :func:`load_runs`)."""
    runs = []
    for raw in paths:
        path = Path(raw)
        if (path / "sweep.json").is_file():
            sweep = _check_sweep(path / "sweep.json", _read(path / "sweep.json"))
            for row in sweep["rows"]:
                label = f"{path.name}/{sweep['key']}={row['value']}"
                folder = path / row["folder"] if isinstance(row.get("folder"), str) else None
                runs.append((label, dict(row["metrics"]), folder))
        elif (path / "metrics.json").is_file():
            label = path.name + ("" if (path / "run.json").is_file() else " (incomplete)")
            metrics = _read(path / "metrics.json")
            if not isinstance(metrics, dict):
                _wrong(path / "metrics.json", "a JSON object of metrics", metrics)
            runs.append((label, scalar_metrics(metrics), path))
        else:
            raise ConfigError(f"compare: {path} holds neither metrics.json nor sweep.json")
    if not runs:
        raise ConfigError("compare: expected at least one run folder")
    return runs


def load_runs(paths: Sequence[str | Path]) -> list[tuple[str, dict[str, Any]]]:
    """``[(label, flat scalar metrics), ...]`` of run or sweep folders (sweeps expanded).

    Raises:
      ConfigError: a path that is neither a run folder nor a sweep folder, or a ``metrics.json``
        / ``sweep.json`` that is not JSON or not of the shape the runner writes (the message
        names the file and what was expected).
    """
    return [(label, metrics) for label, metrics, _ in _entries(paths)]


def load_configs(paths: Sequence[str | Path]) -> list[tuple[str, dict[str, Any] | None]]:
    """``[(label, flat config), ...]`` in the order of :func:`load_runs`: each run's
    ``config.yaml`` with nested mappings as dotted keys (None where a run has none).

    Raises:
      ConfigError: as :func:`load_runs`, or a ``config.yaml`` that is not a YAML mapping.
    """
    configs = []
    for label, _, folder in _entries(paths):
        file = None if folder is None else folder / "config.yaml"
        if file is None or not file.is_file():
            configs.append((label, None))
            continue
        try:
            values = read_yaml(file.read_text())
        except (OSError, ValueError, yaml.YAMLError) as err:
            raise ConfigError(
                f"compare: cannot read {file} ({' '.join(str(err).split())})"
            ) from err
        if not isinstance(values, dict):
            _wrong(file, "a YAML mapping of config keys", values)
        configs.append((label, dotted(values)))
    return configs


def _config_cell(value: Any) -> str:
    """A config value as its YAML spelling (``2.0``, ``[0.0, 1.0]``, ``null``, ``true``)."""
    if isinstance(value, str):
        return value
    if isinstance(value, float):
        return repr(value)
    return json.dumps(value, default=str)


def config_differences(configs) -> list[tuple[str, list[str]]]:
    """``[(key, [value per run]), ...]`` for the config keys whose values differ between runs,
    in first-seen order, each value in its YAML spelling (``2.0``, ``[0.0, 1.0]``, ``null``);
    ``""`` where a run lacks the key, ``?`` where it has no config."""
    keys: dict[str, None] = {}
    for _, values in configs:
        keys.update(dict.fromkeys(values or {}))
    rows = []
    for key in keys:
        cells = [
            "?" if v is None else (_config_cell(v[key]) if key in v else "") for _, v in configs
        ]
        if len(set(cells)) > 1:
            rows.append((key, cells))
    return rows


def _kind(value: Any) -> str:
    """What a JSON value is, in words."""
    if isinstance(value, dict):
        return "an object"
    if isinstance(value, list):
        return "a list"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, (int, float)):
        return "a number"
    return "a string" if isinstance(value, str) else "null"


def _wrong(path: Path, expected: str, got: Any, keys: bool = False) -> None:
    shown = f"keys: {', '.join(map(str, got)) or 'none'}" if keys else _kind(got)
    raise ConfigError(f"compare: {path}: expected {expected}, got {shown}")


def _check_sweep(path: Path, sweep: Any) -> dict:
    """``sweep`` (the contents of ``path``) checked to be what the runner writes: an object with
    ``key`` and a list of ``rows``, each an object with ``value`` and an object of ``metrics``."""
    if not isinstance(sweep, dict):
        _wrong(path, "a JSON object with 'key' and 'rows'", sweep)
    if not {"key", "rows"} <= set(sweep):
        _wrong(path, "a JSON object with 'key' and 'rows'", sweep, keys=True)
    if not isinstance(sweep["rows"], list):
        _wrong(path, "'rows' to be a list", sweep["rows"])
    for i, row in enumerate(sweep["rows"]):
        if not isinstance(row, dict):
            _wrong(path, f"rows[{i}] to be an object", row)
        if not {"value", "metrics"} <= set(row):
            _wrong(path, f"rows[{i}] to hold 'value' and 'metrics'", row, keys=True)
        if not isinstance(row["metrics"], dict):
            _wrong(path, f"rows[{i}].metrics to be an object", row["metrics"])
    return sweep


def _read(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise ConfigError(f"compare: cannot read {path} ({err})") from err


def table_rows(runs, patterns: Sequence[str] = ()) -> list[tuple[str, list[Any]]]:
    """``[(key, [value per run or None]), ...]``: keys matching ``patterns`` (all if empty),
    those whose values differ between runs first, each group in first-seen order."""
    keys: dict[str, None] = {}
    for _, metrics in runs:
        keys.update(dict.fromkeys(metrics))
    if patterns:
        keys = {k: None for k in keys if any(fnmatch.fnmatchcase(k, p) for p in patterns)}
    rows = [(k, [m.get(k) for _, m in runs]) for k in keys]
    differ = [r for r in rows if len({json.dumps(v) for v in r[1]}) > 1]
    return differ + [r for r in rows if r not in differ]


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_cell(v) if v is not None else "null" for v in value) + "]"
    return str(value)


def markdown(runs, rows, first: str = "metric") -> str:
    """The comparison as a markdown table (``first``: the heading of the key column)."""
    head = [first, *(label for label, _ in runs)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join([key, *map(_cell, values)]) + " |" for key, values in rows]
    return "\n".join(lines)


def csv_text(runs, rows) -> str:
    """The comparison as CSV (one row per metric)."""
    buf = _io.StringIO()
    writer = csv.writer(buf)
    writer.writerow(["metric", *(label for label, _ in runs)])
    for key, values in rows:
        writer.writerow([key, *("" if v is None else v for v in values)])
    return buf.getvalue()


def figure(runs, rows):
    """One bar panel per numeric metric (at most ``MAX_PANELS``), runs on the x axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    numeric = [
        (k, v)
        for k, v in rows
        if all(x is None or (isinstance(x, (int, float)) and not isinstance(x, bool)) for x in v)
        and any(x is not None for x in v)
    ][:MAX_PANELS]
    if not numeric:
        raise ConfigError("compare: no numeric metric to plot (check --keys)")
    cols = min(4, len(numeric))
    nrows = math.ceil(len(numeric) / cols)
    fig, axes = plt.subplots(nrows, cols, figsize=(3.2 * cols, 2.6 * nrows), squeeze=False)
    labels = [label for label, _ in runs]
    for ax, (key, values) in zip(axes.flat, numeric, strict=False):
        heights = [math.nan if v is None else float(v) for v in values]
        ax.bar(range(len(labels)), heights, color=[f"C{i % 10}" for i in range(len(labels))])
        ax.set_title(key, fontsize=8)
        ax.set_xticks(range(len(labels)), labels, rotation=30, ha="right", fontsize=7)
        ax.tick_params(axis="y", labelsize=7)
    for ax in list(axes.flat)[len(numeric) :]:
        ax.set_visible(False)
    fig.tight_layout()
    return fig


def main(paths, keys=(), plot=None, csv_path=None) -> int:
    """Print the table; write the plot / CSV when asked. Returns the exit status."""
    runs = load_runs(paths)
    rows = table_rows(runs, keys)
    if not rows:
        raise ConfigError(f"compare: no metric matches --keys {' '.join(keys)}")
    if len(runs) > 1:
        configs = load_configs(paths)
        differ = config_differences(configs)
        if differ:
            print(markdown(configs, differ, "config"))
        elif all(values is None for _, values in configs):
            print("config: no config.yaml in these runs")
        else:
            print("config: the same in every run")
        print()
    print(markdown(runs, rows))
    if csv_path:
        io.write_text(csv_path, csv_text(runs, rows))
    if plot:
        io.write_png(plot, figure(runs, rows))
    return 0
