"""Config files: resolution, parsing, type checks against the experiment's dataclass.

A config file is flat YAML::

    experiment: ch3_lidgpr      # module in the experiments package, or a dotted import path
    seed: 0                     # optional reserved keys: seed, seeds, sweep
    num_agents: 4               # every other key is a field of the experiment's Config
    snr: 10.0

Values (in the file and in ``--set key=value``) are read with YAML's safe loader (a key given
twice is an error) and checked against the field annotations of the frozen ``Config`` dataclass;
floats must be finite unless the field opts in with ``metadata={ALLOW_NONFINITE: True}``; range
checks are the dataclass's own ``__post_init__``. Every problem raises :class:`ConfigError` with a
one-line message that starts with the offending key.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import json
import math
import os
import types
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

REPO_ROOT = Path(__file__).resolve().parents[2]
RESERVED = ("experiment", "seed", "seeds", "sweep")
# Field metadata key: ``dataclasses.field(default=math.inf, metadata={ALLOW_NONFINITE: True})``
# lets that field take inf / nan; every other float value must be finite.
ALLOW_NONFINITE = "allow_nonfinite"
# The way to a configs directory when none is found (configs ship with the source tree, not the
# wheel).
CONFIGS_HINT = "set SAFEJAX_CONFIGS=<clone>/configs or pass a path to a YAML file"


class ConfigError(ValueError):
    """A bad config, override or command-line value; the message is one line naming the key."""


class _DuplicateKey(yaml.YAMLError):
    def __init__(self, key, first: int, second: int):
        super().__init__(f"{key}: given twice (lines {first} and {second})")
        self.key, self.first, self.second = key, first, second


class _Loader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that rejects a mapping key given twice instead of keeping the last."""


def _construct_mapping(loader: _Loader, node: yaml.MappingNode, deep: bool = False):
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        line = key_node.start_mark.line + 1
        try:
            if key in seen:
                raise _DuplicateKey(key, seen[key], line)
            seen[key] = line
        except TypeError:  # an unhashable key; construct_mapping reports it
            pass
    return loader.construct_mapping(node, deep=deep)


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def read_yaml(text: str) -> Any:
    """``yaml.safe_load`` that raises on a key given twice (``yaml.YAMLError``)."""
    return yaml.load(text, Loader=_Loader)  # noqa: S506 (a SafeLoader subclass)


def configs_dir(path: str | os.PathLike | None = None) -> Path:
    """Directory of config files: ``path``, else ``$SAFEJAX_CONFIGS``, else ``<repo>/configs``."""
    if path is not None:
        return Path(path)
    env = os.environ.get("SAFEJAX_CONFIGS")
    return Path(env) if env else REPO_ROOT / "configs"


def results_dir(path: str | os.PathLike | None = None) -> Path:
    """Root of run outputs: ``path``, else ``$SAFEJAX_RESULTS``, else ``results`` under the
    current working directory (not the source tree, which may be an installed package)."""
    if path is not None:
        return Path(path)
    env = os.environ.get("SAFEJAX_RESULTS")
    return Path(env) if env else Path.cwd() / "results"


def config_stems(directory: str | os.PathLike | None = None) -> list[str]:
    """Experiment names of the configs directory: every ``*.yaml`` stem without ``_quick``."""
    root = configs_dir(directory)
    if not root.is_dir():
        return []
    return sorted({p.stem.removesuffix("_quick") for p in root.glob("*.yaml")})


def did_you_mean(name: str, choices: Sequence[str]) -> str:
    """``"; did you mean 'a'?"`` (or ``'a' or 'b'``) for the close matches of a misspelled name
    among ``choices`` (:func:`difflib.get_close_matches`), else ``""``."""
    close = difflib.get_close_matches(name, list(choices), n=3)
    if not close:
        return ""
    quoted = [repr(c) for c in close]
    alternatives = quoted[0] if len(quoted) == 1 else f"{', '.join(quoted[:-1])} or {quoted[-1]}"
    return f"; did you mean {alternatives}?"


