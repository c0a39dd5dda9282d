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


# --- layers and circles --------------------------------------------------------------------

# The house's layers, lowest first: a package may import its own layer or lower ones only.
LAYERS = (
    {"_checks", "_progress", "fixpoint", "buffers", "geometry", "distributed", "testing"},
    {"gp", "consensus", "envs"},
    {"lidgpr", "dslap", "planning"},
    {"rl"},
)
LAYER = {name: i for i, names in enumerate(LAYERS) for name in names}


def _imports(path: pathlib.Path):
    """Top-level safejax packages / modules imported anywhere in a file (function bodies too)."""
    tree = ast.parse(path.read_text())
    found = set()
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("safejax"):
            names = (
                [f"{node.module}.{a.name}" for a in node.names]
                if node.module == "safejax"
                else [node.module]
            )
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names if a.name.startswith("safejax.")]
        found |= {n.split(".")[1] for n in names if n.count(".") >= 1}
    return found


def _package_graph():
    graph = {}
    for path in ROOT.rglob("*.py"):
        rel = path.relative_to(ROOT).parts
        if len(rel) == 1 and rel[0] == "__init__.py":
            continue
        pkg = rel[0].removesuffix(".py")
        graph.setdefault(pkg, set()).update(_imports(path) - {pkg})
    return graph


def test_packages_import_only_their_layer_or_lower_ones():
    graph = _package_graph()
    assert set(graph) <= set(LAYER), set(graph) - set(LAYER)  # a new package needs a layer
    upward = [f"{a} -> {b}" for a, deps in graph.items() for b in deps if LAYER[b] > LAYER[a]]
    assert not upward, upward


def test_no_import_circle_between_packages():
    graph = _package_graph()
    state = {}

    def visit(node, stack):
        state[node] = "open"
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                raise AssertionError(" -> ".join([*stack, node, nxt]))
            if nxt not in state:
                visit(nxt, [*stack, node])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [])


EXPERIMENTS = ROOT.parent / "experiments"


def test_reproduction_reports_never_import_their_run_side():
    packages = [p for p in EXPERIMENTS.iterdir() if (p / "__init__.py").is_file()]
    assert len(packages) >= 12 and (EXPERIMENTS / "framework").is_dir()
    bad = []
    for pkg in packages:
        for name in ("report.py", "problem.py"):
            path = pkg / name
            if not path.is_file():
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                mods = []
                if isinstance(node, ast.ImportFrom) and node.module:
                    mods = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
                elif isinstance(node, ast.Import):
                    mods = [a.name for a in node.names]
                if any(m.startswith("experiments.") and m.endswith(".run") for m in mods):
                    bad.append(f"{pkg.name}/{name}")
    assert not bad, bad
    # the framework never imports a reproduction (the registry finds them by folder)
    for path in (EXPERIMENTS / "framework").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                top = node.module.split(".")
                assert top[0] != "experiments" or top[1:2] in ([], ["framework"]), (path, top)


def test_every_library_config_has_check():
    """One config idiom: an immutable, hashable record with a ``check()`` that returns it
    validated (``ValueError`` naming the field); the library's entry points call it."""
    import importlib
    import inspect

    configs = []
    for path in sorted(ROOT.rglob("*.py")):
        tree = ast.parse(path.read_text())
        names = [n.name for n in tree.body if isinstance(n, ast.ClassDef)]
        names = [n for n in names if n.endswith("Config") and not n.startswith("_")]
        if names:
            module = importlib.import_module(_module(path).removesuffix(".__init__"))
            configs += [getattr(module, n) for n in names]
    assert len(configs) >= 10
    missing = [c.__qualname__ for c in configs if not inspect.isfunction(getattr(c, "check", None))]
    assert not missing, missing
