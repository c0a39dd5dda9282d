"""``python -m experiments show NAME``: an experiment's config keys, types, defaults and help.

The help text of a key comes from, in this order: the field's ``metadata={"help": ...}``; an
entry naming it in an ``Attributes:`` section of the docstring of the ``Config`` class or of a
base class (``name: text``; ``a, b: text`` or ``a / b: text`` for several keys;
``prefix_*: text`` for a shell pattern; continuation lines indented deeper; several entries on
one line separated by ``; `` or ``. ``); a string literal right after the field (an attribute
docstring); a trailing ``#`` comment on the field's line. Exact names come first (the class's
own docstring before its bases'), patterns last. A field whose type is a nested config (a
library ``NamedTuple`` or a dataclass) is shown with dotted keys, ``ftlpp.sigma0``, without the
keys that are not the user's (``config.FIXED``). A key without help shows its type and default
only.
"""

from __future__ import annotations

import ast
import dataclasses
import fnmatch
import inspect
import io as _io
import re
import textwrap
import tokenize
import types
import typing
from pathlib import Path
from typing import Any

import yaml

from experiments.framework.config import (
    ConfigError,
    config_fields,
    config_stems,
    configs_dir,
    did_you_mean,
    dotted,
    fixed_keys,
    is_record,
    load_yaml,
    resolve_config_path,
)

_NAMES = r"[A-Za-z_*][\w*]*(?:\s*[,/]\s*[A-Za-z_*][\w*]*)*"
_ENTRY = re.compile(rf"^({_NAMES})\s*(?:\([^)]*\))?:\s*(.*)$")
# a further entry inside an entry's text: "...; name: text" or "... .  other, keys: text"
_SPLIT = re.compile(rf"(?:(?<=;)|(?<=\.))\s+({_NAMES}):\s")
_SECTION = re.compile(r"^[A-Z][A-Za-z ]*:$")


def plain_text(text: str) -> str:
    """Docstring markup as plain text: ``x`` and :role:`x` become 'x' and x."""
    text = re.sub(r":[\w:]+:`~?([^`]+)`", r"\1", text)
    text = re.sub(r"``([^`]+)``", r"'\1'", text)
    return re.sub(r"`([^`]+)`", r"'\1'", text)


def _names(text: str) -> list[str]:
    return [n.strip() for n in re.split(r"[,/]", text)]


def _split_entry(text: str, fields) -> list[tuple[str, str]]:
    """``"x; b: y.  c: z"`` -> ``[("", "x"), ("b", "y."), ("c", "z")]``, split only where every
    name before a ``:`` is (or, as a pattern, matches) a field (all names when ``fields`` is
    None)."""
    pieces, names, start = [], "", 0
    for match in _SPLIT.finditer(text):
        keys = _names(match.group(1))
        if fields is not None and not all(fnmatch.filter(fields, k) for k in keys):
            continue
        pieces.append((names, text[start : match.start()].strip().removesuffix(";")))
        names, start = match.group(1), match.end()
    return [*pieces, (names, text[start:].strip())]


def attributes_entries(doc: str | None, fields=None) -> list[tuple[list[str], str]]:
    """The entries of a Google-style ``Attributes:`` section: ``[([names], text), ...]``.

    ``names`` are field names or shell patterns (``adapt_*``); the text joins continuation
    lines. Several entries on one line (``r_w: ratio; field_seed: which field``, ``a: x.  b: y``)
    are split where the piece before ``:`` names ``fields`` (any names when None).
    """
    if not doc:
        return []
    lines = inspect.cleandoc(doc).splitlines()
    start = next((i for i, line in enumerate(lines) if line.strip() == "Attributes:"), None)
    if start is None:
        return []
    header = len(lines[start]) - len(lines[start].lstrip())
    raw: list[list[str]] = []  # [names text, text, continuation...]
    indent = None
    for line in lines[start + 1 :]:
        if not line.strip():
            break
        depth = len(line) - len(line.lstrip())
        if indent is None:
            indent = depth
        if depth < indent or (depth == header and _SECTION.match(line.strip())):
            break
        match = _ENTRY.match(line.strip()) if depth == indent else None
        if match:
            raw.append([match.group(1), match.group(2)])
        elif raw and depth >= indent:
            raw[-1].append(line.strip())
        else:
            break
    entries = []
    for names, *text in raw:
        for i, (more, piece) in enumerate(_split_entry(" ".join(t for t in text if t), fields)):
            entries.append((_names(more if i else names), " ".join(piece.split())))
    return entries


