"""Finding experiment modules, reading their ``EXPERIMENT`` record, and resolving a run request
into a :class:`RunSpec`.

The record (:class:`experiments.framework.experiment.Experiment`) and the protocol are described
in ``experiments/__init__.py``.
"""

from __future__ import annotations

import dataclasses
import importlib
import os
import pkgutil
import sys
import types
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from experiments.framework.config import (
    REPO_ROOT,
    RESERVED,
    ConfigError,
    build_config,
    config_keys,
    config_to_dict,
    configs_dir,
    did_you_mean,
    get_path,
    load_yaml,
    merge,
    parse_sweep,
    replace_config,
    resolve_config_path,
)
from experiments.framework.experiment import Experiment


def import_experiment_module(name: str, allow_module: bool = False) -> types.ModuleType:
    """Import the experiment module an ``experiment:`` value names.

    Args:
      name: a plain name (``ch3_lidgpr`` -> ``experiments.ch3_lidgpr``; ``experiments.ch3_lidgpr``
        is the same) or, with ``allow_module``, any dotted import path
        (``tests.experiments.toy_experiment``), resolved from the repository root too.
      allow_module: accept modules outside the ``experiments`` package. Without it only the
        package's experiments (:func:`package_experiments`) are imported, so a config cannot make
        the runner import arbitrary code.

    Raises:
      ConfigError: an unknown experiment, or a module outside the package without
        ``allow_module``.
    """
    plain = name.removeprefix("experiments.")
    if plain in package_experiments():
        return importlib.import_module(f"experiments.{plain}")
    if not allow_module or "." not in name:
        hint = "; pass --allow-module to import another module" if "." in name else ""
        raise ConfigError(
            f"experiment: {name!r} is not an experiment of the experiments package "
            f"(see `python -m experiments list`){hint}"
        )
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as err:
        top = name.split(".")[0]
        if err.name not in (top, name) and not name.startswith(f"{err.name}."):
            raise
        if str(REPO_ROOT) in sys.path or not (REPO_ROOT / top).exists():
            raise ConfigError(f"experiment: no experiment module {name!r}") from err
        sys.path.append(str(REPO_ROOT))
        try:
            return importlib.import_module(name)
        except ModuleNotFoundError as err2:
            raise ConfigError(f"experiment: no experiment module {name!r}") from err2


def load_experiment(name: str, allow_module: bool = False) -> Experiment:
    """Import an experiment module and return its ``EXPERIMENT`` record.

    Args:
      name: the ``experiment:`` value (see :func:`import_experiment_module`).
      allow_module: accept a module outside the ``experiments`` package.

    Raises:
      ConfigError: the module is unknown, not allowed, or has no ``EXPERIMENT`` that is an
        :class:`~experiments.framework.experiment.Experiment`.
    """
    module = import_experiment_module(name, allow_module)
    record = vars(module).get("EXPERIMENT")
    if not isinstance(record, Experiment):
        got = "none" if record is None else type(record).__name__
        raise ConfigError(
            f"experiment: {name} defines no EXPERIMENT = experiments.Experiment(...) (got {got}; "
            "see experiments/__init__.py)"
        )
    return record


def config_names(directory: str | Path | None = None) -> list[str]:
    """Names with a full-scale config ``<configs>/<name>.yaml``, sorted."""
    root = configs_dir(directory)
    if not root.is_dir():
        return []
    return sorted(p.stem for p in root.glob("*.yaml") if not p.stem.endswith("_quick"))


def package_experiments() -> list[str]:
    """The reproductions: every folder ``experiments/<name>/`` that is a package, except
    ``framework`` and names starting with ``_`` (code several reproductions share)."""
    pkg = Path(__file__).resolve().parents[1]
    return sorted(
        m.name
        for m in pkgutil.iter_modules([str(pkg)])
        if m.ispkg and m.name != "framework" and not m.name.startswith("_")
    )