def missing_config(name: str, quick: bool, directory: str | os.PathLike | None = None) -> str:
    """The one-line message for a config name with no file ``<configs>/NAME[_quick].yaml``: what
    was looked for and where, and the way forward (a close name, another configs directory)."""
    root = configs_dir(directory)
    path = root / f"{name}{'_quick' if quick else ''}.yaml"
    if not root.is_dir():
        return f"config: no configs directory {root} (looked for {path.name}); {CONFIGS_HINT}"
    known = config_stems(root)
    if not known:
        return f"config: no configs in {root} (looked for {path.name}); {CONFIGS_HINT}"
    if name in known:  # only the other variant exists
        flag = "without" if quick else "with"
        return f"config: no config file {path} ({name} has no {path.name}; run it {flag} --quick)"
    hint = did_you_mean(name, known)
    if hint:
        return f"config: unknown experiment {name!r}{hint} (no config file {path})"
    return (
        f"config: unknown experiment {name!r}: no config file {path} ('python -m experiments list' "
        f"shows the names); {CONFIGS_HINT}"
    )


def reproduction_doc(path: str | os.PathLike | None = None) -> Path:
    """The regenerated document: ``path``, else ``$SAFEJAX_DOCS/reproduction.md``, else
    ``<repo>/docs/reproduction.md``."""
    if path is not None:
        return Path(path)
    env = os.environ.get("SAFEJAX_DOCS")
    return (Path(env) if env else REPO_ROOT / "docs") / "reproduction.md"


def resolve_config_path(
    name_or_path: str | os.PathLike, quick: bool = False, directory: str | os.PathLike | None = None
) -> tuple[Path, str, bool]:
    """Find the config file for a name or path.

    Args:
      name_or_path: ``NAME`` (-> ``<configs>/NAME.yaml``, or ``NAME_quick.yaml`` when ``quick``)
        or a path to a YAML file (used as given).
      quick: select the ``_quick`` variant of a name.
      directory: configs directory (see :func:`configs_dir`).

    Returns:
      ``(path, name, quick)``: the file, the experiment's results name (the file stem without
      ``_quick``) and whether the file is a quick variant.
    """
    text = os.fspath(name_or_path)
    as_path = Path(text)
    if text.endswith((".yaml", ".yml")) or as_path.is_file():
        if not as_path.is_file():
            raise ConfigError(f"config: no such file {text}")
        path = as_path
    else:
        root = configs_dir(directory)
        if not root.is_dir():
            raise ConfigError(
                f"config: no configs directory {root} (configs ship with the source tree, not the "
                f"wheel); {CONFIGS_HINT}"
            )
        path = root / f"{text}{'_quick' if quick else ''}.yaml"
        if not path.is_file():
            raise ConfigError(missing_config(text, quick, root))
    stem = path.stem
    is_quick = stem.endswith("_quick")
    return path, stem[: -len("_quick")] if is_quick else stem, is_quick or quick


def load_yaml(path: str | os.PathLike) -> dict[str, Any]:
    """Read a flat config mapping (UTF-8 YAML, no key twice); it must name its ``experiment``."""
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(
            f"config: {path} is not UTF-8 text (byte {err.object[err.start]:#04x} at offset "
            f"{err.start})"
        ) from err
    except OSError as err:
        raise ConfigError(f"config: cannot read {path} ({err.strerror or err})") from err
    try:
        raw = read_yaml(text)
    except _DuplicateKey as err:
        raise ConfigError(
            f"{err.key}: given twice in {path} (lines {err.first} and {err.second})"
        ) from err
    except yaml.YAMLError as err:
        msg = " ".join(str(err).split())
        raise ConfigError(f"config: {path} is not valid YAML ({msg})") from err
    if not isinstance(raw, dict):
        raise ConfigError(f"config: {path} must hold a mapping of key: value")
    if not isinstance(raw.get("experiment"), str):
        raise ConfigError(f"experiment: {path} must set 'experiment: <module>'")
    return raw


