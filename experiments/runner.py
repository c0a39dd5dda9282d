"""The experiment runner: config -> jitted chunks (vmapped over seeds / traced sweeps) -> files.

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
import sys
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from experiments import io
from experiments.checkpoint import ChunkStore
from experiments.config import REPO_ROOT, ConfigError, fingerprint, reproduction_doc, results_dir
from experiments.config import configs_dir as resolve_configs_dir
from experiments.registry import Experiment, RunSpec, config_names, prepare
from experiments.report import (
    Results,
    build_reproduction_doc,
    demote_headings,
    git_commit,
    relink,
    render_report,
    scalar_metrics,
    sweep_table,
)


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


@functools.cache
def _compiled(
    simulate: Callable,
    seed_axis: bool,
    sweep_key: str | None,
    traced: tuple[str, ...],
    jit_whole: bool = True,
):
    """``jit`` of one chunk: fold the chunk into the key(s), vmap over seeds and sweep values."""

    def call(config, key, chunk, traced_values):
        def one(k, t):
            return simulate(config, jax.random.fold_in(k, chunk), chunk, t)

        f = one
        if seed_axis:
            f = jax.vmap(f, in_axes=(0, None))
        if sweep_key is not None:
            f = jax.vmap(f, in_axes=(None, {k: 0 if k == sweep_key else None for k in traced}))
        return f(key, traced_values)

    return jax.jit(call, static_argnums=0) if jit_whole else call


def traced_inputs(experiment: Experiment, config, sweep=None) -> dict[str, jax.Array]:
    """The ``traced`` dict: every TRACED key as an array (the sweep key with a leading axis).

    Values go through ``np.asarray`` first so singles and sweeps get the same (strong) dtype.
    """
    traced = {k: jnp.asarray(np.asarray(getattr(config, k))) for k in experiment.traced}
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
    and one jitted call evaluates ``simulate`` for all seeds and all traced sweep values.

    Args:
      experiment: the experiment.
      config: its config (static under jit).
      key: base PRNG key.
      seeds: vmap over ``jax.random.split(key, seeds)``; None for no seed axis.
      sweep: ``(key, values)`` of a TRACED key to vmap over; None for none.
      store: checkpoint each computed chunk there.
      resume: restore chunks already in ``store`` instead of computing them.
      on_chunk: called with the index after each computed (and checkpointed) chunk.
      progress: show a tqdm bar on stderr.
      desc: bar label.

    Returns:
      Pytree of numpy arrays with leading axes ``[value?, seed?, chunk, ...]``.
    """
    n = experiment.num_chunks(config)
    keys = jax.random.split(key, seeds) if seeds is not None else key
    traced = traced_inputs(experiment, config, sweep)
    fn = _compiled(
        experiment.simulate,
        seeds is not None,
        sweep[0] if sweep else None,
        tuple(experiment.traced),
        experiment.jit_simulate,
    )
    done = set(store.completed()) if (store is not None and resume) else set()
    abstract = None
    outs = []
    label = desc or experiment.name
    if seeds:
        label += f" ({seeds} seeds)"
    for c in tqdm(range(n), desc=label, unit="chunk", disable=not progress, file=sys.stderr):
        chunk = np.int32(c)
        if c in done:
            if abstract is None and experiment.jit_simulate:
                abstract = jax.eval_shape(functools.partial(fn, config), keys, chunk, traced)
            # a host-side simulate cannot be traced: its chunks come back as saved
            outs.append(store.restore(c, abstract))
            continue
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


def _open_store(directory: Path, digest: str, resume: bool) -> ChunkStore:
    store = ChunkStore(directory / "checkpoints", digest)
    stored = store.stored_fingerprint() if resume else None
    if stored is None:
        store.reset()
    elif stored != digest:
        raise ConfigError(
            f"resume: checkpoints in {store.directory} belong to another config "
            f"({stored} != {digest}); run without --resume or pick another --out"
        )
    return store


def _write_results(out: Path, resolved: dict, meta: dict, results: Results) -> None:
    """Write one run's files; report.md goes last, so its presence marks a complete run."""
    if not isinstance(results, Results):
        raise TypeError(f"summarize must return experiments.Results, got {type(results).__name__}")
    out.mkdir(parents=True, exist_ok=True)
    io.write_yaml(out / "config.yaml", resolved)
    io.write_json(out / "metrics.json", results.metrics)
    io.write_npz(out / "arrays.npz", results.arrays)
    for name, fig in results.figures.items():
        io.write_png(out / f"{name}.png", fig)
        if "matplotlib.pyplot" in sys.modules:  # release figures made with pyplot
            sys.modules["matplotlib.pyplot"].close(fig)
    for name, text in results.tables.items():
        io.write_text(out / f"{name}.csv", text)
    io.write_json(out / "run.json", {**meta, "finished": _now()})
    io.write_text(out / "report.md", render_report(meta, results.report))