def describe_available(
    directory: str | Path | None = None, allow_module: bool = False
) -> list[tuple[str, str, str, str]]:
    """Rows ``(name, configs, experiment module, description)`` for ``python -m experiments list``.

    Every config name is listed (``configs`` tells whether full and quick variants exist), then
    package experiment modules that have no config. A config naming a module outside the package
    is described only with ``allow_module`` (otherwise its row says why it cannot be loaded).
    """
    root = configs_dir(directory)
    rows, seen = [], set()
    stems = {p.stem.removesuffix("_quick") for p in root.glob("*.yaml")} if root.is_dir() else ()
    for name in sorted(stems):
        full, quick = root / f"{name}.yaml", root / f"{name}_quick.yaml"
        variants = "+".join(v for v, f in (("full", full), ("quick", quick)) if f.is_file())
        module, description = "?", ""
        try:
            module = load_yaml(full if full.is_file() else quick)["experiment"]
            seen.add(module)
            description = load_experiment(module, allow_module).description
        except Exception as err:  # listing must not stop on one broken entry
            description = f"(cannot load: {' '.join(str(err).split())})"
        rows.append((name, variants, module, description))
    for name in package_experiments():
        if name in seen:
            continue
        try:
            description = load_experiment(name).description
        except Exception as err:
            description = f"(cannot load: {' '.join(str(err).split())})"
        rows.append((name, "none", name, description))
    return rows


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """A fully resolved and validated request (nothing has run yet).

    Attributes:
      experiment: the experiment's record.
      module: the ``experiment:`` value it was loaded by (``ch3_lidgpr``, a dotted path).
      name: results name (config file stem without ``_quick``).
      config_path: the YAML file.
      quick: whether it is a quick variant.
      config: the validated ``Config`` instance (for a sweep: the base config).
      seed: base seed; the run's key is ``jax.random.PRNGKey(seed)``.
      seeds: number of vmapped Monte Carlo seeds, or None for a single seed without seed axis.
      sweep: ``(key, values)`` with values type-checked, or None.
      sweep_configs: one validated config per sweep value.
      overrides: the ``--set`` values as given.
    """

    experiment: Experiment
    module: str
    name: str
    config_path: Path
    quick: bool
    config: Any
    seed: int
    seeds: int | None
    sweep: tuple[str, tuple[Any, ...]] | None
    sweep_configs: tuple[Any, ...]
    overrides: dict[str, Any]

    @property
    def sweep_mode(self) -> str | None:
        """``"vmap"`` for a sweep over a traced key, ``"loop"`` otherwise, None without sweep."""
        if self.sweep is None:
            return None
        return "vmap" if self.sweep[0] in self.experiment.traced else "loop"

    def resolved(self, config=None, with_sweep: bool = True) -> dict[str, Any]:
        """The config.yaml content: experiment, seed(s), sweep and every field value."""
        out: dict[str, Any] = {"experiment": self.module, "seed": self.seed}
        if self.seeds is not None:
            out["seeds"] = self.seeds
        if with_sweep and self.sweep is not None:
            out["sweep"] = {self.sweep[0]: list(self.sweep[1])}
        out.update(config_to_dict(self.config if config is None else config))
        return out


def prepare(
    name_or_path: str | os.PathLike,
    quick: bool = False,
    overrides: Mapping[str, Any] | None = None,
    seeds: int | None = None,
    sweep: str | Sequence[Any] | Mapping[str, Sequence[Any]] | None = None,
    seed: int | None = None,
    configs_dir: str | os.PathLike | None = None,
    allow_module: bool = False,
) -> RunSpec:
    """Resolve and validate a run request (arguments as in :func:`run_experiment`).

    Raises:
      ConfigError: missing config, unknown key, wrong type or out-of-range value.
    """
    path, name, is_quick = resolve_config_path(name_or_path, quick, configs_dir)
    raw = load_yaml(path)
    overrides = dict(overrides or {})
    raw.update({k: v for k, v in overrides.items() if k in RESERVED})
    module = str(raw.pop("experiment"))
    experiment = load_experiment(module, allow_module)
    yaml_seed, yaml_seeds, yaml_sweep = (
        raw.pop("seed", 0),
        raw.pop("seeds", None),
        raw.pop("sweep", None),
    )
    seed = yaml_seed if seed is None else seed
    seeds = yaml_seeds if seeds is None else seeds
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"seed: expected an int >= 0, got {seed!r}")
    if seeds is not None and (isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1):
        raise ConfigError(f"seeds: expected an int >= 1, got {seeds!r}")
    fields = {k: v for k, v in overrides.items() if k not in RESERVED}
    config = build_config(experiment.config_cls, merge(raw, fields), module)
    sweep = _normalise_sweep(yaml_sweep if sweep is None else sweep)
    configs: tuple[Any, ...] = ()
    if sweep is not None:
        key, values = sweep
        if key not in config_keys(experiment.config_cls):
            hint = did_you_mean(key, config_keys(experiment.config_cls))
            raise ConfigError(f"{key}: unknown config key for {module} (--sweep){hint}")
        configs = tuple(replace_config(config, key, v) for v in values)
        sweep = (key, tuple(get_path(c, key) for c in configs))
    return RunSpec(
        experiment, module, name, path, is_quick, config, seed, seeds, sweep, configs, overrides
    )


def _normalise_sweep(sweep) -> tuple[str, list[Any]] | None:
    if sweep is None:
        return None
    if isinstance(sweep, str):
        return parse_sweep(sweep)
    if isinstance(sweep, Mapping) and len(sweep) == 1:
        ((key, values),) = sweep.items()
    elif isinstance(sweep, Sequence) and len(sweep) == 2 and isinstance(sweep[0], str):
        key, values = sweep
    else:
        raise ConfigError(f"sweep: expected 'key=v1,v2' or {{key: [values]}}, got {sweep!r}")
    if isinstance(values, str) or not isinstance(values, Sequence) or not values:
        raise ConfigError(f"{key}: sweep values must be a non-empty list, got {values!r}")
    return str(key), list(values)
