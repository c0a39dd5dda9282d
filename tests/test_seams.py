"""No module of the library reaches into another package's private names (issue: public seams).

A name ``_x`` of ``safejax.A.m`` may be used inside package ``safejax.A``; from any other
package it must be given a public name first. Scanned with ``ast`` over ``safejax/``: imports
of private names and attribute reads ``alias._x`` / ``alias.m._x`` on imported safejax modules.
"""

import ast
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1] / "safejax"
SHARED = {"_checks", "_progress"}  # the house's ground: private by convention, shared by all


def _package(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 2 else parts[-1]


def _module(path: pathlib.Path) -> str:
    return ".".join(path.relative_to(ROOT.parent).with_suffix("").parts)


def _violations(source: str, module: str):
    pkg = _package(module)
    tree = ast.parse(source)
    alias = {}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("safejax"):
            for a in node.names:
                target = f"{node.module}.{a.name}"
                alias[a.asname or a.name] = target
                private = a.name.startswith("_") and a.name not in SHARED
                if private and _package(target) != pkg:
                    found.append(f"{module}: from {node.module} import {a.name}")
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("safejax"):
                    alias[a.asname or a.name.split(".")[0]] = a.name if a.asname else "safejax"
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Attribute) and node.attr.startswith("_")):
            continue
        if node.attr.startswith("__") or node.attr in SHARED:
            continue
        chain, base = [], node.value
        while isinstance(base, ast.Attribute):
            chain.append(base.attr)
            base = base.value
        if isinstance(base, ast.Name) and base.id in alias:
            target = ".".join([alias[base.id], *reversed(chain)])
            if _package(target + ".x") != pkg:
                found.append(f"{module}: {target}.{node.attr}")
    return found


def test_no_cross_package_private_names():
    files = sorted(ROOT.rglob("*.py"))
    assert len(files) > 50
    found = [v for p in files for v in _violations(p.read_text(), _module(p))]
    assert not found, "\n".join(found)


def test_the_scan_catches_a_private_use():
    source = (
        "from safejax.gp import exact as e\nfrom safejax import envs\n"
        "from safejax.planning import _grid_private\nimport safejax.gp.nn as nn\n"
        "x = e._predict_blocks\ny = envs.wind._sample\nz = nn._update\n"
    )
    found = _violations(source, "safejax.rl.probe")
    assert len(found) == 4, found
    # from inside gp, gp's own privates are allowed: only the planning and envs uses remain
    assert len(_violations(source, "safejax.gp.probe")) == 2
