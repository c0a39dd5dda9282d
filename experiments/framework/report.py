"""Results of an experiment, markdown tables, run reports and ``docs/reproduction.md``."""

from __future__ import annotations

import dataclasses
import datetime
import fnmatch
import functools
import json
import math
import os
import re
import shutil
import subprocess
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from experiments.framework import io
from experiments.framework.config import REPO_ROOT

# Separates the runner's header from the experiment's body in report.md.
BODY_MARKER = "<!-- report body -->"


@dataclasses.dataclass
class Results:
    """What an experiment's ``summarize`` returns.

    Attributes:
      metrics: JSON-able mapping (numbers, strings, lists, nested dicts), saved as metrics.json.
      arrays: name -> array, saved together as arrays.npz.
      figures: name -> matplotlib ``Figure``, each saved as ``<name>.png``.
      tables: name -> CSV text, each saved as ``<name>.csv`` (e.g. every plotted number).
      report: markdown body of report.md, with a paper-vs-ours table
        (:func:`paper_vs_ours_table`); figures are referenced as ``![title](<name>.png)``.
      timing: JSON-able wall-clock measurements, saved as timing.json (kept out of metrics.json,
        which the same config and seed reproduce exactly).
    """

    metrics: dict[str, Any]
    arrays: dict[str, Any] = dataclasses.field(default_factory=dict)
    figures: dict[str, Any] = dataclasses.field(default_factory=dict)
    tables: dict[str, str] = dataclasses.field(default_factory=dict)
    report: str = ""
    timing: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        for field in ("metrics", "timing"):
            if not isinstance(getattr(self, field), Mapping):
                kind = type(getattr(self, field)).__name__
                raise ValueError(f"{field}: expected a dict, got {kind}")
        for field in ("arrays", "figures", "tables"):
            for name in getattr(self, field):
                if not re.fullmatch(r"[A-Za-z0-9_.-]+", str(name)):
                    raise ValueError(f"{field}: name {name!r} must match [A-Za-z0-9_.-]+")
        if not isinstance(self.report, str):
            raise ValueError(f"report: expected a markdown str, got {type(self.report).__name__}")


def format_value(value: Any, digits: int = 4) -> str:
    """Compact cell text: floats to ``digits`` significant digits, None as an em dash."""
    if value is None:
        return "—"
    if isinstance(value, (bool, np.bool_)):
        return str(bool(value))
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return str(value) if not math.isfinite(value) else f"{value:.{digits}g}"
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(format_value(v, digits) for v in np.asarray(value).ravel()) + "]"
    return str(value)


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A GitHub markdown table; cells through :func:`format_value`, ``|`` escaped."""

    def cell(v):
        return format_value(v).replace("|", "\\|").replace("\n", " ")

    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def first_seed(outputs, extras) -> dict:
    """``outputs`` as NumPy arrays, keeping the first Monte Carlo seed when the run had a seed
    axis (host-side experiments that report one run)."""
    out = {k: np.asarray(v) for k, v in outputs.items()}
    if extras.get("seed_axis"):
        out = {k: v[0] for k, v in out.items()}
    return out


def paper_vs_ours_table(rows: Iterable[Sequence[Any]]) -> str:
    """Markdown table comparing the paper's numbers with ours.

    Args:
      rows: ``(quantity, paper, ours)`` or ``(quantity, paper, ours, note)``; ``paper`` may be
        None where the paper gives no number.

    Returns:
      ``| Quantity | Paper | Ours | Note |`` table text.
    """
    full = []
    for row in rows:
        row = tuple(row)
        if len(row) not in (3, 4):
            raise ValueError(f"rows: expected (quantity, paper, ours[, note]), got {row!r}")
        full.append(row if len(row) == 4 else (*row, ""))
    return markdown_table(("Quantity", "Paper", "Ours", "Note"), full)


def scalar_metrics(metrics: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten nested metrics to ``{"a.b": scalar}``, keeping only numbers, bools and strings."""
    out = {}
    for key, value in metrics.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(scalar_metrics(value, f"{name}."))
        elif isinstance(value, (bool, int, float, str, np.generic)) or (
            isinstance(value, np.ndarray) and value.ndim == 0
        ):
            out[name] = io.to_jsonable(value)
    return out


