"""A tiny host-side experiment for the runner's tests (``JIT_SIMULATE = False``): simulate uses
NumPy and the chunk index as a Python int, as the GP-PRM reproductions do."""

from __future__ import annotations

import dataclasses

import numpy as np

from experiments import Results

DESCRIPTION = "host-side NumPy experiment (test of the runner)"
TRACED = ()
JIT_SIMULATE = False


@dataclasses.dataclass(frozen=True)
class Config:
    chunks: int = 3
    size: int = 4


def num_chunks(config):
    return config.chunks


def simulate(config, key, chunk, traced):
    rng = np.random.default_rng([int(chunk), *np.asarray(key).tolist()])
    return {"x": rng.normal(size=config.size), "n": np.int64(int(chunk) * 10)}


def summarize(config, outputs, extras):
    return Results(metrics={"sum": float(np.sum(outputs["x"]))}, arrays=dict(outputs))
