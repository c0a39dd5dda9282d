"""docs/algorithms.md maps the sources' numbers to code: every name it gives must exist, and every
name a dissertation chapter (Ch. N) or the second source (S2) maps says which source it follows."""

import importlib
import inspect
import pathlib
import re

DOC = pathlib.Path(__file__).resolve().parents[1] / "docs" / "algorithms.md"

REF = re.compile(r"`(safejax\.[\w.]+(?::\w+)?)`((?:, `\w+`)*)")


def _references():
    """(source, number, module, [names]) for every ``safejax.module[:name, name...]`` cell.

    ``source`` and ``number`` are the first two columns of the table row the cell is in (None
    outside a four-column table row); ``names`` is empty where the cell names a module.
    """
    refs = []
    for line in DOC.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        row = line.lstrip().startswith("|") and len(cells) == 4
        source, number = (cells[0], cells[1]) if row else (None, None)
        for head, more in REF.findall(line):
            mod, _, first = head.partition(":")
            names = ([first] if first else []) + re.findall(r"`(\w+)`", more)
            refs.append((source, number, mod, names))
    return refs


def _resolve(mod):
    """The module ``mod``, or the attribute a dotted path ends in; None when neither exists."""
    try:
        return importlib.import_module(mod)
    except ImportError:
        # a dotted path ending in an attribute (safejax.dslap.reach:fr_boxes is split above)
        parent, _, attr = mod.rpartition(".")
        return getattr(importlib.import_module(parent), attr, None)


def _prefixes(source):
    """The summary-line prefixes a row's source allows: ("Ch. 4", "Ch. 6") for "Ch. 4 / Ch. 6",
    ("Second source",) for "S2"; () for the other sources (R&W, Huber 2014)."""
    if source == "S2":
        return ("Second source",)
    parts = [p.strip() for p in (source or "").split("/")]
    if parts and all(re.fullmatch(r"Ch\. \d+", p) for p in parts):
        return tuple(parts)
    return ()


def test_every_mapped_name_exists():
    refs = _references()
    assert len(refs) >= 50  # the tables were parsed
    missing = []
    for _, _, mod, names in refs:
        m = _resolve(mod)
        if m is None:
            missing.append(mod)
            continue
        missing += [f"{mod}:{n}" for n in names if not hasattr(m, n)]
    assert not missing, missing


def test_mapped_docstrings_name_their_source():
    """Both sources number their algorithms from 1 ("Algorithm 1" is LiDGPR in Ch. 3 and adaptive
    path evaluation in the second source), so every name a Ch. N or S2 row maps starts its
    docstring's summary line with its source: ``Ch. N, ...`` or ``Second source, ...``."""
    checked, wrong = 0, []
    for source, number, mod, names in _references():
        prefixes = _prefixes(source)
        if not prefixes:
            continue
        m = _resolve(mod)
        assert m is not None, mod
        for label, obj in [(f"{mod}:{n}", getattr(m, n)) for n in names] or [(mod, m)]:
            first = (inspect.getdoc(obj) or "").partition("\n")[0]
            checked += 1
            if not any(re.match(re.escape(p) + r"\b", first) for p in prefixes):
                wrong.append(f"{label} ({source}, {number}): {first!r}")
    assert checked >= 90  # the chapter and S2 rows were parsed
    assert not wrong, "\n".join(wrong)