def metric_paths(metrics: Any, prefix: str = "") -> dict[str, Any]:
    """Every leaf of nested metrics by path: ``{"a.b[2]": value}`` (dict keys joined by ``.``,
    list items as ``[i]``)."""
    if isinstance(metrics, Mapping):
        out = {}
        for key, value in metrics.items():
            out.update(metric_paths(value, f"{prefix}.{key}" if prefix else str(key)))
        return out
    if isinstance(metrics, (list, tuple)) or (isinstance(metrics, np.ndarray) and metrics.ndim):
        out = {}
        for i, value in enumerate(metrics):
            out.update(metric_paths(value, f"{prefix}[{i}]"))
        return out
    return {prefix: metrics}


def matches(path: str, patterns: Iterable[str]) -> bool:
    """Whether a metrics path matches one of ``fnmatch`` patterns such as ``"mean_time.*"``
    (``*`` crosses dots; list indices ``[i]`` are dropped from the path before matching)."""
    bare = re.sub(r"\[\d+\]", "", path)
    return any(fnmatch.fnmatchcase(bare, p) for p in patterns)


def nonfinite_metrics(metrics: Mapping[str, Any], allowed: Iterable[str] = ()) -> list[str]:
    """Paths of nan / inf numbers (or their JSON strings ``"nan"``, ``"inf"``, ``"-inf"``) in
    ``metrics``, except those matching ``allowed`` (an experiment's ``nan_metrics``)."""
    allowed = tuple(allowed)
    bad = []
    for path, value in metric_paths(metrics).items():
        if isinstance(value, str):
            finite = value not in ("nan", "inf", "-inf")
        elif isinstance(value, (float, np.floating)) or (
            isinstance(value, np.ndarray) and value.dtype.kind in "fc"
        ):
            finite = bool(np.all(np.isfinite(value)))
        else:
            finite = True
        if not finite and not matches(path, allowed):
            bad.append(path)
    return bad


def sweep_table(key: str, values: Sequence[Any], metrics: Sequence[Mapping[str, Any]]) -> str:
    """Markdown table ``value -> scalar metrics`` for a sweep."""
    flat = [scalar_metrics(m) for m in metrics]
    columns = list(dict.fromkeys(c for f in flat for c in f))
    rows = [(v, *(f.get(c) for c in columns)) for v, f in zip(values, flat, strict=True)]
    return markdown_table((key, *columns), rows)


def render_report(meta: Mapping[str, Any], body: str) -> str:
    """report.md text: a header describing the run, the marker, then the experiment's body."""
    title = meta.get("name", meta.get("experiment", "run"))
    seeds = meta.get("seeds")
    rows = [
        ("experiment", f"`{meta.get('experiment')}`"),
        ("config", f"`{meta.get('config_path')}`"),
        ("quick", "yes" if meta.get("quick") else "no"),
        ("run id", f"`{meta.get('run_id')}`"),
        ("seed", f"{meta.get('seed')}" + (f" ({seeds} Monte Carlo seeds)" if seeds else "")),
    ]
    if meta.get("overrides"):
        rows.append(("overrides", ", ".join(f"`{k}={v}`" for k, v in meta["overrides"].items())))
    if meta.get("sweep"):
        sw = meta["sweep"]
        rows.append(("sweep", f"`{sw['key']}` over {sw['values']} ({sw['mode']})"))
    rows.append(("commit", f"`{meta['commit']}`" if meta.get("commit") else "unknown"))
    head = [f"# {title}", "", "| | |", "|---|---|"]
    head += [f"| {k} | {v} |" for k, v in rows]
    return "\n".join(head) + f"\n\n{BODY_MARKER}\n\n{body.strip()}\n"


def report_body(text: str) -> str:
    """The experiment's part of a report.md (everything after the header marker)."""
    return text.split(BODY_MARKER, 1)[1].strip() if BODY_MARKER in text else text.strip()


FIGURES = "figures"  # beside the doc: the copies of the figures it shows
_LINK = re.compile(r"(!?\[[^\]]*\]\()([^)\s]+)(\))")


