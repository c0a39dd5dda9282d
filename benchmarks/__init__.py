"""Speed benchmarks against peer libraries; ``python -m benchmarks`` prints a table of ratios."""
