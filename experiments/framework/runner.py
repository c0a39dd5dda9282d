"""The experiment runner: config -> chunks (vmapped over seeds / traced sweeps) -> files.

Entry points: :func:`run_experiment` (one run, a Monte Carlo batch or a sweep) and
:func:`reproduce` (every configured experiment, then ``docs/reproduction.md``). The protocol an
experiment module follows is described in ``experiments/__init__.py``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import functools
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

import safejax
from experiments.framework import io, rundir
from experiments.framework import progress as progress_mod
from experiments.framework.checkpoint import ChunkStore
from experiments.framework.config import (
    REPO_ROOT,
    ConfigError,
    did_you_mean,
    fingerprint,
    get_path,
    reproduction_doc,
    results_dir,
)
from experiments.framework.config import configs_dir as resolve_configs_dir
from experiments.framework.experiment import Experiment
from experiments.framework.registry import RunSpec, config_names, prepare
from experiments.framework.report import (
    Results,
    build_reproduction_doc,
    demote_headings,
    git_commit,
    nonfinite_metrics,
    relink,
    render_report,
    scalar_metrics,
    sweep_table,
)

KILL_BEFORE_ENV = io.KILL_BEFORE_ENV  # test hook: see experiments.framework.io.kill_point
# The distributions whose versions run.json records beside safejax's (null: not installed).
_OTHER_CONFIGS = "set SAFEJAX_CONFIGS=<clone>/configs for another configs directory"
DEPENDENCIES = ("jax", "jaxlib", "flax", "optax", "brax", "gymnax", "numpy", "scipy")


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM, ``signum``) during a run; ``out`` is the run folder, whose finished
    chunks are kept and whose lock is released."""

    def __init__(self, out: Path, signum: int = signal.SIGINT):
        super().__init__(str(out))
        self.out = out
        self.signum = int(signum)


class NonFiniteMetrics(RuntimeError):
    """``summarize`` returned nan / inf metrics the experiment does not declare in its
    ``nan_metrics``; the files are written for inspection, the completion marker is not."""


@dataclasses.dataclass
class Run:
    """What :func:`run_experiment` returns.

    Attributes:
      out: the run directory.
      run_id: ``<UTC timestamp>-<config hash>``.
      results: the experiment's Results (None for a sweep).
      sweep: ``[(value, Results), ...]`` for a sweep, else None.
    """

    out: Path
    run_id: str
    results: Results | None = None
    sweep: list[tuple[Any, Results]] | None = None


def _log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def package_versions() -> dict[str, str | None]:
    """``{"safejax": safejax.__version__, dist: version or None, ...}`` for :data:`DEPENDENCIES`
    (installed distribution versions, from ``importlib.metadata``), as ``run.json`` records them."""
    versions: dict[str, str | None] = {"safejax": safejax.__version__}
    for name in DEPENDENCIES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


@functools.cache
def _compiled(
    experiment: Experiment, seed_axis: bool, sweep_key: str | None, reporting: bool = False
):
    """One chunk: fold its index into the key(s), decode it into a ``Chunk``, vmap ``simulate``
    over seeds and sweep values; jitted as a whole in traced mode.

    ``reporting`` (an in-chunk progress bar listens, ``experiments.framework.progress``) only keys
    the cache: the program traced with a listener holds its callbacks, the other none."""
    del reporting
    traced = experiment.traced

    def call(config, key, index, traced_values):
        chunk = experiment.chunk(config, index)

        def one(k, t):
            return experiment.simulate(config, jax.random.fold_in(k, index), chunk, t)

        f = one
        if seed_axis:
            f = jax.vmap(f, in_axes=(0, None))
        if sweep_key is not None:
            f = jax.vmap(f, in_axes=(None, {k: 0 if k == sweep_key else None for k in traced}))
        return f(key, traced_values)

    return jax.jit(call, static_argnums=0) if experiment.mode == "traced" else call