def relink(body: str, run_dir: Path, doc_dir: Path) -> str:
    """Rewrite relative markdown links of a run's report so they resolve from ``doc_dir``."""

    def sub(m):
        target = m.group(2)
        if re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:", target) or target.startswith(("/", "#")):
            return m.group(0)
        new = Path(os.path.relpath(run_dir / target, doc_dir)).as_posix()
        return f"{m.group(1)}{new}{m.group(3)}"

    return _LINK.sub(sub, body)


def compact_png(source: Path, dest: Path, colors: int = 256) -> None:
    """Write ``source`` (a PNG) to ``dest`` with an adaptive palette of ``colors`` colours and
    maximal zlib compression (plots have few colours: a few times smaller, visually the same);
    the original is kept where the palette would not be smaller."""
    from PIL import Image

    with Image.open(source) as im:
        small = im.convert("RGB").quantize(colors=colors, method=Image.Quantize.MEDIANCUT)
        tmp = dest.with_name(dest.name + ".tmp")
        small.save(tmp, format="PNG", optimize=True)
    if tmp.stat().st_size < source.stat().st_size:
        os.replace(tmp, dest)
    else:
        tmp.unlink()
        shutil.copyfile(source, dest)


def publish(body: str, run_dir: Path, figures_dir: Path, doc_dir: Path) -> str:
    """Copy the run files a report links to (figures, tables) into ``figures_dir`` and point the
    links there, relative to ``doc_dir``: the doc then works in a clone, where the ignored
    ``results/`` folder does not exist (PNGs through :func:`compact_png`, small enough to
    commit). Links to anything else are kept as they are."""

    def sub(m):
        target = m.group(2)
        source = run_dir / target
        if re.match(r"^[a-zA-Z][a-zA-Z0-9+.-]*:", target) or not source.is_file():
            return m.group(0)
        dest = figures_dir / target
        dest.parent.mkdir(parents=True, exist_ok=True)
        if source.suffix.lower() == ".png":
            compact_png(source, dest)
        else:
            shutil.copyfile(source, dest)
        return f"{m.group(1)}{Path(os.path.relpath(dest, doc_dir)).as_posix()}{m.group(3)}"

    return _LINK.sub(sub, body)


def demote_headings(body: str) -> str:
    """Add one ``#`` to every markdown heading outside code fences (nests a report in a doc)."""
    out, fenced = [], False
    for line in body.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
        out.append("#" + line if not fenced and re.match(r"^#{1,5} ", line) else line)
    return "\n".join(out)


def latest_runs(results_root: str | os.PathLike) -> dict[str, Path]:
    """Experiment name -> its most recently finished run directory: one holding ``run.json``, the
    completion marker the runner writes after every other file (and ``report.md``)."""
    root = Path(results_root)
    latest: dict[str, tuple[str, Path]] = {}
    if not root.is_dir():
        return {}
    for exp_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        for run_dir in exp_dir.iterdir():
            if not (run_dir / "report.md").is_file() or not (run_dir / "run.json").is_file():
                continue
            finished = json.loads((run_dir / "run.json").read_text()).get("finished", "")
            stamp = (str(finished), run_dir.name)
            if exp_dir.name not in latest or stamp > latest[exp_dir.name][0]:
                latest[exp_dir.name] = (stamp, run_dir)
    return {name: run for name, (_, run) in sorted(latest.items())}


def _doc_entry(name: str, run_dir: Path, doc_dir: Path) -> tuple[tuple, str]:
    """The summary-table row and the section of one experiment's run (figures published)."""
    meta = json.loads((run_dir / "run.json").read_text())
    quick = "quick" if meta.get("quick") else "full"
    row = (
        f"[{name}](#{name})",
        f"`{meta.get('config_path')}`",
        quick,
        f"`{run_dir.name}`",
        _commit(meta),
    )
    body = report_body((run_dir / "report.md").read_text())
    figures = doc_dir / FIGURES / name
    if figures.is_dir():
        shutil.rmtree(figures)  # the previous run's copies
    body = demote_headings(publish(body, run_dir.resolve(), figures, doc_dir))
    section = (
        f'<a id="{name}"></a>\n\n## {name}\n\n'
        f"Config `{meta.get('config_path')}` ({quick}), seed {meta.get('seed')}, "
        f"run `{run_dir.name}` (under `results/{name}/`), commit {_commit(meta)}.\n\n"
        f"{body}\n"
    )
    return row, section


