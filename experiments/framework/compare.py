"""``python -m experiments compare RUN_DIR...``: the scalar metrics of several runs side by side.

Each argument is a run folder (one holding ``metrics.json``) or a sweep folder (one holding
``sweep.json``), which stands for its sub-runs in sweep order. The metrics are flattened to
``a.b.c`` keys (:func:`experiments.framework.report.scalar_metrics`); the table has one row per
key and one column per run, a blank where a run lacks the key, and the rows whose values differ
between runs first. ``--keys`` keeps the keys matching shell patterns; ``--plot FILE.png`` draws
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

from experiments.framework import io
from experiments.framework.config import ConfigError
from experiments.framework.report import scalar_metrics

MAX_PANELS = 24


def load_runs(paths: Sequence[str | Path]) -> list[tuple[str, dict[str, Any]]]:
    """``[(label, flat scalar metrics), ...]`` of run or sweep folders (sweeps expanded).

    Raises:
      ConfigError: a path that is neither a run folder nor a sweep folder, or a ``metrics.json``
        / ``sweep.json`` that is not JSON or not of the shape the runner writes (the message
        names the file and what was expected).
    """
    runs = []
    for raw in paths:
        path = Path(raw)
        if (path / "sweep.json").is_file():
            sweep = _check_sweep(path / "sweep.json", _read(path / "sweep.json"))
            for row in sweep["rows"]:
                runs.append((f"{path.name}/{sweep['key']}={row['value']}", dict(row["metrics"])))
        elif (path / "metrics.json").is_file():
            label = path.name + ("" if (path / "run.json").is_file() else " (incomplete)")
            metrics = _read(path / "metrics.json")
            if not isinstance(metrics, dict):
                _wrong(path / "metrics.json", "a JSON object of metrics", metrics)
            runs.append((label, scalar_metrics(metrics)))
        else:
            raise ConfigError(f"compare: {path} holds neither metrics.json nor sweep.json")
    if not runs:
        raise ConfigError("compare: expected at least one run folder")
    return runs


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
    return str(value)


def markdown(runs, rows) -> str:
    """The comparison as a markdown table."""
    head = ["metric", *(label for label, _ in runs)]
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
    print(markdown(runs, rows))
    if csv_path:
        io.write_text(csv_path, csv_text(runs, rows))
    if plot:
        io.write_png(plot, figure(runs, rows))
    return 0