def _source_docs(cls: type) -> tuple[dict[str, str], dict[str, str]]:
    """``(attribute docstrings, trailing comments)`` of the fields in ``cls``'s own source."""
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}, {}
    try:
        tree = ast.parse(source)
    except SyntaxError:
        return {}, {}
    comments = {}
    try:
        for tok in tokenize.generate_tokens(_io.StringIO(source).readline):
            if tok.type == tokenize.COMMENT:
                comments[tok.start[0]] = tok.string.lstrip("#").strip()
    except tokenize.TokenError:
        pass
    body = tree.body[0].body if tree.body and isinstance(tree.body[0], ast.ClassDef) else []
    docstrings, trailing = {}, {}
    for node, after in zip(body, [*body[1:], None], strict=True):
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        name = node.target.id
        if (
            isinstance(after, ast.Expr)
            and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)
        ):
            docstrings[name] = " ".join(inspect.cleandoc(after.value.value).split())
        if node.end_lineno in comments:
            trailing[name] = comments[node.end_lineno]
    return docstrings, trailing


def field_help(cls: type) -> dict[str, str]:
    """Field name -> its help text (module docstring: where it comes from) of a dataclass or a
    ``NamedTuple`` class; fields without help are left out."""
    names = list(config_fields(cls))
    found: dict[str, str] = {}
    for f in dataclasses.fields(cls) if dataclasses.is_dataclass(cls) else ():
        if f.metadata.get("help"):
            found[f.name] = str(f.metadata["help"])
    classes = [c for c in cls.__mro__ if c not in (object, tuple)]
    entries = [e for c in classes for e in attributes_entries(c.__dict__.get("__doc__"), names)]
    for keys, text in entries:  # exact names first, in the subclass's docs before its bases'
        for key in keys:
            if key in names:
                found.setdefault(key, text)
    for c in classes:
        docstrings, trailing = _source_docs(c)
        for source in (docstrings, trailing):
            for key, text in source.items():
                if key in names:
                    found.setdefault(key, text)
    for keys, text in entries:  # then shell patterns (``adapt_*``)
        for pattern in (k for k in keys if "*" in k):
            for key in fnmatch.filter(names, pattern):
                found.setdefault(key, text)
    return {k: plain_text(found[k]) for k in names if found.get(k)}