def traced_inputs(experiment: Experiment, config, sweep=None) -> dict[str, jax.Array]:
    """The ``traced`` dict: every traced key as an array (the sweep key with a leading axis).

    Values go through ``np.asarray`` first so singles and sweeps get the same (strong) dtype.
    """
    traced = {k: jnp.asarray(np.asarray(get_path(config, k))) for k in experiment.traced}
    if sweep is not None:
        traced[sweep[0]] = jnp.asarray(np.asarray(sweep[1]))
    return traced


def compute_outputs(
    experiment: Experiment,
    config,
    key: jax.Array,
    *,
    seeds: int | None = None,
    sweep: tuple[str, Sequence[Any]] | None = None,
    store: ChunkStore | None = None,
    resume: bool = False,
    on_chunk: Callable[[int], None] | None = None,
    progress: bool = False,
    desc: str | None = None,
):
    """Run every chunk of an experiment and stack the outputs.

    For chunk ``c`` the key is ``fold_in(key, c)`` (per seed ``fold_in(split(key, seeds)[i], c)``)
    and one call (jitted in traced mode) evaluates ``simulate`` for all seeds and all traced
    sweep values, with ``experiment.chunk(config, c)`` as its chunk.

    Args:
      experiment: the experiment.
      config: its config (static under jit).
      key: base PRNG key.
      seeds: vmap over ``jax.random.split(key, seeds)``; None for no seed axis.
      sweep: ``(key, values)`` of a traced key to vmap over; None for none.
      store: checkpoint each computed chunk there.
      resume: restore chunks already in ``store`` instead of computing them.
      on_chunk: called with the index after each computed (and checkpointed) chunk.
      progress: show a tqdm bar of the chunks on stderr, and under it the progress the chunk
        reports (``experiments.framework.progress``).
      desc: bar label.

    Returns:
      Pytree of numpy arrays with leading axes ``[value?, seed?, chunk, ...]``.
    """
    n = experiment.num_chunks(config)
    keys = jax.random.split(key, seeds) if seeds is not None else key
    traced = traced_inputs(experiment, config, sweep)
    fn = _compiled(experiment, seeds is not None, sweep[0] if sweep else None, progress)
    done = set(store.completed()) if (store is not None and resume) else set()
    outs = []
    label = desc or "chunks"
    if seeds:
        label += f" ({seeds} seeds)"
    for c in tqdm(range(n), desc=label, unit="chunk", disable=not progress, file=sys.stderr):
        chunk = np.int32(c)
        if c in done:  # with the structure simulate returned (recorded beside the chunk)
            outs.append(store.restore(c))
            continue
        with progress_mod.showing(progress, desc=f"chunk {c}"):
            out = jax.tree.map(np.asarray, jax.device_get(fn(config, keys, chunk, traced)))
        if store is not None:
            store.save(c, out)
        outs.append(out)
        if on_chunk is not None:
            on_chunk(c)
    axis = (seeds is not None) + (sweep is not None)
    return jax.tree.map(lambda *xs: np.stack(xs, axis=axis), *outs)


def _precision(config):
    """float64 for configs with a true ``x64`` field, the ambient default otherwise."""
    return (
        jax.enable_x64(True) if getattr(config, "x64", False) is True else contextlib.nullcontext()
    )


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="milliseconds")


def _display_path(path: Path) -> str:
    path = path.resolve()
    return path.relative_to(REPO_ROOT).as_posix() if path.is_relative_to(REPO_ROOT) else str(path)


def _out_dir(spec: RunSpec, out, resume: bool, results_root) -> tuple[Path, str]:
    digest = fingerprint(spec.resolved())
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%d-%H%M%S")
    run_id = f"{stamp}-{digest}"
    if out is not None:
        return Path(out), run_id
    base = results_dir(results_root) / spec.name
    if resume and base.is_dir():
        earlier = sorted(p.name for p in base.iterdir() if p.name.split("-")[2:3] == [digest])
        if earlier:
            return base / earlier[-1], earlier[-1]
        _log(f"resume: no earlier run of this config under {base}; starting afresh")
    path, k = base / run_id, 1
    while path.exists():
        k += 1
        path = base / f"{run_id}-{k}"
    return path, path.name