def _summarize(spec, config, outputs, index, extras_base, meta_base, out, seconds):
    """measure + summarize for one config (one sweep value), then write its folder."""
    t0 = time.perf_counter()
    measurements = spec.experiment.measure(config)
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
    _write_results(out, spec.resolved(config, with_sweep=False), meta, results)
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
      out: run directory; default ``<results>/NAME/<run-id>/``.
      resume: continue from the checkpoints of an earlier run of the same config (in ``out``, or
        the latest matching run directory under ``<results>/NAME``).
      seeds: number of Monte Carlo seeds, vmapped in one call; None: the config's, else none.
      sweep: ``"key=v1,v2"``, ``(key, [values])`` or ``{key: [values]}``.
      seed: base seed; None: the config's ``seed``, else 0.
      configs_dir: directory of configs (default ``$SAFEJAX_CONFIGS`` or ``<repo>/configs``).
      results_root: root for default run directories (``$SAFEJAX_RESULTS`` or ``<repo>/results``).
      progress: tqdm bars on stderr.
      on_chunk: called with the chunk index after each computed chunk is checkpointed (an
        exception raised there interrupts the run, as a crash would).

    Returns:
      :class:`Run` with the run directory and Results (per value for a sweep).
    """
    spec = prepare(name_or_path, quick, overrides, seeds, sweep, seed, configs_dir)
    out, run_id = _out_dir(spec, out, resume, results_root)
    digest = fingerprint(spec.resolved())
    meta = {
        "name": spec.name,
        "experiment": spec.experiment.name,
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
    }
    extras = {
        "seed_axis": spec.seeds is not None,
        "num_seeds": spec.seeds,
        "seed": spec.seed,
        "quick": spec.quick,
    }
    out.mkdir(parents=True, exist_ok=True)
    if spec.sweep is None:
        results = _run_one(spec, spec.config, out, digest, resume, on_chunk, progress, extras, meta)
        return Run(out, run_id, results=results)

    key_name, values = spec.sweep
    meta["sweep"] = {"key": key_name, "values": list(values), "mode": spec.sweep_mode}
    subs = [_sub_dir(out, key_name, i, v) for i, v in enumerate(values)]
    per_value: list[Results] = []
    if spec.sweep_mode == "vmap":
        store = _open_store(out, digest, resume)
        t0 = time.perf_counter()
        with _precision(spec.config):
            outputs = compute_outputs(
                spec.experiment,
                spec.config,
                jax.random.PRNGKey(spec.seed),
                seeds=spec.seeds,
                sweep=spec.sweep,
                store=store,
                resume=resume,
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
        for i, cfg in enumerate(
            tqdm(
                spec.sweep_configs, desc=f"sweep {key_name}", disable=not progress, file=sys.stderr
            )
        ):
            sub_digest = fingerprint({**spec.resolved(cfg, with_sweep=False), "sweep_index": i})
            per_value.append(
                _run_one(
                    spec,
                    cfg,
                    subs[i],
                    sub_digest,
                    resume,
                    on_chunk,
                    progress,
                    extras,
                    meta,
                    index=i,
                )
            )
    _write_sweep(out, spec, meta, subs, per_value)
    return Run(out, run_id, sweep=list(zip(values, per_value, strict=True)))


def _run_one(spec, config, out, digest, resume, on_chunk, progress, extras, meta, index=None):
    store = _open_store(out, digest, resume)
    t0 = time.perf_counter()
    with _precision(config):
        outputs = compute_outputs(
            spec.experiment,
            config,
            jax.random.PRNGKey(spec.seed),
            seeds=spec.seeds,
            store=store,
            resume=resume,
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
    io.write_yaml(out / "config.yaml", spec.resolved())
    io.write_json(out / "sweep.json", {"key": key, "mode": spec.sweep_mode, "rows": rows})
    io.write_text(out / "sweep.md", table)
    body = [f"## Sweep over `{key}`", "", table]
    for v, s, r in zip(values, subs, per_value, strict=True):
        sub_body = demote_headings(relink(r.report.strip(), Path(s.name), Path(".")))
        body += [f"## {key} = {v} ([folder]({s.name}/))", "", sub_body, ""]
    io.write_json(out / "run.json", {**meta, "finished": _now()})
    io.write_text(out / "report.md", render_report(meta, "\n".join(body)))


def reproduce(
    quick: bool = False,
    configs_dir: str | os.PathLike | None = None,
    results_root: str | os.PathLike | None = None,
    doc_path: str | os.PathLike | None = None,
    progress: bool = True,
) -> list[tuple[str, Path | BaseException | None]]:
    """Run every experiment that has ``<configs>/<name>.yaml`` and rebuild the reproduction doc.

    Args:
      quick: run the ``<name>_quick.yaml`` variants (names without one are skipped).
      configs_dir: configs directory.
      results_root: results root.
      doc_path: the document to regenerate (default ``$SAFEJAX_DOCS/reproduction.md`` or
        ``<repo>/docs/reproduction.md``).
      progress: progress bars.

    Returns:
      ``[(name, run dir | exception | None if skipped), ...]``; empty when there are no configs
      (then no document is written).
    """
    root = resolve_configs_dir(configs_dir)
    outcome: list[tuple[str, Path | BaseException | None]] = []
    for name in config_names(root):
        if quick and not (root / f"{name}_quick.yaml").is_file():
            _log(f"reproduce: {name} has no {name}_quick.yaml; skipped")
            outcome.append((name, None))
            continue
        _log(f"reproduce: {name}{' (quick)' if quick else ''}")
        try:
            run = run_experiment(
                name, quick=quick, configs_dir=root, results_root=results_root, progress=progress
            )
            outcome.append((name, run.out))
        except Exception as err:  # one failing experiment must not stop the others
            _log(f"reproduce: {name} failed:\n{traceback.format_exc()}")
            outcome.append((name, err))
    if outcome:
        doc = reproduction_doc(doc_path)
        build_reproduction_doc(results_dir(results_root), doc)
        _log(f"reproduce: wrote {doc}")
    return outcome


__all__ = [
    "Run",
    "RunSpec",
    "compute_outputs",
    "git_commit",
    "prepare",
    "reproduce",
    "run_experiment",
    "traced_inputs",
]
