"""Config files: resolution, parsing, type checks against the experiment's dataclass.

A config file is YAML::

    experiment: ch6_acrobot     # module in the experiments package, or a dotted import path
    seed: 0                     # optional reserved keys: seed, seeds, sweep
    K: 100                      # every other key is a field of the experiment's Config
    ftlpp:                      # a field typed as a nested config (a library NamedTuple such
      sigma0: 1.0e-3            # as ftlpp.FTLPPConfig, or a dataclass) takes a mapping of its
      alpha0: 1.0e-4            # keys over the field's default: the same as ftlpp.sigma0: 1.0e-3

Values (in the file and in ``--set key=value``, where ``key`` may be dotted: ``ftlpp.sigma0``)
are read with YAML's safe loader (a key given twice is an error) and checked against the field
annotations of the frozen ``Config`` dataclass and, for a nested config, of its fields (messages
name the dotted key); floats must be finite unless the field opts in with
``metadata={ALLOW_NONFINITE: True}``; range checks are the dataclass's own ``__post_init__``.
Every problem raises :class:`ConfigError` with a one-line message that starts with the
offending key.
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
# Field metadata key of a nested config field: ``{key: why}`` for the keys of the nested config
# that are not the user's: the experiment sets them itself (``__post_init__``) from other
# settings, or does not read them, e.g. ``metadata={FIXED: {"capacity": "set from K"}}``. They
# are not config keys (an error naming ``why`` if given; left out of config.yaml and ``show``).
FIXED = "fixed"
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


def is_record(tp: Any) -> bool:
    """Whether ``tp`` is a nested config type: a dataclass or a ``NamedTuple`` class (a library
    config such as ``ftlpp.FTLPPConfig``, or an experiment's own dataclass)."""
    if not isinstance(tp, type):
        return False
    return dataclasses.is_dataclass(tp) or (issubclass(tp, tuple) and hasattr(tp, "_fields"))


def config_fields(cls: type) -> dict[str, Any]:
    """Field name -> resolved type annotation of a dataclass (its ``init`` fields) or of a
    ``NamedTuple`` class."""
    hints = typing.get_type_hints(cls)
    if dataclasses.is_dataclass(cls):
        return {f.name: hints.get(f.name, Any) for f in dataclasses.fields(cls) if f.init}
    return {name: hints.get(name, Any) for name in cls._fields}


def fixed_keys(cls: type, name: str) -> dict[str, str]:
    """The keys of the nested config in field ``name`` of the dataclass ``cls`` that are not
    config keys (``metadata={FIXED: {key: why}}``; ``{}`` for none)."""
    if not dataclasses.is_dataclass(cls):
        return {}
    found = [f for f in dataclasses.fields(cls) if f.name == name]
    return dict(found[0].metadata.get(FIXED, {})) if found else {}


def _record_arm(tp: Any) -> type | None:
    """The nested config type of an annotation: ``tp`` itself, or the one record arm of a union
    (``Revisit | None``); None for any other annotation."""
    if is_record(tp):
        return tp
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        arms = [a for a in typing.get_args(tp) if is_record(a)]
        return arms[0] if len(arms) == 1 else None
    return None


def _field_default(cls: type, name: str) -> Any:
    if dataclasses.is_dataclass(cls):
        for f in dataclasses.fields(cls):
            if f.name == name and f.default is not dataclasses.MISSING:
                return f.default
            if f.name == name and f.default_factory is not dataclasses.MISSING:
                return f.default_factory()
        return None
    return cls._field_defaults.get(name)


def config_keys(cls: type, prefix: str = "", skip=()) -> list[str]:
    """Every settable key of a config class, nested configs' fields as dotted keys
    (``ftlpp.sigma0``; the ``FIXED`` keys, and the fields in ``skip``, left out)."""
    keys = []
    for name, tp in config_fields(cls).items():
        arm = _record_arm(tp)
        if name in skip:
            continue
        if arm is None:
            keys.append(prefix + name)
        else:
            keys += config_keys(arm, f"{prefix}{name}.", fixed_keys(cls, name))
    return keys


def get_path(config, key: str) -> Any:
    """The value of a (dotted) key: ``get_path(config, "ftlpp.sigma0")``."""
    value = config
    for part in key.split("."):
        value = getattr(value, part)
    return value


def nest(values: Mapping[str, Any]) -> dict[str, Any]:
    """Dotted keys as nested mappings, merged key by key with mappings given for the same
    prefix: ``{"a": {"x": 1}, "a.y": 2}`` -> ``{"a": {"x": 1, "y": 2}}`` (a later value of the
    same key wins).

    Raises:
      ConfigError: a prefix that is also given a value that is not a mapping.
    """
    out: dict[str, Any] = {}
    for key, value in values.items():
        parts = str(key).split(".")
        node = out
        for i, part in enumerate(parts[:-1]):
            if part in node and not isinstance(node[part], dict):
                where = ".".join(parts[: i + 1])
                raise ConfigError(f"{key}: {where} is given a value, not a mapping of keys")
            node = node.setdefault(part, {})
        leaf = parts[-1]
        if isinstance(value, Mapping):
            value = nest(value)
            if isinstance(node.get(leaf), dict):
                value = merge(node[leaf], value)
        node[leaf] = value
    return out


def merge(base: Mapping[str, Any], more: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with the values of ``more`` laid over it (both may use dotted keys), nested
    mappings merged key by key (:func:`nest`)."""
    out = nest(base)
    for key, value in nest(more).items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            value = merge(out[key], value)
        out[key] = value
    return out


def build_config(cls: type, values: Mapping[str, Any], where: str = "config"):
    """Construct ``cls(**values)`` after checking keys and types.

    A field whose type is a nested config (:func:`is_record`: a library ``NamedTuple`` such as
    ``ftlpp.FTLPPConfig``, or a dataclass) takes a mapping of its own keys, which override the
    field's default (``ftlpp: {sigma0: 1e-3}``; the same as the dotted key ``ftlpp.sigma0``),
    checked the same way with dotted key names in the messages; its keys listed in the field's
    ``metadata={FIXED: {...}}`` are not the user's and may not be given.

    Args:
      cls: the experiment's frozen ``Config`` dataclass.
      values: field values (reserved keys already removed); dotted keys address nested configs.
      where: used in the unknown-key message (the experiment's name).

    Returns:
      The config instance (lists converted to tuples so it stays hashable).

    Raises:
      ConfigError: unknown key, wrong type, inf / nan in a field without ``ALLOW_NONFINITE``
        metadata, a ``FIXED`` key, or a ``ValueError`` from ``__post_init__``.
    """
    return _build(cls, nest(values), where, "", None, {}, cls)


def _build(cls, values, where, prefix, base, fixed, top):
    fields = config_fields(cls)
    lenient = set()
    if dataclasses.is_dataclass(cls):
        lenient = {f.name for f in dataclasses.fields(cls) if f.metadata.get(ALLOW_NONFINITE)}
    kwargs = {}
    for key, value in values.items():
        name = f"{prefix}{key}"
        if key in fixed:
            raise ConfigError(f"{name}: not a config key of {where} ({fixed[key]})")
        if key not in fields:
            known = [f for f in fields if f not in fixed]
            raise ConfigError(_unknown(name, prefix, known, where, top))
        tp = fields[key]
        arm = _record_arm(tp)
        if arm is not None and isinstance(value, Mapping):
            inner = getattr(base, key) if base is not None else _field_default(cls, key)
            kwargs[key] = _build(
                arm,
                value,
                where,
                f"{name}.",
                inner if isinstance(inner, arm) else None,
                fixed_keys(cls, key),
                top,
            )
            continue
        if arm is not None and value is not None and not isinstance(value, arm):
            raise ConfigError(
                f"{name}: expected a mapping of {arm.__name__} keys, got {value!r} "
                f"({type(value).__name__})"
            )
        kwargs[key] = coerce(name, value, tp)
        if arm is None and key not in lenient and not _all_finite(kwargs[key]):
            raise ConfigError(f"{name}: expected finite numbers, got {value!r}")
    try:
        if base is None:
            return cls(**kwargs)
        if dataclasses.is_dataclass(cls):
            return dataclasses.replace(base, **kwargs)
        return base._replace(**kwargs)
    except ValueError as err:
        msg = " ".join(str(err).split())
        first = msg.split(":", 1)[0].strip()
        if first.split(".")[0] in fields:
            raise ConfigError(f"{prefix}{msg}") from err
        raise ConfigError(f"{prefix[:-1] or 'config'}: {msg}") from err


def _unknown(name: str, prefix: str, fields, where: str, top: type) -> str:
    """The message for an unknown key: the close keys of the whole config (dotted: an old flat
    key ``ftlpp_sigma0`` finds ``ftlpp.sigma0``), then the known keys at that level."""
    hint = did_you_mean(name, config_keys(top))
    known = ", ".join(fields) or "none"
    if prefix:
        return f"{name}: unknown key of {prefix[:-1]} for {where}{hint} (known keys: {known})"
    return f"{name}: unknown config key for {where}{hint} (known keys: {known})"


def replace_config(config, key: str, value: Any):
    """The config with one (dotted) key replaced, with the same checks as :func:`build_config`
    (rebuilt from :func:`config_to_dict`, so ``FIXED`` keys are set again by the config)."""
    cls = type(config)
    return build_config(cls, merge(config_to_dict(config), {key: value}), cls.__module__)


def check_nested(name: str, value, *args):
    """``value.check(*args)`` of a nested library config (for a ``Config.__post_init__``), its
    ``ValueError("field: ...")`` re-raised as ``ValueError("name.field: ...")``."""
    try:
        return value.check(*args)
    except ValueError as err:
        raise ValueError(f"{name}.{' '.join(str(err).split())}") from err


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
    if isinstance(value, (list, tuple)) and not hasattr(value, "_fields"):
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
    """Field values of a config instance as plain YAML/JSON-able data (tuples -> lists, a
    nested config -> a mapping of its keys, without its ``FIXED`` keys)."""

    def plain(v, skip=()):
        if is_record(type(v)):
            return {
                f: plain(getattr(v, f), fixed_keys(type(v), f))
                for f in config_fields(type(v))
                if f not in skip
            }
        return [plain(x) for x in v] if isinstance(v, (list, tuple)) else v

    return plain(config)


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
    """``ValueError("name: ...")`` unless every named field of ``config`` (dotted for a nested
    config's: ``ftlpp.n_grad``) is >= ``minimum`` (for a ``Config.__post_init__``)."""
    for name in names:
        value = get_path(config, name)
        if value < minimum:
            raise ValueError(f"{name}: expected an integer >= {minimum}, got {value}")