def parse_assignment(text: str, option: str = "--set") -> tuple[str, Any]:
    """Split ``key=value`` and read the value with ``yaml.safe_load``."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"{option}: expected key=value, got {text!r}")
    return key, _yaml_value(key, value)


def parse_overrides(items: Sequence[str] | None) -> dict[str, Any]:
    """``["a=1", "b=[1, 2]"]`` -> ``{"a": 1, "b": [1, 2]}``."""
    return dict(parse_assignment(item) for item in items or ())


def parse_sweep(text: str) -> tuple[str, list[Any]]:
    """``"key=v1,v2,..."`` -> ``(key, [v1, v2, ...])``; commas inside brackets do not split."""
    key, sep, rest = text.partition("=")
    key = key.strip()
    if not sep or not key or not rest.strip():
        raise ConfigError(f"--sweep: expected key=v1,v2,..., got {text!r}")
    parts, depth, start = [], 0, 0
    for i, ch in enumerate(rest):
        depth += ch in "[({"
        depth -= ch in "])}"
        if ch == "," and depth == 0:
            parts.append(rest[start:i])
            start = i + 1
    parts.append(rest[start:])
    return key, [_yaml_value(key, p) for p in parts]


def _yaml_value(key: str, text: str) -> Any:
    try:
        return read_yaml(text)
    except _DuplicateKey as err:
        raise ConfigError(f"{key}: key {err.key!r} given twice in value {text!r}") from err
    except yaml.YAMLError as err:
        raise ConfigError(f"{key}: cannot read value {text!r} as YAML") from err


def config_fields(cls: type) -> dict[str, Any]:
    """Field name -> resolved type annotation of a dataclass."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints.get(f.name, Any) for f in dataclasses.fields(cls) if f.init}


def build_config(cls: type, values: Mapping[str, Any], where: str = "config"):
    """Construct ``cls(**values)`` after checking keys and types.

    Args:
      cls: the experiment's frozen ``Config`` dataclass.
      values: field values (reserved keys already removed).
      where: used in the unknown-key message (the experiment's name).

    Returns:
      The config instance (lists converted to tuples so it stays hashable).

    Raises:
      ConfigError: unknown key, wrong type, inf / nan in a field without ``ALLOW_NONFINITE``
        metadata, or a ``ValueError`` from ``__post_init__``.
    """
    fields = config_fields(cls)
    lenient = {f.name for f in dataclasses.fields(cls) if f.metadata.get(ALLOW_NONFINITE)}
    kwargs = {}
    for key, value in values.items():
        if key not in fields:
            known = ", ".join(fields) or "none"
            raise ConfigError(f"{key}: unknown config key for {where} (known keys: {known})")
        kwargs[key] = coerce(key, value, fields[key])
        if key not in lenient and not _all_finite(kwargs[key]):
            raise ConfigError(f"{key}: expected finite numbers, got {value!r}")
    try:
        return cls(**kwargs)
    except ValueError as err:
        msg = " ".join(str(err).split())
        first = msg.split(":", 1)[0].strip()
        raise ConfigError(msg if first in fields else f"config: {msg}") from err


def replace_config(config, key: str, value: Any):
    """``dataclasses.replace`` with the same type checks as :func:`build_config`."""
    values = {f: getattr(config, f) for f in config_fields(type(config))}
    values[key] = value
    return build_config(type(config), values, type(config).__module__)


