"""Speed benchmarks against peer libraries; ``python -m benchmarks`` prints a table of ratios."""

import statistics
import time

import jax


def row(benchmark: str, case: str, ours_s: float, peer: str, peer_s: float) -> dict:
    """One table row; ``ratio = peer_s / ours_s`` (> 1: safejax is faster)."""
    return {
        "benchmark": benchmark,
        "case": case,
        "ours_s": ours_s,
        "peer": peer,
        "peer_s": peer_s,
        "ratio": peer_s / ours_s,
    }


def median_time(fn, reps: int, warmup: bool = False) -> float:
    """Median wall time of ``fn()`` (blocking on its result) over ``reps`` calls, after one
    untimed call when ``warmup`` (compilation)."""
    if warmup:
        jax.block_until_ready(fn())
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return statistics.median(times)
