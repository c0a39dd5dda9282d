"""Command line: ``python -m experiments {run,reproduce,list}``.

Exit status 0 on success, 2 for a bad config / option (one line on stderr naming the key),
1 when an experiment fails while running or ``reproduce`` had failures.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

os.environ.setdefault("MPLBACKEND", "Agg")

from experiments.config import ConfigError, configs_dir, parse_overrides  # noqa: E402


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m experiments", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run one experiment config")
    run.add_argument("name", help="config name (configs/NAME.yaml) or path to a YAML file")
    run.add_argument("--quick", action="store_true", help="use configs/NAME_quick.yaml")
    run.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value (YAML syntax); repeatable",
    )
    run.add_argument("--out", help="run directory (default results/NAME/<run-id>/)")
    run.add_argument(
        "--resume",
        action="store_true",
        help="continue from the checkpoints of an earlier run of this config",
    )
    run.add_argument("--seeds", type=int, help="number of Monte Carlo seeds, vmapped")
    run.add_argument("--sweep", metavar="KEY=V1,V2,...", help="sweep one config key")
    run.add_argument("--seed", type=int, help="base seed (default: the config's, else 0)")
    run.add_argument("--no-progress", action="store_true", help="hide progress bars")

    rep = sub.add_parser("reproduce", help="run every configured experiment, rebuild the docs")
    rep.add_argument("--quick", action="store_true", help="run the _quick variants")
    rep.add_argument("--no-progress", action="store_true", help="hide progress bars")

    sub.add_parser("list", help="list experiments and configs")
    return parser


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        if args.command == "run":
            return _run(args)
        if args.command == "reproduce":
            return _reproduce(args)
        return _list()
    except ConfigError as err:
        print(f"error: {_one_line(err)}", file=sys.stderr)
        return 2


def _run(args) -> int:
    from experiments import runner
    from experiments.report import scalar_metrics

    run = runner.run_experiment(
        args.name,
        quick=args.quick,
        overrides=parse_overrides(args.overrides),
        out=args.out,
        resume=args.resume,
        seeds=args.seeds,
        sweep=args.sweep,
        seed=args.seed,
        progress=not args.no_progress,
    )
    if run.results is not None:
        for key, value in scalar_metrics(run.results.metrics).items():
            print(f"  {key}: {value}")
    print(run.out)
    return 0


def _reproduce(args) -> int:
    from experiments.registry import config_names

    if not config_names():
        print(f"reproduce: no configs in {configs_dir()}; nothing to reproduce")
        return 0
    from experiments import runner

    outcome = runner.reproduce(quick=args.quick, progress=not args.no_progress)
    failed = [name for name, res in outcome if isinstance(res, BaseException)]
    for name, res in outcome:
        state = "skipped" if res is None else ("FAILED" if name in failed else str(res))
        print(f"{name}: {state}")
    return 1 if failed else 0


def _list() -> int:
    from experiments.registry import describe_available

    rows = describe_available()
    if not rows:
        print(f"no experiments or configs found (configs directory: {configs_dir()})")
        return 0
    width = max(len(r[0]) for r in rows)
    vwidth = max(len(r[1]) for r in rows) + 2
    for name, variants, module, description in rows:
        print(f"{name:<{width}}  {'[' + variants + ']':<{vwidth}}  {description}  ({module})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