def _open_store(directory: Path, digest: str, resuming: bool) -> ChunkStore:
    """The chunk store of one run folder: continued when resuming, else created empty.

    The top folder's fingerprint was checked by :func:`rundir.open_run_folder`; the sub-folders
    of a looped sweep are checked here. Nothing is deleted.
    """
    store = ChunkStore(directory / "checkpoints", digest)
    stored = store.stored_fingerprint() if resuming else None
    if resuming and stored is not None:
        if stored != digest:
            raise ConfigError(
                f"resume: checkpoints in {store.directory} belong to another config "
                f"({stored} != {digest}); pick another --out, or replace them with --overwrite"
            )
        rundir.remove_marker(directory)
        return store
    try:
        store.create()
    except FileExistsError as err:
        raise ConfigError(
            f"resume: {store.directory} holds chunks but no fingerprint.json; pick another "
            "--out, or replace them with --overwrite"
        ) from err
    return store


def _write(out: Path, name: str, write: Callable[[Path], Any]) -> None:
    io.kill_point(name)
    write(out / name)


def _write_results(out: Path, resolved: dict, meta: dict, results: Results, nan_ok=()) -> None:
    """Write one run's files; ``run.json``, the completion marker, goes last (and not at all
    when the metrics hold undeclared nan / inf values: :class:`NonFiniteMetrics`)."""
    if not isinstance(results, Results):
        raise TypeError(f"summarize must return experiments.Results, got {type(results).__name__}")
    rundir.remove_marker(out)
    out.mkdir(parents=True, exist_ok=True)
    _write(out, "config.yaml", lambda p: io.write_yaml(p, resolved))
    _write(out, "metrics.json", lambda p: io.write_json(p, results.metrics))
    if results.timing:
        _write(out, "timing.json", lambda p: io.write_json(p, results.timing))
    _write(out, "arrays.npz", lambda p: io.write_npz(p, results.arrays))
    for name, fig in results.figures.items():
        _write(out, f"{name}.png", lambda p, fig=fig: io.write_png(p, fig))
        if "matplotlib.pyplot" in sys.modules:  # release figures made with pyplot
            sys.modules["matplotlib.pyplot"].close(fig)
    for name, text in results.tables.items():
        _write(out, f"{name}.csv", lambda p, text=text: io.write_text(p, text))
    _write(out, "report.md", lambda p: io.write_text(p, render_report(meta, results.report)))
    bad = nonfinite_metrics(results.metrics, nan_ok)
    if bad:
        more = f" and {len(bad) - 3} more" if len(bad) > 3 else ""
        raise NonFiniteMetrics(
            f"metrics: non-finite value at {', '.join(bad[:3])}{more} (see {out / 'metrics.json'}"
            "); the run is not marked complete"
        )
    _write(out, rundir.MARKER, lambda p: io.write_json(p, {**meta, "finished": _now()}))


def _summarize(spec, config, outputs, index, extras_base, meta_base, out, seconds):
    """measure + summarize for one config (one sweep value), then write its folder."""
    t0 = time.perf_counter()
    measure = spec.experiment.measure
    measurements = {} if measure is None else dict(measure(config))
    sweep_info = None
    if index is not None:
        key, values = spec.sweep
        sweep_info = {"key": key, "value": values[index], "index": index, "values": list(values)}
    extras = {**extras_base, "sweep": sweep_info, "measure": measurements}
    results = spec.experiment.summarize(config, outputs, extras)
    meta = dict(meta_base)
    if sweep_info is not None:
        meta["name"] = f"{spec.name} [{sweep_info['key']}={sweep_info['value']}]"
        meta["sweep_value"] = {k: sweep_info[k] for k in ("key", "value", "index")}
    meta["seconds"] = {**seconds, "summarize": time.perf_counter() - t0}
    resolved = spec.resolved(config, with_sweep=False)
    _write_results(out, resolved, meta, results, spec.experiment.nan_metrics)
    return results


