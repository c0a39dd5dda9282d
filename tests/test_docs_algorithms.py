"""docs/algorithms.md maps the sources' numbers to code: every name it gives must exist."""

import importlib
import pathlib
import re

DOC = pathlib.Path(__file__).resolve().parents[1] / "docs" / "algorithms.md"


def _references():
    """(module, [names]) for every ``safejax.module[:name, name...]`` cell of the tables."""
    refs = []
    for cell in re.findall(r"`(safejax\.[\w.]+(?::\w+)?)`((?:, `\w+`)*)", DOC.read_text()):
        head, more = cell
        mod, _, first = head.partition(":")
        names = ([first] if first else []) + re.findall(r"`(\w+)`", more)
        refs.append((mod, names))
    return refs


def test_every_mapped_name_exists():
    refs = _references()
    assert len(refs) >= 50  # the tables were parsed
    missing = []
    for mod, names in refs:
        try:
            m = importlib.import_module(mod)
        except ImportError:
            # a dotted path ending in an attribute (safejax.planning.reach:fr_boxes is split above)
            parent, _, attr = mod.rpartition(".")
            m = getattr(importlib.import_module(parent), attr, None)
            if m is None:
                missing.append(mod)
                continue
        missing += [f"{mod}:{n}" for n in names if not hasattr(m, n)]
    assert not missing, missing
