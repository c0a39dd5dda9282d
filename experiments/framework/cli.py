"""Command line: ``python -m experiments {run,reproduce,compare,list,show}``.

Exit status 0 on success; 2 for a bad config or option, a name with no config, nothing to
reproduce, or a run folder that may not be used this way (one line on stderr naming the key or
option and the way forward); 1 when an experiment fails while running, its metrics hold
undeclared nan / inf values (one line naming the key) or ``reproduce`` had failures; 130 on
Ctrl-C and 143 on SIGTERM (the run's lock released, one line naming ``--resume --out DIR``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shlex
import signal
import sys
from collections.abc import Sequence

os.environ.setdefault("MPLBACKEND", "Agg")

from experiments.framework.config import ConfigError, configs_dir, parse_overrides  # noqa: E402


def _plain(text: str) -> str:
    """Docstring markup for a terminal: ``x`` -> 'x', :func:`x` -> x."""
    from experiments.framework.show import plain_text

    return plain_text(text)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m experiments", description=_plain(__doc__))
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
    run.add_argument(
        "--out",
        help="run directory (default: results/NAME/<run-id>/ under the current directory, or "
        "under $SAFEJAX_RESULTS)",
    )
    run.add_argument(
        "--resume",
        action="store_true",
        help="continue from the checkpoints of an earlier run of this config",
    )
    run.add_argument(
        "--overwrite",
        action="store_true",
        help="delete the earlier run in --out first (never done without this flag)",
    )
    run.add_argument("--seeds", type=int, help="number of Monte Carlo seeds, vmapped")
    run.add_argument("--sweep", metavar="KEY=V1,V2,...", help="sweep one config key")
    run.add_argument("--seed", type=int, help="base seed (default: the config's, else 0)")
    run.add_argument("--no-progress", action="store_true", help="hide progress bars")

    rep = sub.add_parser("reproduce", help="run every configured experiment, rebuild the docs")
    rep.add_argument("--quick", action="store_true", help="run the _quick variants")
    rep.add_argument("--no-progress", action="store_true", help="hide progress bars")
    rep.add_argument(
        "--only",
        metavar="NAME,...",
        help="run these experiments and regenerate only their parts of the doc",
    )

    cmp_ = sub.add_parser("compare", help="the scalar metrics of several runs side by side")
    cmp_.add_argument("runs", nargs="+", metavar="RUN_DIR", help="run or sweep folders")
    cmp_.add_argument("--keys", nargs="+", default=(), metavar="PATTERN", help="shell patterns")
    cmp_.add_argument("--plot", metavar="FILE.png", help="one bar panel per numeric metric")
    cmp_.add_argument("--csv", metavar="FILE.csv", help="write the table as CSV")

    lst = sub.add_parser("list", help="list experiments and configs")

    show = sub.add_parser("show", help="an experiment's config keys: type, default and help")
    show.add_argument(
        "name", help="config name (configs/NAME.yaml), path to a YAML file, or experiment name"
    )
    show.add_argument("--quick", action="store_true", help="use configs/NAME_quick.yaml")
    for p in (run, rep, lst, show):
        p.add_argument(
            "--allow-module",
            action="store_true",
            help="let 'experiment:' name a module outside the experiments package",
        )
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread like Ctrl-C's ``KeyboardInterrupt``, so that a run
    unwinds the same way: its lock released, finished chunks kept, the resume command printed."""

    signum = signal.SIGTERM


def _terminate(signum, frame) -> None:
    raise Terminated


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """While the command runs, SIGTERM raises :class:`Terminated` (where its handler is the
    default one and this is the main thread); the previous handler is restored after."""
    try:
        previous = signal.getsignal(signal.SIGTERM)
        if previous is not signal.SIG_DFL:
            previous = None
        else:
            signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread
        previous = None
    try:
        yield
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())