def _sub_dir(out: Path, key: str, index: int, value: Any) -> Path:
    text = "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in str(value))
    return out / f"{index:02d}_{key}={text}"


def run_experiment(
    name_or_path: str | os.PathLike,
    quick: bool = False,
    overrides: Mapping[str, Any] | None = None,
    out: str | os.PathLike | None = None,
    resume: bool = False,
    seeds: int | None = None,
    sweep: str | Sequence[Any] | Mapping[str, Sequence[Any]] | None = None,
    seed: int | None = None,
    *,
    overwrite: bool = False,
    allow_module: bool = False,
    configs_dir: str | os.PathLike | None = None,
    results_root: str | os.PathLike | None = None,
    progress: bool = True,
    on_chunk: Callable[[int], None] | None = None,
) -> Run:
    """Run an experiment and write its folder (the Python form of ``python -m experiments run``).

    Args:
      name_or_path: config name (``<configs>/NAME.yaml``) or path to a YAML file.
      quick: use ``NAME_quick.yaml``.
      overrides: ``{key: value}`` replacing config values (``--set``).
      out: run directory; default ``<results>/NAME/<run-id>/``. It must be missing or empty
        unless ``resume`` or ``overwrite`` says what to do with an earlier run there
        (:mod:`experiments.framework.rundir`); one run at a time holds it (a lock file).
      resume: continue from the checkpoints of an earlier run of the same config (in ``out``, or
        the latest matching run directory under ``<results>/NAME``).
      seeds: number of Monte Carlo seeds, vmapped in one call; None: the config's, else none.
      sweep: ``"key=v1,v2"``, ``(key, [values])`` or ``{key: [values]}``.
      seed: base seed; None: the config's ``seed``, else 0.
      overwrite: delete an earlier run in ``out`` first (``--overwrite``).
      allow_module: let ``experiment:`` name a module outside the ``experiments`` package.
      configs_dir: directory of configs (default ``$SAFEJAX_CONFIGS`` or ``<repo>/configs``).
      results_root: root for default run directories (``$SAFEJAX_RESULTS``, else ``results``
        under the current working directory).
      progress: tqdm bars on stderr.
      on_chunk: called with the chunk index after each computed chunk is checkpointed (an
        exception raised there interrupts the run, as a crash would).

    Returns:
      :class:`Run` with the run directory and Results (per value for a sweep).

    Raises:
      ConfigError: a bad config or option, or a run folder that may not be used this way.
      NonFiniteMetrics: undeclared nan / inf in the metrics (the run is not marked complete).
      RunInterrupted: Ctrl-C, or SIGTERM under the command line (a ``KeyboardInterrupt``
        carrying ``signum``); the finished chunks are kept for ``resume``.
    """
    if resume and overwrite:
        raise ConfigError("--overwrite: cannot be combined with --resume")
    spec = prepare(name_or_path, quick, overrides, seeds, sweep, seed, configs_dir, allow_module)
    out, run_id = _out_dir(spec, out, resume, results_root)
    digest = fingerprint(spec.resolved())
    rundir.make_folder(out)
    try:
        with rundir.RunLock(out):
            resuming = rundir.open_run_folder(out, digest, resume, overwrite)
            return _run_locked(spec, out, run_id, digest, resuming, on_chunk, progress)
    except KeyboardInterrupt as err:  # Ctrl-C, or the command line's SIGTERM (``signum``)
        raise RunInterrupted(out, getattr(err, "signum", signal.SIGINT)) from None