_ANCHOR = re.compile(r'^<a id="([^"]+)"></a>$', re.M)


def _doc_entries(text: str) -> dict[str, tuple[str, str]]:
    """``{name: (table row line, section text)}`` of an existing reproduction doc."""
    rows = {
        m.group(1): m.group(0)
        for m in re.finditer(r"^\| \[([^\]]+)\]\(#[^)]*\) \|.*$", text, flags=re.M)
    }
    marks = list(_ANCHOR.finditer(text))
    out = {}
    for i, m in enumerate(marks):
        stop = marks[i + 1].start() if i + 1 < len(marks) else len(text)
        if m.group(1) in rows:
            out[m.group(1)] = (rows[m.group(1)], text[m.start() : stop].rstrip() + "\n")
    return out


def build_reproduction_doc(
    results_root: str | os.PathLike, doc_path: str | os.PathLike, only=None
) -> Path:
    """Regenerate ``docs/reproduction.md`` from the latest run of every experiment.

    Args:
      results_root: the ``results/`` directory (``<name>/<run-id>/report.md``).
      doc_path: the markdown file to write (atomically).
      only: experiment names to regenerate; the others keep their row and section of the
        existing doc (so a doc can be brought up to date one experiment at a time, on machines
        that hold different runs). None: every experiment, from ``results_root`` alone.

    Returns:
      ``doc_path``.
    """
    doc_path = Path(doc_path)
    doc_dir = doc_path.parent.resolve()
    runs = latest_runs(results_root)
    kept = {}
    if only is not None:
        only = set(only)
        old = doc_path.read_text() if doc_path.is_file() else ""
        kept = {k: v for k, v in _doc_entries(old).items() if k not in only}
        runs = {k: v for k, v in runs.items() if k in only}
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    when = (
        f"on {now} from the most recent run of each experiment under `results/`"
        if only is None
        else f"(the sections of {', '.join(sorted(runs)) or 'no experiment'} on {now}, the others "
        "earlier: see each run and commit)"
    )
    parts = [
        "# Reproduction: paper vs ours",
        "",
        f"Regenerated by `python -m experiments reproduce` {when}. Runs marked *quick* use the "
        "reduced `_quick` config (minutes on a CPU); their numbers are indicative, not paper "
        f"scale. Figures are copied to `{FIGURES}/`; a commit flagged *uncommitted tree* marks a "
        "run to redo from a committed one.",
        "",
    ]
    header = ("Experiment", "Config", "Scale", "Run", "Commit")
    entries = dict(kept)  # name -> (table line, section)
    for name, run_dir in runs.items():
        row, section = _doc_entry(name, run_dir, doc_dir)
        entries[name] = (markdown_table(header, [row]).rstrip("\n").split("\n")[-1], section)
    if entries:
        lines = [markdown_table(header, []).rstrip("\n")]
        lines += [entries[name][0] for name in sorted(entries)]
        parts.append("\n".join(lines) + "\n")
    else:
        parts.append("No completed runs yet.\n")
    sections = [entries[name][1] for name in sorted(entries)]
    text = "\n".join(parts) + "\n" + "\n".join(sections)
    return io.write_text(doc_path, text)


def _commit(meta: dict) -> str:
    """The run's commit, flagged when it was made from an uncommitted tree."""
    commit = meta.get("commit") or "unknown"
    return f"{commit} (**uncommitted tree**)" if commit.endswith("+dirty") else commit


@functools.cache
def git_commit() -> str | None:
    """Short commit hash of the repository, ``+dirty`` with local changes; None without git."""
    env = {**os.environ, "GIT_OPTIONAL_LOCKS": "0"}
    cmd = ["git", "-C", str(REPO_ROOT)]

    def git(*args):
        return subprocess.run(
            [*cmd, *args], capture_output=True, text=True, timeout=10, env=env, check=False
        )

    try:
        head = git("rev-parse", "--short=12", "HEAD")
        if head.returncode != 0:
            return None
        status = git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.SubprocessError):
        return None
    return head.stdout.strip() + ("+dirty" if status.stdout.strip() else "")
