"""Speed benchmarks against peer libraries; ``python -m benchmarks`` prints a table of ratios."""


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