def _run_locked(spec, out, run_id, digest, resuming, on_chunk, progress) -> Run:
    meta = {
        "name": spec.name,
        "experiment": spec.module,
        "config_path": _display_path(spec.config_path),
        "quick": spec.quick,
        "run_id": run_id,
        "seed": spec.seed,
        "seeds": spec.seeds,
        "overrides": io.to_jsonable(spec.overrides),
        "sweep": None,
        "commit": git_commit(),
        "config_hash": digest,
        "started": _now(),
        "jax": {
            "version": jax.__version__,
            "backend": jax.default_backend(),
            "devices": jax.device_count(),
        },
        "versions": package_versions(),
    }
    extras = {
        "seed_axis": spec.seeds is not None,
        "num_seeds": spec.seeds,
        "seed": spec.seed,
        "quick": spec.quick,
    }
    run_one = functools.partial(
        _run_one, spec, resuming=resuming, on_chunk=on_chunk, progress=progress, extras=extras
    )
    if spec.sweep is None:
        return Run(out, run_id, results=run_one(spec.config, out, digest, meta))

    key_name, values = spec.sweep
    meta["sweep"] = {"key": key_name, "values": list(values), "mode": spec.sweep_mode}
    subs = [_sub_dir(out, key_name, i, v) for i, v in enumerate(values)]
    per_value: list[Results] = []
    store = _open_store(out, digest, resuming)  # a looped sweep's top store holds no chunks
    if spec.sweep_mode == "vmap":
        t0 = time.perf_counter()
        with _precision(spec.config):
            outputs = compute_outputs(
                spec.experiment,
                spec.config,
                jax.random.PRNGKey(spec.seed),
                seeds=spec.seeds,
                sweep=spec.sweep,
                store=store,
                resume=resuming,
                on_chunk=on_chunk,
                progress=progress,
                desc=f"{spec.name} sweep {key_name}",
            )
            seconds = {"simulate": time.perf_counter() - t0}
            for i, cfg in enumerate(spec.sweep_configs):
                outputs_i = jax.tree.map(lambda x, i=i: x[i], outputs)
                per_value.append(
                    _summarize(spec, cfg, outputs_i, i, extras, meta, subs[i], seconds)
                )
    else:
        configs = tqdm(
            spec.sweep_configs, desc=f"sweep {key_name}", disable=not progress, file=sys.stderr
        )
        for i, cfg in enumerate(configs):
            sub_digest = fingerprint({**spec.resolved(cfg, with_sweep=False), "sweep_index": i})
            per_value.append(run_one(cfg, subs[i], sub_digest, meta, index=i))
    _write_sweep(out, spec, meta, subs, per_value)
    return Run(out, run_id, sweep=list(zip(values, per_value, strict=True)))


def _run_one(spec, config, out, digest, meta, *, resuming, on_chunk, progress, extras, index=None):
    store = _open_store(out, digest, resuming)
    t0 = time.perf_counter()
    with _precision(config):
        outputs = compute_outputs(
            spec.experiment,
            config,
            jax.random.PRNGKey(spec.seed),
            seeds=spec.seeds,
            store=store,
            resume=resuming,
            on_chunk=on_chunk,
            progress=progress,
            desc=spec.name,
        )
        seconds = {"simulate": time.perf_counter() - t0}
        return _summarize(spec, config, outputs, index, extras, meta, out, seconds)


def _write_sweep(out: Path, spec: RunSpec, meta: dict, subs: list[Path], per_value: list) -> None:
    key, values = spec.sweep
    table = sweep_table(key, values, [r.metrics for r in per_value])
    rows = [
        {"value": v, "folder": s.name, "metrics": scalar_metrics(r.metrics)}
        for v, s, r in zip(values, subs, per_value, strict=True)
    ]
    summary = {"key": key, "mode": spec.sweep_mode, "rows": rows}
    _write(out, "config.yaml", lambda p: io.write_yaml(p, spec.resolved()))
    _write(out, "sweep.json", lambda p: io.write_json(p, summary))
    _write(out, "sweep.md", lambda p: io.write_text(p, table))
    body = [f"## Sweep over `{key}`", "", table]
    for v, s, r in zip(values, subs, per_value, strict=True):
        sub_body = demote_headings(relink(r.report.strip(), Path(s.name), Path(".")))
        body += [f"## {key} = {v} ([folder]({s.name}/))", "", sub_body, ""]
    report = render_report(meta, "\n".join(body))
    _write(out, "report.md", lambda p: io.write_text(p, report))
    _write(out, rundir.MARKER, lambda p: io.write_json(p, {**meta, "finished": _now()}))


