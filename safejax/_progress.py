"""Progress callbacks of the library's long calls (``dslap.loop.run``, ``fedgen.run``,
``online.run``): ``progress(done, total)`` on the host after each iteration.

With ``progress=None`` (the default) nothing is added to the traced program. Inside ``jit`` the
callback goes through ``jax.debug.callback`` (unordered, so it does not serialize the program);
under ``vmap`` it runs once per batch member (e.g. once per seed), with the same ``done``.
"""

from __future__ import annotations

from collections.abc import Callable

import jax

from safejax import _checks

Progress = Callable[[int, int], object]


def check(progress) -> Progress | None:
    """``progress`` if it is None or callable, else a ValueError naming it."""
    if progress is not None and not callable(progress):
        raise ValueError(
            f"progress: expected None or a callable (done, total), got {type(progress).__name__}"
        )
    return progress


def tick(progress: Progress | None, done, total: int) -> None:
    """Report ``done`` of ``total`` iterations (``done`` may be traced); no-op for None."""
    if progress is None:
        return
    if _checks.is_concrete(done):
        progress(int(done), int(total))
    else:
        jax.debug.callback(lambda d: progress(int(d), int(total)), done)
