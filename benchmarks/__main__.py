"""Run the benchmarks and print one table of speed ratios measured in the same run.

Usage::

    python -m benchmarks [--quick] [--only gp,lidgpr] [--json FILE]

Every ``benchmarks/bench_*.py`` module exposes ``run(quick: bool) -> list[dict]`` with rows
``{benchmark, case, ours_s, peer, peer_s, ratio}`` where ``ratio = peer_s / ours_s`` (> 1: we are
faster). Absolute times depend on the machine; only the ratios measured in one run are compared.
"""

from __future__ import annotations

import argparse
import importlib
import json
import pkgutil
import platform
import sys

import benchmarks


def _modules(only: set[str] | None):
    for info in sorted(pkgutil.iter_modules(benchmarks.__path__), key=lambda m: m.name):
        if not info.name.startswith("bench_"):
            continue
        short = info.name.removeprefix("bench_")
        if only and short not in only:
            continue
        yield short, importlib.import_module(f"benchmarks.{info.name}")


def format_table(rows: list[dict]) -> str:
    """Markdown table of benchmark rows."""
    lines = [
        "| benchmark | case | ours (s) | peer | peer (s) | ratio peer/ours |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['benchmark']} | {r['case']} | {r['ours_s']:.3g} | {r['peer']} | "
            f"{r['peer_s']:.3g} | {r['ratio']:.2f}x |"
        )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--quick", action="store_true", help="smaller sizes, fewer repetitions")
    parser.add_argument("--only", default="", help="comma-separated names (gp, lidgpr, ...)")
    parser.add_argument("--json", default=None, help="also write the rows to this JSON file")
    args = parser.parse_args(argv)
    only = {s for s in args.only.split(",") if s} or None
    rows: list[dict] = []
    for short, mod in _modules(only):
        print(f"running {short} ...", file=sys.stderr, flush=True)
        rows.extend(mod.run(args.quick))
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}; quick={args.quick}")
    print(format_table(rows))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