def reproduce(
    quick: bool = False,
    configs_dir: str | os.PathLike | None = None,
    results_root: str | os.PathLike | None = None,
    doc_path: str | os.PathLike | None = None,
    progress: bool = True,
    allow_module: bool = False,
    only: Sequence[str] | None = None,
) -> list[tuple[str, Path | BaseException | None]]:
    """Run every experiment that has ``<configs>/<name>.yaml`` and rebuild the reproduction doc.

    Args:
      quick: run the ``<name>_quick.yaml`` variants (names without one are skipped).
      configs_dir: configs directory.
      results_root: results root.
      doc_path: the document to regenerate (default ``$SAFEJAX_DOCS/reproduction.md`` or
        ``<repo>/docs/reproduction.md``).
      progress: progress bars.
      allow_module: let configs name modules outside the ``experiments`` package.
      only: run these experiments and regenerate only their parts of the doc (the others keep
        theirs); None: all.

    Returns:
      ``[(name, run dir | exception | None if skipped), ...]``.

    Raises:
      ConfigError: nothing to run: no configs directory, no ``<name>.yaml`` in it, ``only``
        naming none of them, or ``quick`` with no ``<name>_quick.yaml`` among those selected
        (then nothing is run and no document is written).
    """
    root = resolve_configs_dir(configs_dir)
    names = config_names(root)
    if not names:
        where = "no configs directory" if not root.is_dir() else "no configs (NAME.yaml) in"
        raise ConfigError(
            f"reproduce: {where} {root}; set SAFEJAX_CONFIGS=<clone>/configs (the configs of a "
            "source tree)"
        )
    if only is not None:
        unknown = sorted(set(only) - set(names))
        if unknown or not only:
            hint = "".join(did_you_mean(u, names) for u in unknown[:1])
            raise ConfigError(
                f"only: expected names among the configs of {root} ({', '.join(names)}), "
                f"got {', '.join(unknown) or 'none'}{hint or '; ' + _OTHER_CONFIGS}"
            )
        names = [n for n in names if n in set(only)]
    if quick and not any((root / f"{name}_quick.yaml").is_file() for name in names):
        raise ConfigError(
            f"--quick: no {names[0] + '_quick.yaml' if len(names) == 1 else 'NAME_quick.yaml'} "
            f"in {root} for {', '.join(names)}; run without --quick"
        )
    outcome: list[tuple[str, Path | BaseException | None]] = []
    for name in names:
        if quick and not (root / f"{name}_quick.yaml").is_file():
            _log(f"reproduce: {name} has no {name}_quick.yaml; skipped")
            outcome.append((name, None))
            continue
        _log(f"reproduce: {name}{' (quick)' if quick else ''}")
        try:
            run = run_experiment(
                name,
                quick=quick,
                allow_module=allow_module,
                configs_dir=root,
                results_root=results_root,
                progress=progress,
            )
            outcome.append((name, run.out))
        except Exception as err:  # one failing experiment must not stop the others
            _log(f"reproduce: {name} failed:\n{traceback.format_exc()}")
            outcome.append((name, err))
    if outcome:
        doc = reproduction_doc(doc_path)
        build_reproduction_doc(results_dir(results_root), doc, only=only)
        _log(f"reproduce: wrote {doc}")
    return outcome


__all__ = [
    "NonFiniteMetrics",
    "Run",
    "RunInterrupted",
    "RunSpec",
    "compute_outputs",
    "git_commit",
    "prepare",
    "reproduce",
    "run_experiment",
    "traced_inputs",
]