def coerce(key: str, value: Any, annotation: Any) -> Any:
    """Check ``value`` against ``annotation`` and return it in canonical form.

    Supported annotations: ``int``, ``float`` (ints and numeric strings such as ``1e-3``, which
    YAML 1.1 reads as strings, are accepted), ``bool``, ``str``, ``Literal[...]``,
    ``tuple[T, ...]`` / ``tuple[T1, T2]`` / ``list[T]`` (stored as tuples), ``X | None`` and
    ``Any``.

    Raises:
      ConfigError: naming ``key``, the expected type and the value.
    """
    ok, out = _coerce(value, annotation)
    if not ok:
        raise ConfigError(
            f"{key}: expected {_type_name(annotation)}, got {value!r} ({type(value).__name__})"
        )
    return out


def _coerce(value: Any, tp: Any) -> tuple[bool, Any]:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is Any:
        return True, _freeze(value)
    if tp is type(None):
        return value is None, None
    if tp is bool:
        return isinstance(value, bool), value
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool), value
    if tp is float:
        if isinstance(value, bool):
            return False, None
        if isinstance(value, (int, float)):
            return True, float(value)
        if isinstance(value, str):
            try:
                return True, float(value)
            except ValueError:
                return False, None
        return False, None
    if tp is str:
        return isinstance(value, str), value
    if origin is typing.Literal:
        for choice in args:
            if type(choice) is type(value) and choice == value:
                return True, value
        return False, None
    if origin in (typing.Union, types.UnionType):
        for arm in args:
            ok, out = _coerce(value, arm)
            if ok:
                return True, out
        return False, None
    if tp in (tuple, list) or origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            return False, None
        if not args:
            return True, _freeze(value)
        if origin is tuple and not (len(args) == 2 and args[1] is Ellipsis):
            if len(args) != len(value):
                return False, None
            arms = args
        else:
            arms = (args[0],) * len(value)
        items = [_coerce(v, a) for v, a in zip(value, arms, strict=True)]
        if not all(ok for ok, _ in items):
            return False, None
        return True, tuple(out for _, out in items)
    if isinstance(tp, type):
        return isinstance(value, tp), value
    return True, _freeze(value)


def _all_finite(value: Any) -> bool:
    """False if ``value`` is, or (in tuples) holds, an inf or nan float."""
    if isinstance(value, (list, tuple)):
        return all(_all_finite(v) for v in value)
    return not isinstance(value, float) or math.isfinite(value)


def _freeze(value: Any) -> Any:
    if isinstance(value, (list, tuple)):
        return tuple(_freeze(v) for v in value)
    return value


def _type_name(tp: Any) -> str:
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in args)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type_name(a) for a in args)
    if origin in (tuple, list):
        if len(args) == 2 and args[1] is Ellipsis:
            return f"a list of {_type_name(args[0])}"
        if args:
            return "a list [" + ", ".join(_type_name(a) for a in args) + "]"
        return "a list"
    if tp is type(None):
        return "null"
    return getattr(tp, "__name__", str(tp))


def config_to_dict(config) -> dict[str, Any]:
    """Field values of a config instance as plain YAML/JSON-able data (tuples -> lists)."""

    def plain(v):
        return [plain(x) for x in v] if isinstance(v, (list, tuple)) else v

    return {f: plain(getattr(config, f)) for f in config_fields(type(config))}


def dotted(values: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mappings (a nested config's values) flattened to dotted keys."""
    out = {}
    for key, value in values.items():
        if isinstance(value, Mapping):
            out.update(dotted(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def fingerprint(resolved: Mapping[str, Any]) -> str:
    """Short stable hash of a resolved config (8 hex digits)."""
    text = json.dumps(resolved, sort_keys=True, default=str)
    return hashlib.sha1(text.encode("utf-8")).hexdigest()[:8]


def check_at_least(config, names: Sequence[str], minimum: int = 1) -> None:
    """``ValueError("name: ...")`` unless every named field of ``config`` is >= ``minimum``
    (for a ``Config.__post_init__``)."""
    for name in names:
        value = getattr(config, name)
        if value < minimum:
            raise ValueError(f"{name}: expected an integer >= {minimum}, got {value}")