def resume_command(argv: Sequence[str], out: str | os.PathLike) -> str:
    """The ``run`` command line ``argv`` with ``--resume --out OUT`` in place of its own
    ``--out`` / ``--resume`` / ``--overwrite``."""
    kept, skip = [], False
    for arg in argv:
        if skip:
            skip = False
        elif arg == "--out":
            skip = True
        elif not (arg.startswith("--out=") or arg in ("--resume", "--overwrite")):
            kept.append(arg)
    return shlex.join(["python", "-m", "experiments", *kept, "--resume", "--out", str(out)])


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    # Ctrl-C / SIGINT interrupts a run cleanly even when this process inherited SIGINT as
    # ignored (a job started with `&` from a script): without this the signal did nothing
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with _sigterm_as_interrupt():
            return _command(args)
    except ConfigError as err:
        print(f"error: {_one_line(err)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as err:  # Ctrl-C, or SIGTERM (Terminated, RunInterrupted.signum)
        out = getattr(err, "out", None)
        signum = int(getattr(err, "signum", signal.SIGINT))
        if args.command == "run" and out is not None:
            hint = f"finished chunks are kept; continue with: {resume_command(argv, out)}"
        else:
            hint = "finished runs and chunks are kept; continue a run with --resume --out DIR"
        end_bar = "" if getattr(args, "no_progress", True) else "\n"  # after a progress bar
        what = "terminated" if signum == signal.SIGTERM else "interrupted"
        print(f"{end_bar}{what}: {hint}", file=sys.stderr)
        return 128 + signum
    except Exception as err:
        from experiments.framework.runner import NonFiniteMetrics

        if not isinstance(err, NonFiniteMetrics):
            raise
        print(f"error: {_one_line(err)}", file=sys.stderr)
        return 1


def _command(args) -> int:
    if args.command == "run":
        return _run(args)
    if args.command == "reproduce":
        return _reproduce(args)
    if args.command == "compare":
        from experiments.framework import compare

        return compare.main(args.runs, args.keys, args.plot, args.csv)
    if args.command == "show":
        from experiments.framework import show

        return show.main(args.name, args.quick, args.allow_module)
    return _list(args)


def _run(args) -> int:
    from experiments.framework import runner
    from experiments.framework.report import scalar_metrics

    run = runner.run_experiment(
        args.name,
        quick=args.quick,
        overrides=parse_overrides(args.overrides),
        out=args.out,
        resume=args.resume,
        seeds=args.seeds,
        sweep=args.sweep,
        seed=args.seed,
        overwrite=args.overwrite,
        allow_module=args.allow_module,
        progress=not args.no_progress,
    )
    if run.results is not None:
        for key, value in scalar_metrics(run.results.metrics).items():
            print(f"  {key}: {value}")
    if run.sweep:
        key = json.loads((run.out / "sweep.json").read_text())["key"]
        print(sweep_summary(key, run.sweep))
    print(run.out)
    return 0


def sweep_summary(key: str, sweep) -> str:
    """A sweep's scalar metrics, one row per metric and one column per sweep point (a markdown
    table, like ``compare``'s)."""
    from experiments.framework.report import markdown_table, scalar_metrics

    flat = [scalar_metrics(results.metrics) for _, results in sweep]
    metrics = list(dict.fromkeys(k for f in flat for k in f))
    header = ["metric", *(f"{key}={value}" for value, _ in sweep)]
    rows = [(m, *(f.get(m) for f in flat)) for m in metrics]
    return markdown_table(header, rows).rstrip("\n")


def _reproduce(args) -> int:
    from experiments.framework import runner

    only = [n for n in args.only.split(",") if n] if args.only is not None else None
    outcome = runner.reproduce(
        quick=args.quick, progress=not args.no_progress, allow_module=args.allow_module, only=only
    )
    failed = [name for name, res in outcome if isinstance(res, BaseException)]
    for name, res in outcome:
        state = "skipped" if res is None else ("FAILED" if name in failed else str(res))
        print(f"{name}: {state}")
    return 1 if failed else 0


def _list(args) -> int:
    from experiments.framework.registry import describe_available

    root = configs_dir()
    if not root.is_dir():
        print(f"configs: {root} (no such directory; set SAFEJAX_CONFIGS=<clone>/configs)")
    else:
        print(f"configs: {root}")
    rows = describe_available(allow_module=args.allow_module)
    if not rows:
        print("no experiments or configs found")
        return 0
    shown = [(n, "no config" if v == "none" else v, m, d) for n, v, m, d in rows]
    width = max(len(r[0]) for r in shown)
    vwidth = max(len(r[1]) for r in shown) + 2
    for (name, variants, module, description), (_, found, _, _) in zip(shown, rows, strict=True):
        why = f": no {name}.yaml in {root}" if found == "none" else ""
        print(f"{name:<{width}}  {'[' + variants + ']':<{vwidth}}  {description}  ({module}){why}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
