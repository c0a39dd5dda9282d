"""Progress inside a chunk: the runner's second bar (iterations, scenarios, tasks, methods).

An experiment passes ``progress.reporter(label)`` as the ``progress=`` callback of the library's
long calls (``dslap.loop.run``, ``fedgen.run``, ``online.run``) or calls ``progress.tick(label,
done, total)`` from its host loops. While the runner shows progress (``run`` with
``progress=True``, the CLI's default) each report moves a bar under the chunk bar (a new label
or total restarts it: give each piece of work its own label); otherwise ``reporter`` returns
None, so nothing is compiled into the program, and ``tick`` does nothing.

The callbacks are stable functions (one per label), so jitted calls that take them as static
arguments compile once. Under ``vmap`` (seeds) every member reports; the bar shows the furthest.
"""

from __future__ import annotations

import contextlib
import functools
import sys
from collections.abc import Callable, Iterator

from tqdm import tqdm

__all__ = ["reporter", "tick", "active", "showing"]

_sink: Callable[[str, int, int], None] | None = None


def tick(label: str, done: int, total: int) -> None:
    """Report ``done`` of ``total`` units of ``label`` in the current chunk (host values)."""
    if _sink is not None:
        _sink(label, int(done), int(total))


@functools.cache
def _callback(label: str) -> Callable[[int, int], None]:
    def report(done, total):
        tick(label, done, total)

    return report


def reporter(label: str) -> Callable[[int, int], None] | None:
    """A ``progress=(done, total)`` callback reporting under ``label``, or None when the runner
    shows no progress (then the library call compiles without any callback)."""
    return _callback(label) if _sink is not None else None


def active() -> bool:
    """Whether a runner bar is listening (part of a compile cache key, e.g. ``_ch6.run``)."""
    return _sink is not None


@contextlib.contextmanager
def showing(enabled: bool, desc: str = "") -> Iterator[None]:
    """Within the block, reports move one tqdm bar on stderr (``enabled``), labelled
    ``desc label``; the bar is removed at the end (the chunk bar stays)."""
    global _sink
    if not enabled:
        yield
        return
    bar = tqdm(desc=desc, total=0, position=1, leave=False, file=sys.stderr, unit="")

    current = [None]

    def sink(label, done, total):
        if label != current[0] or bar.total != total:  # a new piece of work
            current[0] = label
            bar.set_description(f"{desc} {label}".strip(), refresh=False)
            bar.reset(total)
        if done > bar.n:
            bar.update(done - bar.n)
            if done >= total:  # the last report of a piece is always shown
                bar.refresh()

    previous, _sink = _sink, sink
    try:
        yield
    finally:
        _sink = previous
        bar.close()
