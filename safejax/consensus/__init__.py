"""Consensus over time-varying graphs: weight matrices, assumption checks, FODAC, max-consensus."""

from safejax.consensus import fodac

__all__ = ["fodac"]