def type_text(tp: Any) -> str:
    """An annotation as a short string: ``int``, ``tuple[int, ...]``, ``Literal['a', 'b']``,
    ``float | None``."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is type(None):
        return "None"
    if tp is Any:
        return "Any"
    if origin is typing.Literal:
        return f"Literal[{', '.join(repr(a) for a in args)}]"
    if origin in (typing.Union, types.UnionType):
        return " | ".join(type_text(a) for a in args)
    if origin is not None:
        name = getattr(origin, "__name__", str(origin))
        if not args:
            return name
        parts = ["..." if a is Ellipsis else type_text(a) for a in args]
        return f"{name}[{', '.join(parts)}]"
    return getattr(tp, "__name__", str(tp))


def yaml_text(value: Any) -> str:
    """A value the way ``--set key=VALUE`` reads it back (YAML flow style; tuples as lists)."""

    def plain(v):
        if isinstance(v, (list, tuple)):
            return [plain(x) for x in v]
        if isinstance(v, dict):
            return {k: plain(x) for k, x in v.items()}
        return v

    try:
        text = yaml.safe_dump(plain(value), default_flow_style=True, width=10**6)
    except yaml.YAMLError:
        return repr(value)
    return text.removesuffix("...\n").strip()


@dataclasses.dataclass(frozen=True)
class Key:
    """One config key as ``show`` lists it.

    Attributes:
      key: the key (dotted for a nested config's field).
      type: its annotation as text.
      default: the dataclass default (YAML syntax), or ``(required)``.
      help: the field's help text ("" without one).
    """

    key: str
    type: str
    default: str
    help: str


_REQUIRED = object()
CELL_WIDTH = 24


def _defaults(cls: type) -> dict[str, Any]:
    """Field name -> default of a dataclass or ``NamedTuple`` class (``_REQUIRED`` for none)."""
    if not dataclasses.is_dataclass(cls):
        return {name: cls._field_defaults.get(name, _REQUIRED) for name in cls._fields}
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
        else:
            out[f.name] = _REQUIRED
    return out


def config_keys(cls: type, prefix: str = "", defaults: Any = None, skip=()) -> list[Key]:
    """The keys of a ``Config`` dataclass in field order, a nested config's fields (a dataclass
    or a library ``NamedTuple``) expanded to ``name.field`` (its defaults from the outer
    default instance when there is one; the ``FIXED`` keys left out)."""
    helps = field_help(cls)
    own = _defaults(cls)
    keys = []
    for name, tp in config_fields(cls).items():
        if name in skip:
            continue
        default = own[name] if defaults is None else getattr(defaults, name, own[name])
        if is_record(tp):
            inner = default if isinstance(default, tp) else None
            keys += config_keys(tp, f"{prefix}{name}.", inner, fixed_keys(cls, name))
            continue
        text = "(required)" if default is _REQUIRED else yaml_text(default)
        keys.append(Key(prefix + name, type_text(tp), text, helps.get(name, "")))
    return keys


def resolve(name: str, quick: bool = False, allow_module: bool = False):
    """``(experiment name, its record, config file or None, the file's values)`` for a config
    name, a YAML path or the name of an experiment package without a config."""
    from experiments.framework.registry import load_experiment, package_experiments

    text = str(name)
    root = configs_dir()
    is_path = text.endswith((".yaml", ".yml")) or Path(text).is_file()
    own = root / f"{text}{'_quick' if quick else ''}.yaml"
    if not is_path and not own.is_file() and text in package_experiments():
        return text, load_experiment(text), None, {}
    if not is_path and not own.is_file() and root.is_dir():
        hint = did_you_mean(text, sorted({*config_stems(root), *package_experiments()}))
        if hint:
            raise ConfigError(f"config: unknown experiment {text!r}{hint} (no config file {own})")
    path, _, _ = resolve_config_path(text, quick)
    raw = load_yaml(path)
    module = str(raw.pop("experiment"))
    return module, load_experiment(module, allow_module), path, raw


def render(name: str, experiment, path: Path | None, values: dict[str, Any]) -> str:
    """The text ``show`` prints for the experiment ``name`` (its record ``experiment``): a
    header, then one aligned row per key."""
    keys = config_keys(experiment.config_cls)
    values = dotted(values)
    lines = [f"{name}: {experiment.description}" if experiment.description else name]
    lines.append(f"config: {path}" if path is not None else "config: none (the defaults)")
    header = ["key", "type", "default"] + (["config"] if path is not None else []) + ["help"]
    rows = []
    for k in keys:
        row = [k.key, k.type, k.default]
        if path is not None:
            row.append(yaml_text(values[k.key]) if k.key in values else "")
        rows.append([*row, k.help])
    # a cell longer than CELL_WIDTH (a long tuple default) spills over instead of widening
    # its whole column
    widths = [
        max(len(r[i]) for r in [header, *rows] if len(r[i]) <= CELL_WIDTH)
        for i in range(len(header) - 1)
    ]
    for row in [header, *rows]:
        cells = [c.ljust(w) for c, w in zip(row[:-1], widths, strict=True)]
        lines.append("  ".join([*cells, row[-1]]).rstrip())
    reserved = "reserved keys: seed (int, default 0), seeds (int: vmapped Monte Carlo seeds), "
    lines.append(reserved + "sweep ({key: [values]})")
    if experiment.traced:
        lines.append(f"traced (one vmapped call per --sweep): {', '.join(experiment.traced)}")
    return "\n".join(lines)


def main(name: str, quick: bool = False, allow_module: bool = False) -> int:
    """Print the keys of the experiment ``name`` resolves to; returns the exit status."""
    module, experiment, path, values = resolve(name, quick, allow_module)
    print(render(module, experiment, path, values))
    return 0
